"""Running mean and variance of observations (parallel-merge form, float64)."""

from __future__ import annotations

from typing import Any

import numpy as np

#: added to the variance before the square root (constant entries must not blow up)
VAR_EPS = 1e-8


class RunningMeanStd:
    def __init__(self, shape: tuple[int, ...], epsilon: float = 1e-4) -> None:
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        # A tiny prior count avoids dividing by zero before the first batch.
        self.count = epsilon

    def update(self, batch: np.ndarray) -> None:
        batch = np.asarray(batch, np.float64).reshape(-1, *self.mean.shape)
        b_mean, b_var, b_count = batch.mean(0), batch.var(0), batch.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        # Constant entries (e.g. a contact that never changes) must not blow up.
        return np.sqrt(self.var + VAR_EPS)

    def set_mean_std(self, mean: np.ndarray, std: np.ndarray, count: float) -> None:
        """Make `mean` and `std` (as `std` reports it) this normaliser's, weighted as `count`
        states: e.g. an exported policy's baked-in normalisation."""
        std = np.asarray(std, np.float64)
        self.mean = np.asarray(mean, np.float64).copy()
        self.var = np.maximum(std**2 - VAR_EPS, 0.0)
        self.count = float(count)

    def normalize(self, x: np.ndarray, clip: float) -> np.ndarray:
        return np.clip((np.asarray(x, np.float64) - self.mean) / self.std, -clip, clip)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.mean = np.asarray(d["mean"], np.float64).copy()
        self.var = np.asarray(d["var"], np.float64).copy()
        self.count = float(d["count"])
