"""Calibration on a deliberately miscalibrated SITL: the scripted operator (operator.py) the
tests and the report use, the calibration steps run with it and their errors (in_sitl.py), and
the report generator of docs/results/calibration.md (`python -m rat_hil.bench.calibration`:
__main__.py, one file per section: servos.py, servo_range.py, estimator.py, feet.py)."""
