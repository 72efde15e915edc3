"""`rat-hil sweep report DIR`: the sweep's trials aggregated over seeds.

* Fig. 8-like curves: training-episode forward velocity and reward against simulated seconds,
  mean over seeds with a 95 % Student-t confidence band (seeds are the replications);
* Table 2 with intervals: success rate over all evaluation episodes of all seeds with a 95 %
  Wilson score interval, evaluation speed and reward as mean over seeds +- 95 % t interval;
* JSON with the same numbers.

Reads only DIR/<trial>/result.json (which carries the curve), so it works on the driver of
a cluster without a shared filesystem. No Ray here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.sweep.config import METHODS
from rat_hil.sweep.trial import RESULT

#: two-sided confidence level of every interval in the report
CONFIDENCE = 0.95


def load_results(root: Path) -> list[dict[str, Any]]:
    results = [json.loads(p.read_text()) for p in sorted(root.glob(f"*/{RESULT}"))]
    if not results:
        raise FileNotFoundError(f"{root}: no finished trials (no */{RESULT})")
    return results


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (sensible at 0 % and 100 %)."""
    from scipy.stats import norm

    if n == 0:
        return (math.nan, math.nan)
    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_ci(
    values: list[float] | np.ndarray, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """Mean and the half-width of its Student-t interval (NaN half-width for one value)."""
    from scipy.stats import t

    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return (math.nan, math.nan)
    if len(v) == 1:
        return (float(v[0]), math.nan)
    half = float(t.ppf(0.5 + confidence / 2, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))
    return (float(v.mean()), half)


def _group_key(r: dict[str, Any]) -> tuple[str, str, int]:
    order = list(METHODS).index(r["method"]) if r["method"] in METHODS else len(METHODS)
    return (r["scene"], r["randomisation"], order)


def groups(results: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """Trials that differ only by seed, in the order scene, randomisation, method."""
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in sorted(results, key=lambda r: (_group_key(r), r["seed"])):
        by.setdefault((r["scene"], r["randomisation"], r["method"]), []).append(r)
    return list(by.values())


def band(trials: list[dict[str, Any]], key: str) -> dict[str, list[float]]:
    """A curve on a common simulated-time grid: mean and CI band over seeds."""
    curves = []
    for r in trials:
        pts = [
            (row["sim_time_s"], row[key])
            for row in r["curve"]
            if row[key] is not None and not math.isnan(row[key])
        ]
        if pts:
            curves.append(np.array(pts))
    if not curves:
        return {"sim_time_s": [], "mean": [], "low": [], "high": []}
    end = min(c[-1, 0] for c in curves)  # the grid every seed covers
    grid = np.array([x for x in curves[0][:, 0] if x <= end])
    # before a seed's first finished episode it has no value (not its first one, held)
    ys = np.array([np.interp(grid, c[:, 0], c[:, 1], left=np.nan) for c in curves])
    stats = [mean_ci(ys[:, i]) for i in range(len(grid))]
    mean = np.array([m for m, _ in stats])
    half = np.nan_to_num(np.array([h for _, h in stats]), nan=0.0)
    return {
        "sim_time_s": grid.tolist(),
        "mean": mean.tolist(),
        "low": (mean - half).tolist(),
        "high": (mean + half).tolist(),
    }


def summarise(trials: list[dict[str, Any]]) -> dict[str, Any]:
    first = trials[0]
    evals = [r["evaluation"] for r in trials if r.get("evaluation")]
    n_eps = sum(int(e["n_episodes"]) for e in evals)
    successes = sum(round(e["success_rate"] * e["n_episodes"]) for e in evals)
    terminations: dict[str, int] = {}
    for e in evals:
        for k, v in e["terminations"].items():
            terminations[k] = terminations.get(k, 0) + int(v)
    final_train_v = [
        float(np.nanmean([row["ep_forward_velocity_cm_s"] for row in r["curve"][-3:]]))
        if r["curve"]
        else math.nan
        for r in trials
    ]
    speed, speed_ci = mean_ci([e["mean_forward_velocity_cm_s"] for e in evals])
    reward, reward_ci = mean_ci([e["mean_episode_reward"] for e in evals])
    train_v, train_v_ci = mean_ci(final_train_v)
    low, high = wilson_interval(successes, n_eps)
    return {
        "scene": first["scene"],
        "randomisation": first["randomisation"],
        "method": first["method"],
        "label": METHODS.get(first["method"], first["method"]),
        "seeds": [r["seed"] for r in trials],
        "budget_ticks": first["ticks"],
        "sim_time_s": float(np.mean([r["sim_time_s"] for r in trials])),
        "train_wall_s_mean": float(np.mean([r["train_wall_s"] for r in trials])),
        "eval_episodes": n_eps,
        "successes": successes,
        "success_rate": successes / n_eps if n_eps else math.nan,
        "success_ci": [low, high],
        "eval_velocity_cm_s": speed,
        "eval_velocity_ci": speed_ci,
        "eval_episode_reward": reward,
        "eval_episode_reward_ci": reward_ci,
        "final_train_velocity_cm_s": train_v,
        "final_train_velocity_ci": train_v_ci,
        "terminations": terminations,
        "curves": {
            "velocity": band(trials, "ep_forward_velocity_cm_s"),
            "reward": band(trials, "ep_reward"),
        },
    }


def _missing(x: float | None) -> bool:
    return x is None or math.isnan(x)


def _pm(mean: float | None, half: float | None, digits: int = 2) -> str:
    """ "m ± h"; the report's JSON form has None where a value is undefined (one seed)."""
    if _missing(mean):
        return "-"
    return f"{mean:.{digits}f}" if _missing(half) else f"{mean:.{digits}f} ± {half:.{digits}f}"


def table(summaries: list[dict[str, Any]]) -> str:
    lines = [
        "| scene | method | seeds | simulated time per trial (min) | train wall per trial (s) "
        "| success % [95 % Wilson] | eval velocity cm/s (± 95 % CI) | eval episode reward "
        "| final training velocity cm/s | terminations |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        scene = s["scene"] + ("" if s["randomisation"] == "none" else f" ({s['randomisation']})")
        lo, hi = s["success_ci"]
        success = "-"
        if s["eval_episodes"]:
            success = (
                f"{100 * s['success_rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] "
                f"({s['successes']}/{s['eval_episodes']})"
            )
        terms = ", ".join(f"{k} {v}" for k, v in sorted(s["terminations"].items())) or "-"
        lines.append(
            f"| {scene} | {s['label']} | {len(s['seeds'])} | {s['sim_time_s'] / 60:.1f} | "
            f"{s['train_wall_s_mean']:.0f} | {success} | "
            f"{_pm(s['eval_velocity_cm_s'], s['eval_velocity_ci'])} | "
            f"{_pm(s['eval_episode_reward'], s['eval_episode_reward_ci'], 1)} | "
            f"{_pm(s['final_train_velocity_cm_s'], s['final_train_velocity_ci'])} | {terms} |"
        )
    return "\n".join(lines) + "\n"


def plot(summaries: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys((s["scene"], s["randomisation"]) for s in summaries))
    fig, axes = plt.subplots(len(scenes), 2, figsize=(12, 4.2 * len(scenes)), squeeze=False)
    for row, (scene, rnd) in enumerate(scenes):
        for s in (s for s in summaries if (s["scene"], s["randomisation"]) == (scene, rnd)):
            for ax, key in zip(axes[row], ("velocity", "reward"), strict=True):
                c = s["curves"][key]
                if not c["sim_time_s"]:
                    continue
                marker = "o" if len(c["sim_time_s"]) < 4 else None  # a 1-row curve stays visible
                line = ax.plot(
                    c["sim_time_s"],
                    c["mean"],
                    marker=marker,
                    label=f"{s['label']} ({len(s['seeds'])} seeds)",
                )
                ax.fill_between(
                    c["sim_time_s"], c["low"], c["high"], alpha=0.2, color=line[0].get_color()
                )
        title = scene + ("" if rnd == "none" else f" ({rnd})")
        axes[row][0].set_ylabel(f"{title}: training forward velocity (cm/s)")
        axes[row][1].set_ylabel(f"{title}: training episode reward (N_step=1: / 5)")
        axes[row][0].legend(fontsize=8)
        for ax in axes[row]:
            ax.set_xlabel("simulated time (s)")
            ax.grid(alpha=0.3)
    budgets = {s["method"]: s["budget_ticks"] for s in summaries}
    most = max(budgets.values())
    budget = (
        "equal tick budget"
        if len(set(budgets.values())) == 1
        else "tick budget "
        + ", ".join(f"{m} {b:,}" for m, b in budgets.items() if b != most)
        + f", the others {most:,}"
    )
    fig.suptitle(f"mean over seeds, {100 * CONFIDENCE:.0f} % t-interval band; {budget}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


def report(root: Path) -> dict[str, Any]:
    """Aggregate root's trials; writes root/report.{json,md,png}; returns the JSON record."""
    results = load_results(root)
    summaries = [summarise(g) for g in groups(results)]
    plot(summaries, root / "report.png")
    md = (
        "# Sweep report\n\n![curves](report.png)\n\n"
        + table(summaries)
        + f"\nIntervals: {100 * CONFIDENCE:.0f} %; success over all evaluation episodes "
        "of all seeds (Wilson), the others over per-seed means (Student t).\n"
    )
    (root / "report.md").write_text(md)
    record = _json_safe({"confidence": CONFIDENCE, "trials": len(results), "groups": summaries})
    (root / "report.json").write_text(json.dumps(record, indent=2) + "\n")
    return record
