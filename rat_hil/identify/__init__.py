"""Real to sim (issue 30): `rat-hil identify` fits the twin to a robot from its own logs.

- space: the fitted parameters, their bounds and the map to a mujoco_twin TwinParams;
- profile: per-robot twin profiles (TOML beside the robot's calibration), `--twin`;
- excitation: the safe excitation sequence, run through the Robot interface and logged;
- logs: reading and checking excitation logs;
- features: window statistics that survive chaotic contact;
- fit: replay in the twin, CMA-ES over 2 processes, uncertainties, the PNG.
"""
