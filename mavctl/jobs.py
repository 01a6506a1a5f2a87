"""The job graph's executor: independent jobs run here, on a local process pool, or on a Dask cluster.

A report, ``verify``, the gust-tolerance envelope and the Monte Carlo campaigns are sets of
independent jobs (vehicle × controller × scenario × fidelity runs, Monte Carlo samples,
envelope bisections).  Each job is a module-level function and a small picklable argument
(vehicle, spec, scenario, fidelity: never a CasADi object); a worker rebuilds the plants and
controllers it needs from those and keeps them (:func:`worker_cache`), so a worker designs a
controller once however many of its jobs use it.

:class:`Executor` runs a list of jobs and returns their results in the jobs' order, so the
result does not depend on where or in what order the jobs ran: in this process
(``workers = 1``), on a local process pool (``workers`` processes, default every core), or on
the Dask cluster whose scheduler address is given (the same functions, the same results bit
for bit).  A progress bar counts jobs done out of the total, with tqdm's ETA, on a terminal.
"""

from __future__ import annotations

import os
import pickle
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Callable, Hashable, Iterable, Sequence, TypeVar

from .errors import ArgumentError
from .scheduler import check_scheduler, distributed_module, scheduler_security

__all__ = ["Executor", "MAX_WORKERS", "default_workers", "worker_cache"]

T = TypeVar("T")
R = TypeVar("R")

#: the most local worker processes (more than 4 per core only adds memory and start-up time)
MAX_WORKERS: int = min(64, 4 * (os.cpu_count() or 1))


def default_workers() -> int:
    """Every core this process may use (its CPU affinity where the platform tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_CACHE: dict[bytes, Any] = {}


def worker_cache(key: Hashable | Any, build: Callable[[], T]) -> T:
    """``build()`` once per process for each distinct ``key`` (compared by its pickle), then kept.

    Workers use it to design a controller or build a plant once for all the jobs that share it.
    """
    k = pickle.dumps(key)
    if k not in _CACHE:
        _CACHE[k] = build()
    return _CACHE[k]


def _progress_bar(total: int, desc: str, progress: bool | None):
    """A tqdm bar on stderr when ``progress`` (None: only when stderr is a terminal), else None."""
    show = sys.stderr.isatty() if progress is None else progress
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="job", leave=False, dynamic_ncols=True)


class _Done:
    """Counts finished jobs on a bar (or none) and tells the caller's ``on_done``."""

    def __init__(self, bar, on_done: Callable[[], None] | None):
        self._bar, self._on_done = bar, on_done

    def update(self, n: int) -> None:
        if self._bar is not None:
            self._bar.update(n)
        if self._on_done is not None:
            for _ in range(n):
                self._on_done()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


@dataclass(frozen=True)
class Executor:
    """Where jobs run.

    workers : local processes (None: :func:`default_workers`; 1: in this process)
    scheduler : a Dask scheduler's address (``tcp://HOST:PORT`` / ``tls://HOST:PORT``); when given
        the jobs run on that cluster and ``workers`` is not used.  It must be trusted: jobs and
        results travel by pickle.
    progress : a progress bar (None: only on a terminal; False: never, e.g. under ``--quiet``)
    """

    workers: int | None = None
    scheduler: str | None = None
    progress: bool | None = None

    def __post_init__(self) -> None:
        w = self.workers
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= MAX_WORKERS):
            raise ArgumentError(f"workers must be a whole number in [1, {MAX_WORKERS}], got {w!r}")

    @property
    def processes(self) -> int:
        """The local processes jobs run in (1: this process)."""
        return default_workers() if self.workers is None else self.workers

    def check(self) -> "Executor":
        """Check the scheduler (syntax and a connection) before any compute; returns self."""
        if self.scheduler is not None:
            check_scheduler(self.scheduler)
        return self

    def map(self, fn: Callable[[T], R], jobs: Iterable[T], desc: str = "jobs",
            on_done: Callable[[], None] | None = None) -> list[R]:
        """``[fn(job) for job in jobs]``, computed where this executor says, in the jobs' order;
        ``on_done()`` is called as each job finishes (e.g. a caller's own progress display)."""
        jobs = list(jobs)
        bar = _Done(_progress_bar(len(jobs), desc, self.progress), on_done)
        try:
            if self.scheduler is not None:
                return self._on_cluster(fn, jobs, bar)
            if self.processes == 1 or len(jobs) <= 1:
                out = []
                for job in jobs:
                    out.append(fn(job))
                    bar.update(1)
                return out
            return self._on_pool(fn, jobs, bar)
        finally:
            bar.close()

    def _on_pool(self, fn: Callable[[T], R], jobs: Sequence[T], bar) -> list[R]:
        results: dict[int, R] = {}
        with ProcessPoolExecutor(max_workers=min(self.processes, len(jobs))) as pool:
            pending = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        results[pending.pop(fut)] = fut.result()
                        bar.update(1)
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
        return [results[i] for i in range(len(jobs))]

    def _on_cluster(self, fn: Callable[[T], R], jobs: Sequence[T], bar) -> list[R]:
        distributed = distributed_module()
        with distributed.Client(self.scheduler, security=scheduler_security(self.scheduler),
                                set_as_default=False) as client:
            futures = client.map(fn, jobs, pure=False)
            results: list[R] = []
            for fut in futures:             # in order: the bar may lag the cluster, never the result
                results.append(fut.result())
                bar.update(1)
        return results
