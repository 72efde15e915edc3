"""Policy inputs for checks and their onnxruntime actions (policy_c's test vectors, parity).

A module of its own so that rat_hil.policy.to_c (the generator) and rat_hil.training.parity
(which checks it) both use it without importing each other.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rat_hil.core.config import N_SERVOS, STATE_SIZE


def random_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """States over and beyond the physical range: actions in [-1, 1], rewards and rates up to
    several times what the twin produces, random unit quaternions, 0/1 contacts; one in ten
    is scaled x20 to drive the normalisation into its clip."""
    x = np.empty((n, STATE_SIZE), np.float32)
    x[:, 0:N_SERVOS] = rng.uniform(-1, 1, (n, N_SERVOS))
    x[:, N_SERVOS] = rng.normal(0, 3, n)
    x[:, 9:12] = rng.normal(0, 0.5, (n, 3))
    x[:, 12:15] = rng.normal(0, 2, (n, 3))
    q = rng.normal(0, 1, (n, 4))
    x[:, 15:19] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 19:23] = rng.integers(0, 2, (n, 4))
    wild = rng.random(n) < 0.1
    x[wild] *= 20
    return x


def ort_run(onnx_path: str | Path, x: np.ndarray) -> np.ndarray:
    """onnxruntime's actions for rows x: the state, then (a policy with history) the history
    input's floats, as the learner observes them (rat_hil.core.history)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    s = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
    x = np.asarray(x, np.float32)
    feed, at = {}, 0
    for i in s.get_inputs():  # state, then history: each its columns of x
        feed[i.name] = x[:, at : at + int(i.shape[1])]
        at += int(i.shape[1])
    (y,) = s.run(None, feed)
    return np.asarray(y, np.float32)


def onnx_input_width(onnx_path: str | Path) -> int:
    """The floats of all the graph's inputs together (23, or 23 x (K + 1) with history)."""
    import onnx

    g = onnx.load(str(onnx_path), load_external_data=False).graph
    init = {t.name for t in g.initializer}
    return sum(
        int(i.type.tensor_type.shape.dim[1].dim_value) for i in g.input if i.name not in init
    )
