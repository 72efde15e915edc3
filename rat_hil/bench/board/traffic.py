"""The board's I2C traffic per tick (`traffic`): every transfer the C drivers make in a tick as
the bus counts it, bytes on the wire and bus time in SCL periods, for each foot set-up at 100
and 400 kHz."""

from __future__ import annotations

from typing import Any

from rat_hil.bench.board.rig import FEET_SETUPS, NEUTRAL_US, SPEEDS_HZ, TICK_MS, TickRunner, boot


def traffic(ticks: int = 240, warmup: int = 5) -> list[dict[str, Any]]:
    rows = []
    for name, part, schedule, dr in FEET_SETUPS:
        for speed in SPEEDS_HZ:
            rig, drv = boot(speed, part, schedule, dr)
            run = TickRunner(rig, drv)
            for _ in range(warmup):
                run.tick(NEUTRAL_US, armed=True)
            late0 = run.late
            recs = [run.tick(NEUTRAL_US, armed=True) for _ in range(ticks)]
            n_bytes = [r["bytes"] for r in recs]
            bus_ms = [r["bus_ms"] for r in recs]
            busy_ms = [r["elapsed_ms"] for r in recs]
            by_dev: dict[str, float] = {}
            for r in recs:
                for k, v in r["bytes_by_device"].items():
                    by_dev[k] = by_dev.get(k, 0.0) + v / ticks
            rows.append(
                {
                    "feet": name,
                    "i2c_khz": speed / 1e3,
                    "ticks": ticks,
                    "i2c_bytes_per_tick_mean": sum(n_bytes) / ticks,
                    "i2c_bytes_per_tick_max": max(n_bytes),
                    "i2c_bytes_per_tick_by_device": {
                        k: round(v, 2) for k, v in sorted(by_dev.items())
                    },
                    "transfers_per_tick": sum(r["transfers"] for r in recs) / ticks,
                    "i2c_bus_ms_per_tick_mean": sum(bus_ms) / ticks,
                    "i2c_bus_ms_per_tick_max": max(bus_ms),
                    "i2c_tick_busy_ms_mean": sum(busy_ms) / ticks,
                    "i2c_tick_busy_ms_max": max(busy_ms),
                    "tick_ms": TICK_MS,
                    "i2c_bus_share_of_tick_max": max(bus_ms) / TICK_MS,
                    "late_ticks": run.late - late0,
                    "valid_samples": sum(r["sample"].valid for r in recs),
                    "imu_frames_per_tick": sum(r["sample"].n_frames for r in recs) / ticks,
                }
            )
    return rows
