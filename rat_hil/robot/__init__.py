"""Robot backends behind one interface."""

from rat_hil.robot.base import (
    LinkHealth,
    Robot,
    RobotInfo,
    TickRecord,
    check_action,
    link_health,
)

# The backends (rat_hil.robot.sim.SimRobot, rat_hil.robot.link.LinkRobot) are imported where
# they are built, so that deploy never imports MuJoCo and a simulation never imports pyserial.
__all__ = ["LinkHealth", "Robot", "RobotInfo", "TickRecord", "check_action", "link_health"]

