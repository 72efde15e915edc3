"""LinkRobot's configuration part: RAT_CONFIG_SET in every session (N_step, observation mode,
watchdog, lockstep, telemetry, arm slew), checked against what the firmware reports, and the
firmware's status (a FAULT found at the handshake is refused or, asked, cleared)."""

from __future__ import annotations

from typing import Any

from rat_hil.core.config import OBS_MODES
from rat_hil.link import messages as lm
from rat_hil.link.errors import (
    FirmwareRefused,
    LinkError,
)
from rat_hil.protocol import (
    CAP_ARM_SLEW,
    CAP_SESSION,
    CMD_CLEAR_FAULT,
    CMD_DISARM,
    CMD_GET_STATUS,
    RESULT_NAMES,
)
from rat_hil.protocol.limits import (
    WATCHDOG_TICKS_DEFAULT,
    WATCHDOG_TICKS_MAX,
    WATCHDOG_TICKS_MIN,
)
from rat_hil.robot.base import RobotInfo
from rat_hil.robot.link.connection import (
    LinkConnection,
    check_reported,
)


class LinkConfiguration(LinkConnection):
    """The firmware's configuration and status (rat_hil.robot.capabilities.Configurable)."""

    def configure(self, *, n_step: int | None = None, obs_mode: str | None = None) -> RobotInfo:
        """Set N_step and/or the observation mode (disarmed), e.g. to a policy's contract;
        every later session of this robot configures the same. FirmwareRefused if the
        firmware cannot (an observation mode it lacks)."""
        self._require_open()
        want_n, want_mode, wd = self._want
        self._want = (
            want_n if n_step is None else n_step,
            want_mode if obs_mode is None else obs_mode,
            wd,
        )
        self._config = self._configure(*self._want)
        self._info = self._make_info()
        return self._info

    @property
    def watchdog_ticks(self) -> int:
        """The firmware's watchdog (ticks without a host frame before it disarms; 0 = off)."""
        return int(self._config.watchdog_ticks)

    def request_status(self) -> lm.Status:
        """Status now (state and link counters of the firmware)."""
        self._command(CMD_GET_STATUS, "GET_STATUS")
        return self._wait(lambda m: isinstance(m, lm.Status), "RAT_STATUS")

    def _configure(
        self, n_step: int | None, obs_mode: str | None, watchdog_ticks: int | None
    ) -> Any:
        info = self._fw_info
        if int(info.state) == 3:
            from rat_hil.protocol import dialect

            # which fault (RAT_STATUS.fault; the firmware's text may be long gone)
            code = int(self.request_status().fault)
            entry = dialect.enums["RAT_FAULT"].get(code)
            why = f" {entry.name if entry else code}: {entry.description if entry else '?'}"
            if self.texts:
                why += f" ({self.texts[-1]!r})"
            if not self.clear_fault:
                raise LinkError(
                    f"firmware on {self.port!r} is in FAULT{why}; clear it deliberately "
                    "after fixing the cause (`rat-hil deploy --clear-fault`, LinkRobot("
                    "clear_fault=True): RAT_CMD_CLEAR_FAULT in this host's session)"
                )
            self._command(CMD_CLEAR_FAULT, "CLEAR_FAULT")
            self.cleared_fault = f"cleared a FAULT,{why}"
            if self.on_text is not None:
                self.on_text(f"host: robot was in FAULT{why}; cleared it (--clear-fault)")
        if int(info.state) != 0 and not int(info.capabilities) & CAP_SESSION:
            self._command(CMD_DISARM, "DISARM")  # a previous session left it armed
        n = int(info.n_step) if n_step is None else int(n_step)
        # set explicitly in every session: never a value an earlier session left behind
        wd = WATCHDOG_TICKS_DEFAULT if watchdog_ticks is None else int(watchdog_ticks)
        # (lockstep ticks inside a cluster do not count towards the watchdog: any wd works)
        if self.arm_slew_us and not int(info.capabilities) & CAP_ARM_SLEW:
            raise FirmwareRefused(
                f"firmware on {self.port!r} cannot slew the arm "
                "(no RAT_CAP_ARM_SLEW); use arm_slew_us=0"
            )
        mode = int(info.obs_mode) if obs_mode is None else OBS_MODES.index(obs_mode)
        self._send(
            lm.ConfigSet(
                watchdog_ticks=wd,
                n_step=n,
                obs_mode=mode,
                lockstep=int(self.lockstep),
                telemetry=int(self.telemetry),
                hil=0,
                arm_slew_us=self.arm_slew_us,
            )
        )
        ack = self._wait(
            lambda m: isinstance(m, lm.CommandAck) and m.command == 0,
            "RAT_COMMAND_ACK for RAT_CONFIG_SET",
        )
        if int(ack.result) != 0:
            raise FirmwareRefused(
                f"firmware refused the configuration n_step={n} "
                f"obs_mode={mode} watchdog_ticks={wd}: "
                f"{RESULT_NAMES.get(int(ack.result), ack.result)}"
            )
        config = self._wait(lambda m: isinstance(m, lm.Config), "RAT_CONFIG")
        check_reported(config, self.port)
        # what the firmware says it configured must be what we asked: never arm a robot
        # whose watchdog is off or longer than the protocol allows because it says so
        asked = {"watchdog_ticks": wd, "n_step": n, "obs_mode": mode}
        wrong = {
            k: int(getattr(config, k)) for k, v in asked.items() if int(getattr(config, k)) != v
        }
        if wrong or (
            wd != 0 and not WATCHDOG_TICKS_MIN <= int(config.watchdog_ticks) <= WATCHDOG_TICKS_MAX
        ):
            raise FirmwareRefused(
                f"firmware on {self.port!r} reports another configuration than the one it "
                f"acknowledged: {wrong} (asked {asked}); not arming a robot whose watchdog or "
                "timing is not what this host set"
            )
        return config
