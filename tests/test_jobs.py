"""The job executor: the same results, in the jobs' order, in-process, on a local pool and on a Dask cluster."""

from __future__ import annotations

import os

import pytest

from mavctl.errors import ArgumentError
from mavctl.jobs import MAX_WORKERS, Executor, worker_cache


def _square_with_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def _built_once(key: str) -> int:
    """How many times this process built ``key``'s value (stays 1 however often it is asked)."""
    counter = worker_cache(("count", key), lambda: [0])
    value = worker_cache(key, lambda: counter.__setitem__(0, counter[0] + 1) or key.upper())
    assert value == key.upper()
    return counter[0]


def _fails(x: int) -> int:
    if x == 3:
        raise ValueError("job 3 failed")
    return x


def test_results_are_in_job_order_in_process_and_on_a_pool():
    jobs = list(range(40))[::-1]
    here = Executor(workers=1, progress=False).map(_square_with_pid, jobs)
    pool = Executor(workers=2, progress=False).map(_square_with_pid, jobs)
    assert [r for r, _ in here] == [r for r, _ in pool] == [j * j for j in jobs]
    assert {p for _, p in here} == {os.getpid()}
    assert os.getpid() not in {p for _, p in pool}          # the pool's jobs ran in other processes


def test_worker_cache_builds_once_per_process():
    assert [_built_once("lqr") for _ in range(5)] == [1] * 5
    assert _built_once("mpc") == 1


def test_a_failing_job_raises_its_error():
    with pytest.raises(ValueError, match="job 3 failed"):
        Executor(workers=2, progress=False).map(_fails, range(8))
    with pytest.raises(ValueError, match="job 3 failed"):
        Executor(workers=1, progress=False).map(_fails, range(8))


@pytest.mark.parametrize("workers", [0, -1, MAX_WORKERS + 1, 1.5, True, "2"])
def test_bad_worker_counts_are_refused(workers):
    with pytest.raises(ArgumentError, match="workers must be a whole number"):
        Executor(workers=workers)


def test_a_local_dask_cluster_gives_the_pool_results():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        on_cluster = Executor(scheduler=cluster.scheduler_address, progress=False).check().map(_square_with_pid, range(12))
    assert [r for r, _ in on_cluster] == [j * j for j in range(12)]


def _lqr_gust_peak(source) -> float:
    from mavctl.closed_loop import simulate
    from mavctl.scenarios import load_scenarios

    controller, plant = source.build()
    gust = next(s for s in load_scenarios() if s.name == "gust_side")
    return float(abs(simulate(controller, gust, "linear", plant=plant).x).max())


def test_a_loop_rebuilt_from_its_source_runs_as_the_original():
    from mavctl.closed_loop import simulate
    from mavctl.controllers import Controller, design_for
    from mavctl.scenarios import load_scenarios
    from mavctl.sources import LoopSource

    controller = design_for("fruit_fly", "lqr")
    source = LoopSource.of(controller)
    assert LoopSource.of(Controller.from_gain(controller.plant, controller.K[:, :12])) is None
    gust = next(s for s in load_scenarios() if s.name == "gust_side")
    here = float(abs(simulate(controller, gust, "linear").x).max())
    assert Executor(workers=2, progress=False).map(_lqr_gust_peak, [source, source]) == [here, here]
