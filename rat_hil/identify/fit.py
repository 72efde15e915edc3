"""The fit of `rat-hil identify LOG... --robot-id ID` (issue 30, item 2; docs/identify.md).

Every candidate twin replays each log's commands from the logged start (the twin's settled
standing pose, then the unlogged neutral lead-in, then every logged tick's servo targets) and
reads its IMU as the robot's driver does (the mean of the tick's substeps); the loss is the
sum over the feature groups (rat_hil/identify/features.py) of the mean squared residual, each
scaled by what the log shows. CMA-ES (the `cma` package) searches the box of
rat_hil/sim/profile_space.py, latency and leg variant as integer variables, the candidates of
one generation in parallel over `workers` processes, in two stages: first the servo and body
on the stand and step segments only (they repeat from standing, so their loss is smooth; the
log is cut after its last step, half a rollout's cost), starting from the best of a random
sample of the box (a soft light twin and a stiff heavy one answer a step alike at first
sight); then everything, the friction too, on the whole log from there. The fit then profiles
the latency (the best twin at each latency) and the leg variant, takes the dead band at the
middle of the flat stretch of lowest loss (a small step moves the servo or not: the loss is a
staircase in it, and CMA-ES stops anywhere on its best tread), and probes each continuous
parameter by +-PROBE of its box: one whose loss hardly moves, or whose CMA spread stayed wide,
is not identifiable from these logs, and the fit says so (rat-hil identify then writes no
profile unless asked to keep it marked).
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

from rat_hil.core.config import N_SERVOS
from rat_hil.identify.features import Trace, features, group_losses, scales
from rat_hil.identify.logs import ExcitationLog
from rat_hil.sim import profile_space as space

#: probe step of the identifiability check, search units (the box is space.UNIT wide)
PROBE = 1.0
#: a probe that raises the loss by less than this fraction leaves the parameter unpinned
FLAT = 0.03
#: a CMA spread (1 sigma, search units) above this leaves the parameter unpinned
WIDE = 1.5
#: a best loss above this: the twin does not reproduce the log at all. The truth's own loss
#: on the mystery twins' logs is 0.12-0.16 (the IMU's noise and residual bias), the fits that
#: found them 0.18-0.51, the one that did not 2.7 (set after the benchmark run of
#: docs/results/identify.md, which had it at 3)
BAD_LOSS = 1.0
#: the dead band's profile (rad): a small step moves the servo or not, so the loss is flat
#: across each stretch between the staircase's amplitudes (0.45 deg apart,
#: rat_hil/identify/excitation.py) and CMA-ES stops anywhere on the best one; the profile
#: takes its middle
DEADBAND_GRID_RAD = 0.0025
#: the grid points whose loss is within this fraction of the lowest are that stretch
DEADBAND_FLAT = 0.02
#: the groups the profile scores untrimmed (features.TRIM): the dead band shows only in the
#: few small steps that straddle it, which the trim leaves out (with it, every dead band from
#: 0 to 0.015 rad scored mystery 4's log alike). CMA-ES keeps the trim: its staircase of
#: jumps, untrimmed, cost the search the stiffness on two of five twins
DEADBAND_WHOLE = ("small_steps",)


# ---- replay -------------------------------------------------------------------------------
class Replayer:
    """One twin that replays logs (one per worker process)."""

    def __init__(self, logs: Sequence[ExcitationLog]) -> None:
        import mujoco_twin
        from mujoco_twin.imu import ImuSpec

        self.logs = list(logs)
        self.twin = mujoco_twin.Twin("plane", tick_hz=self.logs[0].tick_hz, imu=ImuSpec.ideal())
        self.measured = [self._features(lg, Trace(lg.acc, lg.gyro, lg.contact)) for lg in self.logs]
        self.scales = [scales(m) for m in self.measured]

    @staticmethod
    def _features(lg: ExcitationLog, tr: Trace) -> dict[str, np.ndarray]:
        return features(tr, lg.segments, lg.first_tick, lg.n_step, lg.tick_hz)

    def replay(self, params: Any, lg: ExcitationLog) -> Trace:
        tw = self.twin
        tw.set_params(params)
        tw.reset(seed=0)
        zero = np.zeros(N_SERVOS)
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

    def losses(
        self,
        values: dict[str, float],
        base: Any = None,
        groups: Sequence[str] | None = None,
        untrimmed: Sequence[str] = (),
    ) -> dict[str, float]:
        """The loss per group (averaged over the logs) and their sum, "total" (over `groups`
        only, when given; the `untrimmed` groups without features.TRIM)."""
        params = space.twin_params(values, base)
        total: dict[str, float] = {}
        for lg, m, sc in zip(self.logs, self.measured, self.scales, strict=True):
            g = group_losses(self._features(lg, self.replay(params, lg)), m, sc, untrimmed)
            for k, v in g.items():
                if groups is None or k in groups:
                    total[k] = total.get(k, 0.0) + v / len(self.logs)
        total["total"] = float(sum(total.values()))
        if not math.isfinite(total["total"]):
            total["total"] = 1e6
        return total


_WORKER: dict[str, Any] = {}


def _init_worker(logs: Sequence[ExcitationLog]) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER["replayer"] = Replayer(logs)


def _evaluate(task: tuple[dict[str, float], Any, Any, Sequence[str]]) -> dict[str, float]:
    values, base, groups, untrimmed = task
    return _WORKER["replayer"].losses(values, base, groups, untrimmed)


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
            "optimiser": f"CMA-ES, cma {cma.__version__}",
            "rollouts": self.rollouts,
            "wall_s": round(self.wall_s, 1),
            "fitted": list(self.fitted),
            "latency_profile": [
                float(self.latency_profile.get(k, math.nan)) for k in sorted(self.latency_profile)
            ],
            "legs_profile": [
                float(self.legs_profile.get(k, math.nan)) for k in sorted(self.legs_profile)
            ],
            "notes": list(self.notes),
        }


class _Pool:
    """Rollouts on `workers` processes (1: in this process)."""

    def __init__(self, logs: Sequence[ExcitationLog], workers: int) -> None:
        self.workers = workers
        self.count = 0
        if workers > 1:
            import multiprocessing as mp

            self.ex: ProcessPoolExecutor | None = ProcessPoolExecutor(
                workers,
                mp_context=mp.get_context("spawn"),
                initializer=_init_worker,
                initargs=(list(logs),),
            )
            self.local: Replayer | None = None
        else:
            self.ex = None
            self.local = Replayer(logs)

    def map(
        self,
        tasks: list[tuple[dict[str, float], Any]],
        groups: Sequence[str] | None = None,
        untrimmed: Sequence[str] = (),
    ) -> list[dict[str, float]]:
        self.count += len(tasks)
        if self.ex is not None:
            return list(self.ex.map(_evaluate, [(v, b, groups, untrimmed) for v, b in tasks]))
        assert self.local is not None
        return [self.local.losses(v, b, groups, untrimmed) for v, b in tasks]

    def close(self) -> None:
        if self.ex is not None:
            self.ex.shutdown()


#: what stage 1 fits on and leaves out (module docstring), and its share of the budget
STAGE1_GROUPS = ("steps", "small_steps", "stand")
STAGE2_ONLY = ("friction_scale",)
STAGE1_SHARE = 0.6


def _cut_after_steps(lg: ExcitationLog) -> ExcitationLog | None:
    """The log up to the end of its last step segment (None: it has no steps)."""
    steps = [s for s in lg.segments if s.kind == "step"]
    if not steps:
        return None
    end = max(s.start + s.clusters for s in steps) * lg.n_step
    return lg.truncated(end / lg.tick_hz)


def _search(
    pool: _Pool,
    names: tuple[str, ...],
    values: dict[str, float],
    base: Any,
    sigma0: float,
    n_init: int,
    budget: int,
    seed: int,
    groups: Sequence[str] | None,
    history: list[float],
    on_generation: Callable[[int, float, int], None] | None,
    popsize: int | None = None,
    starts: int = 1,
) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """`n_init` random twins over the box (and `values`), then CMA-ES from each of the
    `starts` best of them (apart by a fifth of the box at least), all within `budget`
    rollouts of `pool`: the best values, the CMA spread (1 sigma, search units) per
    parameter of the run that found them, the best losses."""
    import cma

    fixed = {n: v for n, v in values.items() if n not in names}
    x0 = space.to_search(names, values)
    lo = [0.0 if not space.PARAMS[n].integer else space.PARAMS[n].low for n in names]
    hi = [space.UNIT if not space.PARAMS[n].integer else space.PARAMS[n].high for n in names]
    ints = [i for i, n in enumerate(names) if space.PARAMS[n].integer]
    stop_at = pool.count + budget

    def run(xs: list[np.ndarray]) -> list[dict[str, float]]:
        return pool.map([({**fixed, **space.from_search(names, x)}, base) for x in xs], groups)

    if len(names) == 1:  # CMA-ES needs two dimensions: a grid, then a finer one at its best
        n = max(3, min(budget // 2, 21))
        if space.PARAMS[names[0]].integer:
            grid = np.arange(lo[0], hi[0] + 1.0)
        else:
            grid = np.linspace(lo[0], hi[0], n)
        res = run([np.array([g]) for g in grid])
        k = int(np.argmin([q["total"] for q in res]))
        step = float(grid[1] - grid[0]) if grid.size > 1 else 1.0
        if not space.PARAMS[names[0]].integer and budget - n >= 3:
            fine = np.linspace(
                max(grid[k] - step, lo[0]), min(grid[k] + step, hi[0]), min(budget - n, 11)
            )
            res2 = run([np.array([g]) for g in fine])
            grid, res, step = np.concatenate([grid, fine]), res + res2, float(fine[1] - fine[0])
            k = int(np.argmin([q["total"] for q in res]))
        history.append(res[k]["total"])
        return (
            {**fixed, names[0]: space.PARAMS[names[0]].from_search(float(grid[k]))},
            {names[0]: step},
            res[k],
        )
    # a global look first: random twins over the whole box (and the start), so that CMA-ES
    # starts in the basin of the best of them rather than the nearest one to the start (a
    # soft light twin and a stiff heavy one answer a step alike at first sight)
    rng = np.random.default_rng(seed)
    n0 = max(1, min(n_init, budget // 4))
    xs0 = [np.array(x0, float)] + [
        np.array(
            [
                rng.integers(int(a), int(b) + 1) if i in ints else rng.uniform(a, b)
                for i, (a, b) in enumerate(zip(lo, hi, strict=True))
            ],
            float,
        )
        for _ in range(n0 - 1)
    ]
    res0 = run(xs0)
    f0 = np.array([r["total"] for r in res0])
    best, best_x, best_losses = math.inf, np.array(x0, float), res0[0]
    history.append(float(f0.min()))
    opts: dict[str, Any] = {"bounds": [lo, hi], "verbose": -9, "tolfun": 1e-4}
    if ints:
        opts["integer_variables"] = ints
    if popsize:
        opts["popsize"] = popsize
    # CMA-ES from each of the `starts` best samples in turn (each its share of what is left):
    # a wrong basin holds one run, rarely all of them
    lam = popsize or 4 + int(3 * math.log(len(names)))  # CMA-ES's default population
    starts = max(1, min(starts, (stop_at - pool.count) // (8 * lam)))  # 8 generations each
    order = [int(k) for k in np.argsort(f0)]
    picks: list[int] = []
    for k in order:
        if len(picks) == starts:
            break
        if all(np.abs(xs0[k] - xs0[j]).max() > space.UNIT / 5 for j in picks):
            picks.append(k)
    sd = np.full(len(names), math.nan)
    for r, k in enumerate(picks):
        if f0[k] < best:
            best, best_x, best_losses = float(f0[k]), xs0[k], res0[k]
        share = (stop_at - pool.count) // (len(picks) - r)
        run_stop = pool.count + share
        es = cma.CMAEvolutionStrategy(xs0[k], sigma0, {**opts, "seed": seed + 1 + r})
        run_best = math.inf
        while not es.stop() and pool.count + es.popsize <= run_stop:
            xs = es.ask()
            res = run(xs)
            f = [q["total"] for q in res]
            es.tell(xs, f)
            i = int(np.argmin(f))
            run_best = min(run_best, f[i])
            if f[i] < best:
                best, best_x, best_losses = f[i], np.array(xs[i], float), res[i]
                sd = np.asarray(es.sigma * np.sqrt(np.diag(es.C)), float)
            history.append(best)
            if on_generation is not None:
                on_generation(len(history), best, pool.count)
        if run_best <= best:  # this run holds the best: its spread is the uncertainty
            sd = np.asarray(es.sigma * np.sqrt(np.diag(es.C)), float)
    return (
        {**fixed, **space.from_search(names, best_x)},
        {n: float(v) for n, v in zip(names, sd, strict=True)},
        best_losses,
    )


def _deadband_profile(
    pool: _Pool, values: dict[str, float], base: Any
) -> tuple[dict[str, float], tuple[float, float]]:
    """The dead band at the middle of the flat stretch of lowest loss (DEADBAND_GRID_RAD over
    its box, the others at `values`, scored on the step and stand groups, which show it
    without the gaits' chaos; the small steps untrimmed), and that stretch's ends."""
    p = space.PARAMS["deadband_rad"]
    grid = np.arange(p.low, p.high + DEADBAND_GRID_RAD / 2, DEADBAND_GRID_RAD)
    res = pool.map(
        [({**values, p.name: float(g)}, base) for g in grid], STAGE1_GROUPS, DEADBAND_WHOLE
    )
    f = np.array([r["total"] for r in res])
    k = int(np.argmin(f))
    flat = f <= f[k] * (1.0 + DEADBAND_FLAT) + 1e-12
    a = b = k
    while a > 0 and flat[a - 1]:
        a -= 1
    while b < grid.size - 1 and flat[b + 1]:
        b += 1
    lo_v, hi_v = float(grid[a]), float(grid[b])
    return {**values, p.name: (lo_v + hi_v) / 2.0}, (lo_v, hi_v)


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
    n_init: int = 80,
    starts: int = 4,
    on_generation: Callable[[int, float, int], None] | None = None,
) -> FitResult:
    """Fit `names` (a subset of space.ALL; the others stay at `base`'s, default legacy) to the
    logs within `max_rollouts` twin rollouts (each rollout replays every log). Stage 1
    (STAGE1_SHARE of the budget): `n_init` random twins, then CMA-ES from each of the
    `starts` best of them in turn, on the stand and step segments only; stage 2: CMA-ES on
    everything from the best of stage 1."""
    from mujoco_twin.params import TwinParams

    t0 = time.monotonic()
    base = base if base is not None else TwinParams()
    names = tuple(names)
    start_values = {**space.values_of(TwinParams.realistic()), **(start or {})}
    fixed = {n: v for n, v in space.values_of(base).items() if n not in names}
    history: list[float] = []
    count = 0
    # stage 1: the twin's servo and body from the logs' stand and step segments only (their
    # responses repeat from standing: a smooth loss), on the logs cut after their last step
    # (half a rollout's cost); the friction, which standing steps do not show, stays put
    first = tuple(n for n in names if n not in STAGE2_ONLY)
    cut = [_cut_after_steps(lg) for lg in logs]
    values = {**start_values, **fixed}  # the fixed ones at the base's, the rest at the start
    spread: dict[str, float] = {}
    if first and all(c is not None for c in cut):
        pool = _Pool([c for c in cut if c is not None], workers)
        try:
            values, spread, _ = _search(
                pool,
                first,
                values,
                base,
                sigma0,
                n_init,
                int(max_rollouts * STAGE1_SHARE),
                seed,
                STAGE1_GROUPS,
                history,
                on_generation,
                starts=starts,
            )
        finally:
            count += pool.count
            pool.close()
        sigma1, n1 = sigma0 / 2.0, 0  # stage 2 refines from there
    else:
        sigma1, n1 = sigma0, n_init
    pool = _Pool(logs, workers)
    pool.count = count
    try:
        values, spread2, best_losses = _search(
            pool,
            names,
            values,
            base,
            sigma1,
            n1,
            max_rollouts - count,
            seed + 7,
            None,
            history,
            on_generation,
        )
        spread = {**spread, **spread2}
        best = best_losses["total"]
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
        deadband_stretch: tuple[float, float] | None = None
        if "deadband_rad" in names:
            values, deadband_stretch = _deadband_profile(pool, values, base)
            best_losses = pool.map([(values, base)])[0]
            best = best_losses["total"]
        # probes: +-PROBE search units on every continuous parameter
        probes: dict[str, tuple[float, float]] = {}
        cont = [n for n in names if not space.PARAMS[n].integer]
        tasks = []
        for n in cont:
            x = space.PARAMS[n].to_search(values[n])
            for d in (-PROBE, PROBE):
                tasks.append(
                    (
                        {
                            **values,
                            n: space.PARAMS[n].from_search(min(max(x + d, 0.0), space.UNIT)),
                        },
                        base,
                    )
                )
        res = pool.map(tasks) if tasks else []
        for i, n in enumerate(cont):
            probes[n] = (res[2 * i]["total"], res[2 * i + 1]["total"])
    finally:
        pool.close()
    uncertainty = {n: 0.0 for n in space.ALL}
    not_ident: list[str] = []
    notes: list[str] = []
    for n in names:
        p = space.PARAMS[n]
        if p.integer:
            prof = lat_profile if n == "latency_ticks" else legs_profile
            others = sorted(v for k, v in prof.items() if k != round(values[n]))
            if others and others[0] - best < FLAT * max(best, 1e-9):
                not_ident.append(n)
            uncertainty[n] = 0.0 if n not in not_ident else 1.0
            continue
        x = p.to_search(values[n])
        if n == "deadband_rad" and deadband_stretch is not None:
            # uniform over the flat stretch (one grid step wider: its edges are that coarse)
            lo_v, hi_v = deadband_stretch
            uncertainty[n] = float((hi_v - lo_v + DEADBAND_GRID_RAD) / math.sqrt(12.0))
            if min(probes[n]) - best < FLAT * max(best, 1e-9):
                not_ident.append(n)
            continue
        # 1 sigma in physical units: the CMA spread through the box's map at the estimate
        sd = spread.get(n, math.nan)
        hi_v = p.from_search(min(x + sd, space.UNIT))
        lo_v = p.from_search(max(x - sd, 0.0))
        uncertainty[n] = float((hi_v - lo_v) / 2.0)
        rise = min(probes[n]) - best
        if not sd <= WIDE or rise < FLAT * max(best, 1e-9):
            not_ident.append(n)
    if best > BAD_LOSS:
        notes.append(
            f"the best twin's loss {best:.3g} is above {BAD_LOSS:g}: the twin does not "
            "reproduce these logs; the values are not a model of this robot"
        )
    residuals = {k: float(v) for k, v in best_losses.items()}
    return FitResult(
        values=values,
        fitted=names,
        uncertainty=uncertainty,
        residuals=residuals,
        not_identifiable=not_ident,
        rollouts=pool.count,
        wall_s=time.monotonic() - t0,
        latency_profile=lat_profile,
        legs_profile=legs_profile,
        probes=probes,
        history=history,
        notes=notes,
    )


def plot(
    logs: Sequence[ExcitationLog], values: dict[str, float], out: str | Path, base: Any = None
) -> Path:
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
    chans = [
        ("gyro y (pitch rate), rad/s", lambda x: x.gyro[:, 1]),
        ("acc z, m/s^2", lambda x: x.acc[:, 2]),
        ("gyro y, rad/s", lambda x: x.gyro[:, 1]),
    ]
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
