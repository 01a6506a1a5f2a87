"""The ``mavctl`` command line: a thin layer over the library.

Exit status: 0 success, 1 a verification FAILed, 2 bad input (a :class:`MavctlError` or
a usage error: one line on stderr), 3 an unexpected error (one line, ``--debug`` for the
traceback), 130 / 143 / 129 when stopped by SIGINT / SIGTERM / SIGHUP.  Every argument
and output path is checked before any compute (the numeric ranges by the argument types at
parse time).  Warnings raised during a command are shown after it succeeds or fails a
verification, never in an error path.  The console entry (``main()`` without ``argv``: the
``mavctl`` script, ``python -m mavctl``) runs the command in a supervised child process
(:mod:`mavctl._supervise`); ``main(argv)`` runs in this process.  The tables use the shared
formatters of :mod:`mavctl.formatting`.

The command handlers import the pipeline modules they need (trim, analysis, plant,
controllers, verification, report) when they run: those pull in CasADi, python-control
and matplotlib, and ``mavctl --help`` or a bad argument should not wait for them.
"""


from __future__ import annotations

import argparse
import logging
import sys
import traceback
import warnings
from typing import Sequence

from . import _supervise
from ._cli_types import MAX_SAMPLES, MAX_WORKERS
from ._output import remove_outputs
from ._schema import shown_text
from .cli_commands import output_files
from .cli_parser import build_parser
from .errors import MavctlError

__all__ = ["MAX_SAMPLES", "MAX_WORKERS", "build_parser", "main"]


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


class _HeldLogs(logging.Handler):
    """Holds the log records that libraries emit during a command (matplotlib, for one, logs its
    style-file complaints at import), to be shown like warnings: after success or FAIL, or with
    ``--debug``; never as extra lines of an error."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command: its exit status, errors as one line (see the module docstring)."""
    prefix = f"mavctl {args.command}"
    held = _HeldLogs()
    root = logging.getLogger()
    own_handlers = bool(root.handlers)  # a caller that configured logging keeps its own output
    if not own_handlers:
        root.addHandler(held)
    try:
        return _run_held(args, prefix, held)
    finally:
        root.removeHandler(held)


def check_files(args: argparse.Namespace) -> None:
    """Read and validate the input files a command names — the fidelity list, a scenario
    file, the controller specs, the vehicle — before its handler imports the pipeline
    (python-control, CasADi, matplotlib): a bad file is reported at once.  Raises the
    :class:`MavctlError` the handler itself would raise."""
    from .signals import parse_fidelities
    from .vehicle import load_vehicle

    if getattr(args, "fidelity", None) is not None:
        parse_fidelities(args.fidelity)
    if getattr(args, "scenarios", None) is not None:
        from .scenarios import load_scenarios

        load_scenarios(args.scenarios)
    specs = ([args.spec] if getattr(args, "spec", None) is not None else []) + (getattr(args, "controller", None) or [])
    if specs:
        from .controllers.spec import load_spec

        for spec in specs:
            load_spec(spec)
    if getattr(args, "sweep_file", None) is not None:
        from .sweep_spec import load_sweep

        load_sweep(args.sweep_file)
    if args.command != "report" and getattr(args, "plant", None) is not None:  # report checks its targets
        load_vehicle(args.plant)


def _run_held(args: argparse.Namespace, prefix: str, held: _HeldLogs) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            check_files(args)
            code = int(args.func(args) or 0)
        except MavctlError as exc:
            sys.stderr.write(f"{prefix}: error: {_one_line(exc)}\n")
            code = 2
        except BrokenPipeError:  # output piped into e.g. `head`
            sys.stderr.close()
            return 0
        except KeyboardInterrupt:
            sys.stderr.write(f"{prefix}: interrupted\n")
            return 130
        except Exception as exc:  # noqa: BLE001 - the one line of an unexpected error
            if args.debug:
                traceback.print_exc()
            sys.stderr.write(f"{prefix}: internal error: {type(exc).__name__}: {shown_text(_one_line(exc))} "
                             "(run with --debug for the traceback)\n")
            code = 3
    if code in (0, 1) or args.debug:
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        for record in held.records:
            logging.lastResort.handle(record)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mavctl`` command.  Without ``argv`` (the console entry) the command runs in a supervised
    child process that a signal stops at once (:mod:`mavctl._supervise`); with ``argv`` in this one."""
    args = build_parser().parse_args(argv)
    if argv is None and _supervise.supported():
        outputs = output_files(args)
        new_dirs = {p.parent for p in outputs if not p.parent.exists()}
        code = _supervise.supervise(args.command, lambda child: remove_outputs(outputs, new_dirs, child))
        if code is not None:
            return code
    return _run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
