"""PDF design reports: the vehicle, its open-loop dynamics, the controllers and the evidence.

:func:`write_report` gathers everything with the library's own functions
(:func:`mavctl.evidence.gather`: analysis by closed forms and blade element, trim, plant,
each controller's design, verification at the three fidelities, margins and Monte Carlo)
and lays it out with matplotlib on A4 pages (:mod:`mavctl.report_pages`,
:mod:`mavctl.report_controller_pages`): titled, axes labelled with units, page numbers,
and a first page with the verdict.

The output path is checked before any compute; the file is written atomically
(:func:`mavctl._output.write_atomically`: a temporary file beside the target with the
user's umask, then renamed), so a failed or interrupted run leaves nothing half-written.
The default path ``reports/<plant>.pdf`` comes from the PLANT argument (a bundled name or
the file's stem), never from the file's content.  The PDF carries no creation date, so
the same inputs give the same numbers and the same file content.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages

from ._output import report_path, write_atomically
from ._output import default_report_path as default_path  # noqa: F401 - the public name here
from .evidence import ControllerEvidence, ReportData, gather  # noqa: F401 - the report's data, re-exported
from .report_controller_pages import controller_pages
from .report_pages import PAGES
from .scenarios import Scenario
from .signals import FIDELITIES
from .vehicle import Vehicle, load_vehicle


def render(d: ReportData, path: Path) -> int:
    """Lay out the report and write it to ``path`` (not atomic: see :func:`write_report`). Pages written."""
    matplotlib.use("Agg", force=False)
    # pyplot after the backend is chosen: a top-level import would pick an interactive one
    import matplotlib.pyplot as plt

    with matplotlib.rc_context({"pdf.fonttype": 42, "font.size": 9, "axes.titlesize": 10,
                                "svg.hashsalt": "mavctl", "path.simplify": True}):
        figs = [make(plt, d) for make in PAGES]
        for c in d.controllers:
            figs += controller_pages(plt, d, c)
        total = len(figs)
        with PdfPages(path, metadata={"Title": f"mavctl design report: {d.vehicle.name}", "Creator": "mavctl",
                                      "Producer": "mavctl", "CreationDate": None, "ModDate": None}) as pdf:
            for i, fig in enumerate(figs, 1):
                fig.text(0.5, 0.015, f"{d.vehicle.name} — page {i} of {total}", ha="center", fontsize=8,
                         color="0.3")
                pdf.savefig(fig)
                plt.close(fig)
    return total


def write_report(vehicle: Vehicle | str, specs: Sequence[str] | None = None, path: str | Path | None = None,
                 fidelities: Sequence[str] = FIDELITIES, scenarios: Sequence[Scenario] | None = None,
                 monte_carlo_samples: int = 200, progress: bool = False, workers: int | None = None) -> Path:
    """Compute the evidence and write the PDF atomically; returns its path.

    Parameters
    ----------
    vehicle : Vehicle or str — a vehicle, bundled name or path
    specs : controller specs (names or paths); default every bundled spec
    path : output file, whose directory must exist; default ``reports/<plant>.pdf``
        (:func:`default_path`; ``reports/`` is created when missing)
    fidelities, scenarios : as :func:`mavctl.verify.verify`
    monte_carlo_samples : per controller (0: none)
    """
    out = report_path(vehicle, path)
    v = load_vehicle(vehicle)
    data = gather(v, specs, fidelities, scenarios, monte_carlo_samples, progress, workers)
    write_atomically(out, lambda tmp: render(data, tmp), create_parent=path is None)
    return out
