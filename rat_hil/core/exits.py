"""The exit codes of every verb that drives a robot (deploy, run --backend link, calibrate,
pair, identify --record; docs/deploy.md, `rat-hil deploy --help`) and DeployError, the refusal
or failure that carries one. One owner: the robot layer (ports), deploy and the CLI import
them from here.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_ERROR = 1  # unexpected error (a bug or an unhandled condition; see the message)
EXIT_USAGE = 2  # bad arguments or bad input file (missing, not ONNX, wrong shape)
EXIT_PORT = 3  # the port cannot be opened: missing, permission, busy
EXIT_HANDSHAKE = 4  # no/failed handshake, protocol version mismatch, firmware refused
EXIT_CONTRACT = 5  # policy contract (or calibration) does not fit the robot
EXIT_LINK_LOST = 6  # the link failed while armed (closed, silent, firmware disarmed)
EXIT_SAFETY = 7  # safety stop: fall/tilt, repeated non-finite policy output
EXIT_INTERRUPTED = 130  # SIGINT (Ctrl-C), after the ramp and disarm
EXIT_TERMINATED = 143  # SIGTERM, after the ramp and disarm

EXIT_CODES: dict[int, str] = {
    EXIT_OK: "ran the requested clusters (or the dry run passed), ramped to rest, disarmed",
    EXIT_ERROR: "unexpected error",
    EXIT_USAGE: "usage error, bad policy file (missing, not ONNX, wrong shape), bad calibration "
    "file (missing, corrupt, outdated schema), dead SITL link",
    EXIT_PORT: "port error: missing device, no permission, busy",
    EXIT_HANDSHAKE: "handshake failed, protocol version mismatch or firmware refused",
    EXIT_CONTRACT: "policy contract or calibration mismatch (refused before arming)",
    EXIT_LINK_LOST: "link lost while armed (closed, silent, or the firmware disarmed)",
    EXIT_SAFETY: "safety stop (fall/tilt, repeated NaN actions); ramped to rest and disarmed",
    EXIT_INTERRUPTED: "interrupted by Ctrl-C (SIGINT); a second Ctrl-C disarms at once",
    EXIT_TERMINATED: "terminated by SIGTERM (handled like the first Ctrl-C)",
}


class DeployError(Exception):
    """A refusal or failure with its exit code; the message says what to do."""

    def __init__(self, code: int, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.reason = reason or EXIT_CODES.get(code, "error")
