"""`rat-hil sweep`: the comparison of learners as a grid of trials, run on Ray.

    config.py  the TOML sweep config and its expansion into trials (no Ray, no torch)
    trial.py   one trial: train (resumably), export ONNX, evaluate; its directory layout
    runner.py  the Ray driver: tasks, progress view, failures (the only module importing ray)
    report.py  aggregation over seeds: curves with bands, Table 2 with intervals, JSON

Ray is an optional extra (`pip install -c constraints.txt '.[sweep]'` in a checkout); only
runner.py imports it.
"""
