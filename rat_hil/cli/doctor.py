"""`rat-hil doctor --port P`: what the robot's board found, for a person bringing it up.

It listens (sends nothing, arms nothing) for the board layer's RAT_BOARD_STATUS (once a
second from a port with the drivers of firmware/drivers: the Linux port, `rat-hil sitl
--devices`, `rat-hil hitl --board linux-*`) and the firmware's heartbeat and status, and
reports the devices and their IDs, the PWM rate, the IMU's sample rate and FIFO health, the
foot readings and the fault counters. docs/hardware.md, "A safe first run", says what to do
with it.

Exit status: 0 every device up and the board not in its safe state; 1 a device missing or
the board safe (the report says why); 2 the port does not open, or a link that cannot carry
the board status (CAN: it is MAVLink only); 3 no board status within --timeout (a port
without the drivers, e.g. the ideal SITL or the QEMU HITL image, or no firmware on the port).

The robot comes from the factory (rat_hil.robot.factory.robot_for) and is only opened, never
connected; what it hears is its BoardStatus part (rat_hil.robot.capabilities).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rat_hil.robot.capabilities import BoardMessages

#: ratdrv_err names of RAT_BOARD_STATUS.faults[k - 1] (firmware/drivers/ratdrv_i2c.h)
FAULT_NAMES = (
    "nack",
    "timeout",
    "bus_stuck",
    "arg",
    "who_am_i",
    "fifo_overflow",
    "device_reset",
    "no_data",
    "not_ready",
    "verify",
)
REASONS = {
    0: "none",
    1: "servo board init failed",
    2: "IMU init failed (wrong WHO_AM_I?)",
    3: "foot ADC init failed",
    4: "servo board reset while running",
    5: "too many bad ticks in a row",
}
WHO_AM_I_MPU6050 = 0x68
STATE_NAMES = {0: "DISARMED", 1: "ARMED", 2: "RUNNING", 3: "FAULT"}


def add_parser(parser: argparse.ArgumentParser) -> None:
    from rat_hil.robot.factory import DEFAULT_BAUD

    parser.add_argument(
        "--port",
        required=True,
        help="the robot's link: a serial device or the SITL's/HITL's pty path",
    )
    parser.add_argument(
        "--baud", type=int, default=DEFAULT_BAUD, help=f"baud rate (default {DEFAULT_BAUD})"
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="listen this long for the board's status (default 3 s)",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def listen(port: str, baud: int, timeout_s: float) -> BoardMessages:
    """The newest RAT_BOARD_STATUS, RAT_HEARTBEAT and RAT_STATUS heard within timeout_s: the
    robot's BoardStatus part, its channel opened and never connected (nothing is sent)."""
    from rat_hil.robot.capabilities import BoardStatus, LinkError
    from rat_hil.robot.factory import robot_for

    robot = robot_for(port, baud=baud)
    try:
        if not isinstance(robot, BoardStatus):
            raise LinkError(
                f"the {type(robot).__name__} behind {port!r} reports no board status: "
                "give the port of a firmware with the board drivers"
            )
        robot.open()
        return robot.listen_board(timeout_s)
    finally:
        robot.close()  # (never connected: closes the channel, sends nothing)


def report(seen: BoardMessages) -> dict[str, Any]:
    out: dict[str, Any] = {}
    hb = seen.get("RAT_HEARTBEAT")
    if hb is not None:
        out["firmware_state"] = STATE_NAMES.get(int(hb.state), str(hb.state))
    st = seen.get("RAT_STATUS")
    if st is not None:
        out["firmware"] = {
            "tick": int(st.tick),
            "watchdog_trips": int(st.watchdog_trips),
            "fault": int(st.fault),
        }
    b = seen.get("RAT_BOARD_STATUS")
    if b is None:
        out["board"] = None
        return out
    dev = int(b.devices)
    feet = {0: "none", 1: "ADC", 2: "GPIO switches"}.get(int(b.feet_kind), "?")
    adc = {0: "ADS1015", 1: "ADS1115"}.get(int(b.adc_variant))
    board = {
        "devices": {
            "pca9685": {
                "address": f"0x{int(b.pwm_addr):02x}",
                "up": bool(dev & 1),
                "prescale": int(b.pwm_prescale),
                "pwm_hz": round(float(b.pwm_hz), 3),
            },
            "mpu6050": {
                "address": f"0x{int(b.imu_addr):02x}",
                "up": bool(dev & 2),
                "who_am_i": f"0x{int(b.who_am_i):02x}",
                "sample_rate_hz": round(float(b.imu_rate_hz), 1),
            },
            "feet": {
                "kind": feet,
                "adc": adc,
                "address": f"0x{int(b.adc_addr):02x}" if adc else None,
                "up": bool(dev & (4 | 8)),
            },
            "oe_line": bool(dev & 16),
        },
        "imu_fifo": {
            "frames_last_tick": float(b.imu_frames_per_tick),
            "frames_since_boot": int(b.imu_frames),
            "overflows": int(b.fifo_overflows),
        },
        "feet": {
            "volts": [round(float(v), 4) for v in b.foot_v],
            "force_n": [round(float(v), 4) for v in b.foot_force],
            "contacts": [bool(int(b.contacts) >> k & 1) for k in range(4)],
        },
        "faults": {n: int(c) for n, c in zip(FAULT_NAMES, b.faults, strict=True) if c},
        "i2c": {"transfers": int(b.i2c_xfers), "failed": int(b.i2c_failed)},
        "ticks": {
            "board": int(b.board_ticks),
            "bad": int(b.bad_ticks),
            "safe_entries": int(b.safe_entries),
        },
        "safe": bool(b.safe),
        "reason": REASONS.get(int(b.reason), str(b.reason)),
        "last_error": int(b.last_error),
    }
    problems = []
    d = board["devices"]
    if not d["pca9685"]["up"]:
        problems.append(
            f"no servo board (PCA9685) at {d['pca9685']['address']}: check SDA/SCL, "
            "its logic supply (VCC 3.3 V) and its address jumpers"
        )
    if not d["mpu6050"]["up"]:
        who = d["mpu6050"]["who_am_i"]
        problems.append(
            f"no IMU at {d['mpu6050']['address']} (WHO_AM_I read {who}, expected "
            f"0x{WHO_AM_I_MPU6050:02x}: another part of the family needs its "
            "WHO_AM_I configured)"
        )
    if feet == "ADC" and not d["feet"]["up"]:
        problems.append(f"no foot ADC at {d['feet']['address']}")
    if board["safe"]:
        problems.append(f"the board is in its safe state (servos full-off): {board['reason']}")
    if board["imu_fifo"]["overflows"]:
        problems.append(
            f"{board['imu_fifo']['overflows']} IMU FIFO overflows since boot (the "
            "loop stalled; recovered by a FIFO reset)"
        )
    rate = board["devices"]["pca9685"]["pwm_hz"]
    if d["pca9685"]["up"] and not 50.0 <= rate <= 70.0:
        problems.append(f"PWM rate {rate} Hz: not a servo rate")
    board["problems"] = problems
    out["board"] = board
    return out


def text(rep: dict[str, Any]) -> str:
    lines = [f"firmware: {rep.get('firmware_state', 'no heartbeat heard')}"]
    b = rep.get("board")
    if b is None:
        lines.append(
            "board: no RAT_BOARD_STATUS heard (a port without the board drivers, or "
            "no firmware on this port)"
        )
        return "\n".join(lines)
    d = b["devices"]
    p, m, f = d["pca9685"], d["mpu6050"], d["feet"]
    ok = {True: "ok", False: "MISSING"}
    lines += [
        f"servo board  PCA9685 at {p['address']}: {ok[p['up']]}, prescale {p['prescale']}, "
        f"PWM {p['pwm_hz']:.2f} Hz" + (", OE line wired" if d["oe_line"] else ", OE not wired"),
        f"IMU          MPU-6050 at {m['address']}: {ok[m['up']]}, WHO_AM_I {m['who_am_i']}, "
        f"{m['sample_rate_hz']:g} Hz; FIFO {b['imu_fifo']['frames_last_tick']:g} frames last "
        f"tick, {b['imu_fifo']['overflows']} overflows",
        f"feet         {f['kind']}"
        + (f" {f['adc']} at {f['address']}: {ok[f['up']]}" if f["adc"] else "")
        + f"; volts {b['feet']['volts']}, N {b['feet']['force_n']}, contacts "
        + "".join("1" if c else "0" for c in b["feet"]["contacts"]),
        f"I2C          {b['i2c']['transfers']} transfers, {b['i2c']['failed']} failed; faults "
        f"{b['faults'] or 'none'}",
        f"board        {b['ticks']['board']} ticks, {b['ticks']['bad']} bad, safe: {b['safe']}"
        + (f" ({b['reason']})" if b["safe"] else ""),
    ]
    lines += [f"problem: {x}" for x in b["problems"]] or ["no problems found"]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from rat_hil.robot.capabilities import LinkError

    try:
        seen = listen(args.port, args.baud, args.timeout)
    except (LinkError, OSError) as exc:
        print(f"rat-hil doctor: {args.port}: {exc}", file=sys.stderr)
        return 2
    rep = report(seen)
    print(json.dumps(rep, indent=1) if args.json else text(rep))
    if rep["board"] is None:
        return 3
    return (
        1
        if rep["board"]["problems"]
        and (
            rep["board"]["safe"]
            or not all(
                v["up"]
                for k, v in rep["board"]["devices"].items()
                if isinstance(v, dict) and (k != "feet" or v["kind"] != "none")
            )
        )
        else 0
    )
