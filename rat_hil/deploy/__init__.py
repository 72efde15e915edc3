"""Deploying a policy on a robot through the Robot interface: DeploySession (session.py) put
together from its parts, one file each: options, state, checks (pre-arm), loop (soft start,
control loop), shutdown (exit ramp, disarm, report); the control session shared with `run`
(control), the safety chain, pilots, supervision of an on-board policy, telemetry logs and
their replay."""
