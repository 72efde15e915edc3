"""State estimation the robot itself can do: attitude and body velocity from the IMU, the foot
contacts and the commanded servo angles (docs/estimation.md).

    output.py      what an estimator gives per tick (numpy only: the plain install needs it)
    reference.py   the Python reference (filterpy, the [estimation] extra) of
                   firmware/core/src/ratfw_estimator.c
    params.py      its constants (the owner; gen_c.py writes the C header from them)
    fit_legs.py    fits the leg kinematics (leg_geometry.py) on twin stance ticks
"""
