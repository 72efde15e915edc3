"""The fit of `rat-hil identify LOG... --robot-id ID` (issue 30, item 2; docs/identify.md).

Every candidate twin replays each log's commands from the logged start (the twin's settled
standing pose, then the unlogged neutral lead-in, then every logged tick's servo targets) and
reads its IMU as the robot's driver does (the mean of the tick's substeps); the loss is the
sum over the feature groups (rat_hil/identify/features.py) of the mean squared residual, each
scaled by what the log shows. CMA-ES (the `cma` package) searches the box of
rat_hil/identify/space.py (from the best of a random sample of it), latency and leg variant as
integer variables; its candidates of one
generation run in parallel over `workers` processes. The fit then profiles the latency (the
best twin at each latency) and the leg variant, and probes each continuous parameter by
+-PROBE of its box: one whose loss hardly moves, or whose CMA spread stayed wide, is not
identifiable from these logs, and the profile says so (it is still written, marked, unless
the caller refuses it).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rat_hil.identify import space
from rat_hil.identify.features import Trace, features, group_losses, scales
from rat_hil.identify.logs import ExcitationLog

#: probe step of the identifiability check, search units (the box is space.UNIT wide)
PROBE = 1.0
#: a probe that raises the loss by less than this fraction leaves the parameter unpinned
FLAT = 0.03
#: a CMA spread (1 sigma, search units) above this leaves the parameter unpinned
WIDE = 1.5
#: a best loss above this: the twin does not reproduce the log at all
BAD_LOSS = 3.0


# ---- replay -------------------------------------------------------------------------------
class Replayer:
    """One twin that replays logs (one per worker process)."""

    def __init__(self, logs: Sequence[ExcitationLog]) -> None:
        import mujoco_twin
        from mujoco_twin.imu import ImuSpec

        self.logs = list(logs)
        self.twin = mujoco_twin.Twin("plane", tick_hz=self.logs[0].tick_hz, imu=ImuSpec.ideal())
        self.measured = [self._features(lg, Trace(lg.acc, lg.gyro, lg.contact))
                         for lg in self.logs]  # fmt: skip
        self.scales = [scales(m) for m in self.measured]

    @staticmethod
    def _features(lg: ExcitationLog, tr: Trace) -> dict[str, np.ndarray]:
        return features(tr, lg.segments, lg.first_tick, lg.n_step, lg.tick_hz)

    def replay(self, params: Any, lg: ExcitationLog) -> Trace:
        tw = self.twin
        tw.set_params(params)
        tw.reset(seed=0)
        zero = np.zeros(8)
        tw.set_servo_targets(zero)
        for _ in range(lg.lead_in_ticks):
            tw.step_tick()
        n = lg.ticks
        acc, gyro, contact = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
        for i in range(n):
            tw.set_servo_targets(lg.targets[i])
            tw.step_tick()
            s = tw.read_sample()
            if not np.isfinite(s.imu_acc).all():  # a twin that blew up: the worst loss
                acc[i:], gyro[i:], contact[i:] = 1e3, 1e3, 0.0
                break
            acc[i], gyro[i], contact[i] = s.imu_acc, s.imu_gyro, s.contact
        return Trace(acc, gyro, contact)

    def losses(self, values: dict[str, float], base: Any = None) -> dict[str, float]:
        params = space.twin_params(values, base)
        total: dict[str, float] = {}
        for lg, m, sc in zip(self.logs, self.measured, self.scales, strict=True):
            g = group_losses(self._features(lg, self.replay(params, lg)), m, sc)
            for k, v in g.items():
                total[k] = total.get(k, 0.0) + v / len(self.logs)
        total["total"] = float(sum(total.values()))
        if not math.isfinite(total["total"]):
            total["total"] = 1e6
        return total


_WORKER: dict[str, Any] = {}


def _init_worker(logs: Sequence[ExcitationLog]) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER["replayer"] = Replayer(logs)


def _evaluate(task: tuple[dict[str, float], Any]) -> dict[str, float]:
    values, base = task
    return _WORKER["replayer"].losses(values, base)


# ---- the fit ------------------------------------------------------------------------------
@dataclass
class FitResult:
    values: dict[str, float]  # every parameter of space.ALL (fixed ones at the base's)
    fitted: tuple[str, ...]
    uncertainty: dict[str, float]  # 1 sigma, physical units (0 for fixed ones)
    residuals: dict[str, float]  # the best twin's loss per group and in total
    not_identifiable: list[str]
    rollouts: int
    wall_s: float
    latency_profile: dict[int, float] = field(default_factory=dict)
    legs_profile: dict[int, float] = field(default_factory=dict)
    probes: dict[str, tuple[float, float]] = field(default_factory=dict)
    history: list[float] = field(default_factory=list)  # the best loss per generation
    notes: list[str] = field(default_factory=list)

    def fit_table(self) -> dict[str, Any]:
        """The profile's [fit] table."""
        import cma

        return {
            "optimiser": f"CMA-ES, cma {cma.__version__}", "rollouts": self.rollouts,
            "wall_s": round(self.wall_s, 1), "fitted": list(self.fitted),
            "latency_profile": [float(self.latency_profile.get(k, math.nan))
                                for k in sorted(self.latency_profile)],
            "legs_profile": [float(self.legs_profile.get(k, math.nan))
                             for k in sorted(self.legs_profile)],
            "notes": list(self.notes),
        }  # fmt: skip


class _Pool:
    """Rollouts on `workers` processes (1: in this process)."""

    def __init__(self, logs: Sequence[ExcitationLog], workers: int) -> None:
        self.workers = workers
        self.count = 0
        if workers > 1:
            import multiprocessing as mp

            self.ex: ProcessPoolExecutor | None = ProcessPoolExecutor(
                workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                initargs=(list(logs),))  # fmt: skip
            self.local: Replayer | None = None
        else:
            self.ex = None
            self.local = Replayer(logs)

    def map(self, tasks: list[tuple[dict[str, float], Any]]) -> list[dict[str, float]]:
        self.count += len(tasks)
        if self.ex is not None:
            return list(self.ex.map(_evaluate, tasks))
        assert self.local is not None
        return [self.local.losses(v, b) for v, b in tasks]

    def close(self) -> None:
        if self.ex is not None:
            self.ex.shutdown()


def fit(
    logs: Sequence[ExcitationLog],
    names: Sequence[str] = space.ALL,
    *,
    base: Any = None,
    start: dict[str, float] | None = None,
    max_rollouts: int = 400,
    workers: int = 2,
    seed: int = 0,
    sigma0: float = 2.0,
    n_init: int = 40,
    on_generation: Callable[[int, float, int], None] | None = None,
) -> FitResult:
    """Fit `names` (a subset of space.ALL; the others stay at `base`'s, default legacy) to the
    logs within `max_rollouts` twin rollouts (each rollout replays every log): `n_init`
    random twins (at most a quarter of the budget), then CMA-ES from the best of them."""
    import cma

    from mujoco_twin.params import TwinParams

    t0 = time.monotonic()
    base = base if base is not None else TwinParams()
    names = tuple(names)
    start_values = {**space.values_of(TwinParams.realistic()), **(start or {})}
    fixed = {n: v for n, v in space.values_of(base).items() if n not in names}
    x0 = space.to_search(names, start_values)
    lo = [0.0 if not space.PARAMS[n].integer else space.PARAMS[n].low for n in names]
    hi = [space.UNIT if not space.PARAMS[n].integer else space.PARAMS[n].high for n in names]
    ints = [i for i, n in enumerate(names) if space.PARAMS[n].integer]
    opts: dict[str, Any] = {"bounds": [lo, hi], "seed": seed + 1, "verbose": -9,
                            "maxfevals": max_rollouts, "tolfun": 1e-4}  # fmt: skip
    if ints:
        opts["integer_variables"] = ints
    pool = _Pool(logs, workers)
    best_x, best = np.array(x0, float), math.inf
    best_losses: dict[str, float] = {}
    history: list[float] = []
    spread = np.full(len(names), math.nan)
    try:
        # a global look first: random twins over the whole box (and the start), so that CMA-ES
        # starts in the basin of the best of them rather than the nearest one to the start
        # (a soft light twin and a stiff heavy one answer a step alike at first sight)
        rng = np.random.default_rng(seed)
        n0 = max(0, min(n_init, max_rollouts // 4))
        xs0 = [np.array(x0, float)] + [np.array([rng.integers(int(a), int(b) + 1) if i in ints
                                                  else rng.uniform(a, b) for i, (a, b)
                                                  in enumerate(zip(lo, hi, strict=True))], float)
                                        for _ in range(n0 - 1)] if n0 else []  # fmt: skip
        if xs0:
            res0 = pool.map([({**fixed, **space.from_search(names, x)}, base) for x in xs0])
            f0 = [r["total"] for r in res0]
            k0 = int(np.argmin(f0))
            best, best_x, best_losses = f0[k0], xs0[k0], res0[k0]
            history.append(best)
            x0 = best_x
        es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
        while not es.stop() and pool.count + es.popsize <= max_rollouts:
            xs = es.ask()
            tasks = [({**fixed, **space.from_search(names, x)}, base) for x in xs]
            res = pool.map(tasks)
            f = [r["total"] for r in res]
            es.tell(xs, f)
            k = int(np.argmin(f))
            if f[k] < best:
                best, best_x, best_losses = f[k], np.array(xs[k], float), res[k]
            history.append(best)
            if on_generation is not None:
                on_generation(len(history), best, pool.count)
        spread = np.asarray(es.sigma * np.sqrt(np.diag(es.C)), float)
        values = {**fixed, **space.from_search(names, best_x)}
        # profiles of the integer parameters: the best twin at each value
        lat_profile: dict[int, float] = {}
        legs_profile: dict[int, float] = {}
        for n, prof in (("latency_ticks", lat_profile), ("legs", legs_profile)):
            if n not in names:
                continue
            p = space.PARAMS[n]
            cand = [int(v) for v in range(int(p.low), int(p.high) + 1)]
            res = pool.map([({**values, n: float(v)}, base) for v in cand])
            for v, r in zip(cand, res, strict=True):
                prof[v] = r["total"]
                if r["total"] < best:  # the profile found a better twin: take it
                    best, best_losses, values = r["total"], r, {**values, n: float(v)}
        # probes: +-PROBE search units on every continuous parameter
        probes: dict[str, tuple[float, float]] = {}
        cont = [n for n in names if not space.PARAMS[n].integer]
        tasks = []
        for n in cont:
            x = space.PARAMS[n].to_search(values[n])
            for d in (-PROBE, PROBE):
                tasks.append(({**values, n: space.PARAMS[n].from_search(
                    min(max(x + d, 0.0), space.UNIT))}, base))  # fmt: skip
        res = pool.map(tasks) if tasks else []
        for i, n in enumerate(cont):
            probes[n] = (res[2 * i]["total"], res[2 * i + 1]["total"])
    finally:
        pool.close()
    uncertainty = {n: 0.0 for n in space.ALL}
    not_ident: list[str] = []
    notes: list[str] = []
    for i, n in enumerate(names):
        p = space.PARAMS[n]
        if p.integer:
            prof = lat_profile if n == "latency_ticks" else legs_profile
            others = sorted(v for k, v in prof.items() if k != round(values[n]))
            if others and others[0] - best < FLAT * max(best, 1e-9):
                not_ident.append(n)
            uncertainty[n] = 0.0 if n not in not_ident else 1.0
            continue
        x = p.to_search(values[n])
        # 1 sigma in physical units: the CMA spread through the box's map at the estimate
        hi_v = p.from_search(min(x + spread[i], space.UNIT))
        lo_v = p.from_search(max(x - spread[i], 0.0))
        uncertainty[n] = float((hi_v - lo_v) / 2.0)
        rise = min(probes[n]) - best
        if spread[i] > WIDE or rise < FLAT * max(best, 1e-9):
            not_ident.append(n)
    if best > BAD_LOSS:
        notes.append(f"the best twin's loss {best:.3g} is above {BAD_LOSS:g}: the twin does not "
                     "reproduce these logs; the values are not a model of this robot")  # fmt: skip
    residuals = {k: float(v) for k, v in best_losses.items()}
    return FitResult(values=values, fitted=names, uncertainty=uncertainty, residuals=residuals,
                     not_identifiable=not_ident, rollouts=pool.count,
                     wall_s=time.monotonic() - t0, latency_profile=lat_profile,
                     legs_profile=legs_profile, probes=probes, history=history,
                     notes=notes)  # fmt: skip


def plot(logs: Sequence[ExcitationLog], values: dict[str, float], out: str | Path,
         base: Any = None) -> Path:  # fmt: skip
    """PNG of measured vs fitted traces: gyro pitch and vertical acceleration over the first
    log's steps, and a gait window; the loss groups of the fit in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lg = logs[0]
    rep = Replayer([lg])
    tr = rep.replay(space.twin_params(values, base), lg)
    t = np.arange(lg.ticks) / lg.tick_hz
    steps = [s for s in lg.segments if s.kind == "step"]
    gaits = [s for s in lg.segments if s.kind == "gait"]
    fig, axes = plt.subplots(3, 1, figsize=(11, 8))
    spans = []
    if steps:
        a = lg.first_tick + steps[0].start * lg.n_step
        b = lg.first_tick + (steps[-1].start + steps[-1].clusters) * lg.n_step
        spans += [("steps", a, b)] * 2
    if gaits:
        a = lg.first_tick + gaits[0].start * lg.n_step
        spans.append(("gait", a, min(a + int(3 * lg.tick_hz), lg.ticks)))
    chans = [("gyro y (pitch rate), rad/s", lambda x: x.gyro[:, 1]),
             ("acc z, m/s^2", lambda x: x.acc[:, 2]),
             ("gyro y, rad/s", lambda x: x.gyro[:, 1])]  # fmt: skip
    for ax, (name, a, b), (label, get) in zip(axes, spans, chans, strict=False):
        meas = get(Trace(lg.acc, lg.gyro, lg.contact))
        ax.plot(t[a:b], meas[a:b], lw=0.9, label="robot (log)")
        ax.plot(t[a:b], get(tr)[a:b], lw=0.9, label="fitted twin", alpha=0.8)
        ax.set_ylabel(label)
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time in the log, s")
    fig.suptitle(f"{lg.path.name}: measured vs fitted", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
