"""The SITL's serial side and frame clock: the host's pseudo-terminal (raw mode, a --link
symlink, unplugging it), the byte pump between it and the firmware, and run(), the loop that
schedules the firmware's frames (docs/timing.md).

The firmware counts frames, not seconds. Frames outside a cluster (disarmed, armed-waiting,
lockstep-waiting) are paced at the tick rate in wall time, so the watchdog keeps its meaning
in lockstep; cluster ticks run as fast as the physics allows in lockstep (default) and at the
tick rate with realtime=True (or when the firmware is free running, because then its clock is
wall time by definition). What a frame is belongs to the subclass (TwinBridge: the twin;
Sitl, Hitl: the firmware).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import time
import tty
from collections.abc import Callable
from typing import Any

from rat_hil.protocol import STATE_ARMED, STATE_RUNNING
from rat_hil.sim.sitl.options import Event, SitlOptions
from rat_hil.sim.sitl.pty_link import PtyLink

#: A paced frame that starts later than this after its slot moves the frame clock
#: (TwinBridge.max_lag_s; docs/timing.md)
FRAME_SLIP_S = 0.002


class FrameClock:
    """The host's pty, the byte pump and the frame schedule; a subclass supplies the frames
    (_frame) and the firmware's side (_feed_host, _firmware_out, _fw_state). run() loops until
    stop(); safe to stop() from another thread."""

    def __init__(self, opt: SitlOptions, on_event: Callable[[Event], None] | None = None) -> None:
        self.opt = opt
        self.on_event = on_event
        self.tick_s = 1.0 / opt.tick_hz
        #: the firmware's lockstep setting as last known (RAT_CONFIG_SET may change it)
        self._fw_lockstep = (not opt.realtime) if opt.lockstep is None else opt.lockstep
        self.frames = 0  # firmware frames (ratfw_tick_begin calls: the firmware's frame clock)
        self._host_frame_at: tuple[int, float] | None = None  # (frame, wall time) of last rx
        self._out = bytearray()
        self.out_dropped = 0
        self._stop = False
        self._unplug_requested = False
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self.master: int | None = None
        self.slave: int | None = None
        #: more ports of the robot's bus (the CAN SITL's --can-node ptys): read and pumped by
        #: run() beside the host's pty; their records go to _feed_node
        self.side_ports: list[Any] = []
        self.slave_path = ""
        #: the --link symlink (removed at close only if it is still this SITL's)
        self.link: PtyLink | None = None
        #: a paced frame that starts later than this after its slot moves the schedule: the
        #: clock slips instead of running catch-up frames back to back (docs/timing.md)
        self.max_lag_s = FRAME_SLIP_S

    # -- what a firmware backend supplies ----------------------------------------------------
    def _fw_state(self) -> int:
        raise NotImplementedError

    def _feed_host(self, data: bytes) -> int:
        """Give received host bytes to the firmware; returns the valid frames among them."""
        raise NotImplementedError

    def _firmware_out(self) -> bytes:
        """Bytes the firmware sent to the host since the last call (truth included)."""
        raise NotImplementedError

    def _from_session_host(self) -> bool:
        """Whether the frames just fed came from the session's host (they fed the watchdog);
        a backend that cannot tell says yes."""
        return True

    def _feed_node(self, records: bytes) -> int:
        """Records from another node of the bus (side_ports) for the firmware."""
        return 0

    def _frame(self) -> str:
        """One firmware frame; returns "wait", "idle" or "cluster"."""
        raise NotImplementedError

    def _after_frame(self) -> None:
        """Called by run() after each frame, on run()'s thread (TwinBridge: the viewer)."""

    # -- pty ------------------------------------------------------------------------------------
    def open_pty(self, link: str | os.PathLike[str] | None = None) -> str:
        master, slave = os.openpty()
        # raw on both ends: no echo, no line editing, no CR/LF mangling of binary frames
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave  # the SITL keeps the slave open: no EIO churn
        self.slave_path = os.ttyname(slave)
        if link is not None:
            self.link = PtyLink.make(link, self.slave_path)
        self._event("pty", path=self.slave_path, link=str(link) if link else None)
        return self.slave_path

    def unplug(self) -> None:
        """Fault injection: the cable is pulled. The host sees the port vanish; the firmware
        keeps running and sees silence (its watchdog must disarm)."""
        if self.master is None:
            return
        self._close_pty()
        self._event("unplugged", frame=self.frames)

    def _close_pty(self) -> None:
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None
        self._out.clear()

    def _handle_requests(self) -> None:
        """What other threads or signal handlers asked for (request_unplug, ...)."""
        if self._unplug_requested:
            self._unplug_requested = False
            self.unplug()

    def _wait(self, extra: list[Any], timeout_s: float) -> list[Any] | None:
        """select() on the wake pipe, the host's pty (writable too while output waits) and
        `extra`: what is readable, or None when the wake pipe woke it (other threads'
        requests handled: the loop looks at its stop flag again)."""
        rlist = [self._wake_r, *extra]
        if self.master is not None:
            rlist.append(self.master)
        wlist = [self.master] if self.master is not None and self._out else []
        readable, _, _ = select.select(rlist, wlist, [], timeout_s)
        if self._wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                os.read(self._wake_r, 64)
            self._handle_requests()
            return None
        return readable

    def request_unplug(self) -> None:
        """unplug() from a signal handler or another thread: done by the loop, race-free."""
        self._unplug_requested = True
        self.stop_wake()

    def stop_wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")

    def stop(self) -> None:
        self._stop = True
        self.stop_wake()

    def close(self) -> None:
        # the link first, while the pty is still ours: once it is closed another SITL may get
        # the same /dev/pts number and link it; a link a newer SITL replaced stays (PtyLink)
        if self.link is not None:
            with contextlib.suppress(OSError):
                self.link.remove()
            self.link = None
        self._close_pty()
        for side in self.side_ports:
            side.close()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    # -- events ---------------------------------------------------------------------------------
    def _event(self, kind: str, **fields: Any) -> None:
        if self.on_event is not None:
            self.on_event({"event": kind, "t": round(time.monotonic(), 6), **fields})

    # -- byte pump --------------------------------------------------------------------------------
    def _queue(self, data: bytes) -> None:
        if self.master is None:
            return
        self._out += data
        if len(self._out) > 1 << 16:  # nobody reads: keep the newest, count the loss
            cut = len(self._out) - (1 << 16)
            self.out_dropped += cut
            del self._out[:cut]

    def _pump_tx(self) -> None:
        data = self._firmware_out()
        if data:
            self._queue(data)
        for side in self.side_ports:
            side.pump()
        if self.master is None or not self._out:
            return
        try:
            n = os.write(self.master, self._out)
            del self._out[:n]
        except BlockingIOError:
            pass  # the host is not reading; keep the bytes for later
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                self.unplug()
            else:
                raise

    def _read_rx(self) -> bool:
        """Feed available bytes to the firmware; True if it got at least one valid frame."""
        assert self.master is not None
        try:
            data = os.read(self.master, 65536)
        except BlockingIOError:
            return False
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                self.unplug()
                return False
            raise
        if not data:
            return False
        frames = self._feed_host(data)
        if frames and self._from_session_host():
            self._host_frame_at = (self.frames, time.monotonic())
        return frames > 0

    # -- main loop --------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        """Serve until stop() (or for duration_s)."""
        if self.master is None and self.slave is None and not self.slave_path:
            self.open_pty()
        tick_s = self.tick_s
        end_at = None if duration_s is None else time.monotonic() + duration_s
        next_frame = time.monotonic()
        eager = False  # run the next frame now (lockstep cluster in progress / action arrived)
        while not self._stop:
            now = time.monotonic()
            if end_at is not None and now >= end_at:
                break
            timeout = 0.0 if eager else max(0.0, next_frame - now)
            readable = self._wait(
                [p.master for p in self.side_ports if p.master is not None], timeout
            )
            if readable is None:
                continue
            if (
                self.master is not None
                and self.master in readable
                and self._read_rx()
                and self._eager_allowed()
                and fw_active(self._fw_state())
            ):
                eager = True  # an action may have arrived: the waiting boundary can go on
            for side in self.side_ports:
                if side.master is not None and side.master in readable:
                    self._feed_node(side.read())
            now = time.monotonic()
            if eager or now >= next_frame:
                kind = self._frame()
                self._after_frame()
                if eager or now - next_frame > self.max_lag_s:
                    # Started late (the process was descheduled): the clock slips instead of
                    # running catch-up frames back to back, which would leave the host less
                    # than the tick after a cluster state that a robot's timer gives it.
                    next_frame = now + tick_s
                else:
                    next_frame += tick_s
                eager = kind == "cluster" and self._eager_allowed()
            self._pump_tx()

    def _eager_allowed(self) -> bool:
        return not self.opt.realtime and self._fw_lockstep


def fw_active(state: int) -> bool:
    return state in (STATE_ARMED, STATE_RUNNING)
