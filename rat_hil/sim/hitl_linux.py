"""`rat-hil hitl --board linux-aarch64`: the Linux port's binary (firmware/ports/linux,
cross-compiled with Debian's gcc-aarch64-linux-gnu) under qemu-aarch64-static, its real
drivers on a socket bus served by the device models of rat_hil.devices, fed by the twin.

    host <-> pty (TwinBridge) <-> this relay <-> pty <-> ratfw-linux --serial
                                                         ratfw-linux --i2c unix:SOCK <-> TwinRig

The port runs on its own timerfd at the tick rate (wall time, as on the robot); its bus leaf
is a Unix socket (ports/linux/linux_i2c.h), the only difference from the robot's binary
with /dev/i2c-1. At each tick's sample point (outputs written, sensors not yet read) the
leaf sends a tick marker; this side then reads the PCA9685 model's pulses, runs the twin's
tick and feeds the MPU-6050 and ADS1115 models with it (rat_hil.sim.sitl.devices.TwinRig, the
clock of `sitl --devices`), and answers, so the port reads this tick's sample.

The host sees the SITL's interface: the port is started with --sim (RAT_CAP_SITL and
SITL_TRUTH: episodes seeded by RAT_CMD_SITL_RESET) and RAT_SITL_TRUTH follows each
RAT_CLUSTER_STATE. `--board linux-native` runs the same port built for this machine (the
jitter bench: qemu-user's timing is not the robot's).
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
import tty
from collections.abc import Callable
from pathlib import Path

from rat_hil.devices.bus import BusStuck, BusTimeout, I2CError
from rat_hil.link.codec import Codec
from rat_hil.native.binding import OBS_MODES
from rat_hil.native.build import BUILD_ROOT, FIRMWARE_DIR, cmake_build, dir_lock
from rat_hil.sim.child import accept_from, exit_text, stop
from rat_hil.sim.sitl import STATE_NAMES, Event, SitlOptions, TwinBridge
from rat_hil.sim.sitl.devices import PulseTrace, TwinRig, board_cfg_default

BOARDS = ("linux-aarch64", "linux-native")
QEMU_USER = "qemu-aarch64-static"
CROSS_GCC = "aarch64-linux-gnu-gcc"
TOOLCHAIN_FILE = FIRMWARE_DIR / "cmake" / "aarch64-linux-gnu.cmake"
TARGET = "ratfw_linux"
#: ratdrv_err of the socket protocol (ports/linux/linux_i2c.h)
E_NACK, E_TIMEOUT, E_BUS_STUCK = -1, -2, -3
#: the tick marker's payload (linux_i2c_tick_t): frame, tick, cluster_id, seed, state,
#: tick_in_cluster, enabled, seeded
TICK = struct.Struct("<IIIIBBBB")
STATE_DISARMED, STATE_ARMED, STATE_FAULT = 0, 1, 3
#: truth frames kept for cluster states not yet relayed
TRUTH_KEEP = 64
#: the port answers the bus within this (bounds a hung emulator)
START_TIMEOUT_S = 30.0


class LinuxHitlUnavailable(RuntimeError):
    """The cross compiler or qemu-user is missing."""


def check_tools(board: str = "linux-aarch64") -> None:
    missing = []
    if shutil.which("cmake") is None:
        missing.append("cmake (apt-get install cmake)")
    if board == "linux-aarch64":
        if shutil.which(CROSS_GCC) is None:
            missing.append(
                f"{CROSS_GCC} (apt-get install gcc-aarch64-linux-gnu): it builds "
                "the port for the robot's computer"
            )
        if shutil.which(QEMU_USER) is None:
            missing.append(f"{QEMU_USER} (apt-get install qemu-user-static): it runs it here")
    if missing:
        raise LinuxHitlUnavailable(f"rat-hil hitl --board {board} needs " + "; ".join(missing))


def build_dir(board: str) -> Path:
    return BUILD_ROOT / board


def build_port(board: str = "linux-aarch64") -> Path:
    """Build (incrementally) ratfw-linux for the board; its path."""
    check_tools(board)
    out = build_dir(board)
    elf = out / "ports" / "linux" / "ratfw-linux"
    extra = ["-DRATFW_BUILD_HOST=OFF", "-DRATFW_BUILD_LINUX=ON", "-DRATFW_BUILD_TOOLS=OFF"]
    if board == "linux-aarch64":
        extra += ["--toolchain", str(TOOLCHAIN_FILE)]
    if (out / "CMakeCache.txt").is_file():
        with dir_lock(out):
            proc = subprocess.run(
                ["cmake", "--build", str(out), "--target", TARGET], capture_output=True, text=True
            )
        if proc.returncode == 0:
            return elf
    cmake_build(out, build_type="Release", tests=False, targets=[TARGET], extra=extra)
    return elf


def port_argv(board: str, elf: Path, *args: str) -> list[str]:
    return ([QEMU_USER] if board == "linux-aarch64" else []) + [str(elf), *args]


class LinuxHitl(TwinBridge):
    """ratfw-linux (under qemu-aarch64-static, or native) + the device models + the twin."""

    def __init__(
        self,
        options: SitlOptions | None = None,
        on_event: Callable[[Event], None] | None = None,
        board: str = "linux-aarch64",
        pulse_trace: str | None = None,
        jitter_log: str | None = None,
        port_args: tuple[str, ...] = (),
    ) -> None:
        super().__init__(options, on_event)
        opt = self.opt
        if board not in BOARDS:
            raise ValueError(f"board is one of {BOARDS}, not {board!r}")
        if opt.servo_input != "pulse" or opt.policy_c or opt.can or not opt.truth:
            raise ValueError(
                "--board linux-*: the servos see the PCA9685's pulses, the MAVLink "
                "link, ground truth on, no on-board policy"
            )
        self.board = board
        self.policy_id = ""
        self.elf = build_port(board)
        cfg = board_cfg_default()  # the port's defaults: channel map, foot sensor gain
        self.channels = [int(c) for c in cfg.pwm_cal.channel]
        self.rig = TwinRig(self.tick_s, float(cfg.foot_n_per_v))
        self._dir = tempfile.mkdtemp(prefix="rat-linux-hitl-")
        self._listen = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listen.bind(os.path.join(self._dir, "bus"))
        self._listen.listen(1)
        pm, ps = os.openpty()  # the port's serial device
        tty.setraw(pm)
        tty.setraw(ps)
        os.set_blocking(pm, False)
        self._port_master, self._port_slave = pm, ps
        state = os.path.join(self._dir, "state")
        os.mkdir(state)
        argv = port_argv(
            board,
            self.elf,
            "--i2c",
            f"unix:{self._dir}/bus",
            "--serial",
            os.ttyname(ps),
            "--sim",
            "--state-dir",
            state,
            "--tick-hz",
            f"{opt.tick_hz:g}",
            *port_args,
        )
        if jitter_log:
            argv += ["--jitter-log", jitter_log]
        self.proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        self._stderr: list[str] = []
        self._bus: socket.socket | None = None
        self._rx = bytearray()  # bus requests not yet whole
        self._fw_out_codec = Codec()
        self._host_codec = Codec()
        self._truth_by_tick: dict[int, bytes] = {}
        self._state = STATE_DISARMED
        self._trace = PulseTrace(pulse_trace) if pulse_trace else None
        self.markers = 0
        try:
            self._accept()
            self._serve_until_booted()
        except BaseException:
            self.close()
            raise

    # -- the port's process ------------------------------------------------------------------
    def _accept(self) -> None:
        self._listen.settimeout(0.2)
        self._bus = accept_from(self._listen, self.proc, START_TIMEOUT_S, "ratfw-linux")
        self._bus.setblocking(False)

    def _serve_until_booted(self) -> None:
        """The drivers' init runs before the first tick: serve it, then the tick clock starts
        (TwinRig.booted) at the first marker."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while self.markers == 0:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"ratfw-linux did not run a frame: {exit_text(self.proc)}")
            assert self._bus is not None
            ready, _, _ = select.select([self._bus], [], [], 0.2)
            if ready:
                self._serve_bus()

    # -- the bus -------------------------------------------------------------------------------
    def _serve_bus(self) -> None:
        assert self._bus is not None
        try:
            data = self._bus.recv(65536)
        except BlockingIOError:
            return
        if not data:
            raise RuntimeError(f"ratfw-linux closed the bus: {exit_text(self.proc)}")
        self._rx += data
        out = bytearray()
        while self._rx:
            n = self._request(self._rx, out)
            if n == 0:
                break
            del self._rx[:n]
        if out:
            self._bus.setblocking(True)
            self._bus.sendall(out)
            self._bus.setblocking(False)

    def _request(self, buf: bytearray, out: bytearray) -> int:
        """Serve one whole request at the start of buf into out; its length (0: incomplete)."""
        op = buf[0]
        bus = self.rig.bus
        if op == ord("X"):
            if len(buf) < 6:
                return 0
            addr, n_wr, n_rd = buf[1], buf[2] | buf[3] << 8, buf[4] | buf[5] << 8
            if len(buf) < 6 + n_wr:
                return 0
            try:
                rd = bus.transfer(addr, bytes(buf[6 : 6 + n_wr]), n_rd)
                out += b"\x00" + rd
            except I2CError as e:
                code = (
                    E_BUS_STUCK
                    if isinstance(e, BusStuck)
                    else (E_TIMEOUT if isinstance(e, BusTimeout) else E_NACK)
                )
                out += struct.pack("<b", code)
            return 6 + n_wr
        if op == ord("D"):
            if len(buf) < 5:
                return 0
            bus.delay_us(struct.unpack_from("<I", buf, 1)[0])
            out += b"\x00"
            return 5
        if op == ord("R"):
            out += struct.pack("<b", 0 if bus.recover() else E_BUS_STUCK)
            return 1
        if op == ord("T"):
            if len(buf) < 1 + TICK.size:
                return 0
            self._tick(*TICK.unpack_from(buf, 1))
            out += b"\x00"
            return 1 + TICK.size
        raise RuntimeError(f"ratfw-linux sent an unknown bus request {op:#x}")

    def _tick(
        self,
        frame: int,
        tick: int,
        cluster_id: int,
        seed: int,
        state: int,
        tick_in_cluster: int,
        enabled: int,
        seeded: int,
    ) -> None:
        """The sample point of one frame: the twin's tick under the chip's pulses."""
        if self.markers == 0:
            self.rig.booted()
        self.markers += 1
        self.frames = frame
        old, self._state = self._state, state
        if state != old:
            self._event(
                "state",
                state=STATE_NAMES.get(state, str(state)),
                frame=frame,
                previous=STATE_NAMES.get(old, str(old)),
                tick=tick,
            )
            if state == STATE_ARMED and old in (STATE_DISARMED, STATE_FAULT):
                self._new_episode(seed if seeded else None)
        pulses = self.rig.pulses_us(self.channels)
        if self._trace is not None:
            self._trace.write(frame, state, pulses)
        in_cluster = tick_in_cluster > 0
        sample = self._physics_tick(any(p > 0.0 for p in pulses), pulses, None, in_cluster)
        self.rig.feed(sample.acc, sample.gyro, sample.foot_force)
        if in_cluster:  # the cluster state of this tick, if it closes one, carries `tick`
            self._truth_by_tick[tick] = self._truth_frame(cluster_id, tick)
            if len(self._truth_by_tick) > TRUTH_KEEP:
                del self._truth_by_tick[min(self._truth_by_tick)]

    # -- TwinBridge ----------------------------------------------------------------------------
    def _fw_state(self) -> int:
        return self._state

    def _feed_host(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self._port_master, view) :]
            except BlockingIOError:
                select.select([], [self._port_master], [], 0.05)
        return len(self._host_codec.feed(data))

    def _firmware_out(self) -> bytes:
        out = bytearray()
        while True:
            try:
                data = os.read(self._port_master, 65536)
            except (BlockingIOError, OSError):
                break
            if not data:
                break
            for msg in self._fw_out_codec.feed(data):
                out += msg.get_msgbuf()
                kind = msg.get_type()
                if kind == "RAT_CONFIG":
                    self._fw_estimated = int(msg.obs_mode) == OBS_MODES["estimated"]
                    self._fw_lockstep = bool(msg.lockstep)
                elif kind == "RAT_CLUSTER_STATE":
                    truth = self._truth_by_tick.pop(int(msg.tick), None)
                    if truth is not None:
                        out += truth
        return bytes(out)

    def run(self, duration_s: float | None = None) -> None:
        """The port's timer is the clock: serve its bus, relay its link, until stop()."""
        if self.master is None and self.slave is None and not self.slave_path:
            self.open_pty()
        end_at = None if duration_s is None else time.monotonic() + duration_s
        assert self._bus is not None
        while not self._stop:
            if end_at is not None and time.monotonic() >= end_at:
                break
            if self.proc.poll() is not None:
                raise RuntimeError(f"ratfw-linux exited: {exit_text(self.proc)}")
            readable = self._wait([self._bus, self._port_master], 0.1)
            if readable is None:
                continue
            if self._bus in readable:
                self._serve_bus()
            if self.master is not None and self.master in readable:
                self._read_rx()
            self._pump_tx()

    def close(self) -> None:
        if getattr(self, "proc", None) is not None:
            stop(self.proc)  # the port switches its outputs off and stores its files
        if getattr(self, "_trace", None) is not None:
            self._trace.close()
        for fd in (getattr(self, "_port_master", None), getattr(self, "_port_slave", None)):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        for sock in (getattr(self, "_bus", None), getattr(self, "_listen", None)):
            if sock is not None:
                sock.close()
        if getattr(self, "_dir", None):
            shutil.rmtree(self._dir, ignore_errors=True)
        super().close()


def main_check() -> None:  # pragma: no cover - `python -m rat_hil.sim.hitl_linux`: build only
    print(build_port(sys.argv[1] if len(sys.argv) > 1 else "linux-aarch64"))


if __name__ == "__main__":  # pragma: no cover
    main_check()
