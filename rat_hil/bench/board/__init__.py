"""The board benchmark (`python -m rat_hil.bench.board`, __main__.py: docs/results/board.{md,json}),
one file per section: the bench board (rig.py), I2C traffic per tick (traffic.py), agreement
with Adafruit's drivers (reference.py), fault cases (faults.py), the Cortex-M4F footprint,
image and instructions (cortex_m4.py), the Linux port's jitter and the deploys (ports.py), and
the report (report.py)."""
