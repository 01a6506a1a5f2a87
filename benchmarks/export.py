#!/usr/bin/env python
"""Step time of the exported C controllers against the Python step of the same controller.

For each controller kind (fruit fly; bundled specs ``lqr``, ``pole_placement``, ``mpc``,
``nmpc``; a kind whose export is not available yet is skipped with a note) the script

1. runs the Python controller in a closed loop on the ZOH-discrete fruit-fly plant with the
   actuators' range and rate limits, from φ_b = θ_b = 10° (the inputs saturate in the first
   wingbeats), for ``--steps`` samples, and records the measured states;
2. times, on that same state sequence and in the same run, ``controller.step(x)`` in Python,
   the exported C through ctypes (``mavctl.sil.CController.step``: what software in the loop
   pays) and the C alone: a C program, compiled with the package's flags (``-O2``), that
   calls ``mavctl_step`` on the same states and reads ``clock_gettime`` around each call.

Each timing is the minimum over ``--repeats`` passes per sample (which removes the
preemptions of a shared machine, not its slowness); the table gives median and p99 in µs
and as a share of a fruit-fly wingbeat (1/218 s = 4.6 ms).  The C program's own timer
overhead (two ``clock_gettime`` calls with nothing between) is printed beside it.

Run ``python benchmarks/export.py`` (``--help`` for the options).

Recorded run
------------
``--single``, this 2-vCPU development machine (load average 8.6)::

                                               median µs    p99 µs  med/beat  p99/beat
      lqr (double): Python step                    17.78     18.44    0.388%    0.402%
      lqr (double): C via ctypes                    5.72      6.15    0.125%    0.134%  speed-up over Python 3x
      lqr (double): C alone (-O2)                   0.07      0.07    0.002%    0.002%  speed-up 258x; timer overhead 19 ns included
      lqr (single): Python step                    17.78     18.34    0.388%    0.400%
      lqr (single): C via ctypes                    6.05      6.53    0.132%    0.142%  speed-up over Python 3x
      lqr (single): C alone (-O2)                   0.06      0.07    0.001%    0.001%  speed-up 278x; timer overhead 20 ns included
      pole_placement (double): Python step         17.98     18.49    0.392%    0.403%
      pole_placement (double): C via ctypes         5.64      5.95    0.123%    0.130%  speed-up over Python 3x
      pole_placement (double): C alone (-O2)        0.07      0.08    0.002%    0.002%  speed-up 243x; timer overhead 19 ns included
      mpc: skipped (export of mpc controllers is not yet available (mavctl.export_mpc is missing))
      nmpc: skipped (export of nmpc controllers is not yet available (mavctl.export_nmpc is missing))

With exportmpc's generators (a trial merge of its branch at 4dd4661; ``--kind mpc --kind nmpc``,
load average 12.9)::

      mpc (double): Python step                    54.58    126.07    1.190%    2.748%
      mpc (double): C via ctypes                   22.32     99.22    0.486%    2.163%
      mpc (double): C alone (-O2)                  15.21     89.54    0.332%    1.952%
      nmpc (double): Python step                  656.69   7166.63   14.316%  156.233%
      nmpc (double): C via ctypes                 781.92   1052.51   17.046%   22.945%
      nmpc (double): C alone (-O2)                936.18   1028.21   20.409%   22.415%

The C law itself is ~50 ns (a 4 × 15 matrix-vector product, one sin/cos and the wrap); via
ctypes the call costs ~6 µs, nearly all of it ctypes' argument conversion.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

try:
    import mavctl  # noqa: F401
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavctl import sil  # noqa: E402
from mavctl.controllers import design  # noqa: E402
from mavctl.errors import ExportError  # noqa: E402
from mavctl.export import export_controller  # noqa: E402
from mavctl.plant import build_plant  # noqa: E402
from mavctl.signals import STATE_INDEX  # noqa: E402

WINGBEAT = 1 / 218          # s, fruit fly
KINDS = ("lqr", "pole_placement", "mpc", "nmpc")

TIMER_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "mavctl_controller.h"
#include "states.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(void)
{
    mavctl_real inputs[MAVCTL_NU];
    int k, r;
    double t0, t1, best[N_STATES], empty = 1e9;
    for (k = 0; k < N_STATES; ++k) best[k] = 1e9;
    for (r = 0; r < REPEATS; ++r) {
        mavctl_init();
        for (k = 0; k < N_STATES; ++k) {
            t0 = now();
            mavctl_step(STATES[k], NULL, inputs);
            t1 = now();
            if (t1 - t0 < best[k]) best[k] = t1 - t0;
        }
        for (k = 0; k < 1000; ++k) {
            t0 = now();
            t1 = now();
            if (t1 - t0 < empty) empty = t1 - t0;
        }
    }
    printf("%.12g\n", empty);
    for (k = 0; k < N_STATES; ++k) printf("%.12g\n", best[k]);
    return 0;
}
"""


def closed_loop_states(controller, steps: int) -> np.ndarray:
    """The states the Python controller sees in a saturated closed loop on the discrete plant."""
    plant = controller.plant
    sysd = plant.discrete(dt=controller.sample_time)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    rate = plant.limits.per_beat(controller.sample_time)
    x = np.zeros(12)
    x[STATE_INDEX["phi_b"]] = x[STATE_INDEX["theta_b"]] = np.radians(10)
    u_prev = np.zeros(len(plant.inputs))
    controller.reset()
    states = []
    for _ in range(steps):
        states.append(x.copy())
        u = plant.limits.clip(np.asarray(controller.step(x), dtype=float))
        u = np.clip(u, u_prev - rate, u_prev + rate)
        x, u_prev = Ad @ x + Bd @ u, u
    return np.array(states)


def time_python(law, states: np.ndarray, repeats: int) -> np.ndarray:
    best = np.full(len(states), np.inf)
    for _ in range(repeats):
        law.reset()
        for k, x in enumerate(states):
            t0 = time.perf_counter()
            law.step(x)
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def time_c_alone(directory: Path, states: np.ndarray, repeats: int, precision: str) -> tuple[np.ndarray, float]:
    """Per-step time of mavctl_step in a C program (and its timer overhead) [s]."""
    real = "double" if precision == "double" else "float"
    rows = ",\n".join("{" + ", ".join(repr(float(v)) for v in x) + "}" for x in states)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "states.h").write_text(f"#define N_STATES {len(states)}\n#define REPEATS {repeats}\n"
                                      f"static const {real} STATES[N_STATES][12] = {{\n{rows}\n}};\n")
        (tmp / "timer.c").write_text(TIMER_C)
        objects = sil.compile_objects(directory, tmp, position_independent=False)
        exe = tmp / "timer"
        subprocess.run(["gcc", "-std=c99", "-O2", f"-I{directory}", f"-I{tmp}", str(tmp / "timer.c"),
                        *map(str, objects), "-o", str(exe), *sil.link_arguments(directory)], check=True)
        out = np.array([float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True,
                                                         check=True).stdout.split()])
    return out[1:], float(out[0])


def row(name: str, t: np.ndarray, note: str = "") -> str:
    med, p99 = np.median(t), np.percentile(t, 99)
    return (f"  {name:40} {med * 1e6:9.2f} {p99 * 1e6:9.2f} {med / WINGBEAT:9.3%} {p99 / WINGBEAT:9.3%}  {note}")


def bench_kind(plant, kind: str, steps: int, repeats: int, precision: str, workdir: Path) -> list[str]:
    controller = design(plant, kind)
    out = workdir / f"{kind}_{precision}"
    try:
        export_controller(controller, out, precision=precision)
    except ExportError as exc:
        return [f"  {kind}: skipped ({exc})"]
    c = sil.load(out, controller)
    states = closed_loop_states(controller, steps)
    py = time_python(controller, states, repeats)
    via = time_python(c, states, repeats)
    alone, overhead = time_c_alone(out, states, repeats, precision)
    label = f"{kind} ({precision})"
    return [row(f"{label}: Python step", py),
            row(f"{label}: C via ctypes", via, f"speed-up over Python {np.median(py) / np.median(via):.3g}x"),
            row(f"{label}: C alone (-O2)", alone, f"speed-up {np.median(py) / np.median(alone):.3g}x; timer "
                                                  f"overhead {overhead * 1e9:.0f} ns included")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="closed-loop samples (default 300)")
    ap.add_argument("--repeats", type=int, default=5, help="timed passes; a sample's time is its minimum (default 5)")
    ap.add_argument("--kind", action="append", choices=KINDS, default=None, help="controller kinds (default all)")
    ap.add_argument("--single", action="store_true", help="also time the single-precision export of each kind")
    args = ap.parse_args(argv)
    plant = build_plant("fruit_fly")
    print(f"fruit fly, {args.steps} samples from phi_b = theta_b = 10 deg, min over {args.repeats} passes; "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"  {'':40} {'median µs':>9} {'p99 µs':>9} {'med/beat':>9} {'p99/beat':>9}")
    precisions = ("double", "single") if args.single else ("double",)
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.kind or KINDS:
            for precision in precisions:
                lines = bench_kind(plant, kind, args.steps, args.repeats, precision, Path(tmp))
                print("\n".join(lines), flush=True)
                if "skipped" in lines[0]:
                    break
    return 0


if __name__ == "__main__":
    sys.exit(main())
