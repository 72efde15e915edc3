"""LinkRobot's calibration part: the firmware's servo, IMU and foot tables and its
estimator's leg table and servo model read back (checked against the hashes it reports) and
uploaded (disarmed, in our session)."""

from __future__ import annotations

from typing import Any

import numpy as np

from rat_hil.core.config import N_SERVOS
from rat_hil.link import messages as lm
from rat_hil.link.errors import (
    FirmwareRefused,
    LinkError,
)
from rat_hil.native.binding import servo_cal
from rat_hil.protocol import (
    CALIB_ALL_SERVOS,
    CALIB_EST_LEGS,
    CALIB_EST_SERVO,
    CALIB_FEET,
    CALIB_IMU,
    CAP_CALIBRATION,
    CAP_EST_LEGS,
    CAP_EST_SERVO,
    CAP_FOOT_CALIBRATION,
    CAP_IMU_CALIBRATION,
    CAP_SESSION,
    DEFAULT_SERVO_CALIBRATION,
    EST_SERVO_REFUSED_NAMES,
    LEG_TABLE_ROWS,
    LEG_TABLE_TERMS,
    RESULT_NAMES,
    STATE_NAMES,
    calibration_hash,
    leg_table_hash,
    servo_model_hash,
)
from rat_hil.robot.capabilities import ServoModel
from rat_hil.robot.link.connection import (
    CalRow,
    LinkConnection,
)

#: one servo's calibration as the protocol carries it and rat_hil.protocol.calibration_hash
#: hashes it: (centre_us, us_per_rad, min_rad, max_rad, min_us, max_us, direction)
CAL_FIELDS = ("centre_us", "us_per_rad", "min_rad", "max_rad", "min_us", "max_us", "direction")


class LinkCalibration(LinkConnection):
    """The firmware's calibration tables (rat_hil.robot.capabilities.FirmwareCalibration)."""

    # -- calibration ----------------------------------------------------------------------
    @property
    def calibration(self) -> tuple[CalRow, ...]:
        """The firmware's servo calibration, servo 0..7 (CAL_FIELDS each), as last read."""
        return self._cal_table

    def read_calibration(self) -> tuple[CalRow, ...]:
        """RAT_CALIB_GET for all servos: the firmware's table, checked against its hash."""
        self._require_open()
        self._sync_calibration()
        return self._cal_table

    def set_calibration(self, servo: int, cal: CalRow) -> CalRow:
        """RAT_CALIB_SET one servo; returns the values the firmware now holds.

        The firmware takes it only while DISARMED and in our session (FirmwareRefused with its
        reason otherwise: DENIED while armed, INVALID for values it cannot use).
        """
        self._require_open()
        if not 0 <= int(servo) < N_SERVOS:
            raise ValueError(f"servo must be 0..{N_SERVOS - 1}, got {servo}")
        self._reopen_session_if_ended()
        values = dict(zip(CAL_FIELDS, cal, strict=True))
        self._send(lm.CalibrationSet(servo=int(servo), **values))
        msg = self._wait(
            lambda m: isinstance(m, lm.Calibration) and m.servo == int(servo),
            f"RAT_CALIB for servo {servo}",
        )
        if int(msg.result) != 0:
            raise self._calibration_refused(
                f"the calibration of servo {servo} {values}", int(msg.result), "calibration"
            )
        self._sync_calibration()  # the whole table and its hash, as the firmware holds them
        return self._cal_table[int(servo)]

    def imu_calibration(self, values: lm.ImuCalibrationSet | None = None) -> lm.ImuCalibration:
        """The firmware's IMU calibration (RAT_CALIB_GET servo CALIB_IMU); with values, set it
        first (RAT_CALIB_IMU_SET: disarmed and in our session only, FirmwareRefused otherwise;
        a refused set changes nothing). Needs RAT_CAP_IMU_CALIBRATION."""
        return self._calibration_part(
            values,
            CAP_IMU_CALIBRATION,
            "IMU calibration",
            "RAT_CAP_IMU_CALIBRATION",
            CALIB_IMU,
            lm.ImuCalibration,
            "RAT_CALIB_IMU",
        )

    def foot_calibration(self, values: lm.FootCalibrationSet | None = None) -> lm.FootCalibration:
        """The firmware's foot calibration (RAT_CALIB_GET servo CALIB_FEET); with values, set
        it first (RAT_CALIB_FEET_SET: disarmed and in our session only, FirmwareRefused
        otherwise; a refused set changes nothing). Needs RAT_CAP_FOOT_CALIBRATION."""
        return self._calibration_part(
            values,
            CAP_FOOT_CALIBRATION,
            "foot calibration",
            "RAT_CAP_FOOT_CALIBRATION",
            CALIB_FEET,
            lm.FootCalibration,
            "RAT_CALIB_FEET",
        )

    # -- the estimator's leg table ---------------------------------------------------------
    def leg_table(self) -> np.ndarray:
        """The estimator's leg table the firmware uses (RAT_CALIB_GET 252: its 12 rows),
        (4, 3, 10) float32, checked against the hash it reports (LinkError if they differ).
        Needs RAT_CAP_EST_LEGS."""
        self._require_open()
        self._require_leg_table()
        return self._read_leg_table()

    def set_leg_table(self, table: Any) -> np.ndarray:
        """Upload a leg table (4, 3, 10) row by row (RAT_EST_LEGS_SET: disarmed and in our
        session only, FirmwareRefused with the reason otherwise), then read the whole table
        back: its hash must be this table's (as float32), else LinkError. Returns the table
        the firmware now holds."""
        from rat_hil.estimation.params import as_leg_table

        self._require_open()
        self._require_leg_table()
        want = np.asarray(as_leg_table(table), np.float32)  # shape and bounds: ValueError
        self._reopen_session_if_ended()
        for row in range(LEG_TABLE_ROWS):
            coef = tuple(float(v) for v in want[row // 3, row % 3])
            self._send(lm.EstLegsSet(coef=coef, row=row))
            msg = self._wait(
                lambda m, r=row: isinstance(m, lm.EstLegs) and int(m.row) == r,
                f"RAT_EST_LEGS for row {row}",
            )
            if int(msg.result) != 0:
                raise self._calibration_refused(
                    f"row {row} of the estimator's leg table", int(msg.result), "leg table"
                )
        got = self._read_leg_table()
        if leg_table_hash(got) != leg_table_hash(want):
            raise LinkError(
                f"firmware on {self.port!r} holds a leg table of hash "
                f"{leg_table_hash(got):08x} after the upload of {leg_table_hash(want):08x}: "
                "a row was lost or changed on the way; upload it again"
            )
        return got

    def _require_leg_table(self) -> None:
        if not self._fw_caps & CAP_EST_LEGS:
            raise FirmwareRefused(
                f"firmware on {self.port!r} takes no estimator leg table "
                "(no RAT_CAP_EST_LEGS): update it"
            )

    def _read_leg_table(self) -> np.ndarray:
        """RAT_CALIB_GET 252: every row; refuse a table whose hash is not the one reported."""
        self._send(lm.CalibrationGet(servo=CALIB_EST_LEGS))
        got: dict[int, lm.EstLegs] = {}
        while len(got) < LEG_TABLE_ROWS:
            msg = self._wait(
                lambda m: (
                    isinstance(m, lm.EstLegs)
                    and 0 <= int(m.row) < LEG_TABLE_ROWS
                    and int(m.row) not in got
                ),
                f"RAT_EST_LEGS (leg table, {len(got)} of {LEG_TABLE_ROWS} rows received)",
            )
            got[int(msg.row)] = msg
        table = np.array([list(got[r].coef) for r in range(LEG_TABLE_ROWS)], np.float32)
        table = table.reshape(LEG_TABLE_ROWS // 3, 3, LEG_TABLE_TERMS)
        reported = {int(m.leg_table_hash) for m in got.values()}
        mine = leg_table_hash(table)
        if reported != {mine}:
            raise LinkError(
                f"firmware on {self.port!r} sent a leg table whose hash is {mine:08x}, but it "
                f"reports {', '.join(f'{h:08x}' for h in sorted(reported))}: it changed while "
                "being read, or the link corrupts frames; connect again"
            )
        return table

    # -- the estimator's servo model -------------------------------------------------------
    def servo_model(self) -> ServoModel:
        """The estimator's servo model the firmware uses (RAT_CALIB_GET 251), (speed rad/s,
        joint lag s, latency ticks) as float32 values, checked against the hash it reports
        (LinkError if they differ). Needs RAT_CAP_EST_SERVO."""
        self._require_open()
        self._require_servo_model()
        self._send(lm.CalibrationGet(servo=CALIB_EST_SERVO))
        return self._servo_model_of(
            self._wait(lambda m: isinstance(m, lm.EstServo), "RAT_EST_SERVO (servo model)")
        )

    def set_servo_model(self, model: ServoModel) -> ServoModel:
        """Upload a servo model (speed rad/s, joint lag s, latency ticks) with
        RAT_EST_SERVO_SET (disarmed and in our session only; FirmwareRefused with the reason,
        naming the values out of range, otherwise), then read it back: its hash must be this
        model's (as float32), else LinkError. Returns the model the firmware now holds."""
        from rat_hil.estimation.params import EstimatorParams

        self._require_open()
        self._require_servo_model()
        speed, tau, latency = float(model[0]), float(model[1]), model[2]
        EstimatorParams(servo_speed=speed, joint_tau=tau, servo_latency_ticks=latency)  # bounds
        want = servo_model_hash(speed, tau, int(latency))
        self._reopen_session_if_ended()
        self._send(lm.EstServoSet(speed_rad_s=speed, joint_tau_s=tau, latency_ticks=latency))
        msg = self._wait(lambda m: isinstance(m, lm.EstServo), "RAT_EST_SERVO (servo model set)")
        if int(msg.result) != 0:
            bad = [n for bit, n in EST_SERVO_REFUSED_NAMES.items() if int(msg.refused) & bit]
            what = "the estimator's servo model" + (
                f" ({', '.join(bad)} out of range)" if bad else ""
            )
            raise self._calibration_refused(what, int(msg.result), "servo model")
        got = self.servo_model()
        if servo_model_hash(*got) != want:
            raise LinkError(
                f"firmware on {self.port!r} holds a servo model of hash "
                f"{servo_model_hash(*got):08x} after the upload of {want:08x}: it changed on "
                "the way; upload it again"
            )
        return got

    def _require_servo_model(self) -> None:
        if not self._fw_caps & CAP_EST_SERVO:
            raise FirmwareRefused(
                f"firmware on {self.port!r} takes no estimator servo model "
                "(no RAT_CAP_EST_SERVO): update it"
            )

    def _servo_model_of(self, msg: lm.EstServo) -> ServoModel:
        got = (float(msg.speed_rad_s), float(msg.joint_tau_s), int(msg.latency_ticks))
        if servo_model_hash(*got) != int(msg.servo_model_hash):
            raise LinkError(
                f"firmware on {self.port!r} sent a servo model whose hash is "
                f"{servo_model_hash(*got):08x}, but it reports {int(msg.servo_model_hash):08x}: "
                "the link corrupts frames; connect again"
            )
        return got

    def _calibration_part(
        self,
        values: Any,
        cap: int,
        kind: str,
        cap_name: str,
        get: int,
        reply: type,
        reply_name: str,
    ) -> Any:
        """Read (RAT_CALIB_GET servo `get`) or set (`values`) one calibration table the
        firmware announces with `cap`; its reply `reply`, FirmwareRefused if refused."""
        self._require_open()
        if not self._fw_caps & cap:
            raise FirmwareRefused(
                f"firmware on {self.port!r} takes no {kind} (no {cap_name}): update it"
            )
        if values is None:
            self._send(lm.CalibrationGet(servo=get))
        else:
            self._reopen_session_if_ended()
            self._send(values)
        msg = self._wait(lambda m: isinstance(m, reply), reply_name)
        if int(msg.result) != 0:
            raise self._calibration_refused(f"the {kind} {values}", int(msg.result), kind)
        return msg

    def _reopen_session_if_ended(self) -> None:
        if not self._armed and not self._session_fresh and self._fw_caps & CAP_SESSION:
            self._open_session()  # a disarm ended the last session; a new one never arms

    def _calibration_refused(self, what: str, result: int, kind: str) -> FirmwareRefused:
        """The error of a refused RAT_CALIB_SET / RAT_CALIB_IMU_SET / RAT_CALIB_FEET_SET
        (`kind` names the table)."""
        state = STATE_NAMES.get(self.fw_state, "?") if self.fw_state is not None else "?"
        why = {
            1: "the firmware changes its calibration only while DISARMED",
            2: f"the values are not a valid {kind} (docs/protocol.md section 8)",
            4: "no session: open one (a new LinkRobot) first",
        }
        return FirmwareRefused(
            f"firmware on {self.port!r} refused {what}: {RESULT_NAMES.get(result, result)} "
            f"in state {state} ({why.get(result, 'see the firmware text')}); nothing changed"
        )

    def _sync_calibration(self) -> None:
        """Read every servo's RAT_CALIB; refuse a table whose hash is not the one reported.

        A firmware without RAT_CAP_CALIBRATION drives its servos with the default table."""
        if not self._fw_caps & CAP_CALIBRATION:
            self._set_table((DEFAULT_SERVO_CALIBRATION,) * N_SERVOS)
            return
        self._send(lm.CalibrationGet(servo=CALIB_ALL_SERVOS))
        got: dict[int, lm.Calibration] = {}
        while len(got) < N_SERVOS:
            msg = self._wait(
                lambda m: (
                    isinstance(m, lm.Calibration)
                    and 0 <= int(m.servo) < N_SERVOS
                    and int(m.servo) not in got
                ),
                f"RAT_CALIB (servo calibration, {len(got)} of {N_SERVOS} received)",
            )
            got[int(msg.servo)] = msg
        table = tuple(
            (
                float(m.centre_us),
                float(m.us_per_rad),
                float(m.min_rad),
                float(m.max_rad),
                int(m.min_us),
                int(m.max_us),
                int(m.direction),
            )
            for m in (got[k] for k in range(N_SERVOS))
        )
        reported = {int(m.calibration_hash) for m in got.values()}
        mine = calibration_hash(table)
        if reported != {mine}:
            raise LinkError(
                f"firmware on {self.port!r} sent a servo calibration whose hash is "
                f"{mine:08x}, but it reports {', '.join(f'{h:08x}' for h in sorted(reported))}: "
                "it changed while being read, or the link corrupts frames; connect again"
            )
        self._set_table(table)

    def _set_table(self, table: tuple[CalRow, ...]) -> None:
        self._cal_table = table
        self._cal = [servo_cal(*c) for c in table]
        if self._info is not None:
            self._info = self._make_info()  # RobotInfo.calibration_hash: what is loaded now
