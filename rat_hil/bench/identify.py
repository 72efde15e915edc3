"""`rat-hil identify` on mystery twins (issue 30): true vs identified parameters, the fit's
cost, and how the error falls with the excitation log's length.

    python -m rat_hil.bench.identify [--seeds 0 1 2 3 4] [--rollouts 600] [--workers 2]
                                     [--length-seed 0] [--lengths 10 20 30]
                                     [--closed-loop TERRAIN ...] [--finetune-clusters N]
                                     [--episodes 20] [--estimator] [--from-record]

For each seed: the full excitation on the mystery twin of that seed (mujoco_twin/mystery.py; a
SimRobot with the IMU model, through deploy's session, logged as MCAP), then the fit of every
parameter from that log alone (`rat-hil identify LOG --robot-id ID`'s fit, 2 processes). The
truth is used only to score the fit. Writes docs/results/identify.md and identify.json
(`{"cases": [{"seed", "param", "true", "identified", ...}], "closed_loop": [...],
"estimator": [...], ...}`), identify_length.png (median relative error vs log length) and
identify_traces.png (measured vs fitted traces of the first seed).

`--closed-loop` and `--estimator` add what the identified profiles buy on their mystery twins
(rat_hil/bench/identify_loop.py: a fine-tune of the deployable policies on each profile, the
estimator's leg table re-fitted on it), cached under runs/bench_identify/ so that a rerun
resumes. `--from-record` takes the fits from the last docs/results/identify.json instead of
identifying again (a seed it lacks is identified).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.sim import profile_space as space

ROBOT = "000000b1"
#: servo and body parameters (the issue's goal: median relative error <= 15 % each)
SCORED = space.SERVO_BODY
GOAL_REL = 0.15
GOAL_LATENCY = 0.8
NOT_DONE = {
    "closed_loop": "closed_loop: the deployable policies before/after a fine-tune on each "
    "identified profile was not run (--closed-loop TERRAIN ...)",
    "estimator": "estimator: the leg table re-fit on each identified twin was not measured "
    "(--estimator)",
}


def run_case(
    seed: int,
    log_dir: Path,
    rollouts: int,
    workers: int,
    seconds: float | None = None,
    log: Path | None = None,
) -> dict[str, Any]:
    from mujoco_twin import mystery
    from rat_hil.identify import fit, logs
    from rat_hil.identify.excitation import record, sim_robot

    if log is None:
        log = log_dir / f"mystery{seed}.mcap"
        rep = record(log, robot=sim_robot(mystery.draw(seed), ROBOT), length="full")
        if rep.exit_code != 0:
            raise RuntimeError(f"excitation on mystery {seed}: {rep.message}")
    lg = logs.load(log, ROBOT, seconds)
    t0 = time.monotonic()
    res = fit.fit([lg], space.ALL, max_rollouts=rollouts, workers=workers, seed=seed)
    wall = time.monotonic() - t0
    true = space.values_of(mystery.draw(seed))
    cases = [
        {
            "seed": seed,
            "param": n,
            "true": true[n],
            "identified": res.values[n],
            "uncertainty": res.uncertainty[n],
            "identifiable": n not in res.not_identifiable,
            "relative_error": space.relative_error(n, true[n], res.values[n]),
        }
        for n in space.ALL
    ]
    return {
        "seed": seed,
        "log": log,
        "log_s": lg.seconds(),
        "wall_s": wall,
        "rollouts": res.rollouts,
        "loss": res.residuals.get("total", float("nan")),
        "residuals": res.residuals,
        "not_identifiable": res.not_identifiable,
        "latency_profile": res.latency_profile,
        "cases": cases,
        "values": res.values,
        "logs": [lg],
    }


def median_error(cases: list[dict[str, Any]], names: tuple[str, ...] = SCORED) -> float:
    return float(statistics.median(c["relative_error"] for c in cases if c["param"] in names))


def plot_length(rows: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    secs = [r["seconds"] for r in rows]
    ax.plot(
        secs,
        [100 * r["median_rel_error"] for r in rows],
        "o-",
        label="median over the servo and body parameters",
    )
    for n in ("kp", "mass_scale", "stall_torque_nm"):
        ax.plot(secs, [100 * r["per_param"][n] for r in rows], ".--", lw=0.8, label=n)
    ax.axhline(100 * GOAL_REL, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("excitation log length, s")
    ax.set_ylabel("relative error, %")
    ax.set_title(
        f"identification error vs log length (mystery seed {rows[0]['seed']})", fontsize=10
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from rat_hil.bench.common import RESULTS_DIR, write_result
    from rat_hil.identify.fit import plot

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--rollouts", type=int, default=1600)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--length-seed", type=int, default=0)
    ap.add_argument("--lengths", type=float, nargs="*", default=[10.0, 20.0, 30.0])
    ap.add_argument("--out", default="identify", help="result name in docs/results")
    ap.add_argument(
        "--closed-loop",
        nargs="*",
        default=[],
        metavar="TERRAIN",
        help="fine-tune the deployable policy of these scenes on each identified profile "
        "(TERRAIN:S,S,...: on those mystery twins only)",
    )
    ap.add_argument(
        "--closed-loop-seeds",
        type=int,
        nargs="*",
        default=None,
        help="the mystery twins of the closed loop (default: --seeds)",
    )
    ap.add_argument("--finetune-clusters", type=int, default=60_000, help="clusters per fine-tune")
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes per cell")
    ap.add_argument(
        "--control",
        nargs="*",
        default=None,
        metavar="TERRAIN",
        help="also the same fine-tune without a profile on these closed-loop terrains "
        "(no TERRAIN: all of them)",
    )
    ap.add_argument(
        "--policy-set",
        default="deployable",
        choices=["deployable", "randomized"],
        help="the closed loop's shipped policies (rat_hil/policies/<set>/): the deployable "
        "set, fine-tuned with the estimator re-fitted on the profile, or the earlier "
        "randomised one",
    )
    ap.add_argument(
        "--finetune-method",
        default="ppo",
        choices=["ppo", "dagger"],
        help="ppo: the shipped policy fine-tuned with PPO (closed_loop); dagger: the "
        "deployable set's teacher distilled into a new student on the profile "
        "(closed_loop_dagger, beside the record's closed_loop)",
    )
    ap.add_argument("--estimator", action="store_true", help="the leg table re-fit per twin")
    ap.add_argument("--estimator-ticks", type=int, default=3000, help="trace ticks per scene")
    ap.add_argument("--fit-ticks", type=int, default=3000, help="fit_legs ticks per run")
    ap.add_argument(
        "--closed-loop-note", default="", help="why this subset (goes into the markdown)"
    )
    ap.add_argument(
        "--from-record",
        action="store_true",
        help="the fits of the last docs/results/<out>.json instead of identifying again",
    )
    ap.add_argument(
        "--render",
        action="store_true",
        help="only rewrite the markdown from the JSON of the last run",
    )
    args = ap.parse_args(argv)
    if args.render:
        import json

        rec = json.loads((RESULTS_DIR / f"{args.out}.json").read_text())
        args.rollouts = rec["summary"]["rollouts_per_log"][0]
        text = (RESULTS_DIR / f"{args.out}.md").read_text()
        header = text[: text.index("# `rat-hil identify`")]
        (RESULTS_DIR / f"{args.out}.md").write_text(header + markdown(rec, args))
        return 0
    import sys

    command = " ".join(
        ["python -m rat_hil.bench.identify", *(argv if argv is not None else sys.argv[1:])]
    )
    import os

    load0 = os.getloadavg()
    if args.from_record:
        return downstream(args, command)
    fits: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        for seed in args.seeds:
            r = run_case(seed, tmp_dir, args.rollouts, args.workers)
            fits.append(r)
            print(
                f"mystery {seed}: {r['rollouts']} rollouts, {r['wall_s']:.0f} s, median "
                f"error {100 * median_error(r['cases']):.1f} %, latency "
                f"{'exact' if r['cases'][3]['relative_error'] == 0 else 'WRONG'}",
                flush=True,
            )
        first = fits[0]
        plot(first["logs"], first["values"], RESULTS_DIR / f"{args.out}_traces.png")
        length_rows: list[dict[str, Any]] = []
        by_seed = {f["seed"]: f for f in fits}
        if args.lengths and args.length_seed in by_seed:
            base = by_seed[args.length_seed]
            for s in sorted(args.lengths):
                if s >= base["log_s"]:
                    continue
                r = run_case(args.length_seed, tmp_dir, args.rollouts, args.workers, s, base["log"])
                length_rows.append(r)
                print(
                    f"  {s:g} s of it: median error {100 * median_error(r['cases']):.1f} %",
                    flush=True,
                )
            length_rows.append(base)
    study = [
        {
            "seed": r["seed"],
            "seconds": round(r["log_s"], 2),
            "median_rel_error": median_error(r["cases"]),
            "per_param": {c["param"]: c["relative_error"] for c in r["cases"]},
            "rollouts": r["rollouts"],
            "wall_s": round(r["wall_s"], 1),
        }
        for r in length_rows
    ]
    if study:
        plot_length(study, RESULTS_DIR / f"{args.out}_length.png")
    cases = [c for f in fits for c in f["cases"]]
    per_param = {
        n: float(statistics.median(c["relative_error"] for c in cases if c["param"] == n))
        for n in SCORED
    }
    lat = [c for c in cases if c["param"] == "latency_ticks"]
    legs = [c for c in cases if c["param"] == "legs"]
    summary = {
        "median_relative_error": per_param,
        "servo_body_goal_met": {n: v <= GOAL_REL for n, v in per_param.items()},
        "latency_exact_share": float(np.mean([c["relative_error"] == 0 for c in lat])),
        "legs_exact_share": float(np.mean([c["relative_error"] == 0 for c in legs])),
        "wall_s_per_log": [round(f["wall_s"], 1) for f in fits],
        "rollouts_per_log": [f["rollouts"] for f in fits],
        "log_s": [round(f["log_s"], 1) for f in fits],
    }
    data = {
        "cases": cases,
        "closed_loop": [],
        "estimator": [],
        "fits": [
            {
                k: f[k]
                for k in (
                    "seed",
                    "log_s",
                    "wall_s",
                    "rollouts",
                    "loss",
                    "residuals",
                    "not_identifiable",
                )
            }
            | {"latency_profile": {str(k): v for k, v in f["latency_profile"].items()}}
            for f in fits
        ],
        "length_study": study,
        "summary": summary,
        # the machine is shared: the 1-minute load average when the run started and ended
        "load_average": [round(load0[0], 2), round(os.getloadavg()[0], 2)],
    }
    add_downstream(data, fits, args)
    write_result(args.out, command, data, markdown(data, args))
    print(f"wrote {RESULTS_DIR / (args.out + '.md')}")
    return 0


def add_downstream(data: dict[str, Any], fits: list[dict[str, Any]], args: Any) -> None:
    """The closed loop and the estimator re-fit on the fits' profiles, into `data`."""
    from rat_hil.bench import identify_loop as loop

    profiles = {f["seed"]: loop.cached_profile(f, data["cases"]) for f in fits}
    if args.estimator:  # the quicker part first
        data["estimator"] = loop.estimator(
            args.seeds, profiles, args.estimator_ticks, args.fit_ticks
        )
    seeds = args.closed_loop_seeds if args.closed_loop_seeds is not None else args.seeds
    if args.closed_loop and args.finetune_method == "dagger":
        data["closed_loop_dagger"] = loop.closed_loop(
            seeds,
            args.closed_loop,
            profiles,
            args.finetune_clusters,
            args.episodes,
            "deployable",
            "dagger",
        )
    elif args.closed_loop:
        earlier = data.get("closed_loop") or []
        if earlier and earlier[0].get("policy_set", "randomized") != args.policy_set:
            # another set's closed loop (the record's): kept beside the new one
            data["closed_loop_earlier"] = {
                "rows": earlier,
                "note": data.get("closed_loop_note", ""),
                "control": data.get("closed_loop_control"),
            }
        data["closed_loop"] = loop.closed_loop(
            seeds,
            args.closed_loop,
            profiles,
            args.finetune_clusters,
            args.episodes,
            args.policy_set,
        )
        data["closed_loop_note"] = args.closed_loop_note
        data.pop("closed_loop_control", None)
        if args.control is not None:
            data["closed_loop_control"] = loop.control(
                data["closed_loop"],
                args.finetune_clusters,
                args.episodes,
                args.control or None,
                args.policy_set,
            )
    data["profiles"] = {str(s): portable(p) for s, p in profiles.items()}
    data["not_done"] = [t for k, t in NOT_DONE.items() if not data[k]]


def portable(path: Path) -> str:
    from rat_hil.core.provenance import portable_path

    return portable_path(path)


def downstream(args: argparse.Namespace, command: str) -> int:
    """--from-record: the last run's fits (identifying only the seeds it lacks), then the
    closed loop and the estimator; the identification's own numbers stay those of its run."""
    import json
    import os

    from rat_hil.bench.common import RESULTS_DIR, write_result

    rec = json.loads((RESULTS_DIR / f"{args.out}.json").read_text())
    have = {f["seed"] for f in rec["fits"]}
    missing = [s for s in args.seeds if s not in have]
    if missing:
        with tempfile.TemporaryDirectory() as tmp:
            for seed in missing:
                r = run_case(seed, Path(tmp), args.rollouts, args.workers)
                rec["cases"] += r["cases"]
                rec["fits"].append(
                    {k: r[k] for k in ("seed", "log_s", "wall_s", "rollouts", "loss")}
                    | {
                        "residuals": r["residuals"],
                        "not_identifiable": r["not_identifiable"],
                        "latency_profile": {str(k): v for k, v in r["latency_profile"].items()},
                    }
                )
    data = {k: v for k, v in rec.items() if k not in ("command", "date", "machine", "versions")}
    data["identification_run"] = {
        k: rec.get(k) for k in ("command", "date", "machine", "versions")
    } | dict(rec.get("identification_run", {}))
    fits = [f for f in rec["fits"] if f["seed"] in args.seeds]
    load0 = os.getloadavg()
    add_downstream(data, fits, args)
    data["downstream_load_average"] = [round(load0[0], 2), round(os.getloadavg()[0], 2)]
    args.rollouts = rec["summary"]["rollouts_per_log"][0]
    write_result(args.out, command, data, markdown(data, args))
    print(f"wrote {RESULTS_DIR / (args.out + '.md')}")
    return 0


def _fmt(name: str, v: float) -> str:
    if name == "t60_s" and v < space.UNLIMITED_T60_S:
        return "no limit"
    if name == "legs":
        return ("legacy", "realistic")[int(round(v))]
    if name == "latency_ticks":
        return f"{int(round(v))}"
    return f"{v:.4g}"


def reading(data: dict[str, Any]) -> list[str]:
    """What the numbers say, from the numbers (so that a re-run cannot keep a stale text)."""
    from rat_hil.identify.fit import BAD_LOSS

    s = data["summary"]
    met = [n for n, ok in s["servo_body_goal_met"].items() if ok]
    missed = [n for n, ok in s["servo_body_goal_met"].items() if not ok]
    out = [f"Goal met for {', '.join(met) or 'none'}; not met for {', '.join(missed) or 'none'}."]
    flagged = {
        n: sum(1 for c in data["cases"] if c["param"] == n and not c["identifiable"])
        for n in space.ALL
    }
    said = [f"{n} on {k} of {len(data['fits'])}" for n, k in flagged.items() if k]
    if said:
        out.append(
            "The fit said these were not identifiable from the log: "
            + "; ".join(said)
            + " (those values are in the table with (?); `rat-hil identify` writes no "
            "profile for such a fit unless --accept-partial)."
        )
    bad = [f["seed"] for f in data["fits"] if f["loss"] > BAD_LOSS]
    if bad:
        out.append(
            f"On mystery {', '.join(map(str, bad))} the optimiser did not find the "
            f"twin: its best loss is above rat_hil.identify.fit.BAD_LOSS = {BAD_LOSS:g} "
            "(the truth's, where measured, 0.12-0.16), so `rat-hil identify` says the "
            "twin does not reproduce the log and writes no profile; its values are in "
            "the medians above all the same."
        )
    wrong = [
        c
        for c in data["cases"]
        if c["param"] in SCORED
        and c["identifiable"]
        and c["relative_error"] > 2 * GOAL_REL
        and c["seed"] not in bad
    ]
    if wrong:
        out.append(
            "Confidently wrong (said identifiable, error above 30 %): "
            + ", ".join(
                f"{c['param']} of mystery {c['seed']} ({100 * c['relative_error']:.0f} %)"
                for c in wrong
            )
            + "."
        )
    return out


def markdown(data: dict[str, Any], args: argparse.Namespace) -> str:
    s = data["summary"]
    out = [
        "# `rat-hil identify` on mystery twins (issue 30)\n",
        f"{len(data['fits'])} mystery twins (mujoco_twin/mystery.py, seeds "
        f"{', '.join(str(f['seed']) for f in data['fits'])}); for each, the full excitation "
        "(rat_hil/identify/excitation.py) on a SimRobot with the IMU model through deploy's "
        f"session, then a fit of all {len(space.ALL)} parameters from that one log "
        f"(CMA-ES, at most {args.rollouts} rollouts, {args.workers} processes). The truth "
        "scores the fit only. Relative errors as rat_hil.sim.profile_space.relative_error "
        "defines them (CoM against its 3 cm half-range, the dead band against 1 deg where "
        "it is smaller, an unlimited servo speed exact when the fit says unlimited).\n",
        "## Against the goals\n",
        "| parameter | median relative error | goal <= 15 % |",
        "|---|---|---|",
    ]
    for n, v in s["median_relative_error"].items():
        out.append(f"| {n} | {100 * v:.1f} % | {'met' if v <= GOAL_REL else 'NOT met'} |")
    out += ["", *reading(data), ""]
    out += [
        "",
        f"Latency exact in {100 * s['latency_exact_share']:.0f} % of the twins (goal >= "
        f"80 %: {'met' if s['latency_exact_share'] >= GOAL_LATENCY else 'NOT met'}); the leg "
        f"variant right in {100 * s['legs_exact_share']:.0f} %.\n",
        "## Cost\n",
        "| seed | log s | rollouts | wall s (2 processes) | best loss | not identifiable |",
        "|---|---|---|---|---|---|",
    ]
    for f in data["fits"]:
        out.append(
            f"| {f['seed']} | {f['log_s']:.1f} | {f['rollouts']} | {f['wall_s']:.0f} | "
            f"{f['loss']:.3g} | {', '.join(f['not_identifiable']) or '-'} |"
        )
    load = data.get("load_average")
    when = (
        f"1-minute load average {load[0]:g} at the start, {load[1]:g} at the end"
        if load
        else "its load was not recorded in this run"
    )
    out += [
        "",
        f"The wall times are on a 2-core machine shared with other jobs ({when}): a "
        "quiet machine is faster. Goal: <= 10 minutes per log.\n",
        "## Per twin: true vs identified\n",
        "| seed | " + " | ".join(space.ALL) + " |",
        "|---|" + "---|" * len(space.ALL),
    ]
    for f in data["fits"]:
        cs = {c["param"]: c for c in data["cases"] if c["seed"] == f["seed"]}
        out.append(
            f"| {f['seed']} true | " + " | ".join(_fmt(n, cs[n]["true"]) for n in space.ALL) + " |"
        )
        out.append(
            f"| {f['seed']} fit | "
            + " | ".join(
                _fmt(n, cs[n]["identified"]) + ("" if cs[n]["identifiable"] else " (?)")
                for n in space.ALL
            )
            + " |"
        )
    out += [
        "",
        "(?) = the fit said this parameter is not identifiable from the log (its "
        "probes or its CMA spread; rat_hil/identify/fit.py).\n",
    ]
    if data["length_study"]:
        out += [
            "## Error vs log length\n",
            f"Mystery seed {data['length_study'][0]['seed']}, its log cut to the first N "
            f"seconds ({args.out}_length.png):\n",
            "| seconds | median relative error | rollouts | wall s |",
            "|---|---|---|---|",
        ]
        for r in data["length_study"]:
            out.append(
                f"| {r['seconds']:.0f} | {100 * r['median_rel_error']:.1f} % | "
                f"{r['rollouts']} | {r['wall_s']:.0f} |"
            )
        out.append("")
    out += [f"![measured vs fitted]({args.out}_traces.png)\n"]
    ident = data.get("identification_run")
    if ident and (data.get("closed_loop") or data.get("estimator")):
        out.append(
            f"The identification above is the run of {ident['date']} (`{ident['command']}`, "
            f"versions as its record: {', '.join(f'{k} {v}' for k, v in ident['versions'].items())}"
            "); the sections below were added to its fits by the command in this file's "
            "header (`--from-record`: the profiles are those fits, written as `rat-hil "
            "identify --accept-partial` would; runs/bench_identify/profiles/).\n"
        )
    from rat_hil.bench import identify_report as report
    from rat_hil.identify.fit import BAD_LOSS

    wrong_legs = {
        c["seed"]
        for c in data["cases"]
        if c["param"] == "legs" and round(c["true"]) != round(c["identified"])
    }
    flags = {
        f["seed"]: ", ".join(
            [
                *f["not_identifiable"],
                *(["the twin (loss > BAD_LOSS)"] if f["loss"] > BAD_LOSS else []),
            ]
        )
        + ("; its leg variant is the wrong one" if f["seed"] in wrong_legs else "")
        for f in data["fits"]
    }
    out += report.closed_loop_markdown(
        data.get("closed_loop", []),
        data.get("closed_loop_note", ""),
        flags,
        data.get("closed_loop_control"),
    )
    out += report.closed_loop_markdown(data.get("closed_loop_dagger", []), "", flags)
    earlier = data.get("closed_loop_earlier")
    if earlier:
        out += report.closed_loop_markdown(
            earlier["rows"], earlier["note"], flags, earlier.get("control")
        )
    out += report.estimator_markdown(data.get("estimator", []))
    if data.get("not_done"):
        out += ["## Not done\n", *(f"- {t}" for t in data["not_done"])]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
