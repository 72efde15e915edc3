"""Calibration of the rat robot's servos, IMU and foot sensors (import calibration).

Not built yet: the firmware already carries per-servo calibration (centre, us per radian,
direction, limits; RAT_CALIB_GET/SET in docs/protocol.md) and reports its hash in RAT_INFO,
and `rat-hil deploy --expect-calibration HASH` refuses a robot whose table differs. The
fitting tools and the calibration file format belong here.
"""
