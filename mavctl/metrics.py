"""Metrics of a closed-loop run and its verdict against the scenario's criteria.

The *normalised error* of a beat is the largest of the state errors (state minus
reference), each divided by its scale — 0.1 U for velocities, 0.05 rad per wingbeat
for rates, 10° for angles, one wing length R for positions — computed on the
wingbeat-averaged state, so the wingbeat-resolved model's intra-beat ripple does not
count as error.  A run has settled at the first beat after which the normalised error
stays below the scenario's ``settle_tolerance``; its settling time is counted from the
disturbance onset.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .closed_loop import Run
from .plant import Plant
from .scales import noise_scales
from .scenario_kinds import position_error
from .signals import STATE_INDEX

_ATTITUDE = [STATE_INDEX["phi_b"], STATE_INDEX["theta_b"]]


@dataclass(frozen=True)
class Metrics:
    """Per-run metrics (SI unless stated; None where not applicable).

    peak_attitude : largest |φ_b| or |θ_b| [rad]
    peak_position_deviation : largest distance from the commanded position [m]
    settling_beats / settling_time : from the disturbance onset [wingbeats] / [s]
    overshoot : position or heading steps: overshoot beyond the command ÷ the step [-]
    peak_input / rms_input : largest / RMS applied input ÷ its limit, worst input [-]
    peak_command : largest commanded input ÷ its limit [-]
    saturation_fraction : share of beats with any input at a range or rate limit [-]
    final_error : normalised error at the end [-]
    final_position_error : distance from the command at the end [m]
    diverged : bool;  divergence : why and when it diverged (None if it did not)
    fallback_share : share of the controller's samples that fell back from its solver [-]
    fallbacks : those samples per fallback kind (empty for a linear law)
    """

    peak_attitude: float
    peak_position_deviation: float
    settling_beats: float | None
    settling_time: float | None
    overshoot: float | None
    peak_input: float
    rms_input: float
    peak_command: float
    saturation_fraction: float
    final_error: float
    final_position_error: float
    diverged: bool
    divergence: str | None = None
    fallback_share: float = 0.0
    fallbacks: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["peak_attitude_deg"] = math.degrees(self.peak_attitude) if math.isfinite(self.peak_attitude) else None
        return d


@dataclass(frozen=True)
class Verdict:
    """passed : bool; failures : one sentence per failed criterion."""

    passed: bool
    failures: tuple[str, ...]


def normalised_error(run: Run, plant: Plant) -> np.ndarray:
    """Per beat, max_i |x̄_i − ref_i| / scale_i on the wingbeat-averaged state (NaN after
    divergence) [-]; ref is what the scenario settles to (:meth:`Scenario.settle_reference`:
    the beat-mean reference, but under a steady wind the final equilibrium, tilted into it).
    """
    scales = noise_scales(plant.vehicle, plant.flap_frequency)
    ref = run.scenario.settle_reference(0.5 * (run.reference[:-1] + run.reference[1:]), run.x_mean)
    return np.max(np.abs(run.x_mean - ref) / scales, axis=1)


def _settling_beats(run: Run, e: np.ndarray) -> float | None:
    """Beats from the onset after which the normalised error ``e`` stays within tolerance."""
    onset = run.scenario.onset_beat
    if run.diverged or not np.all(np.isfinite(e)):
        return None
    outside = np.nonzero(e[onset:] > run.scenario.criteria.settle_tolerance)[0]
    if len(outside) == 0:
        return 0.0
    return float(outside[-1] + 1) if outside[-1] + 1 < len(e) - onset else None


def compute_metrics(run: Run, plant: Plant) -> Metrics:
    """The :class:`Metrics` of ``run`` on ``plant`` (its scales, limits and beat)."""
    sc = run.scenario
    valid = np.isfinite(run.x).all(axis=1)
    xv = run.x[valid]
    peak_att = float(np.nanmax(np.abs(np.concatenate([xv[:, _ATTITUDE].ravel(),
                                                       run.x_mean[np.isfinite(run.x_mean).all(axis=1)][:, _ATTITUDE].ravel()]))))
    pos_err = position_error(run.x, run.reference)
    after = slice(sc.onset_beat + 1, None)
    deviation = sc.position_deviation(run.x[after], run.reference[after])
    peak_pos = float(np.nanmax(deviation)) if np.isfinite(deviation).any() else math.nan
    e = normalised_error(run, plant)
    settling = _settling_beats(run, e)
    overshoot = sc.overshoot(run.x_mean, run.reference)
    limit = np.maximum(np.abs(plant.limits.lower), np.abs(plant.limits.upper))
    u = run.u[np.isfinite(run.u).all(axis=1)]
    uc = run.u_command[np.isfinite(run.u_command).all(axis=1)]
    peak_in = float(np.max(np.abs(u) / limit)) if len(u) else math.nan
    rms_in = float(np.max(np.sqrt(np.mean((u / limit) ** 2, axis=0)))) if len(u) else math.nan
    peak_cmd = float(np.max(np.abs(uc) / limit)) if len(uc) else math.nan
    steps = int(np.sum(np.isfinite(run.u).all(axis=1)))
    sat = float(np.sum(run.saturated[:steps]) / steps) if steps else 1.0
    last = np.nonzero(np.isfinite(e))[0]
    final = float(e[last[-1]]) if len(last) and not run.diverged else math.inf
    final_pos = float(pos_err[valid][-1]) if not run.diverged else math.inf
    return Metrics(peak_attitude=peak_att, peak_position_deviation=peak_pos, settling_beats=settling,
                   settling_time=None if settling is None else settling * plant.dt, overshoot=overshoot,
                   peak_input=peak_in, rms_input=rms_in, peak_command=peak_cmd, saturation_fraction=sat,
                   final_error=final, final_position_error=final_pos, diverged=run.diverged,
                   divergence=run.divergence, fallback_share=run.fallback_share, fallbacks=dict(run.fallbacks))


def verdict(metrics: Metrics, run: Run) -> Verdict:
    """Pass/fail of ``metrics`` against the criteria of ``run``'s scenario, with the reasons."""
    c = run.scenario.criteria
    fails = []
    if metrics.diverged:
        fails.append(f"diverged ({metrics.divergence or 'attitude passed 90° or the state became non-finite'})")
    if metrics.peak_attitude > c.attitude_limit:
        fails.append(f"peak attitude {math.degrees(metrics.peak_attitude):.1f}° > {math.degrees(c.attitude_limit):.1f}°")
    if c.settle_wingbeats is not None:
        if metrics.settling_beats is None:
            fails.append(f"did not settle (normalised error ≤ {c.settle_tolerance:g}) within the run")
        elif metrics.settling_beats > c.settle_wingbeats:
            fails.append(f"settled after {metrics.settling_beats:.0f} wingbeats > {c.settle_wingbeats:g}")
    if metrics.saturation_fraction > c.max_saturation_fraction:
        fails.append(f"inputs saturated in {metrics.saturation_fraction:.0%} of beats > {c.max_saturation_fraction:.0%}")
    if metrics.peak_command > 1.0 + c.input_excess:
        fails.append(f"commanded input reached {metrics.peak_command:.2f}× its limit > {1 + c.input_excess:.2f}×")
    if metrics.fallback_share > c.max_fallback_share:
        kinds = ", ".join(f"{n} {kind}" for kind, n in metrics.fallbacks.items())
        fails.append(f"the controller fell back in {metrics.fallback_share:.1%} of its samples ({kinds}) > "
                     f"max_fallback_share {c.max_fallback_share:.1%}")
    return Verdict(passed=not fails, failures=tuple(fails))


def fidelity_difference(averaged: Run, resolved: Run, plant: Plant, resolved_baseline: Run | None = None) -> float:
    """Difference of the wingbeat-averaged responses of the averaged and resolved models:
    max over beats of the largest scaled state difference, ÷ the largest scaled response
    of the averaged model [-].

    ``resolved_baseline``: the resolved model's undisturbed closed-loop hover over the same
    beats.  At the averaged model's trim the wingbeat-resolved hover is not exactly at
    rest (it drifts slowly, e.g. climbs, until integral action takes it out); subtracting
    the baseline compares the responses to the scenario alone.
    """
    scales = noise_scales(plant.vehicle, plant.flap_frequency)
    ref = 0.5 * (averaged.reference[:-1] + averaged.reference[1:])
    a = (averaged.x_mean - ref) / scales
    r = (resolved.x_mean - ref) / scales
    if resolved_baseline is not None:
        r = r - resolved_baseline.x_mean / scales
    ok = np.isfinite(a).all(axis=1) & np.isfinite(r).all(axis=1)
    if not ok.any():
        return math.inf
    scale = np.max(np.abs(a[ok]))
    return float(np.max(np.abs(r[ok] - a[ok])) / scale) if scale > 0 else 0.0
