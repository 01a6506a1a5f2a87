"""Run a command in a supervised child process, so that a signal always stops it at once.

CasADi defers a KeyboardInterrupt while it builds expressions in C++, and a process-pool
Monte Carlo may print a traceback per worker when Ctrl-C reaches the whole process
group.  The console entry of ``mavctl`` therefore forks: the child runs the command in a
process group of its own (its Monte Carlo workers join it) and dies with the parent
(``prctl(PR_SET_PDEATHSIG, SIGKILL)`` on Linux); the light parent only waits.  On SIGINT,
SIGTERM or SIGHUP the parent kills the child's whole process group with SIGKILL, removes
the child's temporary files (the ``cleanup`` callback), prints one line and exits with
``128 + signal number``: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP.  Ctrl-Z stops
the child with the parent and ``fg``/``bg`` resumes both.  Standard output and error are
shared file descriptors, so they pass through unchanged, and so does the exit status.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from typing import Callable

#: the signals the parent turns into "stop the child now", and what it says for each
STOPPING = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated", signal.SIGHUP: "hung up"}
_PR_SET_PDEATHSIG = 1


def supported() -> bool:
    """Whether this platform can supervise (POSIX with fork)."""
    return hasattr(os, "fork") and hasattr(os, "killpg") and hasattr(signal, "pthread_sigmask")


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(128 + signal.SIGKILL)


def _kill_group(pgid: int, sig: int = signal.SIGKILL) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _install(child: int, caught: list[int]) -> None:
    def stop(signum, _frame):
        caught.append(signum)
        _kill_group(child)

    def suspend(_signum, _frame):
        _kill_group(child, signal.SIGSTOP)
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTSTP)  # the parent stops here until SIGCONT
        signal.signal(signal.SIGTSTP, suspend)
        _kill_group(child, signal.SIGCONT)

    for sig in STOPPING:
        signal.signal(sig, stop)
    signal.signal(signal.SIGTSTP, suspend)


def supervise(command: str, cleanup: Callable[[int], None]) -> int | None:
    """Fork.  In the child return None (the caller runs the command and exits as usual); in the
    parent wait for the child and return the exit status to use.

    command : the subcommand's name, for the one line on a signal
    cleanup : called with the child's pid after the child was killed (remove its temporaries)
    """
    handled = (*STOPPING, signal.SIGTSTP)
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, handled)
    parent = os.getpid()
    sys.stdout.flush()
    sys.stderr.flush()
    child = os.fork()
    if child == 0:
        os.setpgid(0, 0)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGTSTP):
            signal.signal(sig, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        _die_with_parent(parent)
        return None
    try:
        os.setpgid(child, child)  # also here: a signal may arrive before the child runs
    except (ProcessLookupError, PermissionError):
        pass
    caught: list[int] = []
    _install(child, caught)
    signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
    _pid, status = os.waitpid(child, 0)
    _kill_group(child)  # whatever of the child's group outlived it (pool workers)
    if caught or os.WIFSIGNALED(status):
        sig = caught[0] if caught else os.WTERMSIG(status)
        cleanup(child)
        what = STOPPING.get(sig, f"killed by signal {signal.Signals(sig).name}")
        sys.stderr.write(f"mavctl {command}: {what}\n")
        return 128 + sig
    return os.waitstatus_to_exitcode(status)
