"""Robot backends behind one interface."""

from rat_hil.robot.base import (
    LinkHealth,
    Robot,
    RobotInfo,
    TickRecord,
    check_action,
    link_health,
)
from rat_hil.robot.capabilities import (
    Autonomous,
    CalibrationRobot,
    Configurable,
    FirmwareCalibration,
    FirmwareSession,
    Idling,
    OnboardStep,
    SoftStarting,
    WireTimed,
    offers_truth,
)
from rat_hil.robot.factory import BACKENDS, robot_for

# The backends (rat_hil.robot.sim.SimRobot, rat_hil.robot.link.LinkRobot) are imported where
# they are built, so that deploy never imports MuJoCo and a simulation never imports pyserial.
# (rat_hil.robot.factory.robot_for builds either from a port string, importing it then.)
__all__ = [
    "BACKENDS",
    "Autonomous",
    "CalibrationRobot",
    "Configurable",
    "FirmwareCalibration",
    "FirmwareSession",
    "Idling",
    "LinkHealth",
    "OnboardStep",
    "Robot",
    "RobotInfo",
    "SoftStarting",
    "TickRecord",
    "WireTimed",
    "check_action",
    "link_health",
    "offers_truth",
    "robot_for",
]
