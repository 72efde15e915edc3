"""LinkRobot's parts, one file each (rat_hil.robot.link puts them together; callers import
LinkRobot from there, never a part)."""
