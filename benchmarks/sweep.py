#!/usr/bin/env python
"""Design-space sweeps: batched analytical designs per CPU-second against the per-design loop.

1. ``--designs`` random fruit-fly designs (wing-base height, stroke amplitude, flap
   frequency, mass, wing length) through the batched model — trim, closed forms, hover
   matrices, eigenvalues (:func:`mavctl.batch_linear.analyze`) — against ``--loop`` of them
   through the per-design path, :func:`mavctl.analysis.analyze` at the batch's trimmed
   kinematics (closed forms, A, modes), in the same run: median CPU time of ``--repeat``
   runs, designs per CPU-second and the ratio; the largest relative difference of the
   eigenvalues between the two.
2. The bundled example sweep with its outputs (CSV, PDF), and a 10⁴-design grid of the same
   two parameters with the LQR and gust columns and the PDF: wall and CPU time.

Run ``PYTHONPATH=. python benchmarks/sweep.py`` (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from mavctl import batch, batch_linear
from mavctl.analysis import analyze
from mavctl.sweep import run_sweep
from mavctl.sweep_report import write_outputs
from mavctl.sweep_spec import load_sweep
from mavctl.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "sweeps" / "fruit_fly_hinge_amplitude.toml"


def random_designs(n: int, seed: int = 0) -> batch.Designs:
    v = load_vehicle("fruit_fly")
    rng = np.random.default_rng(seed)
    return batch.Designs.from_vehicle(
        v, wing_base_height=rng.uniform(0.05, 0.4, n) * v.body_length,
        stroke_amplitude=np.radians(rng.uniform(100.0, 170.0, n)),
        flap_frequency=v.flap_frequency * rng.uniform(0.8, 1.25, n), mass=v.mass * rng.uniform(0.7, 1.1, n),
        wing_length=v.wing_length * rng.uniform(0.9, 1.1, n))


def _cpu(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        start = time.process_time()
        out = fn()
        times.append(time.process_time() - start)
    return statistics.median(times), out


def per_design(d: batch.Designs, count: int) -> list:
    return [analyze(d.vehicle(i)) for i in range(count)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=10_000, help="batch size (default 10000)")
    ap.add_argument("--loop", type=int, default=300, help="designs through the per-design loop (default 300)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per median (default 5)")
    ap.add_argument("--grid", type=int, default=100, help="points per axis of the 10⁴-design sweep (default 100)")
    args = ap.parse_args()

    d = random_designs(args.designs)
    t_batch, res = _cpu(lambda: batch_linear.analyze(d), args.repeat)
    trimmed = res.designs
    loop = trimmed.with_values(**{k: v[:args.loop] for k, v in trimmed.values.items()})
    t_loop, per = _cpu(lambda: per_design(loop, args.loop), max(1, args.repeat // 2))
    rate_batch, rate_loop = args.designs / t_batch, args.loop / t_loop
    worst = 0.0
    for i, a in enumerate(per):
        for m in a.modes:
            if m.number is not None:
                worst = max(worst, abs(res.modes.eigenvalues[i, m.number - 1] - m.eigenvalue) / abs(m.eigenvalue))
    print(f"batched (trim + closed forms + A + eigenvalues): {args.designs} designs in {t_batch:.3f} CPU-s "
          f"(median of {args.repeat}) = {rate_batch:,.0f} designs per CPU-second")
    print(f"per-design analyze() loop: {args.loop} designs in {t_loop:.3f} CPU-s = {rate_loop:,.0f} designs per "
          f"CPU-second ({1e3 / rate_loop:.2f} ms each)")
    print(f"ratio: {rate_batch / rate_loop:.0f}x;  largest relative eigenvalue difference {worst:.1e}")

    spec = load_sweep(EXAMPLE)
    big = dataclasses.replace(spec, name="fruit_fly_hinge_amplitude_1e4",
                              parameters=tuple(dataclasses.replace(q, points=args.grid) for q in spec.parameters))
    with tempfile.TemporaryDirectory() as tmp:
        for s in (spec, big):
            wall, cpu = time.perf_counter(), time.process_time()
            result = run_sweep(s)
            files = write_outputs(result, Path(tmp))
            print(f"sweep {s.name}: {result.size} designs with LQR, gust input use, CSV and PDF: "
                  f"{time.perf_counter() - wall:.1f} s wall, {time.process_time() - cpu:.1f} CPU-s "
                  f"({len(files)} files)")


if __name__ == "__main__":
    main()
