"""Per-robot calibration files: TOML, a versioned schema, a content hash (docs/calibration.md).

One file per robot, ``<data dir>/robots/<robot id>/calibration.toml`` (the data directory of
rat_hil.link.keys: platformdirs, ``$RAT_HIL_DATA_DIR`` overrides), beside its signing key:

    schema = 1                       # SCHEMA; an older or newer file is refused
    robot_id = "0000002a"            # RAT_INFO.robot_id, 8 hex digits (the SITL is 00000000)
    date = 2026-12-16T09:00:00Z      # when it was written (UTC)
    tool_version = "rat-hil 0.1.0"   # what wrote it
    hash = "sha256:..."              # of everything else (content_hash): a hand edit is refused

    [[servo]]                        # 8 tables, servo 0..7 in order: the firmware's table
    index = 0
    neutral_us = 1500.0              # pulse at angle 0 (the firmware's centre_us)
    direction = 1                    # +1 / -1
    us_per_rad = 509.2958            # > 0
    min_rad = -1.5707964             # angle limits (rad)
    max_rad = 1.5707964
    min_us = 700                     # pulse limits (us), 400 <= min_us <= neutral <= max_us <= 2600
    max_us = 2300

    [imu]                            # optional: what the estimator corrects
    gyro_bias = [0.0, 0.0, 0.0]      # rad/s, subtracted from the gyro
    accel_offset = [0.0, 0.0, 0.0]   # m/s^2, subtracted from the accelerometer ...
    accel_scale = [1.0, 1.0, 1.0]    # ... then divided by this, per axis (> 0)
    mounting = [1.0, 0.0, 0.0, 0.0]  # unit quaternion w, x, y, z: IMU frame -> trunk frame

    [feet]                           # optional
    threshold = [0.2, 0.2, 0.2, 0.2] # foot reading (N) above which the foot is in contact
    unloaded = [0.0, 0.0, 0.0, 0.0]  # optional (rat-hil calibrate --only feet writes them):
    loaded = [0.6, 0.6, 0.5, 0.5]    # the readings lifted and standing; unloaded < threshold
                                     # < loaded per foot

The [imu] and [feet] parts are optional and their fields are schema 1's from the start, so
files with only a servo part stay valid (no schema change came with the IMU and feet steps);
the threshold is in the sensor's reading, so it may be negative (a sensor with an offset).

Every way a file can be unusable (missing, not TOML, another robot's, another schema, edited
after writing, values the firmware would not take) is a CalibrationError that names the file,
the problem and what to do.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rat_hil.core.config import N_FEET, N_SERVOS

#: The schema this rat-hil reads and writes. Raise it when a field changes meaning or is
#: added as required; files of other schemas are refused (calibrate the robot again).
SCHEMA = 1
FILE_NAME = "calibration.toml"
#: a stored mounting quaternion must be a rotation to this tolerance on its norm
QUAT_NORM_TOL = 1e-6
RECALIBRATE = "calibrate the robot again (rat-hil calibrate --port PORT --robot-id ID)"


class CalibrationError(ValueError):
    """A calibration file that cannot be used; the message says which, why and what to do."""

    def __init__(self, path: str | os.PathLike[str] | None, problem: str, fix: str) -> None:
        self.path = None if path is None else Path(path)
        self.problem = problem
        self.fix = fix
        where = f"calibration file {self.path}" if self.path is not None else "calibration"
        super().__init__(f"{where}: {problem}; {fix}")


class CalibrationMismatch(CalibrationError):
    """A usable calibration that does not fit this robot (another robot's, another hash)."""


@dataclass(frozen=True)
class ServoCalibration:
    """One servo: the firmware's calibration table row (docs/protocol.md section 8)."""

    neutral_us: float
    direction: int
    us_per_rad: float
    min_rad: float
    max_rad: float
    min_us: int
    max_us: int

    def firmware_row(self) -> tuple[float, float, float, float, int, int, int]:
        """As RAT_CALIB_SET carries it and rat_hil.protocol.calibration_hash hashes it."""
        return (
            self.neutral_us,
            self.us_per_rad,
            self.min_rad,
            self.max_rad,
            self.min_us,
            self.max_us,
            self.direction,
        )

    @classmethod
    def from_firmware_row(cls, row: Any) -> ServoCalibration:
        centre, per_rad, lo, hi, lo_us, hi_us, direction = row
        return cls(
            float(centre),
            int(direction),
            float(per_rad),
            float(lo),
            float(hi),
            int(lo_us),
            int(hi_us),
        )


@dataclass(frozen=True)
class ImuCalibration:
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    mounting: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FeetCalibration:
    threshold: tuple[float, ...]
    unloaded: tuple[float, ...] | None = None
    loaded: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Calibration:
    """One robot's calibration; any of servos / imu / feet may be absent (not calibrated)."""

    robot_id: int
    servos: tuple[ServoCalibration, ...] | None = None
    imu: ImuCalibration | None = None
    feet: FeetCalibration | None = None
    date: datetime = dataclasses.field(default_factory=lambda: _now())
    tool_version: str = dataclasses.field(default_factory=lambda: _tool_version())

    # -- what the firmware holds ------------------------------------------------------------
    def firmware_table(self) -> tuple[tuple[float, float, float, float, int, int, int], ...]:
        if self.servos is None:
            raise CalibrationError(
                None,
                f"robot {self.robot_hex} has no servo calibration",
                "run rat-hil calibrate --only servos",
            )
        return tuple(s.firmware_row() for s in self.servos)

    def firmware_hash(self) -> int:
        """The hash the firmware reports (RAT_INFO.calibration_hash) once this is uploaded."""
        from rat_hil.protocol import calibration_hash

        return calibration_hash(self.firmware_table())

    @property
    def robot_hex(self) -> str:
        return f"{self.robot_id & 0xFFFFFFFF:08x}"

    # -- the file ---------------------------------------------------------------------------
    def content(self) -> dict[str, Any]:
        """The file's data without its hash (what content_hash covers)."""
        data: dict[str, Any] = {
            "schema": SCHEMA,
            "robot_id": self.robot_hex,
            "date": self.date,
            "tool_version": self.tool_version,
        }
        if self.servos is not None:
            data["servo"] = [
                {"index": k, **dataclasses.asdict(s)} for k, s in enumerate(self.servos)
            ]
        if self.imu is not None:
            data["imu"] = {k: list(v) for k, v in dataclasses.asdict(self.imu).items()}
        if self.feet is not None:
            data["feet"] = {
                k: list(v) for k, v in dataclasses.asdict(self.feet).items() if v is not None
            }
        return data

    def content_hash(self) -> str:
        return content_hash(self.content())

    def to_toml(self) -> str:
        import tomli_w  # (only writing needs it)

        data = self.content()
        data = {
            **{k: data[k] for k in ("schema", "robot_id", "date", "tool_version")},
            "hash": content_hash(data),
            **{k: v for k, v in data.items() if k in ("servo", "imu", "feet")},
        }
        return tomli_w.dumps(data)

    def save(self, path: str | os.PathLike[str] | None = None) -> Path:
        """Write the file (atomically; default: this robot's file in the data directory)."""
        out = Path(path) if path is not None else calibration_path(self.robot_id)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(self.to_toml())
        os.replace(tmp, out)
        return out


def content_hash(data: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of a file's data (its 'hash' key left out)."""
    body = {k: v for k, v in data.items() if k != "hash"}
    text = json.dumps(
        body, sort_keys=True, separators=(",", ":"), default=_json_default, allow_nan=True
    )
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _json_default(value: Any) -> str:
    if isinstance(value, datetime):
        return value.isoformat()
    raise TypeError(f"not JSON: {value!r}")


def _now() -> datetime:
    return datetime.now(UTC).replace(microsecond=0)


def _tool_version() -> str:
    from rat_hil.core.version import __version__

    return f"rat-hil {__version__}"


def parse_robot_id(text: str | int) -> int:
    """A robot id as RAT_INFO reports it and RobotInfo.robot_id prints it (hex, 0x optional)."""
    if isinstance(text, int):
        value = text
    else:
        try:
            value = int(str(text).strip().lower().removeprefix("0x"), 16)
        except ValueError:
            raise ValueError(
                f"robot id {text!r} is not hexadecimal (e.g. 0000002a, as "
                "`rat-hil deploy --dry-run` prints it)"
            ) from None
    if not 0 <= value <= 0xFFFFFFFF:
        raise ValueError(f"robot id {text!r} is outside 32 bits")
    return value


def calibration_path(robot_id: int) -> Path:
    """Where this host keeps a robot's calibration (beside its signing key)."""
    from rat_hil.robot.capabilities import robot_dir

    return robot_dir(robot_id) / FILE_NAME


def load(path: str | os.PathLike[str], robot_id: int | None = None) -> Calibration:
    """Read and check a calibration file; robot_id: refuse another robot's file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise CalibrationError(path, "does not exist", RECALIBRATE) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(
            path, f"cannot be read ({exc})", "check the file, or " + RECALIBRATE
        ) from None
    return loads(text, path, robot_id)


def load_for_robot(robot_id: int) -> Calibration:
    """This robot's file from the data directory."""
    path = calibration_path(robot_id)
    if not path.exists():
        raise CalibrationError(
            path,
            f"no calibration for robot {robot_id & 0xFFFFFFFF:08x} on this host",
            RECALIBRATE + ", or give the file with --calibration PATH",
        )
    return load(path, robot_id)


def loads(
    text: str, path: str | os.PathLike[str] | None = None, robot_id: int | None = None
) -> Calibration:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(
            path,
            f"is corrupt: not valid TOML ({exc})",
            "restore it from a backup, or " + RECALIBRATE,
        ) from None
    schema = data.get("schema")
    if not isinstance(schema, int) or isinstance(schema, bool):
        raise CalibrationError(
            path,
            "has no schema number: not a rat-hil calibration file",
            "give the robot's calibration.toml, or " + RECALIBRATE,
        )
    if schema < SCHEMA:
        raise CalibrationError(
            path,
            f"has the outdated schema {schema} (this rat-hil reads schema {SCHEMA})",
            RECALIBRATE,
        )
    if schema > SCHEMA:
        raise CalibrationError(
            path,
            f"has schema {schema}, newer than this rat-hil's ({SCHEMA})",
            "upgrade rat-hil on this host",
        )
    stored = data.get("hash")
    if not isinstance(stored, str):
        raise CalibrationError(path, "has no hash", "restore it from a backup, or " + RECALIBRATE)
    if content_hash(data) != stored:
        raise CalibrationError(
            path,
            "is corrupt or was edited after it was written (its content does not match its hash)",
            "restore it from a backup, or " + RECALIBRATE,
        )
    try:
        cal = _parse(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(path, f"has invalid content: {exc}", RECALIBRATE) from None
    if robot_id is not None and cal.robot_id != robot_id & 0xFFFFFFFF:
        raise CalibrationMismatch(
            path,
            f"belongs to robot {cal.robot_hex}, not to robot {robot_id & 0xFFFFFFFF:08x}",
            "give this robot's file, or " + RECALIBRATE,
        )
    return cal


# ---- parsing (after the hash matched: the values are what the tool wrote) --------------------
def _number(table: dict[str, Any], key: str, where: str) -> float:
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where}.{key} = {v!r} is not a finite number")
    return float(v)


def _integer(table: dict[str, Any], key: str, where: str) -> int:
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{where}.{key} = {v!r} is not an integer")
    return v


def _vector(table: dict[str, Any], key: str, n: int, where: str) -> tuple[float, ...]:
    v = table[key]
    if not isinstance(v, list) or len(v) != n:
        raise ValueError(f"{where}.{key} must be a list of {n} numbers, got {v!r}")
    return tuple(_number({key: x}, key, where) for x in v)


def _parse(data: dict[str, Any]) -> Calibration:
    from rat_hil.native.binding import servo_cal, servo_cal_valid

    robot_id = parse_robot_id(str(data["robot_id"]))
    date = data["date"]
    if not isinstance(date, datetime):
        raise ValueError(f"date = {date!r} is not a TOML date-time")
    tool = data["tool_version"]
    if not isinstance(tool, str):
        raise ValueError(f"tool_version = {tool!r} is not a string")
    servos = None
    if "servo" in data:
        rows = data["servo"]
        if not isinstance(rows, list) or len(rows) != N_SERVOS:
            raise ValueError(f"[[servo]] must have {N_SERVOS} entries")
        parsed = []
        for k, row in enumerate(rows):
            where = f"servo[{k}]"
            if _integer(row, "index", where) != k:
                raise ValueError(f"{where}.index is {row['index']}, expected {k} (servo order)")
            s = ServoCalibration(
                neutral_us=_number(row, "neutral_us", where),
                direction=_integer(row, "direction", where),
                us_per_rad=_number(row, "us_per_rad", where),
                min_rad=_number(row, "min_rad", where),
                max_rad=_number(row, "max_rad", where),
                min_us=_integer(row, "min_us", where),
                max_us=_integer(row, "max_us", where),
            )
            # the firmware's own rule (ratfw_servo_cal_valid) decides what it would take
            if not (
                0 <= s.min_us <= 0xFFFF
                and 0 <= s.max_us <= 0xFFFF
                and servo_cal_valid(servo_cal(*s.firmware_row()))
            ):
                raise ValueError(
                    f"{where} {s} is not a calibration the firmware takes "
                    "(direction +-1, us_per_rad > 0, min_rad <= max_rad, 400 <= "
                    "min_us <= neutral_us <= max_us <= 2600)"
                )
            parsed.append(s)
        servos = tuple(parsed)
    imu = None
    if "imu" in data:
        t = data["imu"]
        imu = ImuCalibration(
            gyro_bias=_vector(t, "gyro_bias", 3, "imu"),  # type: ignore[arg-type]
            accel_offset=_vector(t, "accel_offset", 3, "imu"),  # type: ignore[arg-type]
            accel_scale=_vector(t, "accel_scale", 3, "imu"),  # type: ignore[arg-type]
            mounting=_vector(t, "mounting", 4, "imu"),  # type: ignore[arg-type]
        )
        if min(imu.accel_scale) <= 0:
            raise ValueError(f"imu.accel_scale {imu.accel_scale} must be > 0 on every axis")
        if abs(math.fsum(q * q for q in imu.mounting) - 1.0) > QUAT_NORM_TOL:
            raise ValueError(f"imu.mounting {imu.mounting} is not a unit quaternion")
    feet = None
    if "feet" in data:
        t = data["feet"]
        readings = {k: _vector(t, k, N_FEET, "feet") for k in ("unloaded", "loaded") if k in t}
        if len(readings) == 1:
            raise ValueError("feet: unloaded and loaded come together")
        feet = FeetCalibration(threshold=_vector(t, "threshold", N_FEET, "feet"), **readings)
        if (
            feet.unloaded is not None
            and feet.loaded is not None
            and not all(
                u < th < lo
                for u, th, lo in zip(feet.unloaded, feet.threshold, feet.loaded, strict=True)
            )
        ):
            raise ValueError(
                f"feet.threshold {feet.threshold} must lie between unloaded "
                f"{feet.unloaded} and loaded {feet.loaded} on every foot"
            )
    return Calibration(
        robot_id=robot_id, servos=servos, imu=imu, feet=feet, date=date, tool_version=tool
    )
