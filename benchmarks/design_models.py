#!/usr/bin/env python
"""Which design model: the same spec designed on each design model, judged at the resolved fidelity.

For each vehicle, controller spec and design model (``analytical``: the paper's closed
forms; ``blade-element``: the strip model's exact Jacobian, wing-base translation
included; ``floquet``: the once-per-wingbeat monodromy plant of the periodic hover) the
bundled spec is designed with ``design_model`` replaced and judged where it matters — on
the wingbeat-resolved model, the closest to the real vehicle:

- the worst-direction 1-cosine gust at 20 wingbeats that it survives
  (:func:`mavctl.envelope.envelope`, family ``gust``, resolved fidelity), in U and m/s,
  with the direction and the criterion that fails just beyond;
- the default scenarios' verification (:func:`mavctl.verify.verify`, all three
  fidelities, no margins): runs passed, and how many of the resolved runs passed.

The table ends with the worst case over the vehicles of each controller and model (the
smallest envelope as a fraction of the best model's, per vehicle): the README's "Which
design model" quotes it.  NMPC has no Floquet design (its prediction model is its own);
add it with ``--spec nmpc`` (slow).

Run ``PYTHONPATH=. python benchmarks/design_models.py`` (``--help`` for the options;
``--plant fruit_fly --spec lqr`` for a quick look).  Every line is printed as it is
measured, with its wall-clock time.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

from mavctl.controllers import design_for, load_spec
from mavctl.controllers.spec import DESIGN_MODELS
from mavctl.envelope import envelope
from mavctl.verify import verify
from mavctl.vehicle import bundled_vehicles

#: the bundled specs compared by default (nmpc on request: it is slow)
SPECS = ("lqr", "pole_placement", "mpc")


@dataclasses.dataclass(frozen=True)
class Row:
    """One vehicle × controller × design model: the resolved gust envelope and the verification."""

    vehicle: str
    controller: str
    design_model: str
    gust_U: float
    gust_m_per_s: float
    direction: str
    criterion: str | None
    passed: int
    runs: int
    resolved_passed: int
    resolved_runs: int
    seconds: float


def measure(vehicle: str, spec_name: str, model: str, tolerance: float, workers: int, fidelity: str) -> Row:
    """The envelope and verification of ``spec_name`` designed on ``model`` for ``vehicle``."""
    start = time.perf_counter()
    spec = dataclasses.replace(load_spec(spec_name), design_model=model)
    controller = design_for(vehicle, spec)
    env = envelope(controller, ("gust",), (fidelity,), tolerance=tolerance, workers=workers)
    worst = env.worst("gust", fidelity)
    result = verify(controller, margins=False)
    resolved = [r for r in result.runs if r.fidelity == "resolved"]
    return Row(vehicle, spec_name, model, worst.speed_U, worst.speed_m_per_s, worst.direction, worst.criterion,
               sum(r.passed for r in result.runs), len(result.runs), sum(r.passed for r in resolved), len(resolved),
               time.perf_counter() - start)


def models_for(spec_name: str) -> tuple[str, ...]:
    """The design models a spec can take (NMPC predicts with its own model: no Floquet design)."""
    return tuple(m for m in DESIGN_MODELS if not (m == "floquet" and load_spec(spec_name).type == "nmpc"))


def format_row(r: Row) -> str:
    return (f"| {r.vehicle} | {r.controller} | {r.design_model} | {r.gust_U:.3f} U = {r.gust_m_per_s:.3f} m/s "
            f"({r.direction}, {r.criterion or 'survived the largest size'}) | {r.passed}/{r.runs} "
            f"({r.resolved_passed}/{r.resolved_runs} resolved) | {r.seconds:.0f} s |")


def _share(row: Row, best: dict[tuple[str, str], float]) -> float:
    """The row's envelope as a fraction of the best design model's for its vehicle and controller."""
    top = best[(row.vehicle, row.controller)]
    return row.gust_U / top if top else 1.0


def worst_cases(rows: list[Row]) -> list[str]:
    """Per controller and model: the smallest envelope over the vehicles as a share of the
    vehicle's best model, and the fewest verify passes."""
    best = {}
    for r in rows:
        key = (r.vehicle, r.controller)
        best[key] = max(best.get(key, 0.0), r.gust_U)
    lines = ["", "| controller | design model | worst envelope ÷ best model's (vehicle) | fewest passes (vehicle) |",
             "|---|---|---|---|"]
    for spec in dict.fromkeys(r.controller for r in rows):
        for model in dict.fromkeys(r.design_model for r in rows if r.controller == spec):
            mine = [r for r in rows if r.controller == spec and r.design_model == model]
            share = min(mine, key=lambda r: _share(r, best))
            ratio = _share(share, best)
            fewest = min(mine, key=lambda r: r.passed / r.runs)
            where = "every vehicle" if all(r.passed == fewest.passed for r in mine) else fewest.vehicle
            lines.append(f"| {spec} | {model} | {ratio:.3f} ({share.vehicle}) | {fewest.passed}/{fewest.runs} "
                         f"({where}) |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", action="append", default=None, help="vehicle (repeatable; default all bundled)")
    ap.add_argument("--spec", action="append", default=None, help=f"controller spec (repeatable; default {', '.join(SPECS)})")
    ap.add_argument("--model", action="append", default=None, choices=DESIGN_MODELS,
                    help="design model (repeatable; default all)")
    ap.add_argument("--fidelity", default="resolved", help="fidelity of the envelope (default resolved)")
    ap.add_argument("--tolerance", type=float, default=0.05, help="relative bracket of the envelope (default 0.05)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args()
    print(f"gust envelope: worst of ±x, ±y, ±z at 20 wingbeats, {args.fidelity} fidelity, tolerance {args.tolerance:.0%}; "
          "verify: default scenarios × linear, averaged, resolved", flush=True)
    print("| vehicle | controller | design model | worst gust (20 beats) | verify passes | time |\n|---|---|---|---|---|---|",
          flush=True)
    rows = []
    for vehicle in args.plant or bundled_vehicles():
        for spec in args.spec or SPECS:
            for model in args.model or models_for(spec):
                if model not in models_for(spec):
                    continue
                rows.append(measure(vehicle, spec, model, args.tolerance, args.workers, args.fidelity))
                print(format_row(rows[-1]), flush=True)
    print("\n".join(worst_cases(rows)))


if __name__ == "__main__":
    main()
