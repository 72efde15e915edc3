"""Robot backends behind one interface."""

from rat_hil.robot.base import Robot, RobotInfo, TickRecord, check_action

__all__ = ["Robot", "RobotInfo", "TickRecord", "check_action", "make_sim_robot"]


def make_sim_robot(scene: str = "plane", **kwargs: object) -> Robot:
    """The twin backend (imports MuJoCo lazily)."""
    from rat_hil.robot.sim import SimRobot

    return SimRobot(scene, **kwargs)  # type: ignore[arg-type]
