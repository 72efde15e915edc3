"""Training: the paper's time-cluster learner (PPO-style, eq. 2, Algorithm 1) in torch.

torch is imported by the modules of this package only, never by rat_hil's runtime modules,
so that `rat-hil run` and `rat-hil deploy` work without it.

    learner.py     Trainer: rollouts into a 2048-transition buffer, PPO update, reset
    model.py       Gaussian policy (MLP mean, state-independent log std) and value MLP
    buffer.py      the rollout buffer with GAE
    normalizer.py  running observation mean/std (baked into the exported ONNX graph)
    vec.py         vectorised env runner: in-process or subprocess workers
    curves.py      learning-curve CSV and PNG
    config.py      TrainConfig (hyper-parameters, stored in every checkpoint)
"""
