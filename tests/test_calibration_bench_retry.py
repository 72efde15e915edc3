"""rat_hil.bench.calibration.results.run_seed: how the calibration benches run a seed again."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from rat_hil.bench.calibration.results import SEED_TRIES, run_seed


def flaky(failures: int) -> tuple[list[int], Callable[[], str]]:
    calls: list[int] = []

    def run() -> str:
        calls.append(len(calls))
        if len(calls) <= failures:
            raise RuntimeError(f"watchdog {len(calls)}")
        return "row"

    return calls, run


def test_a_seed_that_fails_then_passes_is_run_again_and_its_failures_are_listed() -> None:
    calls, run = flaky(SEED_TRIES - 1)
    retried: list[tuple[int, str]] = []
    assert run_seed(7, run, retried) == "row"
    assert len(calls) == SEED_TRIES
    assert retried == [(7, f"watchdog {k}") for k in range(1, SEED_TRIES)]


def test_a_seed_that_always_fails_raises_its_last_error_after_seed_tries() -> None:
    calls, run = flaky(SEED_TRIES)
    with pytest.raises(RuntimeError, match=f"^watchdog {SEED_TRIES}$"):
        run_seed(3, run)
    assert len(calls) == SEED_TRIES


def test_other_errors_are_not_retried() -> None:
    calls: list[int] = []

    def run() -> None:
        calls.append(0)
        raise ValueError("a bug, not the machine")

    with pytest.raises(ValueError):
        run_seed(1, run, [])
    assert calls == [0]
