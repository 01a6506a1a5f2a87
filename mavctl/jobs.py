"""The job graph's executor: independent jobs run here, on a local process pool, or on a Dask cluster.

A report, ``verify``, the gust-tolerance envelope and the Monte Carlo campaigns are sets of
independent jobs (vehicle × controller × scenario × fidelity runs, Monte Carlo samples,
envelope searches).  Each job is a module-level function and a small picklable argument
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
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Hashable, Iterable, TypeVar

from .errors import ArgumentError
from .scheduler import check_scheduler, distributed_module, scheduler_security

__all__ = ["Executor", "Job", "JobGraph", "MAX_WORKERS", "default_workers", "worker_cache"]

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


class Job:
    """A submitted job: :meth:`result` waits for it (and raises its error).  In this process
    (``workers = 1``) the job runs when its result is first asked for."""

    def __init__(self, future: Any = None, thunk: Callable[[], Any] | None = None):
        self._future, self._thunk, self._value = future, thunk, None

    def done(self) -> bool:
        return self._thunk is None and (self._future is None or self._future.done())

    def result(self) -> Any:
        if self._thunk is not None:
            thunk, self._thunk = self._thunk, None
            self._value = thunk()
        return self._value if self._future is None else self._future.result()

    def cancel(self) -> None:
        self._thunk = None
        if self._future is not None:
            self._future.cancel()


def _run_here(fn: Callable[[T], R], job: T, on_done: Callable[[], None] | None) -> R:
    out = fn(job)
    if on_done is not None:
        on_done()
    return out


@dataclass(frozen=True)
class Executor:
    """Where jobs run.

    workers : local processes (None: :func:`default_workers`; 1: in this process)
    scheduler : a Dask scheduler's address (``tcp://HOST:PORT`` / ``tls://HOST:PORT``); when given
        the jobs run on that cluster and ``workers`` is not used.  It must be trusted: jobs and
        results travel by pickle.
    progress : a progress bar in :meth:`map` (None: only on a terminal; False: never, e.g. under ``--quiet``)

    ``with Executor(...) as ex:`` keeps one pool (or one Dask client) open for every :meth:`submit`
    and :meth:`map` inside it (e.g. verify, envelope, performance and a report's graph on the same
    workers); outside a ``with`` block :meth:`map` opens and closes its own.
    """

    workers: int | None = None
    scheduler: str | None = None
    progress: bool | None = None
    _open: list = field(default_factory=list, compare=False, repr=False)
    _depth: list = field(default_factory=lambda: [0], compare=False, repr=False)

    def __post_init__(self) -> None:
        w = self.workers
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= MAX_WORKERS):
            raise ArgumentError(f"workers must be a whole number in [1, {MAX_WORKERS}], got {w!r}")

    @property
    def processes(self) -> int:
        """The local processes jobs run in (1: this process)."""
        return default_workers() if self.workers is None else self.workers

    @property
    def serial(self) -> bool:
        """Jobs run in this process."""
        return self.scheduler is None and self.processes == 1

    def check(self) -> "Executor":
        """Check the scheduler (syntax and a connection) before any compute; returns self."""
        if self.scheduler is not None:
            check_scheduler(self.scheduler)
        return self

    # -- the persistent pool ----------------------------------------------------------------

    def __enter__(self) -> "Executor":
        self._depth[0] += 1
        self._backend()
        return self

    def __exit__(self, exc_type, *exc) -> None:
        """Leaving the outermost ``with`` closes the pool (nested ones leave it open)."""
        self._depth[0] -= 1
        if self._depth[0] == 0 or exc_type is not None:
            self.close(cancel=exc_type is not None)

    def _backend(self):
        """The open pool or Dask client (opened on first use; None: this process)."""
        if self.serial:
            return None
        if not self._open:
            if self.scheduler is not None:
                distributed = distributed_module()
                self._open.append(distributed.Client(self.scheduler, security=scheduler_security(self.scheduler),
                                                     set_as_default=False))
            else:
                self._open.append(ProcessPoolExecutor(max_workers=self.processes))
        return self._open[0]

    def close(self, cancel: bool = False) -> None:
        """Shut the pool (or the Dask client) down; ``cancel``: drop the jobs not yet started."""
        while self._open:
            backend = self._open.pop()
            if isinstance(backend, ProcessPoolExecutor):
                backend.shutdown(wait=True, cancel_futures=cancel)
            else:
                backend.close()

    def submit(self, fn: Callable[[T], R], job: T, on_done: Callable[[], None] | None = None) -> Job:
        """Start ``fn(job)`` where this executor says and return at once; ``on_done()`` is called when
        it has finished (in another thread on a pool or a cluster).  Keeps the pool open: use ``with``."""
        backend = self._backend()
        if backend is None:
            return Job(thunk=lambda: _run_here(fn, job, on_done))
        if isinstance(backend, ProcessPoolExecutor):
            future = backend.submit(fn, job)
        else:
            future = backend.submit(fn, job, pure=False)
        if on_done is not None:
            future.add_done_callback(lambda _f: on_done())
        return Job(future=future)

    def map(self, fn: Callable[[T], R], jobs: Iterable[T], desc: str = "jobs",
            on_done: Callable[[], None] | None = None) -> list[R]:
        """``[fn(job) for job in jobs]``, computed where this executor says, in the jobs' order;
        ``on_done()`` is called as each job finishes (e.g. a caller's own progress display)."""
        jobs = list(jobs)
        bar = _progress_bar(len(jobs), desc, self.progress)
        lock = threading.Lock()

        def done() -> None:
            with lock:
                if bar is not None:
                    bar.update(1)
                if on_done is not None:
                    on_done()

        temporary = not self._open and not self.serial and len(jobs) > 1
        if not self.serial and not temporary and not self._open:   # one job: here, no pool started
            return [_run_here(fn, job, done) for job in jobs]
        submitted: list[Job] = []
        try:
            submitted = [self.submit(fn, job, done) for job in jobs]
            return [j.result() for j in submitted]
        except BaseException:
            for j in submitted:
                j.cancel()
            raise
        finally:
            if temporary:
                self.close(cancel=True)
            if bar is not None:
                bar.close()


class JobGraph:
    """Jobs submitted to one :class:`Executor` as they are planned, counted on one progress bar
    (jobs done / jobs submitted so far, tqdm's ETA; on stderr, only when ``progress`` — None: when
    stderr is a terminal).  A report (or ``report --all``) is one graph: every job is submitted
    first, the caller does its own work while the workers run, then collects the results."""

    def __init__(self, executor: Executor, desc: str = "jobs", progress: bool | None = None):
        self.executor = executor
        self.total = self.finished = 0
        self._lock = threading.Lock()
        show = sys.stderr.isatty() if progress is None else progress
        self._bar = None
        if show:
            from tqdm import tqdm

            self._bar = tqdm(total=0, desc=desc, unit="job", leave=False, dynamic_ncols=True)

    def submit(self, fn: Callable[[T], R], job: T) -> Job:
        """:meth:`Executor.submit`, counted."""
        with self._lock:
            self.total += 1
            if self._bar is not None:
                self._bar.total = self.total
                self._bar.refresh()
        return self.executor.submit(fn, job, self._done)

    def here(self, thunk: Callable[[], R]) -> Job:
        """A counted job run in this process when its result is asked for (e.g. a law that has no
        source for a worker to rebuild it from)."""
        with self._lock:
            self.total += 1
            if self._bar is not None:
                self._bar.total = self.total
        return Job(thunk=lambda: _run_here(lambda _none: thunk(), None, self._done))

    def _done(self) -> None:
        with self._lock:
            self.finished += 1
            if self._bar is not None:
                self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "JobGraph":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
