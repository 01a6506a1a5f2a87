#!/usr/bin/env python
"""Wall and CPU time of the main job, per phase, with the startup and per-beat costs.

For each tree (this one, "after", and ``--baseline``, "before": default /work/main, the
code before the speed work), in the same run and in child processes with ``PYTHONPATH``
set to the tree:

1. ``mavctl report fruit_fly`` with ``--workers 1`` (serial) and ``--workers 2`` (the job graph on a
   pool of 2) on this tree, the speed-up ratio, and per phase of the graph (designs and submission;
   this process's own work and the collection; rendering) the wall, the CPU of the whole process
   tree (this process and its live pool workers) and their ratio, the busy cores;
2. ``mavctl report fruit_fly`` and ``mavctl report --all`` (``mavctl.cli.main`` in the
   child, output to a temporary directory), with wall and CPU time per phase — the
   functions of the pipeline wrapped wherever they are referenced: closed-loop simulation
   (``simulate``), controller design (``design_for``), loop margins, frequency evidence, the
   Monte Carlo, PDF pages (``Figure.savefig``), the imports, and the rest — and the mean
   number of busy cores: the CPU time of the child and everything it waited for (pool
   workers), over the wall time;
3. the startup: median wall time of 5 runs each of ``mavctl --help`` and of a bad-input
   error (``mavctl verify /no/such/file lqr``, exit 2), through the console entry
   (``python -m mavctl``: the supervised child process included);
4. the averaged against the resolved model per beat (:mod:`benchmarks.averaged`, fruit fly).

The machine is shared: its load average is printed with the tables.  Run
``python benchmarks/report.py`` (``--help``; ``--skip-all`` leaves out ``report --all``,
``--all-trees after`` runs it on this tree only).

Recorded run
------------
``--baseline`` = the speed branch's base (d87b6d6), the 2-core machine shared with other
jobs (load average 2.1–2.7 during the run), wall [s] / CPU [s]::

                                      before            after
    mavctl --help                      0.25 / 0.25       0.21 / 0.21
    verify /no/such/file lqr (exit 2)  1.96 / 1.87       0.26 / 0.25
    averaged ÷ resolved, per beat      375 ÷ 260 µs      159 ÷ 201 µs (fruit fly, CPU)
    report fruit_fly                   38.0 / 39.0       36.0 / 35.4   (simulate 25.2 → 21.8 CPU-s)
    report --all                      194.2 / 168.1     123.1 / 123.4  (simulate 109.4 → 84.9 CPU-s)

Mean busy cores stay at ~1: the job graph (several cores) is not part of this branch.

The job graph (branch ``graph``, 2026-12-15 13:21-13:47 UTC; ``--baseline`` = its base 42141d3;
the 2-core machine shared with ~6 other helpers, load average 3.0-3.8 for most of the run, 1.5
at the end; wall [s] / CPU [s] of the process tree).  "after" reports also run the new
output-feedback runs (``--sensors default``: 4 controllers × 12 scenarios × 2 fidelities more)::

                                          before            after
    verify /no/such/file lqr (exit 2)     0.27 / 0.26       0.31 / 0.29
    report fruit_fly --workers 1            -               287.2 / 241.2  (busy cores 0.84)
    report fruit_fly --workers 2            -               247.1 / 234.1  (speed-up 1.16x; load ≈ 3.3)
    report fruit_fly (default workers)    203.2 / 212.8     230.2 / 241.0  (busy cores 1.05, load ≈ 3.5)
    report --all                            -               473.1 / 843.3  (busy cores 1.78; 1.90 in the graph)

On a loaded machine the pool cannot get two cores (busy cores ≈ 1 in every report run above);
``report --all`` ran when the load fell and kept 1.90 cores busy through its graph.  (The
"graph (simulation phase)" row of that run counted only live workers; the script now adds the
ended ones.)

The guided envelope search, the direct NMPC iteration, the 7-node averaged fidelity and the
cheaper tables (2026-12-15 17:21-17:35 UTC; ``--baseline`` = fee7046, the same report content
before them; ``--all-trees after``; the machine idle, load 0.6 at the start), wall [s] / CPU [s]
of the process tree::

                                          before            after
    mavctl --help                         0.34 / 0.51       0.37 / 0.53
    verify /no/such/file lqr (exit 2)     0.41 / 0.57       0.42 / 0.58
    averaged ÷ resolved, per beat         84 ÷ 122 µs       52 ÷ 121 µs (fruit fly, CPU; 0.69 → 0.43)
    report fruit_fly --workers 1            -               149.7 / 156.0  (busy cores 1.04)
    report fruit_fly --workers 2            -                84.0 / 163.3  (speed-up 1.78x)
    report fruit_fly (default workers)    135.7 / 266.1      86.2 / 167.8  (busy cores 1.95)
    report --all                            -               323.6 / 638.1  (busy cores 1.97)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

#: phase name -> (module, attribute) of the functions timed; each is wrapped in every mavctl
#: module that holds a reference to it
PHASES = {
    "simulate": ("mavctl.closed_loop", "simulate"),
    "design": ("mavctl.controllers", "design_for"),
    "margins": ("mavctl.robustness", "loop_margins"),
    "frequency": ("mavctl.frequency", "frequency_evidence"),
    "monte_carlo": ("mavctl.robustness", "monte_carlo"),
}

CHILD = r"""
import atexit, importlib, json, os, sys, time
t0, c0 = time.perf_counter(), time.process_time()
totals = {}
def wrap(name, f):
    def timed(*a, **k):
        w, c = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            t = totals.setdefault(name, [0.0, 0.0, 0])
            t[0] += time.perf_counter() - w; t[1] += time.process_time() - c; t[2] += 1
    return timed
import mavctl.report, mavctl.cli
totals["imports"] = [time.perf_counter() - t0, time.process_time() - c0, 1]
for name, (mod, attr) in PHASES.items():
    try:
        f = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError):
        continue
    w = wrap(name, f)
    for m in [m for k, m in list(sys.modules.items()) if k.startswith("mavctl") and m is not None]:
        for key, value in list(vars(m).items()):
            if value is f:
                setattr(m, key, w)
from matplotlib.figure import Figure
Figure.savefig = wrap("pdf_pages", Figure.savefig)
# the job graph's phases (this tree only): wall and CPU of the whole process tree (this process,
# its live pool workers read from /proc by psutil, and the workers that have ended) over the calls
def tree_cpu():
    import resource
    r = resource.getrusage(resource.RUSAGE_CHILDREN)   # workers already ended (and waited for)
    try:
        import psutil
    except ImportError:
        return time.process_time() + r.ru_utime + r.ru_stime
    me = psutil.Process()
    total = sum(me.cpu_times()[:2]) + r.ru_utime + r.ru_stime
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.Error:
            pass
    return total
windows = {}
def window(name, f):
    def timed(*a, **k):
        w, c = time.perf_counter(), tree_cpu()
        try:
            return f(*a, **k)
        finally:
            t = windows.setdefault(name, [0.0, 0.0, 0])
            t[0] += time.perf_counter() - w; t[1] += tree_cpu() - c; t[2] += 1
    return timed
try:
    import mavctl.evidence as ev, mavctl.report as rp
    if hasattr(ev, "gather_all"):
        ev._submit = window("graph: designs + submit", ev._submit)
        ev._finish = window("graph: main work + collect", ev._finish)
        ev.gather_all = window("graph (simulation phase)", ev.gather_all)
        rp.gather_all = ev.gather_all
        rp.render = window("render", rp.render)
except ImportError:
    pass
def dump():
    totals["total"] = [time.perf_counter() - t0, time.process_time() - c0, 1]
    totals["windows"] = windows
    with open(os.environ["MAVCTL_BENCH_OUT"], "w") as fh:
        json.dump(totals, fh)
atexit.register(dump)
from mavctl.cli import main
sys.exit(main(ARGV))
"""


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_report(tree: Path, argv: list[str], workdir: Path) -> dict:
    """One report command in a child process: phases {name: [wall, cpu, calls]}, wall, cpu."""
    out = workdir / "phases.json"
    env = {**os.environ, "PYTHONPATH": str(tree), "MAVCTL_BENCH_OUT": str(out)}
    code = CHILD.replace("PHASES.items()", repr(PHASES) + ".items()").replace("ARGV", repr(argv))
    cpu0, wall0 = _children_cpu(), time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], env=env, cwd=workdir, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - wall0, _children_cpu() - cpu0
    if res.returncode not in (0, 1):
        raise SystemExit(f"{tree}: mavctl {' '.join(argv)} exited {res.returncode}: {res.stderr.strip()[-500:]}")
    return {"phases": json.loads(out.read_text()), "wall": wall, "cpu": cpu}


def startup(tree: Path, argv: list[str], runs: int = 5) -> tuple[float, float, int]:
    """Median wall and CPU time [s] of ``python -m mavctl ARGV`` (run outside any tree) and its
    exit status."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    times, cpus, code = [], [], None
    with tempfile.TemporaryDirectory() as cwd:  # `python -m` puts the cwd first on sys.path
        for _ in range(runs):
            t, c = time.perf_counter(), _children_cpu()
            res = subprocess.run([sys.executable, "-m", "mavctl", *argv], env=env, capture_output=True, cwd=cwd)
            times.append(time.perf_counter() - t)
            cpus.append(_children_cpu() - c)
            code = res.returncode
    return statistics.median(times), statistics.median(cpus), code


def print_report(label: str, tree_label: str, r: dict) -> None:
    wall, cpu = r["wall"], r["cpu"]
    print(f"\n{label} [{tree_label}]: {wall:.1f} s wall, {cpu:.1f} CPU-s, mean busy cores {cpu / wall:.2f}")
    phases = dict(r["phases"])
    windows = phases.pop("windows", {})
    timed = sum(v[0] for k, v in phases.items() if k not in ("total", "imports"))
    rows = [(k, v) for k, v in phases.items() if k != "total"]
    rest = phases["total"][0] - phases["imports"][0] - timed
    print(f"  {'phase':12s} {'wall s':>8s} {'CPU s':>8s} {'calls':>6s}")
    for k, (w, c, n) in sorted(rows, key=lambda kv: -kv[1][0]):
        print(f"  {k:12s} {w:8.1f} {c:8.1f} {n:6d}")
    print(f"  {'rest':12s} {rest:8.1f}")
    if windows:
        print("  per phase, whole process tree (this process + pool workers):")
        print(f"  {'phase':30s} {'wall s':>8s} {'CPU s':>8s} {'busy cores':>10s}")
        for k, (w, c, _n) in windows.items():
            print(f"  {k:30s} {w:8.1f} {c:8.1f} {c / w if w else 0:10.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="/work/main", help="the tree before (PYTHONPATH)")
    ap.add_argument("--skip-all", action="store_true", help="leave out `mavctl report --all`")
    ap.add_argument("--all-trees", choices=("both", "after"), default="both",
                    help="trees that run `report --all` (default both)")
    args = ap.parse_args(argv)
    trees = {"before": Path(args.baseline), "after": HERE}
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start (shared)")

    print("\nstartup, median of 5 (python -m mavctl …; wall s, CPU s):")
    for label, tree in trees.items():
        h, hc, _ = startup(tree, ["--help"])
        e, ec, code = startup(tree, ["verify", "/no/such/file", "lqr"])
        print(f"  {label:7s} --help {h:.2f} s ({hc:.2f} CPU-s)   bad input (exit {code}) {e:.2f} s ({ec:.2f} CPU-s)")

    sys.path.insert(0, str(HERE / "benchmarks"))
    import averaged

    print("\naveraged vs resolved, fruit fly, one-beat map (CPU µs per beat):")
    for label, tree in trees.items():
        m = averaged.run_tree(tree, ["fruit_fly"], 5, 100)
        a, r = m["fruit_fly/averaged"]["cpu"], m["fruit_fly/resolved"]["cpu"]
        print(f"  {label:7s} averaged {a * 1e6:.0f} µs, resolved {r * 1e6:.0f} µs, ratio {a / r:.2f}")

    print("\njob graph against a serial run of the same report (this tree):")
    graph = {}
    for w in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            graph[w] = run_report(HERE, ["report", "fruit_fly", "-o", "fruit_fly.pdf", "--quiet", "--workers", str(w)],
                                  Path(tmp))
        print_report(f"mavctl report fruit_fly --workers {w}", "after", graph[w])
    print(f"\n  speed-up, job graph (2 workers) over serial (1): {graph[1]['wall'] / graph[2]['wall']:.2f}x wall")

    jobs = [("mavctl report fruit_fly", ["report", "fruit_fly", "-o", "fruit_fly.pdf", "--quiet"], list(trees))]
    if not args.skip_all:
        jobs.append(("mavctl report --all", ["report", "--all", "--quiet"],
                     list(trees) if args.all_trees == "both" else ["after"]))
    for title, cmd, labels in jobs:
        for label in labels:
            with tempfile.TemporaryDirectory() as tmp:
                print_report(title, label, run_report(trees[label], cmd, Path(tmp)))
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
