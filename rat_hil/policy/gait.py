"""Open-loop trot: a phase-oscillator CPG over the 8 servos (pure numpy).

Each leg has a phase theta = 2 pi (f t + phi_leg); the diagonal pairs (FL, RR) and (FR, RL) are
half a cycle apart. Per leg, in normalised servo units (servo angle = a * pi / 2):

    hip  = hip_offset + hip_amplitude * sin(theta)          (+ swings the foot forward)
    reel = reel_stance + (reel_swing - reel_stance) * lift(theta)

lift(theta) = max(0, cos(theta + 2 pi lift_lead)) ** lift_sharpness is 1 at (about) mid swing
(hip moving forward fastest) and 0 during stance, so the reel winds the tendon, flexes the knee
and lifts the foot while the leg swings forward, and lets the spring extend the knee again for
the stance. Servo order is the twin's action layout:
fl_hip, fl_reel, fr_hip, fr_reel, rl_hip, rl_reel, rr_hip, rr_reel.

    gait = TrotGait()
    a = gait(t)            # (8,) in [-1, 1]
    a = gait.at(times)     # (n, 8) for an array of times
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rat_hil.core.config import N_SERVOS

#: Phase of each leg in cycles (FL, FR, RL, RR): diagonal pairs in phase.
TROT_PHASES = np.array([0.0, 0.5, 0.5, 0.0])


@dataclass(frozen=True)
class TrotGait:
    """Trot parameters; front/rear values may differ (rear legs are longer, knees mirrored)."""

    # Defaults tuned in the twin (plane) so that the trot walks forward both when sampled every
    # tick and when held for a 5-tick time cluster (as GaitController does): see the README of
    # mujoco_twin ("Open-loop gait") for the measured speeds.
    frequency: float = 0.6  # Hz, stride frequency
    hip_amplitude_front: float = 0.34
    hip_amplitude_rear: float = 0.37
    hip_offset_front: float = 0.2  # legs angled forward a little
    hip_offset_rear: float = 0.09
    reel_swing_front: float = 0.76  # reel command at mid swing (knee flexed, foot lifted)
    reel_swing_rear: float = 0.6
    reel_stance_front: float = -0.17  # reel during stance: rope paid out, knee extended
    reel_stance_rear: float = -0.33
    lift_sharpness: float = 1.0
    #: lift leads mid swing by this fraction of a cycle (the servo and tendon lag behind)
    lift_lead: float = 0.19
    #: ramp the amplitudes in over this many seconds from the neutral pose (soft start)
    ramp_s: float = 1.0

    def __post_init__(self) -> None:
        if self.frequency <= 0:
            raise ValueError(f"frequency must be positive, got {self.frequency}")
        if self.lift_sharpness <= 0:
            raise ValueError("lift_sharpness must be positive")
        if self.ramp_s < 0:
            raise ValueError("ramp_s must be >= 0")

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """Commands for times t (s): shape t.shape + (8,), each in [-1, 1]."""
        t = np.asarray(t, dtype=np.float64)
        theta = 2.0 * np.pi * (self.frequency * t[..., None] + TROT_PHASES)  # (..., 4)
        front = np.array([True, True, False, False])
        amp = np.where(front, self.hip_amplitude_front, self.hip_amplitude_rear)
        off = np.where(front, self.hip_offset_front, self.hip_offset_rear)
        swing = np.where(front, self.reel_swing_front, self.reel_swing_rear)
        stance = np.where(front, self.reel_stance_front, self.reel_stance_rear)
        ramp = np.ones_like(t) if self.ramp_s == 0 else np.clip(t / self.ramp_s, 0.0, 1.0)
        ramp = ramp[..., None]
        lead = 2.0 * np.pi * self.lift_lead
        lift = np.maximum(0.0, np.cos(theta + lead)) ** self.lift_sharpness
        hip = ramp * (off + amp * np.sin(theta))
        reel = ramp * (stance + (swing - stance) * lift)
        out = np.empty(t.shape + (N_SERVOS,))
        out[..., 0::2] = hip
        out[..., 1::2] = reel
        return np.clip(out, -1.0, 1.0)

    def __call__(self, t: float) -> np.ndarray:
        return self.at(float(t))


def measure_speed(
    gait: TrotGait | None = None,
    scene: str = "plane",
    seconds: float = 30.0,
    seed: int = 0,
    hold_ticks: int = 1,
    noise: float = 0.0,
) -> dict[str, float]:
    """Run the gait open loop in the twin; mean forward speed and how upright it stayed.

    hold_ticks > 1 samples the gait once per group of ticks and holds the command (a time
    cluster: the command is the gait at the end of the group, as GaitController does).
    noise: the start pose's joint noise (rad, drawn from seed; Twin.reset).
    """
    from mujoco_twin import Twin  # only here: the gait itself is pure numpy

    gait = gait or TrotGait()
    twin = Twin(scene)
    twin.reset(seed=seed, noise=noise)
    ticks = int(round(seconds * twin.tick_hz))
    k = np.arange(ticks)
    cmds = gait.at((k // hold_ticks + 1) * hold_ticks / twin.tick_hz)
    start = twin.trunk_position()
    min_up = 1.0
    for k in range(ticks):
        twin.set_servo_targets(cmds[k] * (np.pi / 2))
        twin.step_tick()
        _, qx, qy, _ = twin.read_sample().quat
        min_up = min(min_up, 1.0 - 2.0 * (qx * qx + qy * qy))
    end = twin.trunk_position()
    return {
        "speed_m_s": float((end[0] - start[0]) / seconds),
        "lateral_m": float(end[1] - start[1]),
        "min_up_z": float(min_up),
        "final_height_m": float(end[2]),
        "seconds": float(seconds),
    }


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description="Measure the open-loop trot in the twin.")
    parser.add_argument("--scene", default="plane")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hold-ticks", type=int, default=1, help="5 = one command per cluster")
    args = parser.parse_args()
    r = measure_speed(TrotGait(), args.scene, args.seconds, args.seed, args.hold_ticks)
    print(
        f"{args.scene} (hold {args.hold_ticks} ticks): {r['speed_m_s'] * 100:.2f} cm/s forward "
        f"over {r['seconds']:.0f} s, "
        f"lateral drift {r['lateral_m'] * 100:.1f} cm, min trunk up-z {r['min_up_z']:.3f}, "
        f"final height {r['final_height_m'] * 1000:.1f} mm"
    )


if __name__ == "__main__":
    main()
