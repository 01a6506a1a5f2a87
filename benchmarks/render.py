#!/usr/bin/env python
"""CPU per page of drawing the report: this tree against a baseline tree, on the same report data.

For each tree (this one, "after", and ``--baseline``, "before": default /work/main, the code
before this work), in the same run and in a child process with ``PYTHONPATH`` set to the tree, the
report data are gathered once (:func:`mavctl.evidence.gather`, fruit fly, the ``--specs``, the
linear fidelity and small campaigns unless told otherwise: the same inputs give both trees the same
data), then the pages are drawn ``--repeats`` times as :func:`mavctl.report_render.render_pages`
draws them on one process (the tree's ``page_makers`` under its ``RC``, footers, ``PdfPages``).  A
page's CPU time (``time.process_time``) is its share of its maker's (a controller's maker draws
several pages) plus its ``savefig``; the script prints, per tree, the median over the repeats of the
median page and of the whole report per page, and a table of every page, before and after.

Run ``PYTHONPATH=. python benchmarks/render.py`` (``--help`` for the options).  Gathering the data
takes ~15 s per tree with the defaults (~80 s with ``--specs lqr,nmpc --fidelities linear,averaged``).

Recorded run
------------
See README.md, "Drawing the report's pages": the numbers of the run quoted there.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def measure(specs: list[str], fidelities: list[str], repeats: int, mc: int, perf: int) -> dict:
    """In this process: gather once, draw every page ``repeats`` times; per page its title and CPU [s] per repeat."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    from mavctl.evidence import gather
    from mavctl.report_layout import footer
    from mavctl.report_render import RC, page_makers

    d = gather("fruit_fly", specs=specs, fidelities=tuple(fidelities), monte_carlo_samples=mc,
               performance_samples=perf, workers=1)
    runs, titles = [], []
    for _ in range(repeats):
        with matplotlib.rc_context(RC), tempfile.TemporaryDirectory() as tmp:
            costs, figs = [], []
            for make in page_makers(d):
                c = time.process_time()
                made = make(plt)
                share = (time.process_time() - c) / len(made)
                costs += [share] * len(made)
                figs += made
            with PdfPages(Path(tmp) / "r.pdf") as pdf:
                for i, fig in enumerate(figs):
                    c = time.process_time()
                    footer(fig, f"{d.vehicle.name} — page {i + 1} of {len(figs)}")
                    pdf.savefig(fig)
                    costs[i] += time.process_time() - c
                    if len(titles) < len(figs):
                        titles.append(fig.texts[0].get_text()[:48])
                    plt.close(fig)
                c = time.process_time()
            costs[-1] += time.process_time() - c  # the PDF's fonts, written as it closes
        runs.append(costs)
    return {"titles": titles, "runs": runs}


def run_tree(tree: Path, args) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    code = (f"import json, sys; sys.path.insert(0, {str(HERE / 'benchmarks')!r}); import render; "
            f"print(json.dumps(render.measure({args.specs.split(',')!r}, {args.fidelities.split(',')!r}, "
            f"{args.repeats}, {args.monte_carlo_samples}, {args.performance_samples})))")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tree)
    if res.returncode != 0:
        raise SystemExit(f"{tree}: {res.stderr.strip().splitlines()[-1] if res.stderr.strip() else res.returncode}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="/work/main", help="tree to compare against (PYTHONPATH)")
    ap.add_argument("--specs", default="lqr,pole_placement", help="comma-separated controller specs")
    ap.add_argument("--fidelities", default="linear", help="comma-separated fidelities")
    ap.add_argument("--repeats", type=int, default=3, help="times every page is drawn per tree")
    ap.add_argument("--monte-carlo-samples", type=int, default=10)
    ap.add_argument("--performance-samples", type=int, default=2)
    args = ap.parse_args(argv)
    trees = {"before": Path(args.baseline), "after": HERE}
    results = {label: run_tree(tree, args) for label, tree in trees.items()}
    print(f"CPU per page of drawing the report [s], median over {args.repeats} repeats (fruit fly, specs "
          f"{args.specs}, fidelities {args.fidelities}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} "
          f"cores, a shared machine)")
    summary = {}
    for label, r in results.items():
        pages = list(zip(*r["runs"]))   # per page, its CPU in each repeat
        med_page = _median([_median(list(run)) for run in r["runs"]])
        per_page = _median([sum(run) / len(run) for run in r["runs"]])
        summary[label] = (len(pages), med_page, per_page, [_median(list(p)) for p in pages])
        print(f"{label:7s} {len(pages):3d} pages: median page {med_page:.3f}, whole report {per_page:.3f} per page "
              f"({per_page * len(pages):.2f} s)")
    b, a = summary["before"], summary["after"]
    print(f"after / before: median page {a[1] / b[1]:.2f}, whole report {a[2] / b[2]:.2f}")
    if b[0] == a[0]:
        print(f"\n{'page':50s} {'before':>7s} {'after':>7s}")
        for title, x, y in zip(results["after"]["titles"], b[3], a[3]):
            print(f"{title:50s} {x:7.3f} {y:7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
