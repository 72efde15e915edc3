"""The learning curve: one CSV row per update, and a PNG plot of it."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

CURVE_FIELDS = (
    "update",
    "clusters",
    "ticks",
    "sim_time_s",
    "wall_s",
    "clusters_per_s",
    "episodes",
    "ep_reward",
    "ep_forward_velocity_cm_s",
    "ep_clusters",
    "step_reward",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_frac",
    "std",
)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    tmp.replace(path)


def read_csv(path: Path) -> list[dict[str, float]]:
    with path.open() as f:
        return [
            {k: float(v) if v not in ("", "nan") else float("nan") for k, v in r.items()}
            for r in csv.DictReader(f)
        ]


def plot_curve(path: Path, rows: list[dict[str, Any]], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["clusters"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax1.plot(x, [r["ep_reward"] for r in rows])
    ax1.set_xlabel("clusters")
    ax1.set_ylabel("episode reward (training, stochastic)")
    ax2.plot(x, [r["ep_forward_velocity_cm_s"] for r in rows], color="tab:green")
    ax2.set_xlabel("clusters")
    ax2.set_ylabel("mean forward velocity (cm/s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_runs(run_dirs: list[Path], out: Path) -> None:
    """Fig. 7-like: the learning curves of several runs (e.g. one per scene) side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for d in run_dirs:
        rows = read_csv(d / "curve.csv")
        x = [r["clusters"] for r in rows]
        ax1.plot(x, [r["ep_reward"] for r in rows], label=d.name)
        ax2.plot(x, [r["ep_forward_velocity_cm_s"] for r in rows], label=d.name)
    ax1.set_ylabel("training episode reward")
    ax2.set_ylabel("training forward velocity (cm/s)")
    for ax in (ax1, ax2):
        ax.set_xlabel("clusters (this run)")
        ax.grid(alpha=0.3)
    ax1.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description="plot the learning curves of run directories")
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    plot_runs(a.runs, a.out)
