"""PDF design reports: the vehicle, its open-loop dynamics, the controllers and the evidence.

:func:`write_report` gathers everything with the library's own functions
(:func:`mavctl.evidence.gather`: analysis by closed forms and blade element, trim, plant,
each controller's design, verification at the three fidelities, margins and Monte Carlo)
and lays it out with matplotlib on A4 pages (:mod:`mavctl.report_pages`,
:mod:`mavctl.report_controller_pages`): titled, axes labelled with units, page numbers,
and a first page with the verdict.

The file is written atomically (to a temporary file beside the target, then renamed), so
a failed run leaves nothing half-written; the PDF carries no creation date, so the same
inputs give the same numbers and the same file content.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages

from .errors import ArgumentError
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


def default_path(vehicle: Vehicle) -> Path:
    return Path("reports") / f"{vehicle.name}.pdf"


def write_report(vehicle: Vehicle | str, specs: Sequence[str] | None = None, path: str | Path | None = None,
                 fidelities: Sequence[str] = FIDELITIES, scenarios: Sequence[Scenario] | None = None,
                 monte_carlo_samples: int = 200, progress: bool = False, workers: int | None = None) -> Path:
    """Compute the evidence and write the PDF atomically; returns its path.

    Parameters
    ----------
    vehicle : Vehicle or str — a vehicle, bundled name or path
    specs : controller specs (names or paths); default every bundled spec
    path : output file; default ``reports/<vehicle>.pdf``
    fidelities, scenarios : as :func:`mavctl.verify.verify`
    monte_carlo_samples : per controller (0: none)
    """
    v = load_vehicle(vehicle)
    out = Path(path) if path is not None else default_path(v)
    if out.suffix.lower() != ".pdf":
        raise ArgumentError(f"{out}: the report is a PDF; give a path ending in .pdf")
    data = gather(v, specs, fidelities, scenarios, monte_carlo_samples, progress, workers)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        render(data, Path(tmp))
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
