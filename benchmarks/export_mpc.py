#!/usr/bin/env python
"""Step time of the exported MPC and NMPC (C, through ctypes) against the Python laws, fruit fly.

Each law runs in the closed loop of ``mavctl.closed_loop.simulate`` (linear fidelity) over the
default scenarios ``mode2_pitch_oscillation`` (saturating start) and ``gust_side``; the Python
law drives the loop and the C law (built with gcc -O2 by tests/c_support.py, the harness of
the tests) is stepped beside it on the same states.  Per sample it records the wall-clock time of
``controller.step`` and of the C ``mavctl_step`` call (``time.perf_counter_ns``; the C figure
includes the ctypes call, whose own cost — a call of ``mavctl_spec_hash`` — is printed too).
Each configuration runs ``--repeats`` times; a sample's time is its minimum over the repeats
(removes the preemptions of a shared machine).  Prints median and p99 in µs.

NMPC: the Python law of the bundled spec (sqpmethod + HPIPM, real-time iteration) and the same
design with qrqp, the QP solver the C exports (``mavctl.export_nmpc``).

Run ``python benchmarks/export_mpc.py`` (``--help``).

Recorded run
------------
Default options, the development machine (2 vCPUs shared, load average ≈ 8)::

    law                                             median       p99
    MPC (OSQP), Python step                           72.5     339.6
    MPC (OSQP), C step (ctypes)                       27.7     319.2
    NMPC (Python: HPIPM; C: qrqp), Python step       682.3     980.8
    NMPC (Python: HPIPM; C: qrqp), C step (ctypes)   849.1    2008.1
    NMPC (Python: qrqp; C: qrqp), Python step       1247.0    5350.9
    NMPC (Python: qrqp; C: qrqp), C step (ctypes)    835.3    1146.6
    ctypes call overhead (mavctl_spec_hash)            0.2       0.3

MPC: the C step is 2.6× faster at the median (the Python wrapper's cost is gone; the p99 is
the ADMM iterations of the saturated transient, the same in both).  NMPC: the C qrqp step is
1.5× faster than Python with qrqp and 1.2× slower than Python with HPIPM (a Riccati interior
point on the stage structure against qrqp's active set on the whole KKT system): the price of
a self-contained exported QP solver; about 18% of a fruit-fly wingbeat (4.6 ms).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from c_support import CLaw, build  # noqa: E402

from mavctl.closed_loop import simulate  # noqa: E402
from mavctl.controllers import design  # noqa: E402
from mavctl.controllers.spec import load_spec  # noqa: E402
from mavctl.export_mpc import mpc_sources  # noqa: E402
from mavctl.export_nmpc import nmpc_sources  # noqa: E402
from mavctl.plant import build_plant  # noqa: E402
from mavctl.scenarios import load_scenarios  # noqa: E402

SCENARIOS = ("mode2_pitch_oscillation", "gust_side")


class Timed:
    """The Python law in the loop, the C law beside it; per-sample times [ns]."""

    def __init__(self, controller, law):
        self.controller, self.law = controller, law
        self.inputs, self.dt, self.plant, self.name = controller.inputs, controller.dt, controller.plant, controller.name
        self.python, self.c = [], []

    def reset(self):
        self.controller.reset()
        self.law.reset()
        self.python, self.c = [], []

    def step(self, x, reference=None):
        t0 = time.perf_counter_ns()
        u = self.controller.step(x, reference)
        t1 = time.perf_counter_ns()
        self.law.step(x, reference)
        t2 = time.perf_counter_ns()
        self.python.append(t1 - t0)
        self.c.append(t2 - t1)
        return u


def measure(controller, law, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    scenarios = [s for s in load_scenarios() if s.name in SCENARIOS]
    python, c = [], []
    for scenario in scenarios:
        runs = []
        for _ in range(repeats):
            timed = Timed(controller, law)
            simulate(timed, scenario, "linear")
            runs.append((timed.python, timed.c))
        python.append(np.min([r[0] for r in runs], axis=0))
        c.append(np.min([r[1] for r in runs], axis=0))
    return np.concatenate(python) / 1e3, np.concatenate(c) / 1e3


def row(name: str, t: np.ndarray) -> str:
    return f"{name:44s} {np.median(t):9.1f} {np.percentile(t, 99):9.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    plant = build_plant("fruit_fly")
    spec = load_spec("nmpc")
    laws = {"MPC (OSQP)": (design(plant, "mpc"), mpc_sources),
            "NMPC (Python: HPIPM; C: qrqp)": (design(plant, spec), nmpc_sources),
            "NMPC (Python: qrqp; C: qrqp)": (design(plant, dataclasses.replace(
                spec, nmpc=dataclasses.replace(spec.nmpc, qpsol="qrqp"))), None)}
    print(f"load average {os.getloadavg()[0]:.1f}; µs per sample, min over {args.repeats} repeats")
    print(f"{'law':44s} {'median':>9s} {'p99':>9s}")
    built = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (controller, sources) in laws.items():
            kind = controller.kind
            if kind not in built:
                built[kind] = CLaw(build(sources(controller), Path(tmp) / kind), len(plant.inputs))
            law = built[kind]
            python, c = measure(controller, law, args.repeats)
            print(row(f"{name}, Python step", python))
            print(row(f"{name}, C step (ctypes)", c))
        law = next(iter(built.values()))
        calls = []
        for _ in range(2000):
            t0 = time.perf_counter_ns()
            law.lib.mavctl_spec_hash()
            calls.append(time.perf_counter_ns() - t0)
        print(row("ctypes call overhead (mavctl_spec_hash)", np.array(calls) / 1e3))


if __name__ == "__main__":
    main()
