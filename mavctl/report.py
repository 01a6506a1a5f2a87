"""PDF design reports: the vehicle, its open-loop dynamics, the controllers and the evidence.

:func:`write_report` gathers everything with the library's own functions
(:func:`mavctl.evidence.gather`: analysis by closed forms and blade element, trim, plant,
each controller's design, verification, margins, Monte Carlo, frequency-domain evidence,
gust-tolerance envelope, step timing, Monte Carlo on performance, provenance) and lays it out
with matplotlib on A4 pages: the vehicle-level pages (:mod:`mavctl.report_pages`), the
scenarios (:mod:`mavctl.report_scenario_pages`), the comparison of the controllers
(:mod:`mavctl.report_comparison_pages`), each controller's section
(:mod:`mavctl.report_controller_pages`), with the provenance block on the first page — titled by section,
axes labelled with units, page numbers, and a first page with the verdict.

The output path is checked before any compute; the file is written atomically
(:func:`mavctl._output.write_atomically`: a temporary file beside the target with the
user's umask, then renamed), so a failed or interrupted run leaves nothing half-written.
The default path ``reports/<plant>.pdf`` comes from the PLANT argument (a bundled name or
the file's stem), never from the file's content.  The PDF carries no creation date, so
the same inputs give the same numbers and the same file content (but for the measured
step times and the command line).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from ._output import report_path, write_atomically
from ._output import default_report_path as default_path  # noqa: F401 - the public name here
from .evidence import ControllerEvidence, ReportData, gather, gather_all  # noqa: F401 - the report's data, re-exported
from .jobs import Executor, default_workers
from .report_render import page_makers, render_pages
from .scenarios import Scenario
from .signals import FIDELITIES
from .vehicle import Vehicle, load_vehicle


def figures(plt, d: ReportData) -> list:
    """Every page of the report, in order, as matplotlib figures (not yet numbered)."""
    return [f for make in page_makers(d) for f in make(plt)]


def render(d: ReportData, path: Path, workers: int = 1) -> int:
    """Lay out the report and write it to ``path`` (not atomic: see :func:`write_report`), its pages drawn
    on ``workers`` processes (:func:`mavctl.report_render.render_pages`). Pages written."""
    return render_pages(d, path, workers)


def _render_workers(workers: int | None) -> int:
    """Processes drawing the pages: ``workers`` (None: every core), on this machine (also when the jobs
    ran on a Dask cluster: the pages are drawn where the report is written)."""
    return default_workers() if workers is None else workers


def write_report(vehicle: Vehicle | str, specs: Sequence[str] | None = None, path: str | Path | None = None,
                 fidelities: Sequence[str] = FIDELITIES, scenarios: Sequence[Scenario] | str | Path | None = None,
                 monte_carlo_samples: int = 200, progress: bool | None = False, workers: int | None = None, *,
                 envelope: bool = True, performance_samples: int = 20, scheduler: str | None = None,
                 perturbation: str | Path | None = None, seed: int = 0, command_line: str | None = None,
                 time_steps: bool = True, sensors: Any = "default", actuators: Any = None,
                 executor: Executor | None = None) -> Path:
    """Compute the evidence and write the PDF atomically; returns its path.

    Parameters
    ----------
    vehicle : Vehicle or str — a vehicle, bundled name or path
    specs : controller specs (names or paths); default every bundled spec
    path : output file, whose directory must exist; default ``reports/<plant>.pdf``
        (:func:`default_path`; ``reports/`` is created when missing)
    fidelities : as :func:`mavctl.verify.verify`
    scenarios : a list of scenarios, or a scenario file's path (hashed in the provenance); default the
        shipped scenarios
    monte_carlo_samples : eigenvalue Monte Carlo samples per controller (0: none)
    progress : one bar on stderr counting the report's jobs (None: when stderr is a terminal)
    envelope : compute each controller's gust-tolerance envelope (linear fidelity, 1-cosine gusts along
        ±x, ±y, ±z over 5–100 wingbeats)
    performance_samples : samples of the Monte Carlo on performance per controller (0: none)
    workers, scheduler : the job graph's executor: local processes (None: every core; 1: this process)
        or a Dask scheduler address; the report is the same wherever its jobs run
    perturbation : the TOML table of the performance Monte Carlo's distributions (default its own)
    seed : of the performance Monte Carlo and of the output-feedback sensor noise
    command_line : the command as run, for the provenance (None: "python API")
    time_steps : measure the median time of a controller step (the only number that differs between
        runs of the same inputs; off: the report's text is reproducible exactly)
    sensors : the output-feedback runs' sensors: "default" (the shipped set,
        :func:`mavctl.sensors.load_sensors` (None)), a sensor file's path (hashed in the provenance), a
        SensorSet, or "none"/None (off)
    actuators : an actuator file's path (hashed) or an ActuatorSet: every closed-loop run of the report
        flies the controllers behind them (None: ideal actuators)
    executor : an open :class:`~mavctl.jobs.Executor` to run on instead of ``workers``/``scheduler``
    """
    (out,) = write_reports([vehicle], specs, [path], fidelities, scenarios, monte_carlo_samples, progress, workers,
                           envelope=envelope, performance_samples=performance_samples, scheduler=scheduler,
                           perturbation=perturbation, seed=seed, command_line=command_line, time_steps=time_steps,
                           sensors=sensors, actuators=actuators, executor=executor)
    return out


def write_reports(vehicles: Sequence[Vehicle | str], specs: Sequence[str] | None = None,
                  paths: Sequence[str | Path | None] | None = None, fidelities: Sequence[str] = FIDELITIES,
                  scenarios: Sequence[Scenario] | str | Path | None = None, monte_carlo_samples: int = 200,
                  progress: bool | None = False, workers: int | None = None, **options: Any) -> list[Path]:
    """:func:`write_report` of several vehicles as ONE job graph on one executor
    (:func:`mavctl.evidence.gather_all`; ``report --all``); ``paths`` one per vehicle (None: the default);
    ``options`` the keywords of :func:`write_report`.  Every output path is checked before any compute."""
    paths = list(paths) if paths is not None else [None] * len(vehicles)
    outs = [report_path(v, p) for v, p in zip(vehicles, paths)]
    options.setdefault("sensors", "default")
    data = gather_all([load_vehicle(v) for v in vehicles], specs, fidelities, scenarios, monte_carlo_samples,
                      progress, workers, **options)
    for d, out, p in zip(data, outs, paths):
        write_atomically(out, lambda tmp, d=d: render(d, tmp, _render_workers(workers)), create_parent=p is None)
    return outs
