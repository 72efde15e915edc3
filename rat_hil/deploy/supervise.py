"""Supervise-only run of a firmware with an on-board policy (autonomous mode).

    python -m rat_hil.deploy.supervise [POLICY.onnx] --port PORT [--clusters N] [--json]

The firmware runs the policy itself (firmware/policy, RAT_CMD_AUTO_ENTER); the host only
supervises: handshake, free running, arm and hold neutral (--settle clusters), enter
autonomous mode, then per cluster: feed the watchdog, record the cluster state with the
state s_t and the action the firmware computed (RAT_AUTO_ACTION), watch the tilt; at the end
(or on a tilt stop) leave autonomous mode, ramp from the last on-board action to neutral and
disarm. The firmware disarms on its own on a fall or trap (its policy's contract).

It is the control session of `rat-hil deploy` (rat_hil.deploy.session.DeploySession: checks, soft
start, loop, tilt/fall stops, exit ramp, report, exit codes, Ctrl-C) with the on-board pilot
(rat_hil.deploy.pilot.OnboardPilot) as the source of the actions; this module maps its report.

With POLICY.onnx (the file the firmware's policy was generated from) the run refuses a
firmware whose policy id differs (the first 16 hex digits of the file's SHA-256) or whose
configuration does not fit the contract, and checks every step in the shadow: onnxruntime on
the firmware's own state s_t (and, for a policy with history, the ring of the firmware's own
last K states, rebuilt on the host by the same rule) against the on-board action, and the
state the host builds from the cluster state (rat_hil.core.state.make_state with
rat_hil.core.reward) against the firmware's.

Against the SITL:
    rat-hil sitl --policy rat_hil/policies/plane.onnx --link /tmp/ratlink &
    python -m rat_hil.deploy.supervise rat_hil/policies/plane.onnx --port /tmp/ratlink
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rat_hil.deploy.safety import SafetyConfig
from rat_hil.protocol import policy_id

#: host-side tilt stop (deg, 2 clusters in a row), below the policy's fall threshold (60 deg):
#: the session's (SafetyConfig), as in deploy
TILT_LIMIT_DEG = SafetyConfig.tilt_limit_deg


@dataclass
class SuperviseReport:
    port: str
    exit_code: int = 0
    termination: str = ""
    message: str = ""
    policy_id: str = ""  # the firmware's (RAT_INFO)
    policy_file_id: str = ""  # of POLICY.onnx, if given
    clusters: int = 0  # on-board clusters supervised (the reset cluster included)
    ramp_clusters: int = 0
    forward_distance_m: float | None = None  # SITL ground truth at the last on-board cluster
    max_tilt_deg: float = 0.0
    #: max |on-board action - onnxruntime(on-board state)| over all steps (POLICY.onnx given)
    onboard_vs_onnxruntime: float | None = None
    #: max |on-board state - host-built state| over all steps (POLICY.onnx given)
    state_vs_host: float | None = None
    #: on-board steps not compared (POLICY.onnx with history: K steps after a lost report)
    unchecked_steps: int | None = None
    auto_flags: dict[str, int] = field(default_factory=dict)
    firmware: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0


def file_policy_id(path: str | Path) -> str:
    """The policy id rat_hil/policy/to_c.py writes into policy.h (RATFW_POLICY_ID)."""
    return policy_id(path)


def supervise_run(port: str, policy: str | Path | None = None, **options: Any) -> SuperviseReport:
    """Run the firmware's policy under supervision (the module doc) and map the session's
    report; `options` are supervise_session's (clusters, settle_clusters, ramp_clusters, seed,
    timeout_s, steps: a list every OnboardStep is appended to, say, log)."""
    return supervise_report(supervise_session(port, policy, **options))


def supervise_session(
    port: str,
    policy: str | Path | None = None,
    *,
    clusters: int = 120,
    settle_clusters: int = 6,
    ramp_clusters: int = 6,
    seed: int | None = None,
    timeout_s: float = 1.0,
    steps: list[Any] | None = None,
    say: Any = None,
    log: Path | None = None,
) -> Any:
    """The session's own report (rat_hil.deploy.session.DeployReport) of a supervise run."""
    from rat_hil.deploy.pilot import OnboardPilot
    from rat_hil.deploy.session import DeployOptions, deploy

    opt = DeployOptions(
        policy=Path(policy) if policy is not None else None,
        port=port,
        clusters=clusters,
        lockstep=False,
        link_timeout_s=timeout_s,
        settle_clusters=settle_clusters,
        ramp_clusters=ramp_clusters,
        engage_s=0.0,
        seed=seed,
        log=log,
        progress_s=0.0,
    )
    pilot = OnboardPilot(policy, steps)
    return deploy(opt, say=say or (lambda _text: None), pilot=pilot)


def supervise_report(rep: Any) -> SuperviseReport:
    """SuperviseReport (this module's JSON) of the session's report."""
    onboard = rep.onboard
    return SuperviseReport(
        port=rep.port,
        exit_code=rep.exit_code,
        termination=rep.termination,
        message=rep.message,
        policy_id=onboard.get("policy_id", ""),
        policy_file_id=onboard.get("policy_file_id", ""),
        clusters=rep.clusters,
        ramp_clusters=rep.ramp_clusters,
        forward_distance_m=onboard.get("forward_distance_m"),
        max_tilt_deg=rep.max_tilt_deg or 0.0,
        onboard_vs_onnxruntime=onboard.get("onboard_vs_onnxruntime"),
        state_vs_host=onboard.get("state_vs_host"),
        unchecked_steps=onboard.get("unchecked_steps"),
        auto_flags=dict(onboard.get("auto_flags", {})),
        firmware={k: rep.firmware[k] for k in _FIRMWARE_KEYS if k in rep.firmware},
        duration_s=rep.duration_s,
    )


#: the firmware's counters a SuperviseReport carries (the session's report has all of them)
_FIRMWARE_KEYS = ("rx_errors", "late_clusters", "seq_skipped", "watchdog_trips")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("policy", nargs="?", type=Path, help="ONNX file of the on-board policy")
    from rat_hil.robot.factory import PORT_HELP

    p.add_argument("--port", required=True, help=PORT_HELP)
    p.add_argument("--clusters", type=int, default=120)
    p.add_argument("--settle", type=int, default=6, help="neutral clusters after arming")
    p.add_argument("--ramp", type=int, default=6, help="exit ramp clusters to neutral")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the run (SITL: its start pose is drawn from it)",
    )
    p.add_argument("--log", type=Path, default=None, help="telemetry log (as deploy's --log)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rep = supervise_report(
        supervise_session(
            args.port,
            args.policy,
            clusters=args.clusters,
            settle_clusters=args.settle,
            ramp_clusters=args.ramp,
            seed=args.seed,
            log=args.log,
            say=lambda text: print(text, file=sys.stderr, flush=True),
        )
    )
    if args.json:
        print(json.dumps(asdict(rep), indent=2))
    else:
        print(
            f"supervise: {rep.termination} (exit {rep.exit_code}): {rep.message}", file=sys.stderr
        )
    return rep.exit_code


if __name__ == "__main__":
    sys.exit(main())
