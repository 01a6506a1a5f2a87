"""Faults: signals and failures while mavctl works, and the files it writes.

The console entry runs each command in a supervised child (:mod:`mavctl._supervise`): SIGINT
stops it within a second or two, exit 130, one line on stderr, nothing left behind, also
while CasADi builds expressions and during a process-pool Monte Carlo; a report killed with
SIGKILL during its write leaves at most a temporary file that the next write into the
directory removes.  Reports are written atomically with the user's umask.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import run_cli
from mavctl import _output, cli
from mavctl.errors import ArgumentError
from test_bad_input import REPORT, _env, assert_refused


# -- writing files (in process, fast) -------------------------------------------------------------

def _write_text(text: str):
    return lambda tmp: tmp.write_text(text)


def test_a_report_file_follows_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        _output.write_atomically(tmp_path / "r.pdf", _write_text("x"))
    finally:
        os.umask(old)
    assert (tmp_path / "r.pdf").stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["r.pdf"]


def test_stale_temporaries_of_dead_processes_are_removed_at_the_next_write(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".old.pdf.{dead}.tmp"
    live = tmp_path / f".old.pdf.{os.getppid()}.tmp"  # a running process's write is left alone
    other = tmp_path / f".notes.txt.{dead}.tmp"  # not ours: another suffix
    for p in (stale, live, other):
        p.write_text("partial")
    _output.write_atomically(tmp_path / "r.pdf", _write_text("x"))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["r.pdf", live.name, other.name])


def test_the_temporary_name_carries_the_pid(tmp_path):
    seen = []
    _output.write_atomically(tmp_path / "r.pdf", lambda tmp: seen.append(tmp.name) or tmp.write_text("x"))
    assert seen == [f".r.pdf.{os.getpid()}.tmp"]


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EACCES, errno.EROFS], ids=["disk full", "permission", "read-only"])
def test_a_failed_write_is_one_error_and_leaves_nothing(tmp_path, err):
    def fail(tmp: Path):
        tmp.write_text("half")
        raise OSError(err, os.strerror(err))

    with pytest.raises(ArgumentError, match=os.strerror(err)):
        _output.write_atomically(tmp_path / "r.pdf", fail)
    assert not any(tmp_path.iterdir())


def test_an_interrupted_write_leaves_nothing(tmp_path):
    def interrupt(tmp: Path):
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _output.write_atomically(tmp_path / "r.pdf", interrupt)
    assert not any(tmp_path.iterdir())


def test_disk_full_during_the_report_write_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    """The CLI path: the report's render fails with ENOSPC after the compute."""
    import mavctl.report

    def full(_data, path, _workers=1):
        Path(path).write_bytes(b"%PDF-1.4 half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(mavctl.report, "render", full)
    monkeypatch.setattr(mavctl.report, "gather_all", lambda vehicles, *a, **k: [None] * len(vehicles))
    monkeypatch.chdir(tmp_path)
    code = cli.main(["report", "fruit_fly", *REPORT, "-o", "r.pdf"])
    assert_refused(code, capsys.readouterr().err, tmp_path)


def test_the_default_report_path_comes_from_the_plant_argument(tmp_path):
    from mavctl.report import default_path

    assert default_path("fruit_fly") == Path("reports/fruit_fly.pdf")
    assert default_path(tmp_path / "my_fly.toml") == Path("reports/my_fly.pdf")
    with pytest.raises(ArgumentError, match="safe default report name"):
        default_path(tmp_path / "../..")


def test_an_unexpected_error_shows_its_traceback_with_debug(monkeypatch, capsys):
    import mavctl.trim

    def boom(*a, **k):
        raise ZeroDivisionError("planted")

    monkeypatch.setattr(mavctl.trim, "trim", boom)
    assert cli.main(["--debug", "trim", "fruit_fly"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("mavctl trim: internal error: "
                                                                           "ZeroDivisionError: planted")


# -- the supervised console entry ---------------------------------------------------------------

def test_the_console_entry_passes_output_and_status_through(tmp_path):
    ok = run_cli("trim", "fruit_fly", "--json", cwd=tmp_path, env=_env())
    assert ok.returncode == 0 and ok.stdout.lstrip().startswith("{") and not ok.stderr
    bad = run_cli("analyze", "no_such_fly", cwd=tmp_path, env=_env())
    assert_refused(bad.returncode, bad.stderr, tmp_path)


def _start(argv, cwd) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mavctl", *argv], cwd=cwd, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _signal_after(argv, cwd: Path, seconds: float, sig=signal.SIGINT) -> tuple[int, str, float]:
    """(exit status, stderr, seconds from the signal to the exit)."""
    proc = _start(argv, cwd)
    time.sleep(seconds)
    assert proc.poll() is None, "finished before the signal"
    proc.send_signal(sig)
    sent = time.monotonic()
    _out, err = proc.communicate(timeout=120)
    return proc.returncode, err, time.monotonic() - sent


def _assert_stopped(code, err, took, cwd, expected=130):
    assert code == expected, err[-2000:]
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err[-2000:]
    assert took < 2.0, took
    assert not any(cwd.iterdir()), sorted(p.name for p in cwd.iterdir())


#: a command that builds CasADi models for seconds, then runs for minutes
_LONG_RUN = ["verify", "hawkmoth", "nmpc", "--fidelity", "resolved", "--no-margins", "--performance-samples", "50"]


@pytest.mark.slow
@pytest.mark.parametrize("seconds", [2.0, 4.0, 6.0])
def test_sigint_while_building_the_model_exits_130(tmp_path, seconds):
    """`verify hawkmoth nmpc` spends its first seconds building CasADi models (the strip model, its
    trim, the NMPC's problem), then simulates, then rebuilds them for each of 50 perturbed vehicles
    (minutes), so every signal time falls inside the run; CasADi alone would defer the interrupt."""
    _assert_stopped(*_signal_after(_LONG_RUN, tmp_path, seconds), tmp_path)


@pytest.mark.slow
def test_sigterm_exits_143(tmp_path):
    _assert_stopped(*_signal_after(_LONG_RUN, tmp_path, 3.0, signal.SIGTERM), tmp_path, 143)


@pytest.mark.slow
def test_sigint_during_a_monte_carlo_exits_130(tmp_path):
    # the performance Monte Carlo on a pool of 2 workers: each sample re-trims a perturbed vehicle (seconds)
    _assert_stopped(*_signal_after(["verify", "fruit_fly", "lqr", "--no-margins", "--fidelity", "linear",
                                    "--performance-samples", "200", "--workers", "2"], tmp_path, 15.0), tmp_path)


def _kill_when_the_temporary_appears(target: Path) -> None:
    proc = _start(["report", "fruit_fly", *REPORT, "-o", str(target)], target.parent)
    deadline = time.monotonic() + 600
    while proc.poll() is None and not any(target.parent.glob(".*.pdf.[0-9]*.tmp")) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, proc.communicate()[1][-2000:]
    proc.kill()
    proc.communicate(timeout=60)


@pytest.mark.slow
def test_sigint_during_the_pdf_write_leaves_nothing(tmp_path):
    target = tmp_path / "r.pdf"
    proc = _start(["report", "fruit_fly", *REPORT, "-o", str(target)], tmp_path)
    while proc.poll() is None and not any(tmp_path.glob(".*.pdf.[0-9]*.tmp")):
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    _out, err = proc.communicate(timeout=60)
    _assert_stopped(proc.returncode, err, time.monotonic() - sent, tmp_path)


@pytest.mark.slow
def test_sigkill_during_the_pdf_write_then_a_second_run_leaves_no_stray_file(tmp_path):
    from pypdf import PdfReader

    target = tmp_path / "r.pdf"
    _kill_when_the_temporary_appears(target)
    time.sleep(0.5)  # the child dies with its parent (PR_SET_PDEATHSIG)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left in ([], [f".r.pdf.{n}.tmp" for n in _pids(left)]), left  # never a partial r.pdf
    r = run_cli("report", "fruit_fly", *REPORT, "-o", str(target), cwd=tmp_path, env=_env())
    assert r.returncode == 0, r.stderr[-2000:]
    assert sorted(tmp_path.iterdir()) == [target]
    assert len(PdfReader(target).pages) > 0


def _pids(names: list[str]) -> list[str]:
    return [n.split(".")[-2] for n in names]


@pytest.mark.parametrize("fails", [True, False], ids=["error path", "success"])
def test_warnings_never_add_lines_to_an_error(monkeypatch, capsys, fails):
    """A RuntimeWarning before a refusal is dropped (one line in total); after a success it is shown."""
    import warnings

    import mavctl.trim
    from mavctl.errors import TrimError

    class Done:
        def to_dict(self):
            return {}

    def warn_then(*a, **k):
        warnings.warn("divide by zero encountered", RuntimeWarning)
        if fails:
            raise TrimError("cannot trim: planted")
        return Done()

    monkeypatch.setattr(mavctl.trim, "trim", warn_then)
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("default")
        code = cli.main(["trim", "fruit_fly", "--json"])
    err = capsys.readouterr().err
    if fails:
        assert code == 2 and err.strip().splitlines() == ["mavctl trim: error: cannot trim: planted"] and not shown
    else:
        assert code == 0 and [str(w.message) for w in shown] == ["divide by zero encountered"]


@pytest.mark.parametrize("fails", [True, False], ids=["error path", "success"])
def test_library_log_records_never_add_lines_to_an_error(monkeypatch, capsys, fails):
    """A library's log record (matplotlib logs style-file complaints at import) before a refusal is
    dropped; after a success it is shown on stderr."""
    import logging

    import mavctl.trim
    from mavctl.errors import TrimError

    class Done:
        def to_dict(self):
            return {}

    def log_then(*a, **k):
        logging.getLogger("some.library").warning("In classic.mplstyle: 'parseString' deprecated")
        if fails:
            raise TrimError("cannot trim: planted")
        return Done()

    monkeypatch.setattr(logging.getLogger(), "handlers", [])  # as in a plain `mavctl` process
    monkeypatch.setattr(mavctl.trim, "trim", log_then)
    code = cli.main(["trim", "fruit_fly", "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    if fails:
        assert code == 2 and err == ["mavctl trim: error: cannot trim: planted"]
    else:
        assert code == 0 and err == ["In classic.mplstyle: 'parseString' deprecated"]
