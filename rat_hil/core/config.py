"""Timing and reward constants of the paper, and the one place where seconds become ticks.

Every count that the paper gives in seconds (the "about 0.5 s" trap threshold, the episode
length of E_ts ticks) is converted here; no other module holds a magic tick count.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

#: Servo frame rate of the robot (the paper's "60 Hz motor signal").
DEFAULT_TICK_HZ = 60.0
#: Ticks per time cluster, paper Table 1.
DEFAULT_N_STEP = 5
#: Maximum ticks of one episode, paper Table 1 (E_ts). `episode_ticks=None` (TimingConfig,
#: ClusterEpisode) is no episode limit: deploy runs until it is stopped.
DEFAULT_EPISODE_TICKS = 2000
#: Number of servos (2 per leg, 4 legs).
N_SERVOS = 8
#: Number of boolean foot contacts.
N_FEET = 4
#: Length of the RL state s_t = (a(8), r(1), V_vel(3), V_gyro(3), V_Q(4), c_F(4)), eq. 6.
STATE_SIZE = N_SERVOS + 1 + 3 + 3 + 4 + N_FEET

#: Observation modes of a cluster: "mean" is the paper's time cluster (incremental mean and
#: contact OR); "last" holds the action for N_step ticks but observes only the last tick;
#: "estimated" is the time cluster of the robot's own estimate (velocity from IMU and legs,
#: bias-corrected gyro, attitude with yaw relative to the start; rat_hil/estimation,
#: docs/estimation.md) instead of the twin's velocimeter and true pose. Index = firmware value.
OBS_MODES = ("mean", "last", "estimated")
#: The gymnasium id of the twin env (rat_hil.sim.env registers it).
ENV_ID = "rat_hil/Rat-v0"
#: Name and version of the robot's state estimator, as policy contracts record it (obs_sources;
#: rat_hil/estimation is the estimator, the C core's ratfw_estimator.c its on-board twin).
ESTIMATOR_NAME = "ratfw-leg-kf"
ESTIMATOR_VERSION = 1
ESTIMATOR_ID = f"{ESTIMATOR_NAME}@{ESTIMATOR_VERSION}"
#: Evaluation seeds start here, far from the training runs' reset seeds.
DEFAULT_EVAL_SEED = 10_000
#: ONNX metadata key of the twin profile a policy was trained on (mujoco_twin.params.PROFILES;
#: absent: "legacy", every policy from before profiles); evaluate and run simulate it
PROFILE_KEY = "twin_profile"


@dataclass(frozen=True)
class TimingConfig:
    """Tick rate, cluster length and episode length; converts seconds to counts.

    `episode_ticks=None`: no episode limit (episode_clusters is None, nothing truncates).
    """

    tick_hz: float = DEFAULT_TICK_HZ
    n_step: int = DEFAULT_N_STEP
    obs_mode: str = "mean"
    episode_ticks: int | None = DEFAULT_EPISODE_TICKS

    def __post_init__(self) -> None:
        if self.tick_hz <= 0:
            raise ValueError(f"tick_hz must be positive, got {self.tick_hz}")
        if self.n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {self.n_step}")
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.episode_ticks is not None and self.episode_ticks < self.n_step:
            raise ValueError(
                f"episode_ticks must hold at least one cluster ({self.n_step} ticks), "
                f"got {self.episode_ticks}; None means no episode limit"
            )

    @property
    def tick_s(self) -> float:
        return 1.0 / self.tick_hz

    @property
    def cluster_s(self) -> float:
        return self.n_step / self.tick_hz

    @property
    def episode_clusters(self) -> int | None:
        """Clusters per episode; E_ts ticks rounded down to whole clusters (None: no limit)."""
        return None if self.episode_ticks is None else self.episode_ticks // self.n_step

    def seconds_to_ticks(self, seconds: float) -> int:
        return max(1, math.ceil(seconds * self.tick_hz - 1e-9))

    def seconds_to_clusters(self, seconds: float) -> int:
        return max(1, math.ceil(seconds / self.cluster_s - 1e-9))


@dataclass(frozen=True)
class RewardConfig:
    """Reward constants (paper eq. 7-11, Table 1) and termination thresholds.

    w_energy is the paper's W_e = 0.1 (the authors' code used 0.05). The paper writes
    r_energy = W_e * sum|a_t - a_{t-1}| without a sign; it is meant as a penalty, so it is
    subtracted. t_vel = 0.7 m/s comes from the authors' code (the paper names T_vel only).
    """

    w_vel: float = 5.0
    k_trap: float = 5.0
    w_energy: float = 0.1
    t_vel_m_s: float = 0.7
    #: "n_air < 10 (about 0.5 s)": the trap fires after this long with no foot on the ground.
    trap_air_s: float = 0.5
    #: The trunk counts as fallen over when its up axis tilts more than this from vertical.
    fall_tilt_deg: float = 60.0
    #: Unit vector of the course direction in world coordinates (forward is +x).
    u_dir: tuple[float, float, float] = field(default=(1.0, 0.0, 0.0))

    def trap_clusters(self, timing: TimingConfig) -> int:
        """n_air threshold in clusters (eq. 9) for the given timing."""
        return timing.seconds_to_clusters(self.trap_air_s)

    def as_dict(self) -> dict[str, object]:
        return asdict(self)
