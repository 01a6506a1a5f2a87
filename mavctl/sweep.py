"""Design-space sweeps: which design is passively stable, which is cheapest to control.

:func:`run_sweep` evaluates every design of a sweep file (:mod:`mavctl.sweep_spec`): its hover
trim, lift/weight at its own kinematics, each mode's λ and λ/n, the growth rate and time to
double of the unstable modes, controllability (PBH), the LQR cost of the default ``lqr``
spec and the worst-case input use for the default gusts at the linear fidelity, and
optionally the gust envelope (:func:`mavctl.envelope.envelope`).

The analytical method runs the batched model (:mod:`mavctl.batch`, :mod:`mavctl.batch_linear`,
:mod:`mavctl.batch_control`) in fixed chunks of :data:`CHUNK` designs, so the results do not
depend on how many workers share them; the blade-element method builds each design's
strip-model plant (:func:`mavctl.plant.build_plant`) as its own job.  Jobs run in this
process (``workers = 1``), a local process pool, or on a Dask cluster (``scheduler``).
Designs that cannot trim are reported per design (``trim_problem``), never fatal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from . import batch, batch_control, batch_linear
from .controllers.spec import load_spec
from .plant import MIXER
from .errors import ArgumentError, MavctlError
from .scenarios import load_scenarios
from .jobs import Executor
from .signals import METHODS
from .sweep_spec import SweepSpec, sample

#: designs per analytical job (fixed: results independent of the worker count)
CHUNK = 2048
#: the controller spec whose LQR cost and gust response a sweep reports
DEFAULT_SPEC = "lqr"
#: mode numbers, in the table's order
MODES = (1, 2, 3, 4, 5, 6)

#: units of the table's columns (swept parameters: SI, l1 per body length where given so)
UNITS: dict[str, str] = {
    "trim_value": "rad or Hz (the trim variable)", "trim_stroke_offset": "rad", "trim_flap_frequency": "Hz",
    "lift_over_weight": "-", "growth_rate": "1/s", "growth_rate_per_n": "-", "time_to_double": "s",
    **{f"mode{k}_{part}": unit for k in MODES for part, unit in
       (("re", "1/s"), ("im", "1/s"), ("re_per_n", "-"), ("im_per_n", "-"), ("time_to_double", "s"))},
    "unstable_modes": "count", "controllable": "bool", "stabilizable": "bool", "lqr_cost": "-",
    "lqr_spectral_radius": "-", "gust_input_use": "fraction of the input limit", "envelope_gust_U": "U",
}


@dataclass(frozen=True)
class SweepResult:
    """The table of a sweep: ``columns`` maps a column name to a (B,) array, in order.

    spec : SweepSpec;  method : str
    columns : dict[str, ndarray] — the swept parameters first, then :data:`UNITS`' columns
    trim_problem : tuple[str] — per design, why it cannot trim ("" when it can)
    """

    spec: SweepSpec
    method: str
    columns: dict[str, np.ndarray]
    trim_problem: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.trim_problem)

    @property
    def trimmed(self) -> np.ndarray:
        return np.array([not p for p in self.trim_problem])

    def to_dict(self) -> dict[str, Any]:
        """Summary for JSON: counts, the ranges of the main outputs, the untrimmable designs."""
        c = self.columns
        finite = lambda x: x[np.isfinite(x)]  # noqa: E731
        summary = {}
        for name in ("growth_rate", "growth_rate_per_n", "lqr_cost", "gust_input_use"):
            if name in c and finite(c[name]).size:
                summary[name] = {"min": float(finite(c[name]).min()), "max": float(finite(c[name]).max())}
        stable = c["growth_rate"] < 0
        return {"sweep": self.spec.name, "vehicle": self.spec.vehicle.name, "method": self.method,
                "designs": self.size, "trimmed": int(self.trimmed.sum()), "passively_stable": int(stable.sum()),
                "parameters": [p.field for p in self.spec.parameters], "trim_variable": self.spec.trim,
                "summary": summary,
                "untrimmed": [{"design": i, "problem": p} for i, p in enumerate(self.trim_problem) if p][:100]}


def run_sweep(spec: SweepSpec, method: str = "analytical", workers: int = 1, scheduler: str | None = None
              ) -> SweepResult:
    """Evaluate every design of ``spec`` (see the module docstring)."""
    if method not in METHODS:
        raise ArgumentError(f"method {method!r} is not known (allowed: {', '.join(METHODS)})")
    if not isinstance(workers, int) or workers < 1:
        raise ArgumentError(f"sweep: workers must be a whole number >= 1, got {workers!r}")
    if method == "blade-element" and spec.trim == "none":
        raise ArgumentError("sweep: the blade-element method needs a trim (a [[rule]] trim variable other than none)")
    values, designs = sample(spec)
    if method == "analytical":
        jobs = [(spec, designs.with_values(**{k: v[i:i + CHUNK] for k, v in designs.values.items()}))
                for i in range(0, len(designs), CHUNK)]
        parts = _map(_analytical_job, jobs, workers, scheduler)
    else:
        parts = _map(_blade_element_job, [(spec, designs.vehicle(i)) for i in range(len(designs))], workers, scheduler)
    columns: dict[str, np.ndarray] = {}
    for q in spec.parameters:
        columns[q.field + ("_per_body_length" if q.per_body_length else "")] = values[q.field]
    for h in spec.holds:
        columns[h.adjust] = designs.values[h.adjust]
    problems: list[str] = []
    for part in parts:
        problems += part.pop("trim_problem")
    for name in parts[0]:
        columns[name] = np.concatenate([p[name] for p in parts])
    result = SweepResult(spec=spec, method=method, columns=columns, trim_problem=tuple(problems))
    if spec.envelope:
        columns["envelope_gust_U"] = _envelopes(spec, designs, result.trimmed, workers, scheduler)
    return result


# -- jobs ------------------------------------------------------------------------------------

def _map(fn, jobs: list, workers: int, scheduler: str | None) -> list:
    """``fn`` over ``jobs`` in order, on the job graph's executor (:class:`mavctl.jobs.Executor`)."""
    return Executor(workers=workers, scheduler=scheduler, progress=False).map(fn, jobs, desc="sweep")


def _with_trim(spec: SweepSpec, d: batch.Designs) -> batch.Designs:
    return d if spec.trim == "none" else replace(d, base=replace(d.base, trim_variable=spec.trim))


def _analytical_job(job: tuple[SweepSpec, batch.Designs]) -> dict[str, Any]:
    spec, d = job
    d = _with_trim(spec, d)
    res = batch_linear.analyze(d, trim_first=spec.trim != "none")
    at = res.designs
    Bm = batch.control_matrices(at, [MIXER[name] for name in d.base.inputs])
    lift = res.trim.lift_over_weight_untrimmed
    if spec.trim == "none":
        lift = batch.wrench_and_jacobian(d)[0][:, 2] / d.weight
    return _columns(spec, d, at, res.trim.ok, res.trim.value, at.stroke_offset, lift, res.A, Bm,
                    res.modes.eigenvalues, res.modes.all_eigenvalues, list(res.trim.reason))


def _blade_element_job(job) -> dict[str, Any]:
    """One design on its strip model: trim, A (blade-element Jacobian) and B at trim."""
    from .plant import build_plant

    spec, vehicle = job
    d = batch.Designs.from_vehicles([vehicle])
    nan = np.full(1, np.nan)
    try:
        plant = build_plant(replace(vehicle, trim_variable=spec.trim), method="blade-element")
    except MavctlError as exc:
        A, Bm = np.full((1, 12, 12), np.nan), np.full((1, 12, len(vehicle.inputs)), np.nan)
        return _columns(spec, d, d, np.zeros(1, bool), nan, nan, nan, A, Bm, np.full((1, 6), np.nan + 0j),
                        np.full((1, 8), np.nan + 0j), [str(exc).split(": ", 1)[-1]])
    t = plant.trim
    at = d.with_values(flap_frequency=[t.kinematics.flap_frequency],
                       stroke_amplitude=[t.kinematics.left.stroke_amplitude],
                       stroke_offset=[t.kinematics.left.stroke_offset])
    A = plant.A[None]
    m = batch_linear.modes(at, A)
    return _columns(spec, d, at, np.ones(1, bool), np.array([t.value]), at.stroke_offset,
                    np.array([t.lift_over_weight_untrimmed]), A, plant.B[None], m.eigenvalues, m.all_eigenvalues, [""])


def _columns(spec, d, at, ok, value, offset, lift, A, Bm, eig, all_eig, problems) -> dict[str, Any]:
    """The table's columns for one job's designs (``d`` as sampled, ``at`` at trim)."""
    n = at.flap_frequency
    out: dict[str, Any] = {"trim_ok": ok, "trim_value": value, "trim_stroke_offset": np.where(ok, offset, np.nan),
                           "trim_flap_frequency": np.where(ok, n, np.nan), "lift_over_weight": lift}
    eig = np.where(ok[:, None], eig, np.nan)
    growth = np.where(ok, all_eig.real.max(axis=1), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        out.update(growth_rate=growth, growth_rate_per_n=growth / n,
                   time_to_double=np.where(growth > 0, math.log(2) / growth, np.nan))
        for k in MODES:
            lam = eig[:, k - 1]
            out[f"mode{k}_re"], out[f"mode{k}_im"] = lam.real, lam.imag
            out[f"mode{k}_re_per_n"], out[f"mode{k}_im_per_n"] = lam.real / n, lam.imag / n
            out[f"mode{k}_time_to_double"] = np.where(lam.real > 0, math.log(2) / lam.real, np.nan)
        out["unstable_modes"] = np.where(ok, (all_eig.real > 0).sum(axis=1) - _pairs_unstable(all_eig), -1)
    out.update(_control_columns(spec, d, at, ok, A, Bm, eig))
    out["trim_problem"] = problems
    return out


def _pairs_unstable(all_eig: np.ndarray) -> np.ndarray:
    """Unstable complex pairs counted once: the conjugates with Im < 0."""
    return ((all_eig.real > 0) & (all_eig.imag < -1e-12 * np.abs(all_eig))).sum(axis=1)


def _control_columns(spec, d, at, ok, A, Bm, eig) -> dict[str, np.ndarray]:
    n = at.flap_frequency
    size = len(d)
    out = {name: np.full(size, np.nan) for name in ("lqr_cost", "lqr_spectral_radius", "gust_input_use")}
    out["controllable"], out["stabilizable"] = np.zeros(size, bool), np.zeros(size, bool)
    good = ok & np.isfinite(A).all(axis=(1, 2)) & np.isfinite(Bm).all(axis=(1, 2))
    if not good.any():
        return out
    sub = d.with_values(**{k: v[good] for k, v in d.values.items()})
    lo, hi = batch_control.input_ranges(sub, d.base.inputs, n[good])
    scales = batch_control.state_scales(sub, n[good])
    lam = np.where(np.isfinite(eig[good]), eig[good], 0.0)
    c = batch_control.controllability(A[good], Bm[good], scales, hi - lo, lam)
    out["controllable"][good], out["stabilizable"][good] = c.controllable, c.stabilizable
    if spec.lqr:
        control = batch_control.lqr(sub, A[good], Bm[good], load_spec(DEFAULT_SPEC), n[good])
        gusts = [s for s in load_scenarios() if s.kind == "gust"]
        use = batch_control.gust_input_use(sub, control, gusts, np.maximum(np.abs(lo), np.abs(hi)))
        out["lqr_cost"][good], out["lqr_spectral_radius"][good] = control.cost, control.spectral_radius
        out["gust_input_use"][good] = use
    return out


def _envelope_job(job) -> float:
    """The smallest 20-beat gust envelope over the directions, linear fidelity [U]."""
    from .controllers import design_for
    from .envelope import envelope

    vehicle, trim_variable = job
    try:
        controller = design_for(replace(vehicle, trim_variable=trim_variable), DEFAULT_SPEC)
        env = envelope(controller, ["gust"], ["linear"])
    except MavctlError:
        return math.nan
    return float(min(p.speed_U for p in env.points))


def _envelopes(spec: SweepSpec, designs: batch.Designs, trimmed: np.ndarray, workers: int,
               scheduler: str | None) -> np.ndarray:
    if spec.trim == "none":
        return np.full(len(designs), np.nan)
    idx = np.flatnonzero(trimmed)
    values = _map(_envelope_job, [(designs.vehicle(i), spec.trim) for i in idx], workers, scheduler)
    out = np.full(len(designs), np.nan)
    out[idx] = values
    return out


# -- text ------------------------------------------------------------------------------------

def format_sweep(result: SweepResult) -> str:
    """A few lines: what was swept, how many designs trimmed and are passively stable, the
    ranges of the main outputs, the first untrimmable designs."""
    d = result.to_dict()
    rows = [f"sweep {d['sweep']} of {d['vehicle']} ({d['method']}, trim variable {d['trim_variable']}): "
            f"{d['designs']} designs over {', '.join(d['parameters'])}",
            f"  trimmed {d['trimmed']}, passively stable {d['passively_stable']}"]
    for name, s in d["summary"].items():
        rows.append(f"  {name:<20} {s['min']:>10.4g} … {s['max']:<10.4g} [{UNITS.get(name, '-')}]")
    for entry in d["untrimmed"][:5]:
        rows.append(f"  design {entry['design']}: cannot trim: {entry['problem']}")
    if len(d["untrimmed"]) > 5 or d["designs"] - d["trimmed"] > len(d["untrimmed"]):
        rows.append(f"  … {d['designs'] - d['trimmed']} designs cannot trim in all (column trim_problem)")
    return "\n".join(rows)
