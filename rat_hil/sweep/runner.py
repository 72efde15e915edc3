"""The Ray driver of `rat-hil sweep`: one Ray task per unfinished trial, a progress view.

Locally `ray.init()` starts a Ray instance on this machine with one slot per CPU (or
`--cpus`); with `--address` the driver joins a running cluster (docs/sweep.md). Each trial
asks for one CPU, so Ray never runs more trials at once than there are cores. A trial that
raises is reported as failed at the end; the others go on. This is the only module of
rat_hil that imports ray, and only inside functions.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from rat_hil.core.extras import install_command
from rat_hil.sweep.config import SweepConfig, Trial
from rat_hil.sweep.trial import RESULT, is_finished, run_trial

#: CPUs Ray reserves for one trial: the learners run their envs in-process on one core
CPUS_PER_TRIAL = 1
#: a small object store: trials return a few kB; Ray's default (30 % of RAM) is for data
LOCAL_OBJECT_STORE_BYTES = 128 * 2**20
INSTALL_HINT = f"rat-hil sweep needs Ray, the [sweep] extra: {install_command('sweep')}"


class RayMissing(RuntimeError):
    pass


def import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise RayMissing(INSTALL_HINT) from exc
    return ray


class _ProgressBoard:
    """A Ray actor (no CPU) that trials report their clusters to; the driver polls it."""

    def __init__(self) -> None:
        self.state: dict[str, tuple[int, int]] = {}

    def report(self, trial_id: str, done: int, total: int) -> None:
        self.state[trial_id] = (done, total)

    def snapshot(self) -> dict[str, tuple[int, int]]:
        return dict(self.state)


def _trial_task(trial: dict[str, Any], root: str, board: Any) -> dict[str, Any]:
    t = Trial.from_dict(trial)

    def progress(done: int, total: int) -> None:
        board.report.remote(t.trial_id, done, total)  # fire and forget

    return run_trial(t, root, progress)


@dataclass
class SweepOutcome:
    skipped: list[str] = field(default_factory=list)
    done: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0


def _init_ray(ray: Any, address: str | None, cpus: int | None) -> None:
    common = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address:
        ray.init(address=address, **common)
        return
    # worker_niceness 0: Ray nices its workers (15) by default, and the trials are the job:
    # behind any other busy process on the machine they would barely run
    ray.init(
        num_cpus=cpus or os.cpu_count(),
        include_dashboard=False,
        object_store_memory=LOCAL_OBJECT_STORE_BYTES,
        _system_config={"worker_niceness": 0},
        **common,
    )


def run_sweep(
    cfg: SweepConfig,
    root: Path,
    *,
    address: str | None = None,
    cpus: int | None = None,
    console: Console | None = None,
) -> SweepOutcome:
    """Run every unfinished trial of `cfg` under `root` on Ray; finished ones are skipped."""
    ray = import_ray()
    console = console or Console(stderr=True)
    trials = cfg.trials()
    outcome = SweepOutcome()
    todo = [t for t in trials if not is_finished(root / t.trial_id)]
    outcome.skipped = [t.trial_id for t in trials if is_finished(root / t.trial_id)]
    if not todo:
        console.print(f"all {len(trials)} trials of {root} are finished")
        return outcome
    _init_ray(ray, address, cpus)
    try:
        board = ray.remote(num_cpus=0)(_ProgressBoard).remote()
        task = ray.remote(num_cpus=CPUS_PER_TRIAL, max_retries=0)(_trial_task)
        pending = {task.remote(t.as_dict(), str(root.resolve()), board): t for t in todo}
        _watch(ray, pending, board, root, len(trials), outcome, console)
    finally:
        ray.shutdown()
    return outcome


def _watch(
    ray: Any,
    pending: dict[Any, Trial],
    board: Any,
    root: Path,
    n_trials: int,
    outcome: SweepOutcome,
    console: Console,
) -> None:
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        TimeElapsedColumn(),
        console=console,
    )
    header = progress.add_task("", total=n_trials, completed=len(outcome.skipped), unit="trials")
    rows: dict[str, Any] = {}

    def refresh(snapshot: dict[str, tuple[int, int]]) -> None:
        ended = set(outcome.done) | set(outcome.failed)
        running = [tid for tid in snapshot if tid not in ended]
        queued = len(pending) - len(running)  # pending holds the running trials too
        progress.update(
            header,
            completed=len(outcome.skipped) + len(ended),
            description=f"[bold]sweep[/] done {len(outcome.done)} · running {len(running)} · "
            f"queued {max(queued, 0)} · failed {len(outcome.failed)} · "
            f"skipped {len(outcome.skipped)}",
        )
        for tid, (done, total) in snapshot.items():
            if tid not in rows:
                rows[tid] = progress.add_task(f"  {tid}", total=total, unit="clusters")
            progress.update(rows[tid], completed=done, total=total, visible=tid not in ended)

    with progress:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                trial = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - any failure of a trial is its own
                    outcome.failed[trial.trial_id] = _short(exc)
                    console.print(f"[red]failed[/] {trial.trial_id}: {escape(_short(exc))}")
                    continue
                _store_result(root, trial, result)
                outcome.done.append(trial.trial_id)
            refresh(ray.get(board.snapshot.remote()))
            time.sleep(0.2)


def _store_result(root: Path, trial: Trial, result: dict[str, Any]) -> None:
    """The driver's copy of a result: the report works even without a shared filesystem."""
    import json

    out = root / trial.trial_id
    if not (out / RESULT).is_file():
        out.mkdir(parents=True, exist_ok=True)
        (out / RESULT).write_text(json.dumps(result, indent=2) + "\n")


def _short(exc: BaseException) -> str:
    """The last line of a (Ray-wrapped) traceback: the actual error."""
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__
