"""`rat-hil identify`: fit the twin to a robot from its own excitation logs (issue 30;
docs/identify.md).

    rat-hil identify --port P --robot-id ID --record [--log PATH]   run and log the excitation
    rat-hil identify --sim-mystery SEED --robot-id ID --record      the same on a mystery twin
    rat-hil identify LOG... --robot-id ID                           fit, write the profile
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rat_hil.core.exits import EXIT_OK, EXIT_USAGE

#: identify's own exit code: the fitted twin does not reproduce the logs (1, as an error)
EXIT_NOT_IDENTIFIABLE = 1
#: the profile's not_identifiable entry for a fit whose twin does not reproduce the logs
WHOLE = "twin"


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "logs",
        nargs="*",
        type=Path,
        metavar="LOG",
        help="excitation logs (MCAP) of this robot to fit",
    )
    p.add_argument(
        "--robot-id",
        required=True,
        metavar="ID",
        help="the robot (hex, as `rat-hil deploy --dry-run` prints it): its logs "
        "only, its profile in this host's data dir",
    )
    rec = p.add_argument_group("recording (--record)")
    rec.add_argument(
        "--record",
        action="store_true",
        help="run the excitation sequence on the robot and log it instead of "
        "fitting (docs/identify.md: stand, servo steps, chirps, open-loop trots; "
        "on the floor, through deploy's soft start and safety chain)",
    )
    rec.add_argument("--port", help="the robot's link (as for rat-hil deploy)")
    rec.add_argument(
        "--sim-mystery",
        type=int,
        default=None,
        metavar="SEED",
        help="record on the mystery twin of this seed (a SimRobot, in-process) "
        "instead of a robot: tests and the benchmark",
    )
    rec.add_argument(
        "--log",
        type=Path,
        default=None,
        help="where the excitation log goes (default: excitation-<robot id>.mcap)",
    )
    rec.add_argument(
        "--lockstep",
        action="store_true",
        help="the firmware waits for the host every cluster (the SITL only, as "
        "deploy --lockstep: no late clusters on a loaded machine)",
    )
    rec.add_argument(
        "--length",
        choices=("full", "short"),
        default="full",
        help="the full sequence (~42 s) or the short one (~14 s, quick checks)",
    )
    fit = p.add_argument_group("fitting")
    fit.add_argument(
        "--params",
        default="all",
        help="comma-separated parameters to fit (rat_hil/sim/profile_space.py), or "
        "'all'; the others stay at the legacy twin's",
    )
    fit.add_argument(
        "--rollouts",
        type=int,
        default=1600,
        help="twin rollouts the optimiser may spend (each replays every log)",
    )
    fit.add_argument("--workers", type=int, default=2, help="rollout processes")
    fit.add_argument("--seed", type=int, default=0, help="the optimiser's seed")
    fit.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="fit only the first this many seconds of each excitation",
    )
    fit.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="PNG of measured vs fitted traces (default: identify-<robot id>.png)",
    )
    fit.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write the profile here instead of the robot's in the data dir",
    )
    fit.add_argument(
        "--accept-partial",
        action="store_true",
        help="write the profile even when some parameters are not identifiable "
        "(it is marked so); without it such a fit writes nothing",
    )


def main(args: argparse.Namespace) -> int:
    from calibration.file import parse_robot_id

    try:
        robot = f"{parse_robot_id(args.robot_id):08x}"
    except ValueError as exc:
        return _usage(str(exc))
    if args.record:
        return _record(args, robot)
    if not args.logs:
        return _usage("give the excitation logs to fit (LOG...), or --record to make one")
    return _fit(args, robot)


def _usage(text: str) -> int:
    print(f"error: {text}", file=sys.stderr)
    return EXIT_USAGE


def _record(args: argparse.Namespace, robot: str) -> int:
    from rat_hil.identify.excitation import record, sim_robot

    if args.logs:
        return _usage("--record makes a log; it takes no LOG arguments")
    if (args.port is None) == (args.sim_mystery is None):
        return _usage("--record needs --port P (a robot or a SITL) or --sim-mystery SEED")
    log = args.log or Path(f"excitation-{robot}.mcap")
    say = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    if args.sim_mystery is not None:
        from mujoco_twin import mystery

        rep = record(
            log,
            robot=sim_robot(mystery.draw(args.sim_mystery), robot),
            length=args.length,
            say=say,
            expect_robot=robot,
        )
    else:
        rep = record(
            log,
            port=args.port,
            length=args.length,
            say=say,
            seed=None,
            expect_robot=robot,
            lockstep=args.lockstep,
        )
    if rep.exit_code != 0:
        print(
            f"error: the excitation did not complete ({rep.termination}): {rep.message}",
            file=sys.stderr,
        )
        return int(rep.exit_code)
    print(
        f"identify: excitation of robot {robot} logged to {log} ({rep.clusters} clusters); "
        f"fit it with `rat-hil identify {log} --robot-id {robot}`"
    )
    return EXIT_OK


def _fit(args: argparse.Namespace, robot: str) -> int:
    from rat_hil.identify import fit as fitmod
    from rat_hil.identify import logs as logmod
    from rat_hil.sim import profile as tp
    from rat_hil.sim.profile_space import ALL, PARAMS

    names = ALL if args.params == "all" else tuple(n.strip() for n in args.params.split(","))
    unknown = [n for n in names if n not in PARAMS]
    if unknown:
        return _usage(
            f"--params: unknown {', '.join(unknown)}; the parameters are {', '.join(ALL)}"
        )
    if args.rollouts < 20:
        return _usage("--rollouts: at least 20")
    loaded = []
    for path in args.logs:
        try:
            lg = logmod.load(path, robot, args.seconds)
        except logmod.LogError as exc:
            return _usage(str(exc))
        loaded.append(lg)
    if len({lg.tick_hz for lg in loaded}) > 1:
        return _usage("the logs have different tick rates")
    print(
        f"identify: fitting {len(names)} parameters of robot {robot} to {len(loaded)} "
        f"log(s), {sum(lg.seconds() for lg in loaded):.0f} s of excitation, "
        f"<= {args.rollouts} rollouts on {args.workers} processes",
        file=sys.stderr,
    )
    res = fitmod.fit(
        loaded,
        names,
        max_rollouts=args.rollouts,
        workers=args.workers,
        seed=args.seed,
        on_generation=lambda g, best, n: (
            print(
                f"  generation {g}: loss {best:.4g} after {n} rollouts", file=sys.stderr, flush=True
            )
            if g % 5 == 0
            else None
        ),
    )
    for n in names:
        p = PARAMS[n]
        tag = "  NOT IDENTIFIABLE" if n in res.not_identifiable else ""
        print(f"  {n:16s} {res.values[n]:10.5g} +- {res.uncertainty[n]:<9.3g} {p.unit}{tag}")
    print("  residuals: " + ", ".join(f"{k} {v:.3g}" for k, v in res.residuals.items()))
    for note in res.notes:
        print(f"  note: {note}")
    plot = args.plot or Path(f"identify-{robot}.png")
    fitmod.plot(loaded, res.values, plot)
    print(f"identify: measured vs fitted traces in {plot}")
    prof = tp.TwinProfile(
        robot,
        res.values,
        uncertainty=res.uncertainty,
        residuals=res.residuals,
        fit=res.fit_table(),
        logs=[lg.path.name for lg in loaded],
        not_identifiable=[*res.not_identifiable, *([WHOLE] if res.notes else [])],
    )
    if not prof.identifiable and not args.accept_partial:
        what = ", ".join(
            "the twin as a whole (its best loss is too high)" if n == WHOLE else n
            for n in prof.not_identifiable
        )
        print(
            f"identify: not identifiable from these logs: {what}; no profile written (the "
            "robot's last one is unchanged). Record a longer excitation (--length full), "
            "fit fewer --params, or --accept-partial to keep it marked",
            file=sys.stderr,
        )
        return EXIT_NOT_IDENTIFIABLE
    if args.out is not None:
        prof.write(args.out)
        print(f"identify: twin profile {prof.name} in {args.out}")
    else:
        rep = tp.save_for_robot(prof)
        for line in rep.lines():
            print(f"identify: {line}")
        print(f"identify: use it with --twin {robot} (train, evaluate, run, sitl)")
    return EXIT_OK
