"""The twin parameters `rat-hil identify` fits, their bounds and the map to a TwinParams.

A fit works in a search space the optimiser sees as boxes of equal size: every continuous
parameter spans [0, UNIT] (log scale where the parameter is a factor), the command latency its
whole ticks 0..MAX_LATENCY_TICKS and the leg variant 0 (legacy) / 1 (realistic), both integer
variables of CMA-ES. Servo speed is fitted as the time the set point takes for 60 degrees (0 =
no limit), so "no speed limit" is inside the box rather than at infinity.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mujoco_twin.params import LEGS, MAX_LATENCY_TICKS, ServoModel, TwinParams

#: the width of every continuous parameter's box in the search space
UNIT = 10.0
#: set points faster than 60 degrees in this many seconds count as "no speed limit"
UNLIMITED_T60_S = 0.01
SIXTY_DEG = math.radians(60.0)


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    low: float
    high: float
    log: bool = False
    integer: bool = False
    doc: str = ""

    def to_search(self, value: float) -> float:
        if self.integer:
            return float(value)
        lo, hi, v = self.low, self.high, min(max(value, self.low), self.high)
        if self.log:
            lo, hi, v = math.log(lo), math.log(hi), math.log(v)
        return UNIT * (v - lo) / (hi - lo)

    def from_search(self, x: float) -> float:
        if self.integer:
            return float(int(round(min(max(x, self.low), self.high))))
        f = min(max(x / UNIT, 0.0), 1.0)
        if self.log:
            return math.exp(math.log(self.low) + f * (math.log(self.high) - math.log(self.low)))
        return self.low + f * (self.high - self.low)

    @property
    def search_width(self) -> float:
        return self.high - self.low if self.integer else UNIT


PARAMS: dict[str, Param] = {
    p.name: p
    for p in (
        Param(
            "kp",
            "N m/rad",
            1.0,
            250.0,
            log=True,
            doc="servo position-loop stiffness (a "
            "hobby servo at its stall torque beyond 20 deg of error is not one: >= 1)",
        ),
        Param("stall_torque_nm", "N m", 0.04, 1.0, log=True, doc="servo stall torque"),
        Param(
            "t60_s",
            "s",
            0.0,
            0.3,
            doc="servo set point time for 60 deg (0: no speed limit); "
            "the no-load speed is 60 deg / t60",
        ),
        Param(
            "latency_ticks",
            "ticks",
            0,
            MAX_LATENCY_TICKS,
            integer=True,
            doc="command latency, whole ticks",
        ),
        Param("deadband_rad", "rad", 0.0, 0.05, doc="servo dead band"),
        Param("mass_scale", "x", 0.5, 2.0, doc="total mass / the twin's 0.2314 kg"),
        Param("com_shift_x_m", "m", -0.05, 0.05, doc="trunk centre of mass forward"),
        Param("friction_scale", "x", 0.2, 3.0, log=True, doc="every geom's friction"),
        Param(
            "legs",
            "",
            0,
            len(LEGS) - 1,
            integer=True,
            doc="leg collision volumes: 0 legacy, 1 realistic",
        ),
    )
}
ALL = tuple(PARAMS)
#: the parameters a default test fit frees (the rest stay at the truth or a given base)
SERVO_BODY = (
    "kp",
    "stall_torque_nm",
    "t60_s",
    "deadband_rad",
    "mass_scale",
    "com_shift_x_m",
    "friction_scale",
)


def values_of(params: TwinParams) -> dict[str, float]:
    """The fit's view of a twin (what a fit of that twin should find)."""
    sv = params.servo
    speed = (
        sv.speed_rad_s
        if sv.no_load_speed_rad_s is None
        else min(sv.speed_rad_s, sv.no_load_speed_rad_s)
    )
    t60 = 0.0 if not math.isfinite(speed) else SIXTY_DEG / speed
    return {
        "kp": sv.kp,
        "stall_torque_nm": sv.stall_torque_nm,
        "t60_s": t60,
        "latency_ticks": float(sv.latency_ticks),
        "deadband_rad": sv.deadband_rad,
        "mass_scale": params.mass_scale,
        "com_shift_x_m": params.com_shift_x_m,
        "friction_scale": params.friction_scale,
        "legs": float(LEGS.index(params.legs)),
    }


def twin_params(values: Mapping[str, float], base: TwinParams | None = None) -> TwinParams:
    """A TwinParams from fitted values (missing names keep `base`'s, default legacy). The
    servo is the DC-motor model of the realistic profile (no-load speed = slew speed, kv 0),
    or, at t60 below UNLIMITED_T60_S, a servo without a speed limit and a flat torque limit."""
    b = base if base is not None else TwinParams()
    v = {**values_of(b), **{k: float(x) for k, x in values.items()}}
    t60 = v["t60_s"]
    if t60 < UNLIMITED_T60_S:
        speed, no_load = math.inf, None
    else:
        speed = no_load = SIXTY_DEG / t60
    keep_curve = "t60_s" in values or b.servo.no_load_speed_rad_s is not None
    servo = ServoModel(
        speed_rad_s=speed,
        stall_torque_nm=v["stall_torque_nm"],
        no_load_speed_rad_s=no_load if keep_curve else b.servo.no_load_speed_rad_s,
        kp=v["kp"],
        kv=0.0 if keep_curve else b.servo.kv,
        latency_ticks=int(round(v["latency_ticks"])),
        deadband_rad=v["deadband_rad"],
    )
    return TwinParams(
        servo=servo,
        friction_scale=v["friction_scale"],
        mass_scale=v["mass_scale"],
        com_shift_x_m=v["com_shift_x_m"],
        legs=LEGS[int(round(v["legs"]))],
        imu_bias_scale=b.imu_bias_scale,
        imu_noise_scale=b.imu_noise_scale,
        imu_tilt_deg=b.imu_tilt_deg,
    )


def to_search(names: Sequence[str], values: Mapping[str, float]) -> np.ndarray:
    return np.array([PARAMS[n].to_search(values[n]) for n in names])


def from_search(names: Sequence[str], x: Sequence[float]) -> dict[str, float]:
    return {n: PARAMS[n].from_search(float(xi)) for n, xi in zip(names, x, strict=True)}


def relative_error(name: str, true: float, identified: float) -> float:
    """|identified - true| / |true|, in the unit the goals judge: mass as total mass, the CoM
    shift in cm against the 3 cm half-range (it is 0 on average), the speed as t60 (an
    unlimited truth: 0 when the fit says unlimited too, else the fit's t60 / the 0.1 s
    datasheet figure), latency and legs exact (0 or 1)."""
    p = PARAMS[name]
    if p.integer:
        return float(round(identified) != round(true))
    if name == "com_shift_x_m":
        return abs(identified - true) / 0.03
    if name == "t60_s" and true < UNLIMITED_T60_S:
        return 0.0 if identified < UNLIMITED_T60_S else identified / 0.1
    if name == "deadband_rad":  # 0 is a legal truth: judged against the 1 deg scale
        return abs(identified - true) / max(abs(true), math.radians(1.0))
    return abs(identified - true) / abs(true)
