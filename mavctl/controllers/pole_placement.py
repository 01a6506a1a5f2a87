"""Pole placement: targets given directly or from per-axis specifications.

Specification, relative to the open-loop modes, per axis — heave (w, z), longitudinal
(u, q, θ_b, x) and lateral (v, p, r, φ_b, y, ψ_b), each with one more pole under
integral action:

- the axis's oscillation (mode 2, mode 5; for heave, the w–z pair) is placed with damping
  ratio ζ at natural frequency ω_n (rad per wingbeat; default the open-loop oscillation's
  |λ|, i.e. the unstable pair is reflected and damped; or from a 2% settling time T_s in
  wingbeats, ω_n = 4/(ζ T_s));
- the stable open-loop subsidences (modes 1, 4, 6) stay where they are — moving them
  costs control for nothing — unless one is slower than ρ³ × ``position_frequency``: then
  it goes there, so that it stays distinct from (and faster than) the position poles;
- the position, heading and integral poles are real, at ``position_frequency`` (rad per
  wingbeat) times 1, ρ, ρ² … (ρ = ``spread``) so they stay distinct.

Discrete designs place z = exp(s·dt).  Where the plant's axes are decoupled (they are at a symmetric trim) each axis is
placed on its own, so K is block-diagonal; the gain of a multi-input axis comes from
python-control's ``place_varga``, of a single-input axis from scipy's ``place_poles``,
on the state-scaled plant (velocities ÷ U, rates ÷ n,
positions ÷ R), which keeps the problem well conditioned.
"""

from __future__ import annotations

import math
import warnings

from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.signal

from ..errors import ArgumentError, NotStabilizableError
from ..linear import submatrix
from ..modes import modal_analysis
from ..plant import Plant
from ..scales import state_scales
from .base import Controller, Design, design_matrices, design_state_names, is_stable
from .lqr import SYNTHESIS_ERRORS
from .spec import ControllerSpec


@dataclass(frozen=True, eq=False)
class PolePlacementDesign(Design):
    """A pole-placement design: the :class:`~.base.Design` fields and

    target_poles : array — the targets in the design's plane (s [1/s] or z)
    target_poles_per_wingbeat : array — the s-plane targets divided by n [-]
    placement_error : float — largest relative distance of a closed-loop pole from its target [-]
    """

    target_poles: np.ndarray
    target_poles_per_wingbeat: np.ndarray
    placement_error: float

    def extras(self) -> dict[str, Any]:
        pair = lambda zs: [[float(z.real), float(z.imag)] for z in zs]  # noqa: E731
        return {"target_poles": pair(self.target_poles), "target_poles_per_wingbeat": pair(self.target_poles_per_wingbeat),
                "placement_error": self.placement_error}


def _open_loop_modes(plant: Plant) -> dict[int, complex]:
    out = {}
    for sub in ("longitudinal", "lateral"):
        for m in modal_analysis(submatrix(plant.A, sub), sub, plant.vehicle):
            if m.number is not None:
                out[m.number] = m.eigenvalue
    missing = sorted(set(range(1, 7)) - set(out))
    if missing:
        raise ArgumentError(f"{plant.vehicle.name}: pole specification relative to the open loop needs the paper's "
                            f"six modes; the design plant lacks modes {missing} (give the poles directly)")
    return out


def _pair(zeta: float, omega: float) -> list[complex]:
    return [complex(-zeta * omega, omega * math.sqrt(1 - zeta**2)),
            complex(-zeta * omega, -omega * math.sqrt(1 - zeta**2))]


#: design states of each axis (integral states named integral_<s>)
AXIS_STATES: dict[str, tuple[str, ...]] = {
    "heave": ("w", "z", "integral_z"),
    "longitudinal": ("u", "q", "theta_b", "x", "integral_x"),
    "lateral": ("v", "p", "r", "phi_b", "psi_b", "y", "integral_y"),
}


def target_poles(plant: Plant, spec: ControllerSpec) -> tuple[np.ndarray, np.ndarray]:
    """(s-plane targets [1/s], targets in the design's plane) from the spec."""
    s, z, _axes, _axes_s = _targets(plant, spec)
    return s, z


def _targets(plant: Plant, spec: ControllerSpec):
    n = plant.flap_frequency
    integral = spec.integral_action
    size = 12 + (3 if integral else 0)
    if spec.poles.placement == "direct":
        given = spec.poles.values
        s = []
        for z in given:
            s.append(z * n)
            if z.imag != 0 and not any(abs(w - z.conjugate()) < 1e-12 for w in given):
                s.append(z.conjugate() * n)
        s = np.array(s)
        if len(s) != size:
            raise ArgumentError(f"pole placement needs {size} poles ({'with' if integral else 'without'} integral "
                                f"action) but the spec gives {len(s)} (counting conjugates)")
        axes = None
    else:
        ol = _open_loop_modes(plant)
        s = []
        axes = {}
        # (axis, open-loop oscillation, stable subsidences kept, position-like poles)
        layout = {"heave": (None, [], 0), "longitudinal": (2, [1], 1), "lateral": (5, [4, 6], 2)}
        for axis, (osc, keep, positions) in layout.items():
            a = spec.axis(axis)
            if a.natural_frequency is not None:
                omega = a.natural_frequency * n
            elif a.settling_wingbeats is not None:
                omega = 4.0 / (a.damping_ratio * a.settling_wingbeats) * n
            else:
                omega = abs(ol[osc]) if osc is not None else 0.1 * n
            poles = _pair(a.damping_ratio, omega)
            poles += [complex(min(ol[k].real, -a.position_frequency * n * a.spread ** 3), 0.0) for k in keep]
            count = positions + (1 if integral else 0)
            poles += [complex(-a.position_frequency * n * a.spread**j, 0.0) for j in range(count)]
            axes[axis] = np.array(poles)
            s += poles
        s = np.array(s)
    if np.any(s.real >= 0):
        bad = [f"{z / n:.4g}" for z in s if z.real >= 0]
        raise ArgumentError(f"requested poles must be stable (Re < 0); got {', '.join(bad)} per wingbeat")
    to_plane = (lambda x: np.exp(x * spec.sample_wingbeats * plant.dt)) if spec.discrete else (lambda x: x)
    return (s, to_plane(s), None if axes is None else {k: to_plane(v) for k, v in axes.items()}, axes)


def _axis_blocks(A: np.ndarray, B: np.ndarray, names: list[str]):
    """Index sets (states, inputs) of the axes if A and B are block-diagonal over them, else None."""
    blocks = {}
    colmax = np.abs(B).max(axis=0)
    for axis, states in AXIS_STATES.items():
        idx = [names.index(x) for x in states if x in names]
        cols = [j for j in range(B.shape[1]) if np.any(np.abs(B[idx, j]) > 1e-9 * colmax[j])]
        blocks[axis] = (idx, cols)
    all_idx = sorted(i for idx, _ in blocks.values() for i in idx)
    if all_idx != list(range(A.shape[0])):
        return None
    used = sorted(j for _, cols in blocks.values() for j in cols)
    if used != sorted(set(used)) or len(used) != B.shape[1]:
        return None  # an input acts on two axes (or on none)
    scale = np.abs(A).max()
    for a1, (i1, _c1) in blocks.items():
        for a2, (i2, c2) in blocks.items():
            if a1 != a2 and (np.abs(A[np.ix_(i1, i2)]).max(initial=0) > 1e-9 * scale
                             or np.abs(B[np.ix_(i1, c2)]).max(initial=0) > 1e-9 * colmax[c2].max(initial=0)):
                return None
    return blocks


def _yt(A: np.ndarray, B: np.ndarray, targets: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        # the YT algorithm warns when its *robustness* iteration (conditioning of the
        # closed-loop eigenvectors) stops early; the poles are placed all the same
        warnings.filterwarnings("ignore", message="Convergence was not reached")
        return np.asarray(scipy.signal.place_poles(A, B, targets, method="YT", rtol=1e-6, maxiter=200).gain_matrix)


def _placement_error(A: np.ndarray, B: np.ndarray, K: np.ndarray, targets: np.ndarray) -> float:
    cl = np.linalg.eigvals(A - B @ K)
    return float(max(np.min(np.abs(cl - z)) / max(abs(z), 1e-12) for z in targets))


def _place(A: np.ndarray, B: np.ndarray, targets: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Single input: the unique gain (scipy's ``place_poles``).  Several inputs: python-control's
    ``place_varga`` (Varga's Schur method, SLICOT SB01BD), whose choice among the many
    gains that place the same poles proved far more robust here (disk margins ~0.8 against
    0.2–0.5 for the Tits–Yang choice on the lateral axis of the bundled vehicles) — unless
    it misses the targets (it can, on large coupled problems), then Tits–Yang."""
    if B.shape[1] > 1:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SLICOT's numerical-stability notes; the result is checked
            try:
                K = np.asarray(control.place_varga(A, B, targets))
            except SYNTHESIS_ERRORS:  # fall back below
                K = None
        if K is not None and np.all(np.isfinite(K)) and _placement_error(A, B, K, targets) <= tol:
            return K
    return _yt(A, B, targets)


def _check_multiplicity(poles: np.ndarray, rank: int, shown: np.ndarray | None = None, where: str = "the plant",
                        unit: str = "") -> None:
    """A pole may be placed at most ``rank`` (independent inputs) times; ``shown`` are the
    poles as the user gave them (per wingbeat), for the message."""
    shown = poles if shown is None else shown
    for z, w in zip(poles, shown):
        count = int(np.sum(np.abs(poles - z) <= 1e-9 * max(1.0, abs(z))))
        if count > rank:
            raise ArgumentError(f"pole {w:.6g}{unit} is requested {count} times but {where} has only {rank} "
                                f"independent input{'s' if rank != 1 else ''}: a pole can be placed at most "
                                f"{rank} times")


def design_pole_placement(plant: Plant, spec: ControllerSpec) -> Controller:
    """State feedback placing the closed-loop poles at the spec's targets."""
    if not plant.controllable:
        names = "; ".join(m.name for m in plant.uncontrollable_modes)
        raise NotStabilizableError(f"{plant.vehicle.name}: pole placement needs a controllable plant; "
                                   f"the inputs {', '.join(plant.inputs)} leave uncontrollable: {names}")
    A, B, dt = design_matrices(plant, spec)
    s_targets, targets, axes, axes_s = _targets(plant, spec)
    rank = int(np.linalg.matrix_rank(B))
    n = plant.flap_frequency
    _check_multiplicity(targets, rank, s_targets / n, unit=" per wingbeat")
    scale = state_scales(plant.vehicle, plant.flap_frequency)
    if spec.integral_action:
        scale = np.concatenate([scale, scale[9:12] / plant.flap_frequency])
    T = np.diag(1.0 / scale)
    Ti = np.diag(scale)
    As, Bs = T @ A @ Ti, T @ B
    names = design_state_names(spec.integral_action)
    blocks = _axis_blocks(As, Bs, names) if axes is not None else None
    try:
        if blocks is not None:
            # the axes are decoupled: place each on its own, so that K is block-diagonal and
            # no axis's input answers another axis's states
            Ks = np.zeros((B.shape[1], A.shape[0]))
            for axis, (idx, cols) in blocks.items():
                _check_multiplicity(axes[axis], len(cols), axes_s[axis] / n, f"the {axis} axis", " per wingbeat")
                Ks[np.ix_(cols, idx)] = _place(As[np.ix_(idx, idx)], Bs[np.ix_(idx, cols)], axes[axis])
        else:
            Ks = _place(As, Bs, targets)
    except ArgumentError:
        raise
    except SYNTHESIS_ERRORS as exc:
        raise ArgumentError(f"pole placement failed: {exc}") from None
    K = Ks @ T
    cl = np.linalg.eigvals(A - B @ K)
    if not is_stable(cl, dt is not None):
        raise NotStabilizableError(f"pole placement gave an unstable closed loop: {np.round(cl, 4).tolist()}")
    err = _placement_error(A, B, K, targets)
    if err > 1e-6:
        raise ArgumentError(f"pole placement missed its targets (largest relative error {err:.2e}); the request "
                            "is numerically ill-posed for this plant")
    return Controller(PolePlacementDesign(name=spec.name, kind="pole_placement", plant=plant, spec=spec, dt=dt, K=K,
                                          closed_loop_eigenvalues=cl, integral=spec.integral_action,
                                          target_poles=np.asarray(targets), target_poles_per_wingbeat=s_targets.real / n + 1j * (s_targets.imag / n),
                                          placement_error=float(err)))
