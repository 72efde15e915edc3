"""DeploySession's parts, one file each (rat_hil.deploy puts them together; callers import
from there): options, state, checks (pre-arm), loop (soft start, control loop), shutdown
(exit ramp, disarm, report)."""
