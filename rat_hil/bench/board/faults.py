"""Fault cases (`faults`): each fault injected into a running armed board, without and with the
PCA9685's OE line wired, and the state the drivers and the board ended in."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rat_hil.bench.board.rig import NEUTRAL_US, TickRunner, boot
from rat_hil.core.config import DEFAULT_TICK_HZ
from rat_hil.devices import driver_lib as dl
from rat_hil.devices.pca9685 import LED0_ON_L
from rat_hil.devices.rig import ADS1X15_ADDR, PCA9685_ADDR, Rig


def _state(rig: Rig, drv: dl.Drivers) -> dict[str, Any]:
    pulses = rig.pca.pulses_us()[: dl.N_SERVOS]
    return {
        "board_safe": drv.safe,
        "reason": drv.reason,
        "last_error": dl.ERR_NAMES.get(int(drv.board.last_error), str(drv.board.last_error)),
        "bad_ticks_total": int(drv.board.bad_ticks_total),
        "servo_outputs": "full-off" if not any(pulses) else "driven",
        "servo_pulse_us_max": round(max(pulses), 1),
        "pwm_ready": bool(drv.pwm.ready),
        "imu_ready": bool(drv.imu.ready),
        "pwm_faults": drv.pwm.faults.as_dict(),
        "imu_faults": drv.imu.faults.as_dict(),
        "adc_faults": drv.adc.faults.as_dict(),
    }


def _run_case(
    name: str,
    what: str,
    inject: Callable[[Rig, dl.Drivers], None],
    ticks_after: int = 30,
    then: Callable[[Rig, dl.Drivers, TickRunner, float], dict[str, Any]] | None = None,
    who_am_i: int | None = None,
) -> dict[str, Any]:
    """The case without and with the OE line wired; the record is the one without, plus
    what the OE line changed (`with_oe_line`)."""
    case: dict[str, Any] = {"fault": name, "injected": what}
    for oe in (False, True):
        rig, drv = boot(who_am_i=who_am_i, oe=oe)
        run = TickRunner(rig, drv)
        booted = _state(rig, drv)
        for _ in range(10):
            run.tick(NEUTRAL_US, armed=True)
        t_inject = rig.bus.t_s
        inject(rig, drv)
        recs, driven_while_safe = [], 0
        for _ in range(ticks_after):
            r = run.tick(NEUTRAL_US, armed=True)
            r["pulse_max_us"] = max(rig.pca.pulses_us()[: dl.N_SERVOS])
            driven_while_safe += int(r["safe"] and r["pulse_max_us"] > 0)
            recs.append(r)
        safe_at = next((i for i, r in enumerate(recs) if r["safe"]), None)
        rec: dict[str, Any] = {
            "state_at_boot": {k: booted[k] for k in ("board_safe", "reason", "last_error")},
            "ticks_after_injection": ticks_after,
            "valid_samples_after": sum(r["sample"].valid for r in recs),
            # 0: already safe when the fault was injected (a fault at boot)
            "safe_after_ticks": 0
            if booted["board_safe"]
            else None
            if safe_at is None
            else safe_at + 1,
            # ticks in the safe state whose servos the chip still drove (the bus could not
            # reach it to switch them off)
            "ticks_safe_but_servos_driven": driven_while_safe,
            "ended": _state(rig, drv),
        }
        if then is not None:
            rec.update(then(rig, drv, run, t_inject))
        if not oe:
            case.update(rec)
        else:
            case["with_oe_line"] = {
                k: rec[k] for k in ("safe_after_ticks", "ticks_safe_but_servos_driven")
            } | {"servo_outputs": rec["ended"]["servo_outputs"]}
    return case


def faults() -> list[dict[str, Any]]:
    cases = []
    cases.append(
        _run_case(
            "nack_storm",
            "every transfer NACKed for 40 ticks (bus.inject_nack on any address)",
            lambda rig, drv: rig.bus.inject_nack(duration_s=40 / DEFAULT_TICK_HZ),
            ticks_after=60,
        )
    )
    cases.append(
        _run_case(
            "stuck_bus_recoverable",
            "SDA held low by a slave; freed by the bus recovery (nine SCL pulses) the board calls",
            lambda rig, drv: rig.bus.inject_stuck(recoverable=True),
        )
    )
    cases.append(
        _run_case(
            "stuck_bus_hard",
            "SDA held low for good (recovery fails)",
            lambda rig, drv: rig.bus.inject_stuck(recoverable=False),
        )
    )
    cases.append(
        _run_case(
            "fifo_overflow",
            "the loop stalls 0.5 s (no tick reads the IMU): 250 frames into the 1024-byte FIFO",
            lambda rig, drv: rig.bus.advance(0.5),
        )
    )

    def reset_then(rig: Rig, drv: dl.Drivers, run: TickRunner, t0: float) -> dict[str, Any]:
        # channel writes to the reset chip before the board recovered it: none expected
        writes_after_reset = sum(
            1
            for x in rig.bus.log
            if x.t_s >= t0 and x.addr == PCA9685_ADDR and x.wr[:1] == bytes([LED0_ON_L])
        )
        run.tick(NEUTRAL_US, armed=False)
        rc = drv.recover()
        run.tick(NEUTRAL_US, armed=True)
        run.tick(NEUTRAL_US, armed=True)
        return {
            "channel_writes_after_reset": writes_after_reset,
            "recover_while_disarmed": dl.ERR_NAMES[rc],
            "after_recover": _state(rig, drv),
        }

    cases.append(
        _run_case(
            "pca9685_reset_mid_run",
            "the PCA9685 power-on resets (brown-out of its supply)",
            lambda rig, drv: rig.pca.power_on_reset(),
            ticks_after=10,
            then=reset_then,
        )
    )
    cases.append(
        _run_case(
            "wrong_who_am_i_at_boot",
            "the IMU answers WHO_AM_I 0x70 (an MPU-6500, not 0x68)",
            lambda rig, drv: None,
            ticks_after=10,
            who_am_i=0x70,
        )
    )
    cases.append(
        _run_case(
            "mpu6050_reset_mid_run",
            "the MPU-6050 power-on resets (asleep, FIFO off)",
            lambda rig, drv: rig.mpu.power_on_reset(),
            ticks_after=10,
        )
    )
    cases.append(
        _run_case(
            "adc_nack_storm",
            "the foot ADC (0x48) NACKs for 40 ticks",
            lambda rig, drv: rig.bus.inject_nack(
                addr=ADS1X15_ADDR, duration_s=40 / DEFAULT_TICK_HZ
            ),
            ticks_after=60,
        )
    )
    return cases
