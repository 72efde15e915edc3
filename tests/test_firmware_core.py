"""The C firmware core: its ctest suite (plain and under ASan/UBSan), and the core through the
ctypes binding (rat_hil.native.binding, .firmware) against hand-computed values and the Python
reference.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rat_hil import protocol
from rat_hil.core.cluster import TimeCluster
from rat_hil.native.binding import (
    MAP_ACTION_CLAMPED,
    MAP_LIMITED,
    STEP_CLUSTER_DONE,
    STEP_TICK,
    STEP_WAITING,
    CCluster,
    calibration_hash,
    servo_cal,
    servo_map,
    us_to_angle,
)
from rat_hil.native.build import cmake_build
from rat_hil.native.firmware import Firmware
from rat_hil.protocol import STATE_ARMED, STATE_DISARMED, STATE_RUNNING, dialect

REPO = Path(__file__).resolve().parents[1]
BUILD = REPO / "firmware" / "build"

pytestmark = pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")


def _ctest(build_dir: Path) -> str:
    proc = subprocess.run(
        ["ctest", "--test-dir", str(build_dir), "--output-on-failure"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_ctest_suite() -> None:
    build_dir = cmake_build(BUILD / "pytest-debug", build_type="Debug")
    out = _ctest(build_dir)
    assert "100% tests passed" in out
    for name in (
        "test_cluster",
        "test_servo",
        "test_fw",
        "test_link",
        "test_imu_calib",
        "test_foot_calib",
        "test_est_legs",
        "test_est_servo",
        "test_nolink",
        "fuzz_rx_short",
        "fuzz_can_short",
    ):
        assert name in out


@pytest.mark.slow
def test_ctest_suite_asan_ubsan() -> None:
    build_dir = cmake_build(BUILD / "pytest-asan", build_type="Debug", sanitize=True)
    assert "100% tests passed" in _ctest(build_dir)


def test_core_objects_have_no_globals() -> None:
    """No mutable state outside the caller-owned ratfw_t (no .data/.bss symbols)."""
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("needs nm")
    build_dir = cmake_build(BUILD / "pytest-debug", build_type="Debug")
    core = sorted((build_dir / "CMakeFiles" / "ratfw_objects.dir").rglob("*.o"))
    links = sorted((build_dir / "CMakeFiles" / "ratfw_link_objects.dir").rglob("*.o"))
    assert [o.name.split(".")[0] for o in core] == [
        "ratfw",
        "ratfw_calib",
        "ratfw_cluster",
        "ratfw_config",
        "ratfw_estimator",
        "ratfw_imu_calib",
        "ratfw_init",
        "ratfw_outputs",
        "ratfw_servo",
        "ratfw_session",
        "ratfw_state",
        "ratfw_status",
        "ratfw_tick",
    ]
    assert "ratfw_link_mavlink" in [o.name.split(".")[0] for o in links]
    objs = core + links
    for obj in objs:
        syms = subprocess.run(
            [nm, "-f", "sysv", str(obj)], capture_output=True, text=True, check=True
        ).stdout
        rows = [[c.strip() for c in line.split("|")] for line in syms.splitlines() if "|" in line]
        # a const table of function pointers (a transport's ops) is .data.rel.ro in PIC code:
        # written once by the loader's relocation, read-only after
        mutable = [
            r for r in rows if r[2] in ("b", "B", "d", "D") and not r[6].startswith(".data.rel.ro")
        ]
        assert not mutable, f"{obj.name}: {mutable}"


#: RATFW_LINKS -> (flash limit, symbols the image must have, symbols it must not have)
_CM4_IMAGES = {
    "mavlink": (
        32 * 1024,
        ("ratfw_link_mavlink", "ratfw_port_uart_rx_isr"),
        ("ratfw_link_can", "ratfw_port_can_rx_isr", "board_link_can"),
    ),
    "can": (
        32 * 1024,
        ("ratfw_link_can", "ratfw_port_can_rx_isr"),
        ("ratfw_link_mavlink", "ratfw_port_uart_rx_isr", "board_link_can"),
    ),
    "mavlink;can": (
        48 * 1024,
        (
            "ratfw_link_mavlink",
            "ratfw_link_can",
            "board_link_can",
            "ratfw_port_uart_rx_isr",
            "ratfw_port_can_rx_isr",
        ),
        (),
    ),
}


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="needs arm-none-eabi-gcc")
@pytest.mark.parametrize("links", list(_CM4_IMAGES))
def test_cortex_m_port_builds_the_whole_core(links: str) -> None:
    """ports/cortex-m: the core, the port and the flash calibration record cross-compile
    warning-free (-Werror) for a Cortex-M4F with each choice of host links (RATFW_LINKS), and
    the image has exactly the links chosen.

    Flash limits: a board with one host link (a UART or a CAN bus) builds a single-link image,
    and that is the one that must fit a small MCU, 32 KiB (21.8 kB MAVLink only, 25.0 kB CAN
    only when measured; docs/results/firmware_footprint.md). The both-links image (the default,
    board_link_can() picks one at boot) is for boards that offer both and have the flash: its
    limit is 48 KiB, about 15 kB above the 32.8 kB measured, the room for the protocol to grow
    (a second transport would not fit 32 KiB: each costs 8-11 kB). Static RAM < 16 KiB for all.
    """
    from rat_hil.bench.firmware_footprint import build, elf_sizes, symbol_size

    limit, has, lacks = _CM4_IMAGES[links]
    elf = build(BUILD / f"pytest-cortex-m4-{links.replace(';', '-')}", links=links)
    sizes = elf_sizes(elf)
    assert sizes["flash"] < limit and sizes["ram_static"] < 16 * 1024, sizes
    assert (symbol_size(elf, "g_fw") or 0) > 4096  # the ratfw_t
    syms = subprocess.run(
        ["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    for name in (
        "ratfw_tick_begin",
        "ratfw_cluster_close",
        "ratfw_servo_map",
        "ratfw_port_timer_isr",
        "ratfw_port_calib_unpack",
        "ratfw_port_calib_poll",
        "Reset_Handler",
        *has,
    ):
        assert f" {name}\n" in syms, name
    for name in lacks:
        assert f" {name}\n" not in syms, name


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="needs arm-none-eabi-gcc")
def test_single_link_port_refuses_a_board_that_picks_the_link() -> None:
    """A MAVLink-only image has no board_link_can and no CAN entry points: a board file that
    picks its link at run time, or drives the CAN ISR entry points, does not compile."""
    import tempfile

    from rat_hil.bench.firmware_footprint import build

    build_dir = BUILD / "pytest-cortex-m4-mavlink"
    if not (build_dir / "ports" / "cortex-m" / "ratfw_cm4.elf").exists():
        build(build_dir, links="mavlink")
    fw_dir = REPO / "firmware"
    inc = [
        "-I",
        str(fw_dir / "ports" / "cortex-m"),
        "-I",
        str(fw_dir / "core" / "include"),
        "-I",
        str(build_dir / "mavlink"),
    ]
    boards = {
        "picks": "int board_link_can(void) { return 1; }\n",
        "can_isr": "void f(void);\nvoid f(void) { ratfw_port_can_rx_isr(1u, 0u, 0); }\n",
        "uart_isr": "void f(void);\nvoid f(void) { ratfw_port_uart_rx_isr(1u); }\n",
    }
    with tempfile.TemporaryDirectory() as tmp:
        for name, body in boards.items():
            src = Path(tmp) / f"{name}.c"
            src.write_text('#include "ratfw_port.h"\n' + body)
            proc = subprocess.run(
                [
                    "arm-none-eabi-gcc",
                    "-std=c99",
                    "-Wall",
                    "-Werror",
                    "-c",
                    "-DRATFW_LINK_MAVLINK=1",
                    "-DRATFW_LINK_CAN=0",
                    *inc,
                    str(src),
                    "-o",
                    str(Path(tmp) / f"{name}.o"),
                ],
                capture_output=True,
                text=True,
            )
            if name == "uart_isr":  # the link the image has
                assert proc.returncode == 0, proc.stderr
            else:
                assert proc.returncode != 0, name
            if name == "picks":
                assert 'poisoned "board_link_can"' in proc.stderr, proc.stderr


# ---- the filter --------------------------------------------------------------------------------
def _reading(vel, gyro, quat, contact) -> SimpleNamespace:
    return SimpleNamespace(
        vel=np.asarray(vel, np.float32),
        gyro=np.asarray(gyro, np.float32),
        quat=np.asarray(quat, np.float32),
        contact=np.asarray(contact, bool),
    )


def test_c_filter_hand_values() -> None:
    c = CCluster("mean")
    for k in range(1, 5):  # vel x = 1, 2, 3, 4 -> 2.5; contact only on tick 2 (FR)
        c.add(_reading([k, -k, 0], [0, 0, k * k], [1, 0, 0, 0], [0, k == 2, 0, 0]))
    s = c.close(7)
    assert s.cluster_id == 7 and s.n_ticks == 4
    assert s.vel.tolist() == [2.5, -2.5, 0.0]
    assert s.gyro[2] == np.float32(7.5)
    assert s.contact.tolist() == [False, True, False, False] and s.n_air == 0
    c.add(_reading([0, 0, 0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]))
    assert c.close(8).n_air == 1
    c.reset()
    assert c.n_air == 0
    with pytest.raises(RuntimeError):
        c.close(9)
    last = CCluster("last")
    last.add(_reading([1, 1, 1], [2, 2, 2], [1, 0, 0, 0], [1, 1, 1, 1]))
    last.add(_reading([3, 3, 3], [4, 4, 4], [0, 1, 0, 0], [0, 0, 0, 0]))
    s = last.close(1)
    assert s.vel.tolist() == [3, 3, 3] and s.quat.tolist() == [0, 1, 0, 0]
    assert not s.contact.any() and s.n_air == 1


@pytest.mark.parametrize("mode", ["mean", "last"])
def test_c_filter_equals_python_reference_bitwise(mode: str) -> None:
    rng = np.random.default_rng(1234)
    c, py = CCluster(mode), TimeCluster(mode)
    for cluster_id in range(300):
        n = int(rng.integers(1, 17))
        for _ in range(n):
            r = _reading(
                rng.normal(0, 0.5, 3),
                rng.normal(0, 3.0, 3),
                rng.normal(0, 1.0, 4),
                rng.random(4) < (0.02 if cluster_id % 7 == 0 else 0.4),
            )
            c.add(r)
            py.add(r)
        a, b = c.close(cluster_id), py.close(cluster_id)
        for name in ("vel", "gyro", "quat"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (cluster_id, name)
        assert a.contact.tolist() == b.contact.tolist()
        assert (a.n_air, a.n_ticks) == (b.n_air, b.n_ticks)


# ---- servo mapping -------------------------------------------------------------------------------
def test_servo_mapping_defaults_and_inverse() -> None:
    assert servo_map(0.0)[1:] == (1500, 0)
    assert servo_map(1.0)[1:] == (2300, 0)
    assert servo_map(-1.0)[1:] == (700, 0)
    assert servo_map(0.5)[1] == 1900
    assert servo_map(2.0)[1:] == (2300, MAP_ACTION_CLAMPED)
    q, us, bits = servo_map(float("nan"))
    assert (q, us) == (0.0, 1500) and bits & MAP_LIMITED
    assert math.isclose(servo_map(1.0)[0], math.pi / 2, rel_tol=1e-7)
    assert math.isclose(us_to_angle(1900), math.pi / 4, rel_tol=1e-6)
    cal = servo_cal(centre_us=1480.0, direction=-1, min_rad=-1.0, max_us=2200)
    assert servo_map(0.0, cal)[1] == 1480
    q, us, bits = servo_map(-1.0, cal)
    assert q == np.float32(-1.0) and us == round(1480 + 800 / (math.pi / 2)) and bits
    for a in np.linspace(-0.6, 0.6, 25):
        q, us, _ = servo_map(float(a), cal)
        assert abs(us_to_angle(us, cal) - q) <= 0.5 / cal.us_per_rad + 1e-6


def test_calibration_hash_python_equals_c() -> None:
    cals = [servo_cal() for _ in range(8)]
    assert calibration_hash(cals) == protocol.calibration_hash(
        [protocol.DEFAULT_SERVO_CALIBRATION] * 8
    )
    cals[3] = servo_cal(centre_us=1510.0, direction=-1, us_per_rad=480.0)
    table = [protocol.DEFAULT_SERVO_CALIBRATION] * 8
    table[3] = (1510.0, 480.0, *protocol.DEFAULT_SERVO_CALIBRATION[2:6], -1)
    assert calibration_hash(cals) == protocol.calibration_hash(table)


# ---- the whole firmware through ctypes and bytes from pymavlink ----------------------------------
class Host:
    """pymavlink on the host side of a Firmware's link."""

    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.mav = protocol.host_mavlink()
        self.rx = dialect.MAVLink(None)
        self.rx.robust_parsing = True

    def send(self, msg) -> None:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        assert self.fw.rx(frame) == 1

    def recv(self) -> list:
        msgs = self.rx.parse_buffer(self.fw.tx()) or []
        assert all(m.get_type() != "BAD_DATA" for m in msgs)
        return msgs


def test_firmware_lockstep_over_pymavlink() -> None:
    fw = Firmware(lockstep=1, n_step=4, watchdog_ticks=0)
    host = Host(fw)
    host.send(host.mav.rat_hello_encode(99, protocol.PROTOCOL_VERSION))
    host.send(host.mav.rat_command_encode(dialect.RAT_CMD_ARM))
    msgs = host.recv()
    assert any(m.get_type() == "RAT_INFO" and m.nonce == 99 for m in msgs)
    assert fw.state == STATE_ARMED
    sample = {"vel": [0.2, 0, 0], "gyro": [0, 0, 0.1], "quat": [1, 0, 0, 0], "contact": 0b0101}
    assert fw.step(sample)[0] == STEP_WAITING and fw.tick_count == 0
    py = TimeCluster("mean")
    for cid in range(1, 4):
        host.send(host.mav.rat_action_encode(cid, [0.1 * cid] * 8))
        for k in range(4):
            s = dict(sample, vel=[0.2 * k, cid, 0])
            result, out = fw.step(s)
            assert result == (STEP_CLUSTER_DONE if k == 3 else STEP_TICK)
            assert out.pulse_us[0] == round(1500 + 800 * 0.1 * cid)
            py.add(_reading(s["vel"], s["gyro"], s["quat"], [1, 0, 1, 0]))
        assert fw.step(sample)[0] == STEP_WAITING
        (state,) = [m for m in host.recv() if m.get_type() == "RAT_CLUSTER_STATE"]
        ref = py.close(cid)
        assert state.cluster_id == cid and state.n_ticks == 4 and state.contacts == 0b0101
        assert np.asarray(state.vel, np.float32).tobytes() == ref.vel.tobytes()
    assert fw.counters["late_clusters"] == 0 and fw.counters["rx_errors"] == 0


def test_firmware_free_running_late_and_watchdog() -> None:
    fw = Firmware(n_step=5)  # default watchdog: 0.25 s = 15 ticks at 60 Hz
    assert fw.config["watchdog_ticks"] == 15
    host = Host(fw)
    host.send(host.mav.rat_hello_encode(1, protocol.PROTOCOL_VERSION))
    host.send(host.mav.rat_command_encode(dialect.RAT_CMD_ARM))
    host.send(host.mav.rat_action_encode(1, [0.0] * 8))
    for _ in range(5):
        fw.step({})
    host.send(host.mav.rat_heartbeat_encode(0, 0, dialect.RAT_NODE_HOST, 0))
    for _ in range(5):  # no new action: the next cluster holds action 1 and is flagged late
        fw.step({})
    states = [m for m in host.recv() if m.get_type() == "RAT_CLUSTER_STATE"]
    assert [s.cluster_id for s in states] == [1, 1]
    assert states[1].flags & dialect.RAT_FLAG_LATE and not states[0].flags & dialect.RAT_FLAG_LATE
    for _ in range(4):  # 5 + 4 silent frames since the heartbeat, then 6 more -> 15
        fw.step({})
    assert fw.state == STATE_RUNNING
    for _ in range(6):
        result, out = fw.step({})
    assert fw.state == STATE_DISARMED and not out.enabled and not out.pulse_us.any()
    assert fw.flags & dialect.RAT_FLAG_WATCHDOG and fw.counters["watchdog_trips"] == 1
    msgs = host.recv()
    assert any(m.get_type() == "RAT_STATUSTEXT" and m.text.startswith("watchdog") for m in msgs)


def test_firmware_resynchronises_after_garbage() -> None:
    fw = Firmware()
    mav = protocol.host_mavlink()
    rng = np.random.default_rng(7)
    good = 0
    stream = bytearray()
    for i in range(200):
        stream += rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8).tobytes()
        if i % 5 == 0:
            stream += b"\xfd" + bytes([int(rng.integers(0, 256))])  # a fake frame start
        stream += mav.rat_heartbeat_encode(i, 0, 1, 0).pack(mav)
        mav.seq = (mav.seq + 1) % 256
        good += 1
    stream += bytes(600)  # completes any fake frame still open
    got = fw.rx(bytes(stream))
    # random garbage may, rarely, contain a frame with a valid CRC that swallows a good one
    assert good - 2 <= got <= good + 2
    assert fw.counters["rx_errors"] > 0
    # after the garbage the parser is in sync: the next frame is received
    assert fw.rx(mav.rat_heartbeat_encode(0, 0, 1, 0).pack(mav)) == 1


def test_footprint_stack_bound_follows_the_link_ops_table() -> None:
    """The stack bound's pointer calls: every transport's table is read in the struct's slot
    order, and a core function reaches the slots its (inlined) senders call."""
    from rat_hil.bench.firmware_footprint import core_slot_calls, link_ops_tables

    tables = link_ops_tables()
    assert len(tables) == 2  # MAVLink and CAN
    assert {t["send_cluster_state"] for t in tables} == {
        "mav_send_cluster_state",
        "can_send_cluster_state",
    }
    assert all(t["rx"].endswith("_rx") and t["init"].endswith("_init") for t in tables)
    calls = core_slot_calls()
    # ratfw_tick_end sends the cluster state through send_cluster_state(), a static helper
    assert {"mav_send_cluster_state", "can_send_cluster_state"} <= calls["ratfw_tick_end"]
    assert calls["ratfw_rx"] == {"mav_rx", "can_rx"}
