"""Replay a telemetry log: plots to PNG, and the recorded states fed through a policy.

Plots (one PNG each): servo targets per tick with the actions per cluster; IMU (gyro,
velocity, quaternion) per tick with the cluster means; cluster state (foot contacts, n_air,
reward); loop timing (controller, step and period per cluster, and a histogram of the periods
over their usual range: histogram_range). Servos and feet go by the twin's names (fl_hip,
..., mujoco_twin.names). Episode starts are drawn as vertical lines. matplotlib (a base
dependency since `replay` is a documented verb) is imported only when plotting.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mujoco_twin.names import ACTUATOR_NAMES, FOOT_NAMES
from rat_hil.deploy.telemetry import TelemetryLog

#: the timing histogram spans the fastest period to this percentile, plus HIST_HEADROOM of
#: that spread; slower ones (a first period that waited for the host, a swap-out) go into its
#: last bin, so one outlier does not squeeze every other period into a single bar
HIST_PERCENTILE = 95.0
HIST_HEADROOM = 0.5


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # headless: files only
    import matplotlib.pyplot as plt

    return plt


def _episode_lines(ax: Any, log: TelemetryLog) -> None:
    for e in log.events("episode_start")[1:]:
        ax.axvline(e["t"], color="0.6", lw=0.8, ls="--")


def _t(log: TelemetryLog, topic: str) -> np.ndarray:
    return log.array(topic, "t")


def _save(fig: Any, path: Path) -> Path:
    plt = _plt()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def servo_targets_figure(log: TelemetryLog) -> Any:
    """One panel per servo, named as the twin names it (fl_hip, ...): the target the servo
    was given each tick over the action of each cluster."""
    plt = _plt()
    fig, axes = plt.subplots(4, 2, figsize=(12, 9), sharex=True)
    t_tick, q = _t(log, "/tick"), log.array("/tick", "servo_targets")
    t_act, a = _t(log, "/action"), log.array("/action", "action")
    for i, ax in enumerate(axes.flat):
        if a.size:
            # wide and pale beneath the target: the target follows the action, so a thin line
            # drawn on the same values would be hidden under it
            ax.step(
                t_act,
                a[:, i] * np.pi / 2,
                where="post",
                lw=3.0,
                alpha=0.4,
                color="C1",
                zorder=1,
                label="action x pi/2 (cluster)",
            )
        if q.size:
            ax.plot(t_tick, q[:, i], lw=1.0, color="C0", zorder=2, label="applied target (tick)")
        ax.set_ylabel(f"{ACTUATOR_NAMES[i]} [rad]")
        _episode_lines(ax, log)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"servo targets: {log.path.name}")
    return fig


def plot_servo_targets(log: TelemetryLog, path: Path) -> Path:
    return _save(servo_targets_figure(log), path)


def plot_imu(log: TelemetryLog, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(12, 9), sharex=True)
    t_tick, t_cl = _t(log, "/tick"), _t(log, "/cluster")
    for ax, key, unit, names in (
        (axes[0], "gyro", "rad/s", "xyz"),
        (axes[1], "vel", "m/s", "xyz"),
        (axes[2], "quat", "", "wxyz"),
    ):
        tick, cl = log.array("/tick", key), log.array("/cluster", key)
        for j, n in enumerate(names):
            if tick.size:
                (line,) = ax.plot(t_tick, tick[:, j], lw=0.8, label=f"{key} {n} (tick)")
                color = line.get_color()
            else:
                color = None
            if cl.size:
                ax.step(t_cl, cl[:, j], where="pre", lw=1.2, ls="--", color=color)
        ax.set_ylabel(f"{key} {unit}".strip())
        ax.legend(fontsize=7, ncol=4, loc="upper right")
        _episode_lines(ax, log)
    axes[-1].set_xlabel("t [s]  (dashed: cluster means)")
    fig.suptitle(f"IMU: {log.path.name}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_cluster_state(log: TelemetryLog, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(
        3, 1, figsize=(12, 8), sharex=True, gridspec_kw={"height_ratios": [1.2, 1, 1]}
    )
    t = _t(log, "/cluster")
    contact = log.array("/cluster", "contact")
    if contact.size:
        for k in range(4):
            on = contact[:, k] > 0.5
            axes[0].scatter(t[on], np.full(on.sum(), k), marker="|", s=60)
    axes[0].set_yticks(range(4), FOOT_NAMES)
    axes[0].set_ylabel("contact (OR)")
    axes[1].step(t, log.array("/cluster", "n_air"), where="pre")
    axes[1].set_ylabel("n_air [clusters]")
    axes[2].plot(t, log.array("/cluster", "reward"), lw=1.0)
    axes[2].set_ylabel("reward")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        _episode_lines(ax, log)
    fig.suptitle(f"cluster state: {log.path.name}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def histogram_range(values: np.ndarray) -> tuple[float, float]:
    """(low, high) of the timing histogram: the fastest value to the HIST_PERCENTILE-th
    percentile plus HIST_HEADROOM of that spread (never past the slowest; at least 5 % of the
    fastest wide, so equal periods make one bar in a readable range)."""
    lo, top = float(values.min()), float(values.max())
    p = float(np.percentile(values, HIST_PERCENTILE))
    hi = min(top, p + HIST_HEADROOM * (p - lo))
    return lo, max(hi, lo + max(0.05 * abs(lo), 1e-3))


def timing_figure(log: TelemetryLog) -> Any:
    """Controller, step and period per cluster over time (log scale), and the histogram of the
    periods over their usual range (histogram_range; slower ones counted in its last bin)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [3, 1]})
    t = _t(log, "/timing")
    series = {k: 1e3 * log.array("/timing", k) for k in ("act_s", "step_s", "period_s")}
    for k, v in series.items():
        axes[0].plot(t, v, lw=0.8, label=k.replace("_s", ""))
    budget = log.array("/timing", "cluster_s")
    if budget.size:
        axes[0].axhline(1e3 * budget[0], color="r", lw=0.8, ls=":", label="cluster budget")
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("ms")
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=8)
    period = series["period_s"][np.isfinite(series["period_s"])]
    if period.size:
        lo, hi = histogram_range(period)
        slow = period[period > hi]
        axes[1].hist(np.clip(period, lo, hi), bins=40, range=(lo, hi))
        axes[1].set_xlim(lo, hi)
        axes[1].set_title(
            f"periods to {hi:.1f} ms (p{HIST_PERCENTILE:g} + {100 * HIST_HEADROOM:g} %);\n"
            f"{slow.size} slower (to {slow.max():.0f} ms) in the last bin"
            if slow.size
            else f"all {period.size} periods",
            fontsize=8,
        )
    axes[1].set_xlabel("period [ms]")
    realtime = bool(log["/timing"][0].get("realtime")) if log["/timing"] else False
    fig.suptitle(
        f"loop timing ({'real time' if realtime else 'simulation, not paced'}): {log.path.name}"
    )
    return fig


def plot_timing(log: TelemetryLog, path: Path) -> Path:
    return _save(timing_figure(log), path)


def render(log: TelemetryLog, out_dir: str | Path) -> list[Path]:
    """All plots of a log as PNGs in out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_servo_targets(log, out / "servo_targets.png"),
        plot_imu(log, out / "imu.png"),
        plot_cluster_state(log, out / "cluster_state.png"),
        plot_timing(log, out / "timing.png"),
    ]


@dataclass
class PolicyComparison:
    policy: str
    n: int
    max_abs: float
    mean_abs: float
    per_servo_max: list[float]
    warnings: list[str]

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def compare_policy(
    log: TelemetryLog, policy_path: str | Path, plot: str | Path | None = None
) -> PolicyComparison:
    """Feed every recorded /action state through the policy; compare with the recorded action.

    The difference is ~0 for the policy that made the log; for another policy it shows how
    differently it would have acted in the same states (open loop: the states stay recorded).
    """
    from rat_hil.policy.runtime import OnnxPolicy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = OnnxPolicy(policy_path)
    states = log.array("/action", "state")
    recorded = log.array("/action", "action")
    if states.size == 0:
        raise ValueError(f"{log.path}: no /action messages to replay")
    notes: list[str] = []
    robot = log.metadata.get("rat_hil.run", {}).get("robot")
    if policy.contract is None:
        notes.append("the policy has no contract")
    elif isinstance(robot, dict):
        from rat_hil.robot.base import RobotInfo

        fields = {k: robot[k] for k in RobotInfo.__dataclass_fields__ if k in robot}
        fields["capabilities"] = frozenset(fields.get("capabilities", ()))
        from rat_hil.core.history import supported_history

        try:  # (its ring is fed below, as deploy fed it)
            notes += policy.contract.mismatches(RobotInfo(**fields), history=supported_history())
        except TypeError:
            notes.append("the log's robot info is incomplete")
    rows: list[np.ndarray] = []
    last: int | None = None
    episodes = [int(m.get("episode", -1)) for m in log["/action"]]
    for state, episode in zip(states, episodes, strict=True):
        if episode != last:  # an episode's first state restarts the policy's history ring
            policy.reset()
            last = episode
        rows.append(policy.act(state))
    replayed = np.array(rows)
    diff = np.abs(replayed - recorded)
    finite = np.isfinite(diff)
    d = np.where(finite, diff, 0.0)
    if plot is not None:
        _plot_comparison(log, recorded, replayed, Path(plot), str(policy_path))
    return PolicyComparison(
        policy=str(policy_path),
        n=int(states.shape[0]),
        max_abs=float(d.max()),
        mean_abs=float(d.mean()),
        per_servo_max=[float(v) for v in d.max(axis=0)],
        warnings=notes,
    )


def _plot_comparison(
    log: TelemetryLog, recorded: np.ndarray, replayed: np.ndarray, path: Path, name: str
) -> None:
    plt = _plt()
    t = _t(log, "/action")
    fig, axes = plt.subplots(4, 2, figsize=(12, 9), sharex=True)
    for i, ax in enumerate(axes.flat):
        ax.step(t, recorded[:, i], where="post", lw=1.2, label="recorded")
        ax.step(t, replayed[:, i], where="post", lw=0.8, ls="--", label="policy")
        ax.set_ylabel(ACTUATOR_NAMES[i])
        ax.set_ylim(-1.1, 1.1)
    axes[0, 0].legend(fontsize=7)
    err = np.nanmax(np.abs(recorded - replayed))
    fig.suptitle(f"recorded actions vs {Path(name).name} (max |diff| {err:.2e})")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary(log: TelemetryLog) -> dict[str, Any]:
    """Counts, completeness and episode outcomes of a log."""
    ends = log.events("episode_end")
    return {
        "log": str(log.path),
        "complete": log.complete,
        "truncation": log.truncation,
        "messages": {t: log.count(t) for t in sorted(log.messages)},
        "episodes": [e["data"].get("summary", {}) for e in ends],
        "errors": [e["message"] for e in log.events("error")],
    }
