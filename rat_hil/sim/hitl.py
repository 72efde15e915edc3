"""HITL: the firmware image on an emulated Cortex-M4F (QEMU netduinoplus2), fed by the twin.

The image is firmware/ports/qemu-netduinoplus2 (arm-none-eabi-gcc, the core unchanged): its
USART1 is the host link, USART2 the simulator bus, on which the board replaces the servo PWM
and sensor drivers with RAT_HIL_SERVO / RAT_HIL_SENSOR (the PX4 model: the simulator replaces
the drivers, the flight code does not know). This module is the simulator: it starts QEMU,
runs the twin, and relays the host link between QEMU's USART1 and a pseudo-terminal, so a
host talks to the emulated chip exactly as to `rat-hil sitl` (same pty, same RAT_INFO
capabilities, same RAT_SITL_TRUTH after every cluster state).

Everything else is the SITL's (rat_hil.sim.sitl.TwinBridge): the frame schedule, the servo model,
limp servos, episodes and ground truth. Per frame, in lockstep (default):

    host -> board  RAT_HIL_CLOCK (frame n, host bytes forwarded so far)
    board          feeds exactly those host bytes to ratfw_rx, then ratfw_tick_begin
    board -> host  RAT_HIL_FRAME phase 1 (result, state, episode, instructions) [+ RAT_HIL_SERVO]
    host           pulses -> servo model -> twin tick -> sample
    host -> board  RAT_HIL_SENSOR (tick n)
    board          ratfw_tick_end(sample)
    board -> host  RAT_HIL_FRAME phase 2 (result, instructions of tick_end and the policy)

and host bytes that arrive between frames are fed at once (RAT_HIL_CLOCK command 4, answered
by a phase 4 report), as the SITL's ratfw_rx.
So the firmware sees the same bytes between the same frames as in the SITL, and the same
episode gives the same cluster states (tests/test_hitl.py). --realtime paces the frames at the
tick rate as the SITL's does; with --board-timer the board's SysTick (60 Hz of QEMU's virtual
time) clocks the frames instead and this side only answers.

Instruction counts: QEMU runs with `-icount shift=0` (virtual time advances 1 ns per guest
instruction) and the board reads TIM2 at 1 GHz around each call: exact instruction counts
(not cycles: a Cortex-M4 needs about 1.1-1.5 cycles per instruction plus flash wait states).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import select
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.link.codec import Codec
from rat_hil.native.binding import (
    OBS_MODES,
    STEP_CLUSTER_DONE,
    STEP_OPEN,
    STEP_WAITING,
    make_sample,
)
from rat_hil.native.build import (
    ARM_TOOLCHAIN_FILE,
    BUILD_ROOT,
    CROSS_GCC,
    QEMU,
    qemu_argv,
)
from rat_hil.sim.child import accept_from, exit_text, stop
from rat_hil.sim.sitl import STATE_NAMES, Event, SitlOptions, SitlProcess, TwinBridge

IMAGE_TARGET = "ratfw_hitl"
#: RAT_HIL_CLOCK.command and RAT_HIL_FRAME.phase
PHASE_FRAME, PHASE_BEGIN, PHASE_END, PHASE_TIMER, PHASE_FEED, PHASE_BOOT = 0, 1, 2, 3, 4, 5
PHASE_SEMIHOST = 6
#: the simulator bus in lockstep: named pipes in QEMU's working directory (hitl_board.c)
PIPE_TO_BOARD, PIPE_FROM_BOARD = "hitl_to_board", "hitl_from_board"
FLAG_LOCKSTEP = 64
#: component id of the simulator on the simulator bus (the host link uses 255/190)
SIM_COMPONENT_ID = 191
#: an answer of the board takes microseconds; this only bounds a hung or crashed QEMU
ANSWER_TIMEOUT_S = 10.0


class HitlUnavailable(RuntimeError):
    """qemu-system-arm or the cross toolchain is missing."""


def check_tools() -> None:
    """Raise HitlUnavailable naming what is missing and how to install it."""
    missing = []
    if shutil.which(QEMU) is None:
        missing.append(f"{QEMU} (apt-get install qemu-system-arm): it emulates the chip")
    if shutil.which(CROSS_GCC) is None:
        missing.append(
            f"{CROSS_GCC} (apt-get install gcc-arm-none-eabi "
            "libnewlib-arm-none-eabi): it builds the firmware image"
        )
    if shutil.which("cmake") is None:
        missing.append("cmake (apt-get install cmake)")
    if missing:
        raise HitlUnavailable(
            "rat-hil hitl needs "
            + "; ".join(missing)
            + ". `rat-hil sitl` runs the same firmware core without them."
        )


def image_build_dir(policy_dir: str | os.PathLike[str] | None = None) -> Path:
    root = BUILD_ROOT  # firmware/build in a checkout, the user's cache when installed
    if policy_dir is None:
        return root / "hitl"
    digest = hashlib.sha256(str(Path(policy_dir).resolve()).encode()).hexdigest()[:12]
    return root / f"hitl-policy-{digest}"


def build_image(policy_dir: str | os.PathLike[str] | None = None) -> Path:
    """Build (incrementally) the HITL image, with an on-board policy if given; its path."""
    from rat_hil.native.build import cmake_build, dir_lock, forget_other_source

    check_tools()
    extra = ["--toolchain", str(ARM_TOOLCHAIN_FILE)]
    extra += ["-DRATFW_BUILD_HOST=OFF", "-DRATFW_BUILD_QEMU=ON"]
    if policy_dir is not None:
        extra += ["-DRATFW_WITH_POLICY=ON", f"-DRATFW_POLICY_DIR={Path(policy_dir).resolve()}"]
    build_dir = image_build_dir(policy_dir)
    elf = build_dir / "ports" / "qemu-netduinoplus2" / f"{IMAGE_TARGET}.elf"
    forget_other_source(build_dir)  # else the shortcut below builds the other tree
    if (build_dir / "CMakeCache.txt").is_file():
        # configured: the build alone (it re-runs CMake itself when a CMakeLists changed);
        # a configure under load costs seconds per start
        with dir_lock(build_dir):
            proc = subprocess.run(
                ["cmake", "--build", str(build_dir), "--target", IMAGE_TARGET],
                capture_output=True,
                text=True,
            )
        if proc.returncode == 0:
            return elf
    cmake_build(
        build_dir, build_type="MinSizeRel", tests=False, targets=[IMAGE_TARGET], extra=extra
    )
    return elf


def policy_id_of(policy_dir: str | os.PathLike[str]) -> str:
    """RATFW_POLICY_ID of a generated policy.h (what the image announces in RAT_INFO)."""
    m = re.search(
        r'#define RATFW_POLICY_ID "([0-9a-f]*)"', (Path(policy_dir) / "policy.h").read_text()
    )
    return m.group(1) if m else ""


class Qemu:
    """QEMU running the image; its USART1 (host link) and USART2 (simulator bus) are unix
    sockets that QEMU connects to at start, and two named pipes can carry the simulator bus
    through semihosting instead (use_pipes(): lockstep, whole messages per call)."""

    def __init__(self, elf: Path, icount: str | None = "shift=0,sleep=off") -> None:
        check_tools()
        self._dir = tempfile.mkdtemp(prefix="rat-hitl-")
        for name in (PIPE_TO_BOARD, PIPE_FROM_BOARD):
            os.mkfifo(os.path.join(self._dir, name))
        # read-write opens never block and keep the pipes open whoever comes first
        self.pipe_out = os.open(os.path.join(self._dir, PIPE_TO_BOARD), os.O_RDWR)
        self.pipe_in = os.open(os.path.join(self._dir, PIPE_FROM_BOARD), os.O_RDWR | os.O_NONBLOCK)
        self.piped = False
        listeners = {}
        for name in ("uart", "sim"):
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.bind(os.path.join(self._dir, name))
            sock.listen(1)
            sock.settimeout(0.2)
            listeners[name] = sock
        self.argv = [
            *qemu_argv(elf),
            *(["-icount", icount] if icount else []),
            "-chardev",
            f"socket,id=uart,path={self._dir}/uart",
            "-chardev",
            f"socket,id=sim,path={self._dir}/sim",
            "-serial",
            "chardev:uart",
            "-serial",
            "chardev:sim",
        ]
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            cwd=self._dir,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            self.uart = accept_from(listeners["uart"], self.proc, 20.0, QEMU)
            self.sim = accept_from(listeners["sim"], self.proc, 20.0, QEMU)
        except BaseException:
            self.close()
            raise
        finally:
            for sock in listeners.values():
                sock.close()
        for sock in (self.uart, self.sim):
            sock.setblocking(False)
        # QEMU's USART drops bytes that arrive before the board enabled it: wait for its word
        self.boot = self._read_boot()

    def send(self, data: bytes) -> None:
        """To the board on the simulator bus."""
        if self.piped:
            view = memoryview(data)
            while view:
                view = view[os.write(self.pipe_out, view) :]
        else:
            self.sim.sendall(data)

    @property
    def bus(self) -> int | socket.socket:
        """What the simulator bus reads from now: the semihosting pipe or USART2's socket."""
        return self.pipe_in if self.piped else self.sim

    def recv(self, timeout_s: float) -> bytes | None:
        """From the board on the simulator bus; None if nothing came within timeout_s."""
        src = self.bus
        ready, _, _ = select.select([src], [], [], timeout_s)
        if not ready:
            return None
        try:
            data = os.read(src, 65536) if self.piped else self.sim.recv(65536)
        except BlockingIOError:
            return None
        if not data:
            raise RuntimeError(f"{QEMU} closed the simulator bus: {exit_text(self.proc)}")
        return data

    def _read_boot(self) -> Any:
        codec = Codec()
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and self.proc.poll() is None:
            ready, _, _ = select.select([self.sim], [], [], 0.2)
            if ready:
                for msg in codec.feed(self.sim.recv(4096)):
                    if msg.get_type() == "RAT_HIL_FRAME" and int(msg.phase) == PHASE_BOOT:
                        return msg
        self.close()
        raise RuntimeError(f"the firmware in {QEMU} did not boot: {exit_text(self.proc)}")

    def close(self) -> None:
        for fd in (self.pipe_in, self.pipe_out):
            with contextlib.suppress(OSError):
                os.close(fd)
        for name in ("uart", "sim"):
            sock = getattr(self, name, None)
            if sock is not None:
                sock.close()
        stop(self.proc)
        shutil.rmtree(self._dir, ignore_errors=True)


@dataclass
class HitlCosts:
    """Instruction counts reported by the board (exact with -icount shift=0)."""

    #: consumed ticks: (state, tick_in_cluster, tick_begin, tick_end, policy step, estimator
    #: step, closed); the policy and estimator steps run inside tick_end
    ticks: list[tuple[int, int, int, int, int, int, bool]] = field(default_factory=list)
    #: feeds of host bytes: (instructions in ratfw_rx, valid frames, message types)
    rx: list[tuple[int, int, tuple[str, ...]]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        def stats(values: list[int]) -> dict[str, Any] | None:
            if not values:
                return None
            a = np.asarray(values, np.float64)
            return {
                "n": int(a.size),
                "mean": round(float(a.mean()), 1),
                "min": int(a.min()),
                "p50": int(np.median(a)),
                "max": int(a.max()),
            }

        running = [t for t in self.ticks if t[1] > 0]
        clusters, acc = [], 0
        for t in running:
            acc += t[2] + t[3]
            if t[6]:
                clusters.append(acc)
                acc = 0
        per_type: dict[str, list[int]] = {}
        for insn, frames, types in self.rx:
            if frames == 1 and len(types) == 1:  # one whole frame in this feed: attributable
                per_type.setdefault(types[0], []).append(insn)
        frames_total = sum(f for _, f, _ in self.rx)
        return {
            "tick": stats([t[2] + t[3] for t in running if not t[6]]),
            "tick_closing_cluster": stats([t[2] + t[3] - t[4] for t in running if t[6]]),
            "tick_begin": stats([t[2] for t in running]),
            "tick_end": stats([t[3] for t in running]),
            "cluster": stats(clusters),
            "policy_step": stats([t[4] for t in running if t[4] > 0]),
            "estimator_step": stats([t[5] for t in running if t[5] > 0]),
            "idle_tick": stats([t[2] + t[3] for t in self.ticks if t[1] == 0]),
            "rx_per_frame": (
                round(sum(i for i, _, _ in self.rx) / frames_total, 1) if frames_total else None
            ),
            "rx_by_type": {k: stats(v) for k, v in sorted(per_type.items())},
        }


class Hitl(TwinBridge):
    """The firmware image in QEMU + the twin + the host's pty (`rat-hil hitl`)."""

    def __init__(
        self,
        options: SitlOptions | None = None,
        on_event: Callable[[Event], None] | None = None,
        board_timer: bool = False,
    ) -> None:
        """board_timer: the board's SysTick clocks the frames (free running, QEMU's virtual time
        following wall time); default: the SITL's frame schedule (options.realtime as there)."""
        super().__init__(options, on_event)
        opt = self.opt
        if opt.servo_input != "pulse":
            raise ValueError("HITL drives the twin from the board's pulses (servo_input 'pulse')")
        if opt.watchdog_ticks is not None or not opt.truth or opt.tick_hz != DEFAULT_TICK_HZ:
            raise ValueError(
                f"HITL runs the image's defaults: {DEFAULT_TICK_HZ:g} Hz, the firmware's watchdog "
                "(the host sets it with RAT_CONFIG_SET), ground truth on"
            )
        self.elf = build_image(opt.policy_c)
        self.timer_mode = bool(board_timer)
        # the instruction clock either way; lockstep: virtual time jumps over idle time (it
        # only orders events), timer mode: it follows wall time while the chip sleeps
        self.qemu = Qemu(self.elf, "shift=0,sleep=on" if self.timer_mode else "shift=0,sleep=off")
        self.sim_codec = Codec(src_component=SIM_COMPONENT_ID)
        self._uart_codec = Codec()  # splits the firmware's host-link bytes into frames
        self._host_codec = Codec()  # names the host's frames (cost per message type)
        self.host_bytes = 0
        self._state = 0
        self._truth_by_tick: dict[int, bytes] = {}
        self._inbox: list[Any] = []
        self._uart_rx = bytearray()  # the board's host-link bytes not yet given to the host
        # a chip's timer: a frame more than a period late is dropped, not caught up (as
        # ports/cortex-m/main.c), so a slow emulation never runs a burst of frames that would
        # eat the host's watchdog budget
        self.max_lag_s = self.tick_s
        self.costs = HitlCosts()
        #: the on-board policy's id (its policy.h), "" without one
        self.policy_id = policy_id_of(opt.policy_c) if opt.policy_c else ""
        try:
            if self.timer_mode:
                self._sim_send(PHASE_TIMER, 0)
            else:  # lockstep: the bus moves to the semihosting pipes (whole messages per call)
                self._sim_send(PHASE_SEMIHOST, int(self._fw_lockstep))  # frame: initial lockstep
                self.qemu.piped = True
                ack = self._sim_wait("RAT_HIL_FRAME", PHASE_SEMIHOST)
                if int(ack.result) != 1:
                    raise RuntimeError("the board could not open the semihosting pipes")
        except BaseException:
            self.qemu.close()
            raise

    # -- the simulator bus ---------------------------------------------------------------------
    def _sim_send(self, command: int, frame: int) -> None:
        self.qemu.send(
            self.sim_codec.pack(
                "rat_hil_clock",
                frame=frame & 0xFFFFFFFF,
                host_bytes=self.host_bytes & 0xFFFFFFFF,
                command=command,
            )
        )

    def _sim_recv(self, timeout_s: float) -> bool:
        # Drain the host link while waiting for the board: QEMU's USART writes each byte as
        # its own socket message, so a few hundred unread bytes fill the socket, and then
        # QEMU (the board inside uart_write) waits for us while we wait for the board's
        # report: a stall until ANSWER_TIMEOUT_S.
        readable, _, _ = select.select([self.qemu.bus, self.qemu.uart], [], [], timeout_s)
        if self.qemu.uart in readable:
            self._drain_uart()
        if self.qemu.bus not in readable:
            return False
        data = self.qemu.recv(0.0)
        if data is None:
            return False
        self._inbox += self.sim_codec.feed(data)
        return True

    def _drain_uart(self) -> None:
        """Move what the board sent on the host link into _uart_rx (see _sim_recv)."""
        while True:
            try:
                data = self.qemu.uart.recv(65536)
            except BlockingIOError:
                return
            if not data:
                return
            self._uart_rx += data

    def _sim_wait(self, kind: str, phase: int | None = None) -> Any:
        """The next message of this kind (and phase) from the board; bounded."""
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while True:
            for k, msg in enumerate(self._inbox):
                if msg.get_type() == kind and (phase is None or int(msg.phase) == phase):
                    del self._inbox[: k + 1]
                    return msg
            left = deadline - time.monotonic()
            if left <= 0 or self.qemu.proc.poll() is not None:
                raise RuntimeError(
                    f"the firmware in {QEMU} did not answer ({kind} phase {phase}) "
                    f"within {ANSWER_TIMEOUT_S:g} s: {exit_text(self.qemu.proc)}"
                )
            self._sim_recv(left)

    def _on_report(self, rep: Any) -> None:
        """State changes and episodes from a board report (the SITL's _check_state)."""
        self._fw_lockstep = bool(int(rep.flags) & FLAG_LOCKSTEP)
        new, old = int(rep.state), self._state
        if new != old:
            self._state = new
            self._event(
                "state",
                state=STATE_NAMES.get(new, str(new)),
                previous=STATE_NAMES.get(old, str(old)),
                frame=self.frames,
                tick=int(rep.tick),
            )
        while self.episodes < int(rep.episode):  # an arm: a new episode, seeded as the host said
            last = self.episodes + 1 == int(rep.episode)
            self._new_episode(int(rep.seed) if last and int(rep.seeded) else None)

    # -- TwinBridge ----------------------------------------------------------------------------
    def _fw_state(self) -> int:
        return self._state

    def _feed_host(self, data: bytes) -> int:
        self.qemu.uart.sendall(data)
        self.host_bytes += len(data)
        types = tuple(m.get_type() for m in self._host_codec.feed(data))
        if self.timer_mode:
            return len(types)  # the board feeds them itself, as they come
        self._sim_send(PHASE_FEED, self.frames)
        rep = self._sim_wait("RAT_HIL_FRAME", PHASE_FEED)
        self.costs.rx.append((int(rep.insn_rx), int(rep.rx_frames), types))
        self._on_report(rep)
        return int(rep.rx_frames)

    def _firmware_out(self) -> bytes:
        out = bytearray()
        self._drain_uart()
        data, self._uart_rx = bytes(self._uart_rx), bytearray()
        if data:
            for msg in self._uart_codec.feed(data):
                out += msg.get_msgbuf()
                if msg.get_type() == "RAT_CONFIG":  # the configuration the firmware took
                    self._fw_estimated = int(msg.obs_mode) == OBS_MODES["estimated"]
                if msg.get_type() == "RAT_CLUSTER_STATE":
                    truth = self._truth_by_tick.pop(int(msg.tick), None)
                    if truth is not None:
                        out += truth
        return bytes(out)

    def _frame(self) -> str:
        self.frames += 1
        self._sim_send(PHASE_FRAME, self.frames)
        begin = self._sim_wait("RAT_HIL_FRAME", PHASE_BEGIN)
        return self._tick(begin)

    def _tick(self, begin: Any) -> str:
        """The rest of a frame after the board's phase 1 report: physics, sample, phase 2."""
        self._on_report(begin)
        result = int(begin.result)
        if result == STEP_WAITING:
            return "wait"
        if result != STEP_OPEN:
            raise RuntimeError(f"ratfw_tick_begin on the board returned {result}")
        servo = self._sim_wait("RAT_HIL_SERVO")
        pulses = np.asarray(servo.servo_us, np.float64)
        in_cluster = int(begin.tick_in_cluster) > 0
        sample = make_sample(
            self._physics_tick(bool(np.any(pulses > 0)), pulses, in_cluster=in_cluster)
        )
        self.qemu.send(
            self.sim_codec.pack(
                "rat_hil_sensor",
                tick=int(begin.frame),
                acc=list(sample.acc),
                gyro=list(sample.gyro),
                vel=list(sample.vel),
                quat=list(sample.quat),
                foot_force=list(sample.foot_force),
                contacts=int(sample.contacts),
            )
        )
        end = self._sim_wait("RAT_HIL_FRAME", PHASE_END)
        closed = int(end.result) == STEP_CLUSTER_DONE
        if closed:  # the twin now is the cluster's end: its truth follows the cluster state
            self._truth_by_tick[int(end.tick)] = self._truth_frame(
                int(end.cluster_id), int(end.tick)
            )
        self.costs.ticks.append(
            (
                int(end.state),
                int(begin.tick_in_cluster),
                int(begin.insn_begin),
                int(end.insn_end),
                int(end.insn_policy),
                int(end.insn_estimator),
                closed,
            )
        )
        self._on_report(end)
        return "cluster" if int(begin.tick_in_cluster) > 0 else "idle"

    # -- timer mode: the board's SysTick is the clock -------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        if not self.timer_mode:
            super().run(duration_s)
            return
        if self.master is None and self.slave is None and not self.slave_path:
            self.open_pty()
        end_at = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop:
            if end_at is not None and time.monotonic() >= end_at:
                break
            readable = self._wait([self.qemu.sim, self.qemu.uart], 0.1)
            if readable is None:
                continue
            if self.master is not None and self.master in readable:
                self._read_rx()
            if self.qemu.sim in readable:
                self._sim_recv(0.0)
            while True:  # every frame the board began: answer it
                begin = next(
                    (
                        m
                        for m in self._inbox
                        if m.get_type() == "RAT_HIL_FRAME" and int(m.phase) == PHASE_BEGIN
                    ),
                    None,
                )
                if begin is None:
                    break
                self._inbox.remove(begin)
                self.frames = int(begin.frame)
                self._tick(begin)
            self._pump_tx()

    def close(self) -> None:
        self._event("costs", **self.costs.summary())
        self.qemu.close()
        super().close()


class HitlProcess(SitlProcess):
    """`rat-hil hitl --events` as a child process (tests, benchmarks): as SitlProcess."""

    verb = "hitl"
