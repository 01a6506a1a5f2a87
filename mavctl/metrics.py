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
from typing import Any, Callable

import numpy as np

from .closed_loop import Run
from .plant import Plant
from .scales import noise_scales
from .scenario_kinds import Criteria, position_error
from .scenario_trajectory import TrajectoryScenario
from .signals import STATE_INDEX

_ATTITUDE = [STATE_INDEX["phi_b"], STATE_INDEX["theta_b"]]
_POSITION = [STATE_INDEX["x"], STATE_INDEX["y"], STATE_INDEX["z"]]


@dataclass(frozen=True)
class Metrics:
    """Per-run metrics (SI unless stated; None where not applicable).  Every metric is
    reported whether or not a criterion checks it; :data:`METRIC_UNITS` gives the units.

    peak_attitude : largest |φ_b| or |θ_b| [rad]
    peak_position_deviation : largest distance from the commanded position [m]
    settling_beats / settling_time : from the disturbance onset [wingbeats] / [s]
    overshoot : position or heading steps: overshoot beyond the command ÷ the step [-]
    peak_input / rms_input : largest / RMS applied input ÷ its limit, worst input [-]
    peak_command : largest commanded input ÷ its limit [-]
    input_rate : largest change of an applied input from one wingbeat to the next (from trim
        before the first) ÷ its rate limit per wingbeat, or ÷ its half range where the
        vehicle gives no rate limit; worst input [-]
    saturation_fraction : share of beats with any input at a range or rate limit [-]
    final_error : normalised error at the end (the steady-state error) [-]
    final_position_error : distance from the command at the end [m]; ``final_position_error_R`` ÷ R [R]
    diverged : bool;  divergence : why and when it diverged (None if it did not)
    fallback_share : share of the controller's samples that fell back from its solver [-]
    fallbacks : those samples per fallback kind (empty for a linear law)
    rms_tracking_error / peak_tracking_error : trajectories: RMS / largest ‖p − p_ref‖ at the beat
        starts of the scored window (:meth:`TrajectoryScenario.tracking_window`) [m]; ``…_R`` ÷ R [R];
        None for the other kinds
    tracking_lag_beats / tracking_lag : trajectories: the time shift of the response behind the
        reference that maximises their cross-correlation over the scored window (:func:`tracking_lag`)
        [wingbeats] / [s]; None for the other kinds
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
    input_rate: float = math.nan
    final_position_error_R: float = math.nan
    rms_tracking_error: float | None = None
    rms_tracking_error_R: float | None = None
    peak_tracking_error: float | None = None
    peak_tracking_error_R: float | None = None
    tracking_lag_beats: float | None = None
    tracking_lag: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["peak_attitude_deg"] = math.degrees(self.peak_attitude) if math.isfinite(self.peak_attitude) else None
        d["units"] = dict(METRIC_UNITS)
        return d


#: the unit of each :class:`Metrics` field (and of its ``to_dict`` keys) — "-" dimensionless
#: (a fraction: 0.2 = 20%), "wingbeats" a count of beats; the JSON convention of every output
METRIC_UNITS: dict[str, str] = {
    "peak_attitude": "rad", "peak_attitude_deg": "deg", "peak_position_deviation": "m",
    "settling_beats": "wingbeats", "settling_time": "s", "overshoot": "-", "peak_input": "-", "rms_input": "-",
    "peak_command": "-", "input_rate": "-", "saturation_fraction": "-", "final_error": "-",
    "final_position_error": "m", "final_position_error_R": "R", "fallback_share": "-", "fallbacks": "samples",
    "rms_tracking_error": "m", "rms_tracking_error_R": "R", "peak_tracking_error": "m", "peak_tracking_error_R": "R",
    "tracking_lag_beats": "wingbeats", "tracking_lag": "s"}


@dataclass(frozen=True)
class Failure:
    """One violated criterion of a verdict.

    criterion : the criterion's key in a scenario file (``overshoot_limit``, ``settle_wingbeats``…),
        or ``diverged``;  value : the run's metric (None: e.g. it never settled);
    limit : the criterion's limit (None where there is none);  unit : of value and limit;
    message : one readable sentence, also ``str(failure)``
    """

    criterion: str
    value: float | None
    limit: float | None
    unit: str
    message: str

    def __str__(self) -> str:
        return self.message

    def to_dict(self) -> dict[str, Any]:
        return {"criterion": self.criterion, "value": self.value, "limit": self.limit, "unit": self.unit,
                "message": self.message}


@dataclass(frozen=True)
class Verdict:
    """passed : bool; failures : one :class:`Failure` per violated criterion."""

    passed: bool
    failures: tuple[Failure, ...]

    @property
    def messages(self) -> tuple[str, ...]:
        """The failures as sentences."""
        return tuple(f.message for f in self.failures)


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


def rate_scale(plant: Plant) -> np.ndarray:
    """(m,) what an input's change in one wingbeat is measured against: its rate limit per beat,
    or its half range where the vehicle gives no (a non-finite) rate limit [SI]."""
    per_beat = plant.limits.per_beat(plant.dt)
    return np.where(np.isfinite(per_beat), per_beat, 0.5 * (plant.limits.upper - plant.limits.lower))


def tracking_lag(reference: np.ndarray, response: np.ndarray) -> float:
    """The shift ℓ [samples] of ``response`` (K, d) behind ``reference`` (K, d) that maximises their
    cross-correlation c(ℓ) = mean_k Σ_axes (r_k − r̄)·(y_{k+ℓ} − ȳ) (means removed, shifts −K/2 … K/2;
    negative: the response leads), refined to a fraction of a sample by the parabola through the
    peak and its neighbours.  Of the local maxima of c at least half its largest value, the one
    nearest ℓ = 0 is taken (a periodic path correlates again one period on): for a periodic path
    this is the phase lag ÷ ω; 0 for a still reference."""
    r = reference - reference.mean(axis=0)
    y = response - response.mean(axis=0)
    K = len(r)
    shifts = np.arange(-(K // 2), K // 2 + 1) if K > 1 else np.zeros(1, dtype=int)
    c = np.array([np.sum(r[:K - s] * y[s:]) / (K - s) if s >= 0 else np.sum(r[-s:] * y[:K + s]) / (K + s)
                  for s in shifts])
    if not np.any(c > 0):
        return 0.0
    padded = np.concatenate([[-np.inf], c, [-np.inf]])
    peaks = np.nonzero((c >= padded[:-2]) & (c >= padded[2:]) & (c >= 0.5 * c.max()))[0]
    i = int(peaks[np.argmin(np.abs(shifts[peaks]))])
    lag = float(shifts[i])
    if 0 < i < len(c) - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        lag += 0.5 * (c[i - 1] - c[i + 1]) / den if den < 0 else 0.0
    return lag


def _tracking(run: Run, plant: Plant) -> dict[str, float | None]:
    """The tracking metrics of a trajectory run (an empty dict for the other kinds)."""
    if not isinstance(run.scenario, TrajectoryScenario):
        return {}
    R, window = plant.vehicle.wing_length, run.scenario.tracking_window()
    x, ref = run.x[window], run.reference[window]
    if run.diverged or not np.isfinite(x).all() or len(x) == 0:
        return dict(rms_tracking_error=math.inf, rms_tracking_error_R=math.inf, peak_tracking_error=math.inf,
                    peak_tracking_error_R=math.inf, tracking_lag_beats=None, tracking_lag=None)
    err = position_error(x, ref)
    rms, peak = float(np.sqrt(np.mean(err ** 2))), float(np.max(err))
    lag = tracking_lag(ref[:, _POSITION], x[:, _POSITION])
    return dict(rms_tracking_error=rms, rms_tracking_error_R=rms / R, peak_tracking_error=peak,
                peak_tracking_error_R=peak / R, tracking_lag_beats=lag, tracking_lag=lag * plant.dt)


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
    rate_in = float(np.max(np.abs(np.diff(np.vstack([np.zeros(u.shape[1]), u]), axis=0)) / rate_scale(plant))) \
        if len(u) else math.nan
    steps = int(np.sum(np.isfinite(run.u).all(axis=1)))
    sat = float(np.sum(run.saturated[:steps]) / steps) if steps else 1.0
    last = np.nonzero(np.isfinite(e))[0]
    final = float(e[last[-1]]) if len(last) and not run.diverged else math.inf
    final_pos = float(pos_err[valid][-1]) if not run.diverged else math.inf
    return Metrics(peak_attitude=peak_att, peak_position_deviation=peak_pos, settling_beats=settling,
                   settling_time=None if settling is None else settling * plant.dt, overshoot=overshoot,
                   peak_input=peak_in, rms_input=rms_in, peak_command=peak_cmd, saturation_fraction=sat,
                   final_error=final, final_position_error=final_pos, diverged=run.diverged,
                   divergence=run.divergence, fallback_share=run.fallback_share, fallbacks=dict(run.fallbacks),
                   input_rate=rate_in, final_position_error_R=final_pos / plant.vehicle.wing_length,
                   **_tracking(run, plant))


#: relative round-off below which a value counts as at, not beyond, its limit
_ROUND_OFF = 1e-9


def _above(criterion: str, value: float | None, limit: float | None, unit: str, what: str,
           shown: Callable[[float], str] = "{:.3g}".format) -> list[Failure]:
    """[the Failure] when ``value`` exceeds ``limit`` by more than round-off (1e-9 of it: an input
    rate-limited to exactly its limit passes); a None limit or value is not checked."""
    if limit is None or value is None or not value > limit + _ROUND_OFF * abs(limit):
        return []
    return [Failure(criterion, float(value), float(limit), unit,
                    f"{what} {shown(value)} > {criterion} {shown(limit)}")]


@dataclass(frozen=True)
class _Check:
    """One criterion of a verdict: its key, the run's value and the limit (None: not checked), the unit,
    what the value is and how it prints.  ``missing``: the message when the value is None but the limit
    is checked (it never settled: a failure);  ``exact``: no round-off allowance, ``message`` the text."""

    criterion: str
    value: float | None
    limit: float | None
    unit: str
    what: str
    shown: Callable[[float], str] = "{:.3g}".format
    missing: str | None = None
    exact: bool = False
    message: str = ""

    def failures(self) -> list[Failure]:
        if self.limit is not None and self.value is None and self.missing is not None:
            return [Failure(self.criterion, None, self.limit, self.unit, self.missing)]
        if self.exact:
            return ([Failure(self.criterion, self.value, self.limit, self.unit, self.message)]
                    if self.value is not None and self.limit is not None and self.value > self.limit else [])
        return _above(self.criterion, self.value, self.limit, self.unit, self.what, self.shown)

    def ratio(self) -> float | None:
        """value ÷ limit (inf: the value is missing, i.e. it never settled; None: not checked or NaN)."""
        if self.limit is None or (self.value is None and self.missing is None):
            return None
        if self.value is None:
            return math.inf
        if math.isnan(self.value):
            return None
        return self.value / self.limit if self.limit != 0 else (math.inf if self.value > 0 else 0.0)


def _settling_checks(m: Metrics, c: Criteria) -> list[_Check]:
    if c.settle_wingbeats is None and c.settle_seconds is None:
        return []
    if m.settling_beats is None:
        key, limit, unit = (("settle_wingbeats", c.settle_wingbeats, "wingbeats") if c.settle_wingbeats is not None
                            else ("settle_seconds", c.settle_seconds, "s"))
        return [_Check(key, None, limit, unit, "settling time",
                       missing=f"did not settle (normalised error ≤ {c.settle_tolerance:g}) within the run")]
    return [_Check("settle_wingbeats", m.settling_beats, c.settle_wingbeats, "wingbeats", "settling time",
                   "{:.0f} wingbeats".format),
            _Check("settle_seconds", m.settling_time, c.settle_seconds, "s", "settling time", "{:.3g} s".format)]


def _checks(m: Metrics, c: Criteria) -> list[_Check]:
    """The verdict's criteria (but divergence), in the order its failures are listed."""
    deg = "{:.1f}°".format
    kinds = ", ".join(f"{n} {kind}" for kind, n in m.fallbacks.items())
    return ([_Check("attitude_limit", m.peak_attitude, c.attitude_limit, "rad", "peak attitude",
                    lambda x: deg(math.degrees(x))),
             _Check("overshoot_limit", m.overshoot, c.overshoot_limit, "-", "overshoot", "{:.1%}".format)]
            + _settling_checks(m, c)
            + ([] if m.diverged else
               [_Check("max_final_error", m.final_error, c.max_final_error, "-", "final normalised error"),
                _Check("max_final_position_error", m.final_position_error_R, c.max_final_position_error, "R",
                       "final position error", "{:.3g} R".format)])
            + [_Check("max_rms_tracking_error", m.rms_tracking_error_R, c.max_rms_tracking_error, "R",
                      "RMS tracking error", "{:.3g} R".format),
               _Check("max_peak_tracking_error", m.peak_tracking_error_R, c.max_peak_tracking_error, "R",
                      "peak tracking error", "{:.3g} R".format),
               _Check("max_peak_input", m.peak_input, c.max_peak_input, "-", "peak input ÷ limit"),
               _Check("max_rms_input", m.rms_input, c.max_rms_input, "-", "RMS input ÷ limit"),
               _Check("max_input_rate", m.input_rate, c.max_input_rate, "-", "input change per beat ÷ rate limit"),
               _Check("max_saturation_fraction", m.saturation_fraction, c.max_saturation_fraction, "-",
                      "share of beats saturated", "{:.0%}".format),
               _Check("input_excess", m.peak_command, 1.0 + c.input_excess, "-", "commanded input ÷ limit",
                      "{:.2f}×".format),
               _Check("max_fallback_share", m.fallback_share, c.max_fallback_share, "-", "fallback share",
                      exact=True, message=f"the controller fell back in {m.fallback_share:.1%} of its samples "
                                          f"({kinds}) > max_fallback_share {c.max_fallback_share:.1%}")])


def verdict(metrics: Metrics, run: Run) -> Verdict:
    """Pass/fail of ``metrics`` against the criteria of ``run``'s scenario: one :class:`Failure`
    per violated criterion, named by its scenario-file key, with the value and the limit."""
    fails: list[Failure] = []
    if metrics.diverged:
        why = metrics.divergence or "attitude passed 90° or the state became non-finite"
        fails.append(Failure("diverged", None, None, "", f"diverged ({why})"))
    for check in _checks(metrics, run.scenario.criteria):
        fails += check.failures()
    return Verdict(passed=not fails, failures=tuple(fails))


def criterion_ratios(metrics: Metrics, run: Run) -> dict[str, float]:
    """Each criterion of the verdict of ``run`` that has a limit and a value: the value ÷ the limit [-]
    (≤ 1 passes, up to the verdict's round-off allowance of 1e-9; for ``input_excess`` the peak command ÷
    (1 + input_excess)); ``inf`` for a run that never settled (key ``settle_wingbeats`` or
    ``settle_seconds``) and for divergence (key ``diverged``).  Keys: the scenario file's criterion keys,
    in the verdict's order.  A guide to how far a run is from its limits; the pass/fail decision is
    :func:`verdict`'s."""
    out = {"diverged": math.inf} if metrics.diverged else {}
    for check in _checks(metrics, run.scenario.criteria):
        r = check.ratio()
        if r is not None:
            out[check.criterion] = r
    return out


def fidelity_difference(averaged: Run, resolved: Run, plant: Plant, resolved_baseline: Run | None = None) -> float:
    """Difference of the wingbeat-averaged responses of the averaged and resolved models:
    max over beats of the largest scaled state difference, ÷ the largest scaled response
    of the averaged model [-].

    ``resolved_baseline``: the resolved model's undisturbed closed-loop hover over the same
    beats or more (its first beats are used: a longer hover's start equals a shorter one's).  At the averaged model's trim the wingbeat-resolved hover is not exactly at
    rest (it drifts slowly, e.g. climbs, until integral action takes it out); subtracting
    the baseline compares the responses to the scenario alone.
    """
    scales = noise_scales(plant.vehicle, plant.flap_frequency)
    ref = 0.5 * (averaged.reference[:-1] + averaged.reference[1:])
    a = (averaged.x_mean - ref) / scales
    r = (resolved.x_mean - ref) / scales
    if resolved_baseline is not None:   # a hover at least as long: its first beats are this run's
        r = r - resolved_baseline.x_mean[:len(r)] / scales
    ok = np.isfinite(a).all(axis=1) & np.isfinite(r).all(axis=1)
    if not ok.any():
        return math.inf
    scale = np.max(np.abs(a[ok]))
    return float(np.max(np.abs(r[ok] - a[ok])) / scale) if scale > 0 else 0.0
