"""Drawing a report's pages into a PDF: in this process, or in parallel on every core.

The pages (:func:`page_makers`, in report order) are drawn by matplotlib and written with
``PdfPages``.  Drawing is most of a report's rendering time and each page is independent, so with
``workers > 1`` (and the ``fork`` start method, Linux) the makers are split into contiguous runs
of about equal cost, one per forked child: a child inherits the report's data (nothing is pickled:
the data holds CasADi functions), draws its pages, tells the parent how many it drew, gets back its
first page number and the total (the footers say "page i of N"), writes its own PDF, and the parent
joins the parts with pypdf, in order.  The text of the pages is that of the serial rendering, page
for page (tested); the file identifier is derived from the content, so the same inputs still give
the same bytes.
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import re
import tempfile
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence

import matplotlib

from .report_comparison_pages import comparison_page
from .report_controller_pages import controller_pages
from .report_layout import footer
from .report_pages import PAGES
from .report_scenario_pages import scenarios_page

__all__ = ["RC", "page_makers", "render_pages"]

#: the rc settings every page is drawn with
RC: dict[str, Any] = {"pdf.fonttype": 42, "font.size": 9, "axes.titlesize": 10, "svg.hashsalt": "mavctl",
                      "path.simplify": True, "figure.max_open_warning": 0}

#: relative drawing cost of a maker, for splitting them between workers (a controller's section
#: is several pages of plots and tables; every other maker draws one page)
_CONTROLLER_COST = 5.0

Maker = Callable[[Any], list]


def page_makers(d: Any) -> list[Maker]:
    """The report's page makers in order: each takes pyplot and returns its figures (not yet numbered)."""
    makers: list[Maker] = [lambda plt, make=make: [make(plt, d)] for make in PAGES]
    makers += [lambda plt: [scenarios_page(plt, d)], lambda plt: [comparison_page(plt, d)]]
    makers += [lambda plt, c=c: list(controller_pages(plt, d, c)) for c in d.controllers]
    return makers


def _costs(d: Any) -> list[float]:
    return [1.0] * (len(PAGES) + 2) + [_CONTROLLER_COST] * len(d.controllers)


def _split(costs: Sequence[float], parts: int) -> list[range]:
    """Contiguous runs of the makers, ``parts`` of them (fewer if there are fewer makers), of about equal cost."""
    parts = max(1, min(parts, len(costs)))
    total, out, start, acc = float(sum(costs)), [], 0, 0.0
    for i, c in enumerate(costs):
        acc += c
        left = parts - len(out) - 1               # runs still to start after this one
        if left and (acc >= total * (len(out) + 1) / parts) and len(costs) - (i + 1) >= left:
            out.append(range(start, i + 1))
            start = i + 1
    out.append(range(start, len(costs)))
    return [r for r in out if len(r)]


def _pyplot():
    matplotlib.use("Agg", force=False)
    # pyplot after the backend is chosen: a top-level import would pick an interactive one
    import matplotlib.pyplot as plt

    return plt


def _save(plt, figs: list, path: Path, title: str, vehicle: str, first: int, total: int) -> None:
    from matplotlib.backends.backend_pdf import PdfPages

    with PdfPages(path, metadata={"Title": title, "Creator": "mavctl", "Producer": "mavctl", "CreationDate": None,
                                  "ModDate": None}) as pdf:
        for i, fig in enumerate(figs, first):
            footer(fig, f"{vehicle} — page {i} of {total}")
            pdf.savefig(fig)
            plt.close(fig)


def _title(d: Any) -> str:
    return f"mavctl design report: {d.vehicle.name}"


def _serial(d: Any, path: Path) -> int:
    plt = _pyplot()
    # every page is drawn before the first is written (the footer needs the page count): the
    # figures are closed as they are saved, so matplotlib's many-open-figures warning is moot
    with matplotlib.rc_context(RC):
        figs = [f for make in page_makers(d) for f in make(plt)]
        _save(plt, figs, path, _title(d), d.vehicle.name, 1, len(figs))
    return len(figs)


def _child(conn, inherited: list, d: Any, run: range, path: Path) -> None:
    """In a forked child: draw ``run``'s pages, report their count, get (first page, total), write ``path``.
    ``inherited``: the parent's ends of the pipes, closed here so that the parent closing them ends a wait."""
    for c in inherited:
        c.close()
    try:
        plt = _pyplot()
        with matplotlib.rc_context(RC):
            makers = page_makers(d)
            figs = [f for i in run for f in makers[i](plt)]
            conn.send(("count", len(figs)))
            first, total = conn.recv()
            _save(plt, figs, path, _title(d), d.vehicle.name, first, total)
        conn.send(("done", None))
    except BaseException:  # noqa: BLE001 - the parent re-raises it with the child's traceback
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:   # the parent has gone or given up (another worker failed)
            pass
    finally:
        conn.close()


def _receive(conn, what: str) -> Any:
    kind, value = conn.recv()
    if kind == "error":
        raise RuntimeError(f"drawing report pages failed in a worker:\n{value}")
    if kind != what:  # pragma: no cover - the protocol is fixed
        raise RuntimeError(f"report worker: expected {what!r}, got {kind!r}")
    return value


def _parallel(d: Any, path: Path, runs: list[range]) -> int:
    ctx = mp.get_context("fork")
    with tempfile.TemporaryDirectory(prefix="mavctl-pages-") as tmp:   # not beside the report: a kill leaves nothing there
        parts = [Path(tmp) / f"part{k}.pdf" for k in range(len(runs))]
        pipes, procs = [], []
        try:
            for run, part in zip(runs, parts):
                parent, child = ctx.Pipe()
                pipes.append(parent)
                p = ctx.Process(target=_child, args=(child, list(pipes), d, run, part), daemon=True)
                p.start()
                child.close()
                procs.append(p)
            counts = [_receive(c, "count") for c in pipes]
            total, first = sum(counts), 1
            for c, n in zip(pipes, counts):
                c.send((first, total))
                first += n
            for c in pipes:
                _receive(c, "done")
        finally:
            for c in pipes:   # a worker still waiting for its page numbers (another failed) ends now
                c.close()
            for p in procs:
                p.join(timeout=60)
                if p.is_alive():  # pragma: no cover - a worker that hangs after an error elsewhere
                    p.kill()
        _join(parts, path, _title(d))
    return total


def _join(parts: Sequence[Path], path: Path, title: str) -> None:
    """The parts' pages, in order, in one PDF at ``path``, with the report's metadata and an identifier
    computed from the content (pypdf draws a random one)."""
    from pypdf import PdfReader, PdfWriter

    writer = PdfWriter()
    for part in parts:
        for pg in PdfReader(part).pages:
            writer.add_page(pg)
    writer.add_metadata({"/Title": title, "/Creator": "mavctl", "/Producer": "mavctl"})
    with open(path, "wb") as f:
        writer.write(f)
    data = path.read_bytes()
    ident = re.compile(rb"/ID\s*\[\s*<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>\s*\]")
    m = ident.search(data)
    if m:
        digest = hashlib.md5(data[:m.start()] + data[m.end():]).hexdigest().encode()
        new = (b"/ID[<" + digest[:len(m.group(1))].ljust(len(m.group(1)), b"0") + b"><"
               + digest[:len(m.group(2))].ljust(len(m.group(2)), b"0") + b">]")
        new = new.ljust(m.end() - m.start())    # no longer than the match: padded, so the offsets stay
        path.write_bytes(data[:m.start()] + new + data[m.end():])


def render_pages(d: Any, path: Path, workers: int = 1) -> int:
    """Draw every page of report data ``d`` into the PDF ``path`` (not atomic: see
    :func:`mavctl.report.write_report`) on ``workers`` processes (1: here; more need the fork start
    method, else this process draws them); returns the number of pages."""
    runs = _split(_costs(d), workers)
    if len(runs) <= 1 or "fork" not in mp.get_all_start_methods():
        return _serial(d, path)
    return _parallel(d, path, runs)
