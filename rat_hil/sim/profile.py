"""Per-robot twin profiles (issue 30): the twin parameters `rat-hil identify` fitted to one
robot, kept beside its calibration in the user's data dir (rat_hil.link.keys.robot_dir):

    <data dir>/robots/<robot id>/twin_profile.toml          the robot's current profile
    <data dir>/robots/<robot id>/twin_profiles/<hash>.toml  every profile it ever had (kept)

The file (TOML, read with tomllib, written with tomli-w):

    schema = 1
    robot_id = "0000002a"
    date = 2026-12-24T06:00:00Z
    tool_version = "rat-hil 0.1.0"
    hash = "sha256:..."          # of everything else: a hand edit is refused
    scene = "plane"              # where the excitation ran
    logs = ["excitation.mcap"]   # the fitted logs (file names only)
    identifiable = true          # false: the fit could not pin every fitted parameter
    not_identifiable = []        # the fitted parameters it could not pin
    [values]                     # every parameter of rat_hil.sim.profile_space, fit units
    [uncertainty]                # 1 sigma of each fitted parameter (0: held fixed)
    [residuals]                  # the fit's loss per feature group and in total
    [fit]                        # optimiser, rollouts, wall time, the latency profile
    [estimator]                  # optional: the estimator's leg table fitted on this twin
    legs = [[[...10], ...3], ...4]   #   (rat_hil.sim.fit_legs --twin; uploaded by deploy)
    fit = {...}                      #   its stance residuals
    servo = {speed_rad_s, joint_tau_s, latency_ticks}  # its servo model (fit_legs --twin:
                                     #   EstimatorParams.with_servo_of this twin; uploaded)

A profile is named `robot:<robot id>@<first 8 hex of its hash>`: the name a policy trained on
it records in its contract (rat_hil.core.config.PROFILE_KEY), and what `--twin` resolves.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rat_hil.sim.profile_space import ALL, PARAMS, twin_params

SCHEMA = 1
FILE_NAME = "twin_profile.toml"
HISTORY_DIR = "twin_profiles"
NAME_PREFIX = "robot:"


class ProfileError(ValueError):
    """A twin profile that cannot be used; the message says which, why and what to do."""


def _robot_hex(robot_id: int | str) -> str:
    from calibration.file import parse_robot_id

    return f"{parse_robot_id(robot_id):08x}"


def profile_path(robot_id: int | str) -> Path:
    from calibration.file import parse_robot_id
    from rat_hil.link.keys import robot_dir

    return robot_dir(parse_robot_id(robot_id)) / FILE_NAME


def _hash(data: Mapping[str, Any]) -> str:
    body = {k: v for k, v in data.items() if k != "hash"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), default=str)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


@dataclass
class TwinProfile:
    robot_id: str
    values: dict[str, float]
    uncertainty: dict[str, float] = field(default_factory=dict)
    residuals: dict[str, float] = field(default_factory=dict)
    fit: dict[str, Any] = field(default_factory=dict)
    scene: str = "plane"
    logs: list[str] = field(default_factory=list)
    not_identifiable: list[str] = field(default_factory=list)
    date: str = ""
    tool_version: str = ""
    path: Path | None = None
    #: the estimator's leg table fitted on this twin (rat_hil.sim.fit_legs.fit_profile),
    #: (4, 3, 10) foot-tip polynomial coefficients; None: not fitted, the robot's estimator
    #: keeps the generated table (the legacy twin's legs)
    legs: list[list[list[float]]] | None = None
    #: that fit's stance residuals (RMS mm per leg) and ticks
    legs_fit: dict[str, float] = field(default_factory=dict)
    #: the estimator's servo model recorded for this twin ({speed_rad_s, joint_tau_s,
    #: latency_ticks}: rat_hil.sim.fit_legs.fit_profile); None: not recorded, the one of
    #: EstimatorParams.with_servo_of(this twin) (servo_model)
    servo: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        self.robot_id = _robot_hex(self.robot_id)
        missing = [n for n in ALL if n not in self.values]
        if missing:
            raise ProfileError(
                f"twin profile of robot {self.robot_id}: no value for {', '.join(missing)}"
            )
        for n, v in self.values.items():
            p = PARAMS.get(n)
            if p is None:
                raise ProfileError(f"twin profile: unknown parameter {n!r}")
            if not (math.isfinite(v) and p.low <= v <= p.high):
                raise ProfileError(
                    f"twin profile of robot {self.robot_id}: {n} = {v} is outside {p.low}..{p.high}"
                )
        if self.legs is not None:
            from rat_hil.estimation.params import as_leg_table

            try:
                table = as_leg_table(self.legs)
            except ValueError as exc:
                raise ProfileError(
                    f"twin profile of robot {self.robot_id}: its estimator leg table: {exc}; "
                    "fit it again (python -m rat_hil.sim.fit_legs --twin ...)"
                ) from None
            self.legs = [[list(axis) for axis in leg] for leg in table]
        if self.servo is not None:
            self.servo = _checked_servo(self.robot_id, self.servo)
        if not self.date:
            self.date = datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")
        if not self.tool_version:
            from rat_hil.core.version import __version__

            self.tool_version = f"rat-hil {__version__}"

    @property
    def identifiable(self) -> bool:
        return not self.not_identifiable

    def leg_table(self) -> Any:
        """The leg table the robot's estimator should hold: the fitted one, else the
        generated default (the legacy twin's), (4, 3, 10) float64."""
        from rat_hil.estimation.params import DEFAULT_PARAMS

        return (
            DEFAULT_PARAMS.leg_table()
            if self.legs is None
            else DEFAULT_PARAMS.with_legs(self.legs).leg_table()
        )

    def leg_table_hash(self) -> int:
        """What the firmware reports for that table (RAT_EST_LEGS.leg_table_hash)."""
        from rat_hil.protocol import leg_table_hash

        return leg_table_hash(self.leg_table())

    def servo_model(self) -> tuple[float, float, int]:
        """The servo model the robot's estimator should hold, (speed rad/s, joint lag s,
        latency ticks): the recorded one, else EstimatorParams.with_servo_of this twin (its
        identified slew and latency, the shipped joint lag)."""
        if self.servo is not None:
            s = self.servo
            return (float(s["speed_rad_s"]), float(s["joint_tau_s"]), int(s["latency_ticks"]))
        from rat_hil.estimation.params import DEFAULT_PARAMS

        return DEFAULT_PARAMS.with_servo_of(self.twin_params()).servo_model()

    def servo_model_hash(self) -> int:
        """What the firmware reports for that model (RAT_EST_SERVO.servo_model_hash)."""
        from rat_hil.protocol import servo_model_hash

        return servo_model_hash(*self.servo_model())

    def estimator_params(self, base: Any = None) -> Any:
        """EstimatorParams (base: the defaults) with this profile's servo model and leg table
        (if it has one): what SimRobot's estimated observation uses to be this robot's
        firmware once deploy --twin uploaded them."""
        from dataclasses import replace

        from rat_hil.estimation.params import DEFAULT_PARAMS

        speed, tau, latency = self.servo_model()
        params = replace(
            DEFAULT_PARAMS if base is None else base,
            servo_speed=speed,
            joint_tau=tau,
            servo_latency_ticks=latency,
        )
        return params if self.legs is None else params.with_legs(self.legs)

    def content(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "robot_id": self.robot_id,
            "date": self.date,
            "tool_version": self.tool_version,
            "scene": self.scene,
            "logs": list(self.logs),
            "identifiable": self.identifiable,
            "not_identifiable": list(self.not_identifiable),
            "values": {n: float(self.values[n]) for n in ALL},
            "uncertainty": {n: float(v) for n, v in self.uncertainty.items()},
            "residuals": {n: float(v) for n, v in self.residuals.items()},
            "fit": dict(self.fit),
        } | self._estimator_section()

    def _estimator_section(self) -> dict[str, Any]:
        """[estimator]: only what was fitted (a profile without it hashes as before)."""
        est: dict[str, Any] = {}
        if self.legs is not None:
            est |= {"legs": self.legs, "fit": dict(self.legs_fit)}
        if self.servo is not None:
            est["servo"] = dict(self.servo)
        return {"estimator": est} if est else {}

    @property
    def hash(self) -> str:
        return _hash(self.content())

    @property
    def name(self) -> str:
        """What a policy's contract records: robot:<id>@<8 hex of the hash>."""
        return f"{NAME_PREFIX}{self.robot_id}@{self.hash.removeprefix('sha256:')[:8]}"

    def twin_params(self) -> Any:
        """The mujoco_twin TwinParams of this profile."""
        return twin_params(self.values)

    def to_toml(self) -> str:
        import tomli_w

        data = self.content()
        head = {k: data[k] for k in ("schema", "robot_id", "date", "tool_version")}
        return tomli_w.dumps(
            {**head, "hash": _hash(data), **{k: v for k, v in data.items() if k not in head}}
        )

    def write(self, path: str | os.PathLike[str]) -> Path:
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(self.to_toml())
        os.replace(tmp, out)
        self.path = out
        return out


def _checked_servo(robot_id: str, servo: Mapping[str, Any]) -> dict[str, Any]:
    """A recorded servo model as the firmware's bounds take it (EstimatorParams checks them),
    {speed_rad_s, joint_tau_s, latency_ticks}; ProfileError naming what is wrong."""
    from rat_hil.estimation.params import EstimatorParams

    keys = ("speed_rad_s", "joint_tau_s", "latency_ticks")
    try:
        if set(servo) != set(keys):
            raise ValueError(f"its keys are {sorted(servo)}, not {list(keys)}")
        EstimatorParams(
            servo_speed=float(servo["speed_rad_s"]),
            joint_tau=float(servo["joint_tau_s"]),
            servo_latency_ticks=servo["latency_ticks"],
        )
    except (TypeError, ValueError) as exc:
        raise ProfileError(
            f"twin profile of robot {robot_id}: its estimator servo model: {exc}; record it "
            "again (python -m rat_hil.sim.fit_legs --twin ...)"
        ) from None
    return {
        "speed_rad_s": float(servo["speed_rad_s"]),
        "joint_tau_s": float(servo["joint_tau_s"]),
        "latency_ticks": int(servo["latency_ticks"]),
    }


def loads(text: str, path: Path | None = None) -> TwinProfile:
    where = f"twin profile {path}" if path is not None else "twin profile"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{where}: not TOML ({exc})") from None
    if data.get("schema") != SCHEMA:
        raise ProfileError(
            f"{where}: schema {data.get('schema')!r}, this rat-hil reads "
            f"{SCHEMA}; identify the robot again (rat-hil identify)"
        )
    if data.get("hash") != _hash(data):
        raise ProfileError(
            f"{where}: its hash does not match its content (edited after it "
            "was written?); identify the robot again"
        )
    try:
        date = data["date"]
        prof = TwinProfile(
            robot_id=data["robot_id"],
            values=dict(data["values"]),
            uncertainty=dict(data.get("uncertainty", {})),
            residuals=dict(data.get("residuals", {})),
            fit=dict(data.get("fit", {})),
            scene=data.get("scene", "plane"),
            logs=list(data.get("logs", [])),
            not_identifiable=list(data.get("not_identifiable", [])),
            date=date if isinstance(date, str) else date.isoformat(),
            tool_version=data["tool_version"],
            path=path,
            legs=data.get("estimator", {}).get("legs"),
            legs_fit=dict(data.get("estimator", {}).get("fit", {})),
            servo=data.get("estimator", {}).get("servo"),
        )
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ProfileError):
            raise
        raise ProfileError(f"{where}: malformed ({type(exc).__name__}: {exc})") from None
    if prof.content() != {k: v for k, v in data.items() if k != "hash"}:
        raise ProfileError(f"{where}: fields this rat-hil does not read")
    return prof


def load(path: str | os.PathLike[str]) -> TwinProfile:
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ProfileError(f"twin profile {p}: does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"twin profile {p}: cannot be read ({exc})") from None
    return loads(text, p)


def load_for_robot(robot_id: int | str) -> TwinProfile:
    path = profile_path(robot_id)
    if not path.exists():
        raise ProfileError(
            f"no twin profile of robot {_robot_hex(robot_id)} on this host "
            f"({path}): run `rat-hil identify LOG --robot-id "
            f"{_robot_hex(robot_id)}` first"
        )
    return load(path)


@dataclass
class SaveReport:
    path: Path
    replaced: TwinProfile | None  # the robot's previous profile (kept in the history)
    kept: Path | None
    changes: dict[str, tuple[float, float]]  # parameter -> (old, new), the ones that moved

    def lines(self) -> list[str]:
        if self.replaced is None:
            return [f"twin profile {self.path} (the robot's first)"]
        out = [f"twin profile {self.path} replaces {self.replaced.name}, kept as {self.kept}"]
        out += [f"  {n}: {a:.5g} -> {b:.5g}" for n, (a, b) in self.changes.items()]
        if not self.changes:
            out.append("  no parameter changed")
        return out


def save_for_robot(profile: TwinProfile) -> SaveReport:
    """Write the robot's profile; the one it replaces is kept in the history and the change
    reported (never a silent replacement). Every profile is also kept in the history under
    its hash, so a policy's recorded profile name still resolves later."""
    path = profile_path(profile.robot_id)
    old: TwinProfile | None = None
    kept: Path | None = None
    history = path.parent / HISTORY_DIR
    if path.exists():
        try:
            old = load(path)
        except ProfileError:
            old = None  # unreadable: still kept below, byte for byte
        kept = history / (
            f"{old.hash.removeprefix('sha256:')[:16]}.toml"
            if old is not None
            else f"unreadable-{datetime.now(UTC):%Y%m%dT%H%M%S}.toml"
        )
        history.mkdir(parents=True, exist_ok=True)
        if not kept.exists():
            shutil.copy2(path, kept)
    profile.write(path)
    profile.write(history / f"{profile.hash.removeprefix('sha256:')[:16]}.toml")
    profile.path = path
    changes: dict[str, tuple[float, float]] = {}
    if old is not None:
        for n in ALL:
            a, b = float(old.values[n]), float(profile.values[n])
            if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
                changes[n] = (a, b)
    return SaveReport(path, old, kept, changes)


def resolve(spec: str) -> TwinProfile:
    """`--twin ROBOT_ID|FILE`: a TOML file (an existing path or a name ending in .toml), a
    robot id (its current profile on this host) or a recorded name robot:<id>@<hash8> (that
    exact profile, from the robot's history on this host)."""
    if spec.startswith(NAME_PREFIX):
        return by_name(spec)
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return remember(load(p))
    try:
        return load_for_robot(spec)
    except ValueError as exc:
        if isinstance(exc, ProfileError):
            raise
        raise ProfileError(
            f"--twin {spec}: neither a profile file nor a robot id ({exc})"
        ) from None


def remember(profile: TwinProfile) -> TwinProfile:
    """Keep a profile given as a file in its robot's history on this host (unless it is
    there), so that its name resolves later: in training's worker processes, and when a
    policy trained on it is evaluated."""
    kept = profile_path(profile.robot_id).parent / HISTORY_DIR
    out = kept / f"{profile.hash.removeprefix('sha256:')[:16]}.toml"
    if not out.exists():
        path = profile.path
        profile.write(out)
        profile.path = path
    return profile


def by_name(name: str) -> TwinProfile:
    """The profile a policy's contract names (robot:<id>@<hash8>), from this host's store."""
    body = name.removeprefix(NAME_PREFIX)
    robot, _, short = body.partition("@")
    if not short:
        raise ProfileError(f"twin profile name {name!r}: expected robot:<robot id>@<hash>")
    current = profile_path(robot)
    for cand in [current, *sorted((current.parent / HISTORY_DIR).glob(f"{short}*.toml"))]:
        if cand.exists():
            try:
                prof = load(cand)
            except ProfileError:
                continue
            if prof.name == name:
                return prof
    raise ProfileError(
        f"twin profile {name} is not on this host (robot {robot}'s profiles "
        f"are in {current.parent}); copy it there or give --twin FILE"
    )


def is_profile_name(name: str) -> bool:
    return name.startswith(NAME_PREFIX)


def profile_params(name: str) -> Any:
    """The TwinParams of a profile name: a mujoco_twin.params.PROFILES name or a robot
    profile's robot:<id>@<hash8>. Raises ValueError (ProfileError) for an unknown one."""
    from mujoco_twin.params import PROFILES

    if name in PROFILES:
        return PROFILES[name]
    if is_profile_name(name):
        return by_name(name).twin_params()
    raise ProfileError(
        f"twin profile {name!r}: one of {', '.join(PROFILES)} or a robot profile robot:<id>@<hash>"
    )


#: `rat-hil train --randomize FILE --twin ID`: the servo and body ranges become the profile's
#: value +- this many of its 1-sigma uncertainties (issue 30: "widened by a factor"). On the
#: five mystery twins of docs/results/identify.json an identified parameter missed its truth
#: by up to 3.09 sigma (mystery 0's centre of mass; 2.94 mystery 2's friction): 3.5 holds
#: every one of them on the sigma alone (tests/test_profile_ranges.py, docs/identify.md) ...
WIDEN = 3.5
#: ... a parameter the fit could not pin (its not_identifiable list, every one when the
#: whole twin is) by up to 10.38 sigma (mystery 4's dead band, a failed fit; 7.60 mystery
#: 1's stiffness): this many ...
WIDEN_NOT_IDENTIFIABLE = 12.0
#: ... and at least this fraction of the value either side (a fit's sigma can be tiny), the
#: centre of mass at least this many metres (it is 0 on average)
MIN_HALF_WIDTH = 0.1
MIN_COM_HALF_WIDTH_M = 0.005
#: the no-load speed a profile without a speed limit is randomised around, rad/s (the
#: randomisation's servo always has the DC-motor curve; 100 rad/s is beyond what the legs reach)
UNLIMITED_SPEED_RAD_S = 100.0
#: the profile's entry in not_identifiable for a fit whose twin does not reproduce its logs
#: (what rat_hil.cli.identify.WHOLE writes; tests/test_profile_ranges.py holds them equal)
WHOLE_TWIN = "twin"


def centred_randomization(
    rand: Any,
    profile: TwinProfile,
    widen: float = WIDEN,
    widen_not_identifiable: float = WIDEN_NOT_IDENTIFIABLE,
) -> Any:
    """`rand` (a rat_hil.sim.randomization.Randomization) with its servo and body ranges centred
    on the profile: value +- widen x its uncertainty (widen_not_identifiable x for a
    parameter the fit could not pin; at least MIN_HALF_WIDTH of the value), the latency its
    fitted value (+-1 tick where it was not identifiable); the legs drawn per episode, the
    profile's first (the fits got them right on 2 of 5 mystery twins, once wrong without
    saying so: docs/identify.md); the IMU and start ranges stay the file's."""
    from mujoco_twin.params import LEGS, MAX_LATENCY_TICKS
    from rat_hil.sim.profile_space import SIXTY_DEG, UNLIMITED_T60_S
    from rat_hil.sim.randomization import Randomization, nominal_mass_kg

    v, u = profile.values, profile.uncertainty
    unsure = set(profile.not_identifiable)

    def unpinned(name: str) -> bool:
        return name in unsure or WHOLE_TWIN in unsure

    def factor(name: str) -> float:
        return widen_not_identifiable if unpinned(name) else widen

    def around(name: str, value: float, low: float = 0.0) -> tuple[float, float]:
        half = max(factor(name) * float(u.get(name, 0.0)), MIN_HALF_WIDTH * abs(value))
        return (max(value - half, low), value + half)

    kp = around("kp", v["kp"], 0.05)
    stall = around("stall_torque_nm", v["stall_torque_nm"], 0.01)
    t60 = v["t60_s"]
    if t60 < UNLIMITED_T60_S:
        speed = (
            UNLIMITED_SPEED_RAD_S * (1 - MIN_HALF_WIDTH),
            UNLIMITED_SPEED_RAD_S * (1 + MIN_HALF_WIDTH),
        )
    else:
        lo_t, hi_t = around("t60_s", t60, UNLIMITED_T60_S)
        speed = (SIXTY_DEG / hi_t, SIXTY_DEG / lo_t)
    lat = int(round(v["latency_ticks"]))
    spread = 1 if unpinned("latency_ticks") else 0
    mass = tuple(x * nominal_mass_kg() for x in around("mass_scale", v["mass_scale"], 0.1))
    com_sigma = float(u.get("com_shift_x_m", 0.0))
    com_half = max(factor("com_shift_x_m") * com_sigma, MIN_COM_HALF_WIDTH_M)
    ranges = {
        **rand.ranges,
        "servo": {
            "kp": kp,
            "stall_torque_nm": stall,
            "no_load_speed_rad_s": speed,
            "speed_rad_s": speed,
            "latency_ticks": (
                float(max(lat - spread, 0)),
                float(min(lat + spread, MAX_LATENCY_TICKS)),
            ),
            "deadband_rad": around("deadband_rad", v["deadband_rad"]),
        },
        "body": {
            "total_mass_kg": mass,
            "com_shift_x_m": (v["com_shift_x_m"] - com_half, v["com_shift_x_m"] + com_half),
            "friction_scale": around("friction_scale", v["friction_scale"], 0.05),
        },
    }
    mine = LEGS[int(round(v["legs"]))]
    legs = (mine, *(x for x in LEGS if x != mine))
    return Randomization(ranges, legs=legs, nominal_share=rand.nominal_share)
