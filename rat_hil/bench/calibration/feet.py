"""The firmware's contact bits without and with the uploaded foot calibration
(docs/results/calibration.md, its foot contacts section: `python -m rat_hil.bench.calibration
--feet ...`): a miscalibrated SITL's contact bits against the twin's true ones (ContactSitl)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from rat_hil.bench.calibration.in_sitl import feet_in_sitl, upload_ideal_servos
from rat_hil.bench.calibration.operator import sitl_in_thread
from rat_hil.bench.calibration.results import FEET_BEGIN, FEET_END, measured_with, run_seed
from rat_hil.bench.calibration.ticks import TickRecordingSitl, lockstep_episodes
from rat_hil.core.config import DEFAULT_N_STEP, DEFAULT_TICK_HZ
from rat_hil.policies import POLICY_DIR


class ContactSitl(TickRecordingSitl):
    """The SITL, recording the twin's true contact bits (its threshold on the true force) at
    every cluster tick: the truth the firmware's contact bits (from the miscalibrated foot
    readings) are compared with."""

    def record(self, sample: Any) -> np.ndarray:
        contact = np.asarray(sample.contact, bool)
        e = self.foot_errors
        if e is not None:  # the reading undone: the true force (exact to ~1e-16 N)
            force = (np.asarray(sample.foot_force) - np.asarray(e.offset_n)) / np.asarray(e.gain)
            contact = force > self.twin.contact_threshold_n
        return contact  # (4,) bool


def contact_errors(
    sitl: ContactSitl, path: str, seeds: Iterable[int], clusters: int, policy: Any = None
) -> dict[str, float]:
    """Episodes (lockstep, observation mode "mean") standing (policy None: neutral actions)
    or walking; per cluster (the reset cluster included) the firmware's contact bits
    (RAT_CLUSTER_STATE.contacts, the OR over the cluster's ticks) against the OR of the
    twin's true bits over the same ticks. Returns the share of (cluster, foot) bits that
    differ, of clusters with any foot differing, and the clusters counted."""
    from rat_hil.robot.link import LinkRobot

    wrong_bits = wrong_clusters = total = 0
    with LinkRobot(path, lockstep=True) as robot:
        for states, ticks in lockstep_episodes(robot, sitl, seeds, clusters, policy):
            for st, truth in zip(states, ticks, strict=True):
                diff = np.asarray(st.contact, bool) != np.any(truth, axis=0)
                wrong_bits += int(diff.sum())
                wrong_clusters += int(diff.any())
                total += 1
    return {"bits": wrong_bits / (4 * total), "clusters": wrong_clusters / total, "n": float(total)}


def feet_rows(seeds: Iterable[int], episodes: int, clusters: int, tmp: str) -> list[dict]:
    """Per miscalibration seed (servos uploaded with their ideal calibration first, so only
    the foot sensors are miscalibrated): contact_errors standing and walking (the plane
    policy) without a foot calibration, then `rat-hil calibrate --only feet` (scripted
    operator; uploads), the same episodes again."""
    from rat_hil.policy.runtime import OnnxPolicy

    policy = OnnxPolicy(POLICY_DIR / "plane.onnx")
    rows = []
    for seed in seeds:
        row = run_seed(seed, lambda seed=seed: feet_row(seed, episodes, clusters, tmp, policy))
        rows.append(row)
        print(
            f"seed {seed}: "
            + ", ".join(
                f"{k} bits {v['bits']:.3f} clusters {v['clusters']:.3f}"
                for k, v in row.items()
                if isinstance(v, dict) and "bits" in v
            ),
            flush=True,
        )
    return rows


def feet_row(seed: int, episodes: int, clusters: int, tmp: str, policy: Any) -> dict[str, Any]:
    """One seed of feet_rows."""
    eps = list(range(100, 100 + episodes))
    with sitl_in_thread(ContactSitl, miscalibrate=seed, reset_noise=0.02) as (sitl, path, _):
        upload_ideal_servos(path, seed)
        assert sitl.foot_errors is not None
        row: dict[str, Any] = {
            "seed": seed,
            "feet_offset": sitl.foot_errors.offset_n,
            "offset_max": max(sitl.foot_errors.offset_n),
        }
        for when in ("without", "with"):
            if when == "with":
                row["calib"] = feet_in_sitl(sitl, path, f"{tmp}/feet-{seed}.toml")
                row["hash"] = f"{_firmware_feet_hash(path):08x}"
            row[f"stand_{when}"] = contact_errors(sitl, path, eps, clusters)
            row[f"walk_{when}"] = contact_errors(sitl, path, eps, clusters, policy)
    return row


def _firmware_feet_hash(path: str) -> int:
    from rat_hil.robot.link import LinkRobot

    with LinkRobot(path) as robot:
        return int(robot.foot_calibration().foot_calibration_hash)


def feet_report(rows: list[dict], a: Any) -> str:
    from mujoco_twin import DEFAULT_CONTACT_THRESHOLD

    def cells(key: str) -> str:
        b = np.array([r[key]["bits"] for r in rows])
        c = np.array([r[key]["clusters"] for r in rows])
        return f"{100 * b.mean():.1f} % ({100 * b.max():.1f}) | {100 * c.mean():.1f} %"

    wrong = sum(max(r["feet_offset"]) > DEFAULT_CONTACT_THRESHOLD for r in rows)
    worst_with = max(r["walk_with"]["bits"] for r in rows)
    worse = sum(r["walk_with"]["bits"] > r["walk_without"]["bits"] for r in rows)
    lines = [
        FEET_BEGIN,
        "## Foot contacts without and with the uploaded foot calibration",
        "",
        measured_with(
            f"python -m rat_hil.bench.calibration --feet --seeds {a.seeds} "
            f"--episodes {a.episodes} --clusters {a.clusters}",
            "shared with a training job",
        )
        + " Per "
        f"miscalibration seed 1..{a.seeds}: the servos get their ideal calibration (so only the "
        "foot sensors are miscalibrated: offset up to 0.1 N, gain up to 20 %); the SITL's port "
        "gives the firmware an uncalibrated board's contact bits, reading > "
        f"{DEFAULT_CONTACT_THRESHOLD} N (the twin's own threshold, which its truth applies to "
        f"the true force). {a.episodes} episodes (seeds 100..) of {a.clusters} clusters "
        f"({a.clusters * DEFAULT_N_STEP / DEFAULT_TICK_HZ:.0f} s, lockstep, observation mode "
        "mean) standing (neutral "
        "actions) and walking (rat_hil/policies/plane.onnx); every cluster's contact bits as "
        "the firmware reports them (RAT_CLUSTER_STATE.contacts, OR over the cluster) against "
        "the OR of the twin's true bits over the same ticks (ContactSitl; the reset cluster "
        "included). Then `rat-hil calibrate --only feet` runs (scripted operator), uploads "
        "(RAT_CALIB_FEET_SET; the firmware's RAT_CALIB_FEET hash checked against the file's) "
        "and the same episodes run again: the firmware's bits are then reading > its "
        "threshold, 0.3 of the way from the lifted to the standing reading.",
        "",
        "Share of (cluster, foot) bits that differ from the truth, mean over the seeds (max) | "
        "share of clusters with any foot wrong:",
        "",
        "| | standing without: bits | clusters | standing with: bits | clusters | walking "
        "without: bits | clusters | walking with: bits | clusters |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| all seeds | {cells('stand_without')} | {cells('stand_with')} | "
        f"{cells('walk_without')} | {cells('walk_with')} |",
        "",
        f"Standing, every foot carries its load: no bit is wrong either way. Walking without "
        f"the calibration, the {wrong} seeds with a foot offset above "
        f'{DEFAULT_CONTACT_THRESHOLD} N are wrong (that foot reads "on the ground" all '
        "through its swing); a negative offset or a low gain only delays a touch-down by a tick "
        "or two, which the cluster's OR hides. With it every seed is at most "
        f"{100 * worst_with:.1f} % of the bits; on {worse} seeds that were (nearly) right "
        "without, it adds up to that: the calibrated threshold is higher than the truth's "
        "(about 0.3 of a foot's standing load, in true newtons), so a light, brief touch "
        "between the two within a cluster is the calibrated firmware's remaining "
        "disagreement.",
        "",
        "Per seed (share of bits wrong, walking without / with; the largest injected offset):",
        "",
        "| seed | largest offset (N) | walking without | walking with | standing without | "
        "standing with | foot hash |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['offset_max']:+.3f} | "
            f"{100 * r['walk_without']['bits']:.1f} % | "
            f"{100 * r['walk_with']['bits']:.1f} % | "
            f"{100 * r['stand_without']['bits']:.1f} % | "
            f"{100 * r['stand_with']['bits']:.1f} % | {r['hash']} |"
        )
    lines.append(FEET_END)
    return "\n".join(lines)
