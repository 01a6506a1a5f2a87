"""The controller interface shared by every synthesis method, and what they share.

A controller maps the state perturbation from trim (12 states, conventions §5) and an
optional reference state to the input perturbations (the plant's inputs), once per
sample (:class:`ControlLaw`).  What was designed — gain, closed-loop poles, spec — is a
frozen :class:`Design`; a :class:`Controller` holds one design plus its runtime state
(integrators, warm starts, the previous input), which :meth:`Controller.reset` clears.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import control
import numpy as np

from ..errors import ArgumentError
from ..floquet import floquet_plant
from ..frames import to_heading_frame, wrap_angle
from ..plant import Plant
from ..scales import state_scales
from ..signals import STATES
from .spec import ControllerSpec

#: States whose error is integrated with integral action.
INTEGRATED: tuple[str, ...] = ("x", "y", "z")
_INTEGRATED_INDEX = np.array([STATES.index(s) for s in INTEGRATED])
_IX, _IY, _IPSI = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")

#: the largest |state| (and |reference|) a controller takes, in multiples of each state's scale
#: (:func:`mavctl.scales.state_scales`: U, n, 1 rad, R): far beyond any flight, well inside what the
#: solvers' arithmetic carries (OSQP's infinity is 1e30); the closed loop calls a run that passes it diverged
STATE_LIMIT: float = 1e6


def _within_limit(x: np.ndarray, scales: np.ndarray) -> bool:
    """Every entry of ``x`` (a state, or rows of states) finite and within :data:`STATE_LIMIT` ×
    ``scales``: one comparison (NaN compares False)."""
    return bool((np.abs(x) <= STATE_LIMIT * scales).all())


def state_problem(x: np.ndarray, scales: np.ndarray) -> str | None:
    """Why the 12-state ``x`` [SI] is not one a controller can take — a non-finite entry, or one
    beyond :data:`STATE_LIMIT` × ``scales`` — or None."""
    x = np.asarray(x, dtype=float)
    if _within_limit(x, scales):
        return None
    bad = ~np.isfinite(x)
    if bad.any():
        i = int(np.argmax(bad))
        return f"{STATES[i]} = {float(x[i])} is not finite"
    i = int(np.argmax(np.abs(x) > STATE_LIMIT * scales))   # finite, so one is beyond the limit
    return f"{STATES[i]} = {x[i]:.3g} is beyond {STATE_LIMIT:g} × its scale ({scales[i]:.3g})"


@runtime_checkable
class ControlLaw(Protocol):
    """What the closed loop runs: ``step`` once every ``dt`` (None: once per wingbeat of the plant).

    inputs : the plant inputs ``step`` returns perturbations of
    dt : how often ``step`` runs [s]; None: once per wingbeat of the plant it runs on

    Optional, not part of the protocol (a law without it runs unchanged): ``preview_samples`` — an
    int N > 0 makes the closed loop call ``step(x, reference, preview=…)`` with the reference at the
    law's next N samples, an (N, 12) array [SI] (:mod:`mavctl.closed_loop`); MPC and NMPC have it.
    """

    inputs: tuple[str, ...]
    dt: float | None

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations [SI] for the 12-state perturbation ``x`` [SI] (and reference state)."""

    def reset(self) -> None:
        """Clear the runtime state."""


def bryson_weights(plant: Plant, spec: ControllerSpec, integral: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal Q and R by Bryson's rule from the spec's allowed excursions (scaled by the vehicle).

    Q_ii = 1 / (largest allowed x_i)², R_jj = 1 / (largest allowed u_j)².  With integral
    action, Q gains three entries for the integrated x, y, z errors.
    """
    w = spec.weights
    fraction = np.array([w.velocity] * 3 + [w.rate] * 3 + [w.attitude] * 2 + [w.heading] + [w.position] * 3)
    xmax = fraction * state_scales(plant.vehicle, plant.flap_frequency)
    q = list(1.0 / xmax ** 2)
    if spec.integral_action if integral is None else integral:
        q += [1.0 / (w.position_integral * plant.vehicle.wing_length / plant.flap_frequency) ** 2] * len(INTEGRATED)
    half_range = 0.5 * (plant.limits.upper - plant.limits.lower)
    r = 1.0 / (w.input * half_range) ** 2
    return np.diag(q), np.diag(r)


def linear_design_model(plant: Plant, dt: float | None, integral: bool) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(A, B, dt) of a linear design: the plant continuous (dt None) or ZOH-discrete at ``dt`` [s],
    with the x, y, z integrators appended when ``integral``."""
    if dt is None:
        A, B = plant.A, plant.B
    else:
        sysd = plant.discrete(dt=dt)
        A, B = np.asarray(sysd.A), np.asarray(sysd.B)
    if integral:
        A, B = augment_with_integrators(A, B, dt)
    return A, B, dt


def floquet_design_model(plant: Plant, integral: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """(Φ, Γ, dt) of a ``design_model = "floquet"`` design: the once-per-wingbeat plant of the
    resolved model about its periodic hover (:func:`mavctl.floquet.floquet_plant`, the resolved
    fidelity's steps per beat; kept with the plant), with the x, y, z integrators appended when
    ``integral``.  dt is the plant's wingbeat (the controller's sample time; with a
    flap-frequency trim the periodic trim's beat differs from it by the trim's Δn/n)."""
    key = ("floquet_plant", tuple(plant.inputs))
    cache = plant.simulation_cache
    if key not in cache:
        cache[key] = floquet_plant(plant, plant.inputs)
    A, B, dt = *cache[key][:2], plant.dt
    if integral:
        A, B = augment_with_integrators(A, B, dt)
    return A, B, dt


def uses_floquet(spec: ControllerSpec | None) -> bool:
    """Whether a spec designs on the Floquet plant (``design_model = "floquet"``)."""
    return spec is not None and spec.design_model == "floquet"


def spec_sample_time(plant: Plant, spec: ControllerSpec) -> float | None:
    """The spec's sample time on ``plant`` [s] (``sample_wingbeats`` / n), None for a continuous design."""
    return spec.sample_wingbeats * plant.dt if spec.discrete else None


def design_matrices(plant: Plant, spec: ControllerSpec, integral: bool | None = None
                    ) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(A, B, dt) of the design model a spec asks for (:func:`linear_design_model`).

    Integrators: ξ̇ = (x, y, z) − reference (continuous), ξ⁺ = ξ + dt·((x, y, z) − reference).
    """
    integral = spec.integral_action if integral is None else integral
    if uses_floquet(spec):
        return floquet_design_model(plant, integral)
    return linear_design_model(plant, spec_sample_time(plant, spec), integral)


def augment_with_integrators(A: np.ndarray, B: np.ndarray, dt: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Append the x, y, z error integrators: ξ̇ = (x, y, z) (continuous), ξ⁺ = ξ + dt·(x, y, z) (discrete)."""
    n, m = B.shape
    k = len(INTEGRATED)
    C = _integrated_rows(n)
    if dt is None:
        A = np.block([[A, np.zeros((n, k))], [C, np.zeros((k, k))]])
    else:
        A = np.block([[A, np.zeros((n, k))], [dt * C, np.eye(k)]])
    return A, np.vstack([B, np.zeros((k, m))])


def _integrated_rows(n: int) -> np.ndarray:
    """(3, n) selector of the integrated states x, y, z."""
    C = np.zeros((len(INTEGRATED), n))
    for i, s in enumerate(INTEGRATED):
        C[i, STATES.index(s)] = 1.0
    return C


def is_stable(eigenvalues: np.ndarray, discrete: bool, margin: float = 1e-9) -> bool:
    ev = np.asarray(eigenvalues)
    return bool(np.all(np.abs(ev) < 1 - margin)) if discrete else bool(np.all(ev.real < -margin))


def design_state_names(integral: bool) -> list[str]:
    return list(STATES) + ([f"integral_{s}" for s in INTEGRATED] if integral else [])


@dataclass(frozen=True, eq=False)
class Design:
    """What a synthesis produced: a state-feedback law u = −K (x̃ − x̃_ref) with optional integrators.

    name : str — the spec's name (or the one given to :meth:`Controller.from_gain`)
    kind : str — lqr, pole_placement, mpc, nmpc or from_gain
    plant : Plant — the design plant
    spec : ControllerSpec | None — None for a gain designed elsewhere
    dt : float | None — sample time of the design [s] (None: continuous design)
    K : (m, n) array — the linear law, SI (for MPC/NMPC: the gain of the unconstrained law)
    closed_loop_eigenvalues : array — s-plane [1/s] (continuous) or z-plane (discrete)
    integral : bool — integral action on x, y, z (n = 15 instead of 12)
    """

    name: str
    kind: str
    plant: Plant
    spec: ControllerSpec | None
    dt: float | None
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    integral: bool

    def extras(self) -> dict[str, Any]:
        """The method's own design data, JSON-ready (none for a bare gain)."""
        return {}


@dataclass(init=False, eq=False)
class Controller:
    """A :class:`Design` and the runtime state of its law (see the module docstring).

    ``Controller(design)``, or ``Controller(name=…, kind=…, …)`` with the :class:`Design`
    fields (``Controller(design, K=…)`` replaces fields of the design, so
    ``dataclasses.replace(controller, K=…)`` works too).  The design's fields are
    read-only attributes of the controller.
    """

    design: Design
    #: the design class keyword construction builds
    design_type = Design

    def __init__(self, design: Design | None = None, **changes: Any):
        options = {f.name for f in dataclasses.fields(self) if f.name != "design"}
        for key in [k for k in changes if k in options]:
            setattr(self, key, changes.pop(key))
        if design is None:
            design = self.design_type(**changes)
        elif changes:
            design = dataclasses.replace(design, **changes)
        self.design = design
        self.reset()

    @classmethod
    def from_gain(cls, plant: Plant, K: np.ndarray, dt: float | None = None, *, name: str = "from_gain") -> Controller:
        """A controller for a gain designed elsewhere (python-control, MATLAB), u = −K x̃.

        K : (m, 12), or (m, 15) with the x, y, z integrators (integral action inferred from the shape), SI
        dt : None for a continuous design (run once per wingbeat), else the sample time of a
            discrete design [s], a whole number of wingbeats
        The closed-loop eigenvalues are those of A − BK on the plant (continuous, or ZOH at dt).
        """
        K = np.array(K, dtype=float)
        m, n = len(plant.inputs), len(STATES)
        shapes = [(m, n), (m, n + len(INTEGRATED))]
        if K.shape not in shapes:
            raise ArgumentError(f"gain K must have shape {shapes[0]} or {shapes[1]} (with the x, y, z integrators) "
                                f"for the plant's {m} inputs {', '.join(plant.inputs)}; got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ArgumentError("gain K must be finite")
        if dt is not None:
            beats = dt / plant.dt if isinstance(dt, (int, float)) and math.isfinite(dt) else math.nan
            if not (math.isfinite(beats) and round(beats) >= 1 and abs(beats - round(beats)) <= 1e-9 * beats):
                raise ArgumentError(f"sample time dt must be a whole number of wingbeats (1/n = {plant.dt:.6g} s); "
                                    f"got dt = {dt!r} s ({beats:.6g} wingbeats)")
        integral = K.shape == shapes[1]
        A, B, _ = linear_design_model(plant, dt, integral)
        return cls(Design(name=name, kind="from_gain", plant=plant, spec=None, dt=dt, K=K,
                          closed_loop_eigenvalues=np.linalg.eigvals(A - B @ K), integral=integral))

    # -- the design's fields ---------------------------------------------------------
    name = property(lambda self: self.design.name, doc="the design's name")
    kind = property(lambda self: self.design.kind, doc="lqr, pole_placement, mpc, nmpc, from_gain, …")
    plant = property(lambda self: self.design.plant, doc="the design plant")
    spec = property(lambda self: self.design.spec, doc="the spec (None for a gain designed elsewhere)")
    dt = property(lambda self: self.design.dt, doc="sample time of the design [s] (None: continuous)")
    K = property(lambda self: self.design.K, doc="the linear law (m, n), SI")
    closed_loop_eigenvalues = property(lambda self: self.design.closed_loop_eigenvalues,
                                       doc="s-plane [1/s] or z-plane closed-loop eigenvalues")
    integral = property(lambda self: self.design.integral, doc="integral action on x, y, z")

    @property
    def inputs(self) -> tuple[str, ...]:
        return self.plant.inputs

    @property
    def states(self) -> list[str]:
        return design_state_names(self.integral)

    @property
    def stable(self) -> bool:
        return is_stable(self.closed_loop_eigenvalues, self.dt is not None)

    @property
    def sample_time(self) -> float:
        """How often the controller runs in a sampled loop [s]: its dt, or one wingbeat."""
        return self.dt if self.dt is not None else self.plant.dt

    @property
    def sample_wingbeats(self) -> int:
        """Wingbeats per sample (1 for a continuous design, which runs once per wingbeat)."""
        return 1 if self.dt is None else int(round(self.dt / self.plant.dt))

    def design_model(self) -> tuple[np.ndarray, np.ndarray, float | None]:
        """(A, B, dt) the gain was designed on: the plant continuous or ZOH-discrete at dt, with the
        x, y, z integrators appended under integral action (:func:`linear_design_model`), or the
        once-per-wingbeat Floquet plant (:func:`floquet_design_model`) for ``design_model = "floquet"``."""
        if uses_floquet(self.spec):
            return floquet_design_model(self.plant, self.integral)
        return linear_design_model(self.plant, self.dt, self.integral)

    @property
    def design_model_name(self) -> str:
        """The design model: "floquet", or the plant's method ("analytical", "blade-element")."""
        return "floquet" if uses_floquet(self.spec) else self.plant.method

    @property
    def info(self) -> dict[str, Any]:
        """A fresh dict: the design's extras and the runtime counters (:meth:`diagnostics`)."""
        return {**self.design.extras(), **self.diagnostics()}

    def diagnostics(self) -> dict[str, Any]:
        """Runtime counters (none for a linear law)."""
        return {}

    @property
    def fallback_counts(self) -> dict[str, int]:
        """Samples since :meth:`reset` in which the law fell back from its solver's answer, per
        kind ("relaxed (primal infeasible)", "LQR (Maximum_Iterations_Exceeded)", …): a new dict;
        empty for a linear law, which has no solver."""
        return dict(self._fallback_kinds)

    def _count_fallback(self, kind: str) -> None:
        """Count one sample that fell back, of ``kind`` (see :attr:`fallback_counts`)."""
        self._fallback_kinds[kind] = self._fallback_kinds.get(kind, 0) + 1

    def reset(self) -> None:
        """Clear internal state (integrators, warm starts, previous input)."""
        self._xi = np.zeros(len(INTEGRATED))
        self._reference = np.zeros(len(STATES))
        self._fallback_kinds: dict[str, int] = {}
        self._state_scales = state_scales(self.plant.vehicle, self.plant.flap_frequency)

    def _augmented_error(self, x: np.ndarray, reference: np.ndarray | None,
                         xi: np.ndarray | None = None) -> np.ndarray:
        """State error for the linear law: the horizontal position error is turned into the
        heading frame (Rz(−ψ_b)) and the heading error wrapped to (−π, π], so the law —
        linearized about ψ_b = 0 — means the same at any heading; with the integrators ``xi``
        (default: the controller's) appended under integral action."""
        x = self._checked("state", x)
        ref = np.zeros(len(STATES)) if reference is None else self._checked("reference", reference)
        e = x - ref
        e[_IPSI] = wrap_angle(e[_IPSI])
        e[_IX], e[_IY] = to_heading_frame(e[_IX], e[_IY], x[_IPSI])
        return np.concatenate([e, self._xi if xi is None else xi]) if self.integral else e

    def _checked(self, what: str, v: Any) -> np.ndarray:
        """``v`` as a 12-state vector, or a one-line error: a controller takes finite states within
        :data:`STATE_LIMIT` × their scales."""
        v = np.asarray(v, dtype=float)
        if v.shape != (len(STATES),):
            raise ArgumentError(f"{what} must have {len(STATES)} entries ({' '.join(STATES)}), got shape {v.shape}")
        problem = state_problem(v, self._state_scales)
        if problem:
            raise ArgumentError(f"controller {self.name!r}: {what} {problem}: a controller takes finite states "
                                f"within {STATE_LIMIT:g} × their scales")
        return v

    def _checked_rows(self, what: str, rows: Any, each: str) -> np.ndarray:
        """``rows`` (named ``what``) as an (n ≥ 1, 12) array of states, each (named ``each``)
        :meth:`_checked` — at once when all are fine, else the one-line error of the first that is not."""
        a = np.asarray(rows, dtype=float)
        if a.ndim != 2 or a.shape[1] != len(STATES) or len(a) == 0:
            raise ArgumentError(f"controller {self.name!r}: {what} must have shape (samples, {len(STATES)}), "
                                f"got {a.shape}")
        if not _within_limit(a, self._state_scales):
            for row in a:
                self._checked(each, row)
        return a

    @property
    def reference_filter_gain(self) -> float:
        """α of the spec's first-order reference filter, r_f ← r_f + α (r − r_f) once per sample
        (α = 1 − exp(−T/τ), τ = ``reference_filter_wingbeats`` beats); 1: no filter."""
        beats = getattr(self.spec, "reference_filter_wingbeats", 0.0) if self.spec is not None else 0.0
        if not beats:
            return 1.0
        return -math.expm1(-self.sample_time / (beats / self.plant.flap_frequency))

    def _filtered_reference(self, reference: np.ndarray | None) -> np.ndarray | None:
        """The reference the law acts on: through the spec's reference filter (from the hover at
        the origin after :meth:`reset`; the heading along the wrapped difference), else as given."""
        alpha = self.reference_filter_gain
        if alpha == 1.0:
            return reference
        r = np.zeros(len(STATES)) if reference is None else self._checked("reference", reference)
        d = r - self._reference
        d[_IPSI] = wrap_angle(d[_IPSI])
        self._reference = self._reference + alpha * d
        return self._reference

    def _advance_integrators(self, e: np.ndarray, u: np.ndarray | None = None) -> None:
        """Integrate the position error — unless ``u`` is outside the actuator range
        (conditional integration: the integrators do not wind up while the inputs saturate)."""
        if not self.integral:
            return
        if u is not None:
            lim = self.plant.limits
            if ((u > lim.upper) | (u < lim.lower)).any():
                return
        self._xi = self._xi + self.sample_time * e[_INTEGRATED_INDEX]

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations for state perturbation ``x`` (and reference state) [SI]."""
        e = self._augmented_error(x, self._filtered_reference(reference))
        u = -self.K @ e
        self._advance_integrators(e, u)
        return u

    def as_iosystem(self) -> control.StateSpace:
        """The law as a python-control system: inputs the plant's states (:data:`STATES`), outputs
        the plant's inputs, states the x, y, z integrators (``integral_x`` …); continuous, or
        discrete at dt.  Linear: the law linearized about ψ_b = 0 (no heading-frame turn, no
        wrap) without the conditional integration, so ``control.interconnect`` with
        ``plant.continuous()`` / ``plant.discrete(dt)`` has the design's closed-loop eigenvalues."""
        K = np.asarray(self.K, dtype=float)
        n = len(STATES)
        k = len(INTEGRATED) if self.integral else 0
        C_int = _integrated_rows(n)
        if self.dt is None:
            A, B, dt = np.zeros((k, k)), C_int[:k], 0
        else:
            A, B, dt = np.eye(k), self.dt * C_int[:k], self.dt
        return control.ss(A, B, -K[:, n:], -K[:, :n], dt, inputs=list(STATES), outputs=list(self.inputs),
                          states=[f"integral_{s}" for s in INTEGRATED][:k], name=f"{self.name}[law]")

    def to_dict(self) -> dict[str, Any]:
        ev = np.asarray(self.closed_loop_eigenvalues)
        return {
            "controller": self.name, "type": self.kind, "plant": self.plant.vehicle.name,
            "design_model": self.design_model_name, "dt": self.dt, "inputs": list(self.inputs), "states": self.states,
            "K": np.asarray(self.K).tolist(),
            "closed_loop_eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
            "eigenvalue_plane": "z" if self.dt is not None else "s",
            "stable": self.stable, "integral_action": self.integral, **self.info,
        }
