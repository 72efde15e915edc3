"""Domain randomisation: per-episode twin parameters drawn from ranges in a TOML file.

    r = Randomization.from_toml("rat_hil/training/randomization.toml")
    params = r.sample(seed)          # a mujoco_twin.params.TwinParams, the same for a seed
    RatEnv("plane", randomization=r)  # a new sample at every reset (off by default)
    replace(r, legs="realistic")      # the same draws on the realistic legs ([twin] legs)
    replace(r, legs=("legacy", "realistic"))  # each episode on one of them, equally likely
    replace(r, nominal_share=0.3)     # 30 % of the episodes on the unperturbed twin

Every range is [low, high], drawn uniformly (integer parameters: each whole value equally
likely) from a numpy Generator of the seed alone, so a sample is reproducible and independent
of the env's other draws. Every sample has the DC-motor torque-speed curve (its back-EMF is
stall / no-load speed, so kv = 0: mujoco_twin/README.md "Torque falling with speed"). The
ranges and their reasons: rat_hil/training/randomization.toml (the default file) and
mujoco_twin/README.md.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The default ranges (issue 10).
DEFAULT_RANGES = Path(__file__).resolve().parents[1] / "training" / "randomization.toml"

#: section -> parameter -> integer-valued?; exactly these keys are accepted
SCHEMA: dict[str, dict[str, bool]] = {
    "servo": {
        "kp": False,
        "stall_torque_nm": False,
        "no_load_speed_rad_s": False,
        "speed_rad_s": False,
        "latency_ticks": True,
        "deadband_rad": False,
    },
    "body": {"total_mass_kg": False, "com_shift_x_m": False, "friction_scale": False},
    "imu": {"bias_scale": False, "noise_scale": False, "tilt_deg": False},
    "start": {"heading_deg": False},
}

#: [twin]: settings that are a choice, not a range, and their defaults (a file or a policy's
#: metadata without [twin] means the legacy legs and no nominal episodes, what every sample
#: had before [twin] existed)
TWIN_DEFAULTS: dict[str, Any] = {"legs": "legacy", "nominal_share": 0.0}

#: a separate stream of the episode seed (never shifts the start-pose or IMU draws)
_STREAM = 0xD0_4A1
#: the nominal-share coin's own stream: with a share, the other draws of a seed stay the same
_NOMINAL_STREAM = 0xD0_4A2
#: the leg variant's own stream (legs drawn): a seed's other draws are the fixed-legs file's
_LEGS_STREAM = 0xD0_4A3


@dataclass(frozen=True)
class Randomization:
    """Ranges {section: {name: (low, high)}}, every SCHEMA entry present, and the [twin]
    choices: `legs`, the leg geometry of every sample (one of mujoco_twin.params.LEGS), or a
    tuple of several, each episode drawing one of them, each equally likely (a one-entry list
    is that one variant, the fixed legs); `nominal_share`, the share of episodes that run the
    unperturbed twin of their legs (only the start heading drawn), so that training also sees
    the twin the benchmark's nominal row is (its legacy servo has no torque-speed curve, which
    every drawn servo has)."""

    ranges: dict[str, dict[str, tuple[float, float]]]
    legs: str | tuple[str, ...] = TWIN_DEFAULTS["legs"]
    nominal_share: float = TWIN_DEFAULTS["nominal_share"]

    def __post_init__(self) -> None:
        from mujoco_twin.params import LEGS  # lazily, like sample: it imports mujoco

        legs = self.legs
        if isinstance(legs, (list, tuple)):  # a one-entry list is the fixed legs, as before
            legs = tuple(legs)
            if len(legs) == 1:
                legs = legs[0]
            object.__setattr__(self, "legs", legs)
        variants = (legs,) if isinstance(legs, str) else legs
        ok = isinstance(variants, tuple) and len(variants) > 0
        if not ok or any(v not in LEGS for v in variants) or len(set(variants)) < len(variants):
            raise ValueError(
                f"[twin] legs must be one of {', '.join(LEGS)} or a list of them, each at "
                f"most once, got {self.legs!r}"
            )
        if not 0.0 <= self.nominal_share <= 1.0:
            raise ValueError(
                f"[twin] nominal_share is a share of the episodes, 0..1, got {self.nominal_share!r}"
            )
        if set(self.ranges) != set(SCHEMA):
            raise ValueError(
                f"randomisation sections must be {sorted(SCHEMA)}, got {sorted(self.ranges)}"
            )
        for sec, names in SCHEMA.items():
            if set(self.ranges[sec]) != set(names):
                missing = sorted(set(names) - set(self.ranges[sec]))
                extra = sorted(set(self.ranges[sec]) - set(names))
                raise ValueError(f"[{sec}]: missing {missing}, unknown {extra}")
            for name, (lo, hi) in self.ranges[sec].items():
                if not lo <= hi:
                    raise ValueError(f"[{sec}] {name}: low {lo} > high {hi}")
                if names[name] and (lo != int(lo) or hi != int(hi)):
                    raise ValueError(f"[{sec}] {name}: a whole-number range, got {lo}, {hi}")

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Randomization:
        twin = d.get("twin", {})
        if not isinstance(twin, dict) or set(twin) - set(TWIN_DEFAULTS):
            raise ValueError(f"[twin]: only {', '.join(TWIN_DEFAULTS)}, got {twin!r}")
        try:
            ranges = {
                sec: {k: (float(v[0]), float(v[1])) for k, v in d[sec].items()}
                for sec in d
                if sec != "twin"
            }
        except (TypeError, IndexError, KeyError) as exc:
            raise ValueError(f"a range is [low, high]: {exc}") from None
        try:
            share = float(twin.get("nominal_share", TWIN_DEFAULTS["nominal_share"]))
        except (TypeError, ValueError):
            raise ValueError(
                f"[twin] nominal_share is a number 0..1, got {twin['nominal_share']!r}"
            ) from None
        legs = twin.get("legs", TWIN_DEFAULTS["legs"])
        return Randomization(
            ranges, legs=tuple(legs) if isinstance(legs, list) else legs, nominal_share=share
        )

    @staticmethod
    def from_toml(path: str | Path = DEFAULT_RANGES) -> Randomization:
        with open(path, "rb") as f:
            return Randomization.from_dict(tomllib.load(f))

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The ranges and the [twin] choices as plain JSON (what a policy's metadata records).
        A [twin] choice only when it is not the default: the legacy JSON stays what it was
        before [twin] existed, so a run started then resumes (TrainConfig compares the
        strings)."""
        d: dict[str, dict[str, Any]] = {
            sec: {k: [lo, hi] for k, (lo, hi) in v.items()} for sec, v in self.ranges.items()
        }
        twin = {
            k: list(v) if isinstance(v := getattr(self, k), tuple) else v
            for k, default in TWIN_DEFAULTS.items()
            if getattr(self, k) != default
        }
        if twin:
            d["twin"] = twin
        return d

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), sort_keys=True)

    @property
    def leg_variants(self) -> tuple[str, ...]:
        """The leg geometries the samples have: one (fixed legs) or the drawn ones, in the
        file's order (the first names the twin a policy trained on them evaluates on)."""
        return (self.legs,) if isinstance(self.legs, str) else self.legs

    def legs_of(self, seed: int) -> str:
        """The leg geometry of the episode with this seed: the fixed one, or a uniform draw
        from its own stream of the seed (so every other draw is the fixed-legs file's)."""
        if isinstance(self.legs, str):
            return self.legs
        pick = np.random.default_rng([int(seed), _LEGS_STREAM]).integers(len(self.legs))
        return self.legs[int(pick)]

    def sample(self, seed: int) -> Any:
        """The twin parameters of the episode with this seed (a mujoco_twin TwinParams)."""
        from mujoco_twin.params import ServoModel, TwinParams

        rng = np.random.default_rng([int(seed), _STREAM])
        draw: dict[str, dict[str, Any]] = {}
        for sec, names in SCHEMA.items():  # a fixed order: the same draws for a seed
            draw[sec] = {}
            for name, integer in names.items():
                lo, hi = self.ranges[sec][name]
                if integer:
                    draw[sec][name] = int(rng.integers(int(lo), int(hi) + 1))
                elif name == "tilt_deg":
                    draw[sec][name] = (float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi)))
                else:
                    draw[sec][name] = float(rng.uniform(lo, hi))
        legs = self.legs_of(seed)
        nominal = np.random.default_rng([int(seed), _NOMINAL_STREAM]).random()
        if nominal < self.nominal_share:
            return TwinParams(initial_heading_deg=draw["start"]["heading_deg"], legs=legs)
        s, b, i = draw["servo"], draw["body"], draw["imu"]
        servo = ServoModel(
            speed_rad_s=s["speed_rad_s"],
            stall_torque_nm=s["stall_torque_nm"],
            no_load_speed_rad_s=s["no_load_speed_rad_s"],
            kp=s["kp"],
            kv=0.0,  # the back-EMF is the curve's, stall / no-load speed
            latency_ticks=s["latency_ticks"],
            deadband_rad=s["deadband_rad"],
        )
        return TwinParams(
            servo=servo,
            friction_scale=b["friction_scale"],
            mass_scale=b["total_mass_kg"] / nominal_mass_kg(),
            com_shift_x_m=b["com_shift_x_m"],
            imu_bias_scale=i["bias_scale"],
            imu_noise_scale=i["noise_scale"],
            imu_tilt_deg=i["tilt_deg"],
            initial_heading_deg=draw["start"]["heading_deg"],
            legs=legs,  # fixed or its own stream: the same draws for a seed on either geometry
        )


_NOMINAL_MASS: list[float] = []


def nominal_mass_kg() -> float:
    """The twin's robot mass (rat.xml; every scene has the same robot)."""
    if not _NOMINAL_MASS:
        import mujoco_twin

        m = mujoco_twin.load_model("plane")
        trunk = m.body("trunk").id
        _NOMINAL_MASS.append(float(m.body_mass[m.body_rootid == trunk].sum()))
    return _NOMINAL_MASS[0]
