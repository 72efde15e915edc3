"""`rat-hil run`: run a policy on a robot backend and summarise the episodes.

--backend sim: the twin in-process (RatEnv, rat_hil.sim.runner). --backend link --port PORT: the
firmware (a robot or the SITL); every episode is one run of deploy's control session
(rat_hil.deploy.session: checks, soft start, safety filter, tilt/fall stops, exit ramp, disarm)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from mujoco_twin.names import SCENES as TERRAINS
from rat_hil.cli.options import DEFAULT_TERRAIN, add_profile_argument, policy_terrain
from rat_hil.core.config import DEFAULT_EPISODE_TICKS, DEFAULT_N_STEP, DEFAULT_TICK_HZ


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["sim", "link"], default="sim", help="robot backend")
    p.add_argument(
        "--port",
        default=None,
        help="--backend link: the robot's or the SITL's port (as deploy's --port; default: none)",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="--backend link: the SITL waits for each action (tests, a loaded host)",
    )
    p.add_argument(
        "--terrain",
        choices=TERRAINS,
        help="scene to run on (default: the scene the --policy was trained on, else plane)",
    )
    p.add_argument("--episodes", type=int, default=1, help="episodes, seeds SEED, SEED+1, ...")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument(
        "--episode-ticks",
        type=int,
        default=DEFAULT_EPISODE_TICKS,
        help="episode length E_ts in ticks",
    )
    p.add_argument(
        "--policy",
        type=Path,
        help="ONNX policy (default: the terrain's shipped policy, else the open-loop gait)",
    )
    p.add_argument("--gait", action="store_true", help="use the open-loop trot gait")
    add_profile_argument(p, "the profile the --policy was trained on, else legacy; --backend sim")
    p.add_argument("--json", action="store_true", help="machine-readable summary on stdout")
    p.add_argument("--video", type=Path, help="render the run headless to out.mp4 or out.gif")
    p.add_argument(
        "--viewer",
        choices=["auto", "on", "off"],
        default="auto",
        help="live MuJoCo viewer (auto: when a display is present and --json is not given)",
    )
    p.add_argument(
        "--log",
        type=Path,
        help="write a telemetry log (MCAP: ticks, clusters, actions, timing, events) here",
    )


def resolve_controller(args: argparse.Namespace) -> Any:
    """The controller of the run; sets args.terrain when it was not given (the --policy's
    training scene, else plane)."""
    from rat_hil.policies import shipped_policy
    from rat_hil.policy.runtime import GaitController, OnnxPolicy

    if args.policy is not None and not args.gait:
        policy = OnnxPolicy(args.policy)
        if args.terrain is None:
            args.terrain = policy_terrain(policy) or DEFAULT_TERRAIN
        return policy
    if args.terrain is None:
        args.terrain = DEFAULT_TERRAIN
    if args.gait:
        return GaitController()
    shipped = shipped_policy(args.terrain)
    return OnnxPolicy(shipped) if shipped is not None else GaitController()


def main(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    if args.video is not None:
        from rat_hil.sim.render import VideoTargetError, check_video_target, ensure_headless_gl

        try:  # before anything is simulated: a run must not end in an unwritable video
            check_video_target(args.video)
        except VideoTargetError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        ensure_headless_gl()
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from rat_hil.policy.runtime import PolicyLoadError
    from rat_hil.sim.env import RatEnv
    from rat_hil.sim.runner import run_episode

    err = Console(stderr=True)
    if args.episode_ticks < DEFAULT_N_STEP:
        print(
            f"error: --episode-ticks must hold at least one cluster ({DEFAULT_N_STEP} ticks), "
            f"got {args.episode_ticks}",
            file=sys.stderr,
        )
        return 2
    try:
        controller = resolve_controller(args)
    except PolicyLoadError as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        return 2
    if args.backend == "link":
        if args.profile is not None or args.twin is not None:
            which = "--profile" if args.profile is not None else "--twin"
            print(
                f"error: {which} needs --backend sim (a link robot is the real one)",
                file=sys.stderr,
            )
            return 2
        return _run_on_link(args, controller)
    from rat_hil.cli.options import resolve_profile
    from rat_hil.sim.evaluation import policy_profile, twin_env_kwargs

    try:  # the open-loop gait records nothing: legacy unless asked
        profile, note = resolve_profile(
            args.profile,
            policy_profile(getattr(controller, "metadata", {})),
            Path(controller.name).name,
            args.twin,
        )
        twin_kwargs = twin_env_kwargs(profile)
    except (ValueError, PolicyLoadError) as exc:
        err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        return 2
    if note:
        err.print(f"[yellow]warning:[/yellow] {escape(note)}", highlight=False)
    # The env runs at the timing the policy was trained with (N_step 1 baselines, ablations).
    contract = getattr(controller, "contract", None)
    note = contract.physics_warning() if contract is not None else None
    if note:
        err.print(f"[yellow]warning:[/yellow] {Path(controller.name).name}: {note}")
    env = RatEnv(
        args.terrain,
        episode_ticks=args.episode_ticks,
        render_mode="rgb_array" if args.video else None,
        **(contract.env_kwargs() if contract is not None else {}),
        # legacy unasked: the env's default twin and estimator, as before profiles existed;
        # a robot's profile: its twin and its estimator's servo model and leg table
        **(twin_kwargs if args.profile or args.twin or profile != "legacy" else {}),
    )
    if args.video is not None:
        try:  # one frame now: a missing GL library fails here, not after the episodes
            env.reset(seed=args.seed)
            env.render()
        except Exception as exc:  # noqa: BLE001 - PyOpenGL/MuJoCo raise many types
            env.close()
            err.print(
                f"[red]error:[/red] --video: headless rendering failed ({type(exc).__name__}: "
                f"{escape(str(exc))}). It needs OSMesa (Debian: apt install libosmesa6) or, "
                "with a GPU, EGL (MUJOCO_GL=egl)",
                highlight=False,
            )
            return 2
    writer = recorder = None
    if args.log is not None:
        writer, recorder = _open_log(args, env, controller)
        controller = recorder.wrap(controller)

    viewer = None
    want_viewer = args.viewer == "on" or (
        args.viewer == "auto" and bool(os.environ.get("DISPLAY")) and not args.json
    )
    if want_viewer:
        import mujoco.viewer

        from rat_hil.sim.render import leg_geomgroup

        twin = env.robot.twin  # type: ignore[attr-defined]
        viewer = mujoco.viewer.launch_passive(twin.model, twin.data)
        with viewer.lock():  # a realistic twin's leg volumes drawn too
            leg_geomgroup(twin, viewer.opt)

    frames: list[Any] = []
    frame_every = max(1, round(env.timing.tick_hz / env.timing.n_step / 30))
    summaries = []
    planned = env.timing.episode_clusters  # an episode that ends early has fewer
    total = args.episodes * planned
    # fits 80 columns: "plane ━━━━━━━━━━━━━━━━━━━━ 123/400 clusters ep 1/1 x=+0.123 m 0:00:05"
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(bar_width=20),
        MofNCompleteColumn(),
        TextColumn("clusters {task.fields[status]}"),
        TimeElapsedColumn(),
        console=err,
        transient=args.json,
    )

    def on_cluster(episode: int, obs: Any, reward: float, info: dict[str, Any]) -> None:
        if recorder is not None:
            recorder.on_cluster(episode, obs, reward, info)
        progress.update(
            task,
            advance=1,
            status=f"ep {episode + 1}/{args.episodes} "
            f"x={info.get('forward_distance_m', 0.0):+.3f} m",
        )
        if args.video is not None and info["clusters"] % frame_every == 0:
            frames.append(env.render())
        if viewer is not None:
            if not viewer.is_running():
                raise KeyboardInterrupt
            viewer.sync()
            time.sleep(env.timing.cluster_s)

    try:
        with progress:
            task = progress.add_task(f"{args.terrain}", total=total, status="")
            for episode in range(args.episodes):
                if recorder is not None:
                    recorder.next_seed = args.seed + episode
                summary = run_episode(
                    env, controller, args.seed + episode, episode=episode, on_cluster=on_cluster
                )
                summaries.append(summary)
                if recorder is not None:
                    recorder.episode_end(summary)
                # An episode that ended early had fewer clusters than planned: the total
                # shrinks by the difference, so the bar counts the real clusters, no jump.
                total -= max(0, planned - summary.clusters)
                progress.update(task, total=total)
    except BaseException as exc:
        if writer is not None:  # the log says why it ends here
            writer.event("error", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if viewer is not None:
            viewer.close()
        env.close()
        if writer is not None:
            writer.event("run_end", f"{len(summaries)} episodes")
            writer.close()

    if args.video is not None:
        from rat_hil.sim.render import write_video

        fps = env.timing.tick_hz / env.timing.n_step / frame_every
        write_video(args.video, frames, fps=fps)
        # plain print: a path must not be wrapped at the terminal width
        print(
            f"wrote {args.video} ({len(frames)} frames, {len(frames) / fps:.1f} s)", file=sys.stderr
        )

    return _report(args, controller, summaries)


def _report(args: argparse.Namespace, controller: Any, summaries: list[Any]) -> int:
    """Print the run's episodes (JSON or the human summary); the run's exit code."""
    report = {
        "backend": args.backend,
        "terrain": args.terrain,
        "policy": controller.name,
        "episodes": [s.as_dict() for s in summaries],
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print_summary(report)
    return 0


def _run_on_link(args: argparse.Namespace, controller: Any) -> int:
    """--backend link: each episode is one session run (deploy's) of --episode-ticks."""
    import math

    from rat_hil.core.exits import EXIT_OK, EXIT_SAFETY
    from rat_hil.deploy.session import DeployOptions, deploy
    from rat_hil.sim.runner import EpisodeSummary, is_success

    if args.port is None:
        print("error: --backend link needs --port PORT", file=sys.stderr)
        return 2
    if args.video is not None or args.viewer == "on" or args.log is not None:
        print(
            "error: --video, --viewer and --log need --backend sim (on a link robot: "
            "rat-hil deploy --log)",
            file=sys.stderr,
        )
        return 2
    policy = getattr(controller, "path", None)  # None: the open-loop trot
    contract = getattr(controller, "contract", None)
    n_step = contract.n_step if contract is not None else DEFAULT_N_STEP
    summaries = []
    for episode in range(args.episodes):
        rep = deploy(
            DeployOptions(
                policy=policy,
                gait=policy is None,
                port=args.port,
                clusters=max(1, args.episode_ticks // n_step),
                seed=args.seed + episode,
                lockstep=args.lockstep,
                progress_s=0.0,
            ),
            say=lambda _text: None,
        )
        if rep.exit_code not in (EXIT_OK, EXIT_SAFETY):  # a refusal, a lost link: no episode
            print(
                f"error: episode {episode + 1}: {rep.termination}: {rep.message}", file=sys.stderr
            )
            return rep.exit_code
        cluster_s = n_step / float(rep.robot.get("tick_hz", DEFAULT_TICK_HZ))
        sim_time = rep.clusters * cluster_s
        distance = rep.forward_distance_m if rep.forward_distance_m is not None else math.nan
        termination = {"clusters": "time_limit"}.get(rep.termination, rep.termination)
        summaries.append(
            EpisodeSummary(
                seed=args.seed + episode,
                clusters=rep.clusters,
                sim_time_s=sim_time,
                episode_reward=rep.reward,
                forward_distance_m=distance,
                mean_forward_velocity_cm_s=100.0 * distance / sim_time if sim_time > 0 else 0.0,
                termination=termination,
                success=is_success(termination),
            )
        )
    return _report(args, controller, summaries)


def _open_log(args: argparse.Namespace, env: Any, controller: Any) -> tuple[Any, Any]:
    """The telemetry writer and recorder of `--log`, with the run's context as metadata."""
    import dataclasses

    from rat_hil.deploy.telemetry import RunRecorder, open_run_log

    contract = getattr(controller, "contract", None)
    writer = open_run_log(
        args.log,
        verb="run",
        backend=args.backend,
        terrain=args.terrain,
        episodes=args.episodes,
        seed=args.seed,
        policy=controller.name,
        robot=dataclasses.asdict(env.robot.info),
        timing=dataclasses.asdict(env.timing),
        contract=contract.to_json() if contract is not None else "",
    )
    writer.event("run_start", f"{args.terrain} with {controller.name}")
    return writer, RunRecorder(writer, env)


def print_summary(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    policy = str(report["policy"])
    shown = Path(policy).name if policy.endswith(".onnx") else policy
    table = Table(title=f"rat-hil run: {report['terrain']} with {shown}")
    for col in ("episode", "seed", "distance m", "velocity cm/s", "reward", "end", "success"):
        table.add_column(col, justify="right")
    for i, ep in enumerate(report["episodes"]):
        table.add_row(
            str(i + 1),
            str(ep["seed"]),
            f"{ep['forward_distance_m']:.3f}",
            f"{ep['mean_forward_velocity_cm_s']:.2f}",
            f"{ep['episode_reward']:.1f}",
            ep["termination"],
            "yes" if ep["success"] else "no",
        )
    Console().print(table)
