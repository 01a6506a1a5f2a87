"""Hover plants: wing-kinematic control inputs, A and B at trim, python-control models.

The control inputs (conventions §5) are perturbations of the wing kinematics from trim,
mapped onto the per-wing parameters by one mixer (:data:`MIXER`)::

    stroke_amplitude               Φ_left += δ,  Φ_right += δ
    stroke_amplitude_differential  Φ_left += δ,  Φ_right −= δ
    stroke_offset                  φ0_left += δ, φ0_right += δ
    split_cycle_differential       σ_left += δ,  σ_right −= δ      (σ = 0.5 ± δ at a symmetric trim)
    flap_frequency                 n += δ                          (optional)

B comes from the exact derivatives of the cycle-averaged blade-element wrench with
respect to those inputs.  A comes from the paper's closed forms evaluated at the trimmed
kinematics (``method="analytical"``, the default design model) or from the
blade-element Jacobian (``"blade-element"``).  Design on the first, verify on the
second: :meth:`Plant.a_matrix_differences` says how the two differ.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
from functools import cached_property
from typing import Any

import control
import numpy as np

from . import blade_element as be
from . import closed_form as cf
from . import linear
from . import trim as trim_mod
from .errors import ArgumentError, NotStabilizableError
from .modes import ModeControllability, pbh
from .scales import state_scales
from .signals import INPUT_UNITS, METHODS, STATES, SUBSYSTEMS
from .vehicle import Vehicle, load_vehicle

#: input name -> {kinematic parameter (blade_element.PARAMETERS): coefficient}
MIXER: dict[str, dict[str, float]] = {
    "stroke_amplitude": {"left_stroke_amplitude": 1.0, "right_stroke_amplitude": 1.0},
    "stroke_amplitude_differential": {"left_stroke_amplitude": 1.0, "right_stroke_amplitude": -1.0},
    "stroke_offset": {"left_stroke_offset": 1.0, "right_stroke_offset": 1.0},
    "split_cycle_differential": {"left_split_cycle": 1.0, "right_split_cycle": -1.0},
    "flap_frequency": {"flap_frequency": 1.0},
}

#: Subsystem states including position and heading, for subsystem plants.
SUBSYSTEM_STATES: dict[str, tuple[str, ...]] = {
    "longitudinal": SUBSYSTEMS["longitudinal"] + ("x", "z"),
    "lateral": SUBSYSTEMS["lateral"] + ("y", "psi_b"),
}


@functools.lru_cache(maxsize=64)
def mixer_matrix(inputs: tuple[str, ...]) -> np.ndarray:
    """The 9×m matrix mapping input perturbations onto :data:`mavctl.blade_element.PARAMETERS`
    (computed once per tuple of input names; read-only)."""
    M = np.zeros((len(be.PARAMETERS), len(inputs)))
    for j, name in enumerate(inputs):
        if name not in MIXER:
            raise ArgumentError(f"input {name!r} is not known (allowed: {', '.join(MIXER)})")
        for param, coefficient in MIXER[name].items():
            M[be.PARAMETERS.index(param), j] = coefficient
    M.flags.writeable = False
    return M


def kinematic_parameters(trim_params, inputs: tuple[str, ...], delta):
    """Kinematic parameter vector at trim plus the input perturbations (numpy or CasADi)."""
    return trim_params + mixer_matrix(tuple(inputs)) @ delta


@dataclass(frozen=True)
class InputLimits:
    """Actuator limits: perturbation range about trim and rate limit [unit per s], SI."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    rate: np.ndarray

    def per_beat(self, dt: float) -> np.ndarray:
        """The largest change of each input from one wingbeat to the next."""
        return self.rate * dt

    def clip(self, u: np.ndarray) -> np.ndarray:
        return np.clip(u, self.lower, self.upper)

    def to_dict(self) -> dict[str, dict[str, float]]:
        return {n: {"min": float(lo), "max": float(hi), "rate": float(r), "unit": INPUT_UNITS.get(n, "")}
                for n, lo, hi, r in zip(self.names, self.lower, self.upper, self.rate)}


@dataclass(frozen=True)
class AMatrixEntry:
    """One entry where the analytical and blade-element A differ.

    row, col : str — state names (:data:`mavctl.signals.STATES`)
    analytical, blade_element : float — the entry from each source, SI
    relative : float | None — blade_element / analytical − 1 [-]; None where the closed forms give 0
    """

    row: str
    col: str
    analytical: float
    blade_element: float
    relative: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"row": self.row, "col": self.col, "analytical": self.analytical,
                "blade_element": self.blade_element, "relative": self.relative}


@dataclass(frozen=True)
class AMatrixDifferences:
    """How the analytical and blade-element A matrices differ.

    entries : tuple[AMatrixEntry] — the differing entries, largest relative difference first
    eigenvalues_analytical, eigenvalues_blade_element : tuple[complex] — nonzero eigenvalues
        of each A [1/s], sorted by real then imaginary part
    """

    entries: tuple[AMatrixEntry, ...]
    eigenvalues_analytical: tuple[complex, ...]
    eigenvalues_blade_element: tuple[complex, ...]

    def to_dict(self) -> dict[str, Any]:
        eig = {"analytical": self.eigenvalues_analytical, "blade_element": self.eigenvalues_blade_element}
        return {"entries": [e.to_dict() for e in self.entries],
                "eigenvalues": {k: [[z.real, z.imag] for z in v] for k, v in eig.items()}}


@dataclass(frozen=True)
class ControlDerivative:
    """The wrench component one input moves most.

    input : str — input name
    component : str — "X", "Y", "Z", "L", "M" or "N"
    value : float — ∂component/∂input, SI ([N] or [N·m] per input unit)
    normalised : dict[str, float] — the whole column, forces ÷ weight, moments ÷ (weight·R),
        per input unit
    """

    input: str
    component: str
    value: float
    normalised: dict[str, float]


@dataclass(frozen=True)
class Plant:
    """A linear hover plant at trim: 12 states, wing-kinematic inputs.

    vehicle : Vehicle — as loaded (its file kinematics untouched)
    trim : Trim — the trimmed kinematics the plant is linearized about
    method : str — where A comes from ("analytical" or "blade-element")
    inputs : tuple[str] — input names
    A : (12, 12) array; B : (12, m) array — SI, states :data:`mavctl.signals.STATES`
    A_analytical, A_blade_element : (12, 12) arrays — both sources, for comparison
    control_derivatives : (6, m) array — ∂(X, Y, Z, L, M, N)/∂inputs, SI
    limits : InputLimits
    """

    vehicle: Vehicle
    trim: trim_mod.Trim
    method: str
    inputs: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    A_analytical: np.ndarray
    A_blade_element: np.ndarray
    control_derivatives: np.ndarray
    limits: InputLimits
    model: be.BladeElementModel

    states: tuple[str, ...] = STATES

    @property
    def name(self) -> str:
        return f"{self.vehicle.name}[{self.method}]"

    @property
    def flap_frequency(self) -> float:
        return self.trim.kinematics.flap_frequency

    @property
    def dt(self) -> float:
        """The natural sample time: one wingbeat at trim, 1/n [s]."""
        return 1.0 / self.flap_frequency

    @property
    def trim_params(self) -> np.ndarray:
        return be.parameter_vector(self.trim.kinematics)

    # -- python-control models ---------------------------------------------------------
    def continuous(self) -> control.StateSpace:
        """Continuous-time ``control.StateSpace``; outputs are the 12 states (C = I)."""
        n, m = self.B.shape
        return control.ss(self.A, self.B, np.eye(n), np.zeros((n, m)), states=list(self.states),
                          inputs=list(self.inputs), outputs=list(self.states), name=self.name)

    def discrete(self, dt: float | None = None, input_delay: bool = False) -> control.StateSpace:
        """Zero-order hold over one wingbeat (or ``dt``): the kinematics change once per beat.

        With ``input_delay`` the input acts one sample late: the state gains one entry per
        input, named ``<input>_delayed``, holding the previous command.
        """
        dt = self.dt if dt is None else dt
        if not dt > 0:
            raise ArgumentError(f"sample time must be > 0 s, got {dt!r}")
        sysd = self.continuous().sample(dt, method="zoh", name=f"{self.name}[dt]")
        if not input_delay:
            return sysd
        n, m = self.B.shape
        Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
        A = np.block([[Ad, Bd], [np.zeros((m, n)), np.zeros((m, m))]])
        B = np.vstack([np.zeros((n, m)), np.eye(m)])
        C = np.hstack([np.eye(n), np.zeros((n, m))])
        delayed = [f"{u}_delayed" for u in self.inputs]
        return control.ss(A, B, C, np.zeros((n, m)), dt, states=list(self.states) + delayed,
                          inputs=list(self.inputs), outputs=list(self.states), name=f"{self.name}[dt,delay]")

    def subsystem(self, name: str, inputs: tuple[str, ...] | None = None) -> control.StateSpace:
        """The longitudinal (u w q theta_b x z) or lateral (v p r phi_b y psi_b) block."""
        if name not in SUBSYSTEM_STATES:
            raise ArgumentError(f"subsystem {name!r} is not known (allowed: {', '.join(SUBSYSTEM_STATES)})")
        states = SUBSYSTEM_STATES[name]
        inputs = tuple(self.inputs) if inputs is None else inputs
        si = [STATES.index(s) for s in states]
        try:
            ui = [self.inputs.index(u) for u in inputs]
        except ValueError:
            raise ArgumentError(f"inputs {inputs} are not all inputs of the plant {self.inputs}") from None
        A = self.A[np.ix_(si, si)]
        B = self.B[np.ix_(si, ui)]
        return control.ss(A, B, np.eye(len(si)), np.zeros((len(si), len(ui))), states=list(states),
                          inputs=list(inputs), outputs=list(states), name=f"{self.name}[{name}]")

    # -- controllability ---------------------------------------------------------------
    def state_scales(self) -> np.ndarray:
        """Typical magnitudes at the trimmed frequency: :func:`mavctl.scales.state_scales`."""
        return state_scales(self.vehicle, self.flap_frequency)

    @cached_property
    def simulation_cache(self) -> dict:
        """Simulators built for this plant (by :mod:`mavctl.closed_loop`), freed with it."""
        return {}

    @cached_property
    def controllability(self) -> list[ModeControllability]:
        """PBH test per distinct eigenvalue of A, in scaled coordinates, with mode names."""
        return pbh(self.A, self.B, self.state_scales(), self.limits.upper - self.limits.lower, self.vehicle)

    @property
    def controllable(self) -> bool:
        return all(m.controllable for m in self.controllability)

    @property
    def stabilizable(self) -> bool:
        return all(m.controllable or m.stable for m in self.controllability)

    @property
    def uncontrollable_modes(self) -> list[ModeControllability]:
        return [m for m in self.controllability if not m.controllable]

    def require_stabilizable(self) -> None:
        """Raise :class:`NotStabilizableError` naming the unstable modes the inputs cannot reach."""
        bad = [m for m in self.uncontrollable_modes if not m.stable]
        if bad:
            names = "; ".join(f"{m.name} (λ = {m.eigenvalue.real:.4g}{m.eigenvalue.imag:+.4g}j)" for m in bad)
            raise NotStabilizableError(
                f"{self.vehicle.name}: the inputs {', '.join(self.inputs)} cannot stabilise the hover: "
                f"uncontrollable unstable modes: {names}")

    # -- reporting ---------------------------------------------------------------------
    def a_matrix_differences(self) -> AMatrixDifferences:
        """How the analytical and blade-element A matrices differ (entries and eigenvalues)."""
        Aa, Ab = self.A_analytical, self.A_blade_element
        diff = Ab - Aa
        entries = []
        for i, j in zip(*np.nonzero(np.abs(diff) > 1e-9 * np.abs(Ab).max())):
            ref = Aa[i, j]
            entries.append(AMatrixEntry(row=STATES[i], col=STATES[j], analytical=float(ref),
                                        blade_element=float(Ab[i, j]),
                                        relative=float(diff[i, j] / ref) if ref != 0 else None))
        entries.sort(key=lambda e: -abs(e.blade_element - e.analytical) / (abs(e.analytical) + 1e-300))
        eig = [tuple(sorted((complex(z) for z in np.linalg.eigvals(A) if abs(z) > 1e-9),
                            key=lambda z: (z.real, z.imag))) for A in (Aa, Ab)]
        return AMatrixDifferences(entries=tuple(entries), eigenvalues_analytical=eig[0],
                                  eigenvalues_blade_element=eig[1])

    def to_dict(self, discrete: bool = False, input_delay: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {"plant": self.vehicle.name, "method": self.method, "states": list(self.states),
                               "inputs": list(self.inputs)}
        if discrete:
            sysd = self.discrete(input_delay=input_delay)
            out.update(dt=self.dt, A=np.asarray(sysd.A).tolist(), B=np.asarray(sysd.B).tolist(),
                       states=list(sysd.state_labels), A_continuous=self.A.tolist(), B_continuous=self.B.tolist())
        else:
            out.update(dt=None, A=self.A.tolist(), B=self.B.tolist())
        out["trim"] = self.trim.to_dict()
        out["limits"] = self.limits.to_dict()
        out["control_derivatives"] = {"rows": list(be.WRENCH), "cols": list(self.inputs),
                                      "dimensional": self.control_derivatives.tolist()}
        out["controllable"] = self.controllable
        out["stabilizable"] = self.stabilizable
        out["uncontrollable_modes"] = [m.to_dict() for m in self.uncontrollable_modes]
        out["modes"] = [m.to_dict() for m in self.controllability]
        out["A_differences"] = self.a_matrix_differences().to_dict()
        return out


def build_plant(vehicle: Vehicle | str, method: str = "analytical", inputs: tuple[str, ...] | None = None,
                model: be.BladeElementModel | None = None, trim: trim_mod.Trim | None = None) -> Plant:
    """The linear hover plant of a vehicle at its trim.

    Parameters
    ----------
    vehicle : Vehicle or str — vehicle, bundled name or path
    method : str — source of A: "analytical" (closed forms at the trimmed kinematics, default)
        or "blade-element" (the exact Jacobian of the strip model)
    inputs : tuple[str], optional — input names; default the vehicle file's ``[actuators] inputs``
    model : BladeElementModel, optional — reuse a built strip model
    trim : Trim, optional — reuse a trim of that model
    """
    v = load_vehicle(vehicle)
    if method not in METHODS:
        raise ArgumentError(f"method {method!r} is not known (allowed: {', '.join(METHODS)})")
    inputs = tuple(v.inputs if inputs is None else inputs)
    if not inputs:
        raise ArgumentError("a plant needs at least one input")
    if len(set(inputs)) != len(inputs):
        raise ArgumentError(f"inputs {inputs} name an input twice")
    mixer = mixer_matrix(inputs)
    model = model if model is not None else be.BladeElementModel(v)
    t = trim if trim is not None else trim_mod.trim(v, model)
    k = t.kinematics
    _f, J, P = model.averaged_jacobians(np.zeros(6), be.parameter_vector(k))
    J, P = np.array(J), np.array(P)
    control_derivatives = P @ mixer
    A_be = linear.hover_matrix(v, J)
    A_an = linear.hover_matrix(v, cf.flapping_damping(v, k).jacobian())
    B = np.zeros((len(STATES), len(inputs)))
    B[0:3] = control_derivatives[0:3] / v.mass
    B[3:6] = np.linalg.solve(v.inertia_matrix, control_derivatives[3:6])
    lim = [v.limits(name) for name in inputs]
    limits = InputLimits(names=inputs, lower=np.array([x[0] for x in lim]), upper=np.array([x[1] for x in lim]),
                         rate=np.array([x[2] for x in lim]))
    return Plant(vehicle=v, trim=t, method=method, inputs=inputs, A=A_an if method == "analytical" else A_be,
                 B=B, A_analytical=A_an, A_blade_element=A_be, control_derivatives=control_derivatives,
                 limits=limits, model=model)


def dominant_control_derivatives(plant: Plant) -> dict[str, ControlDerivative]:
    """For each input (by name), the wrench component it moves most (relative to weight and weight·R)."""
    scale = trim_mod.wrench_scale(plant.vehicle)
    out = {}
    for j, name in enumerate(plant.inputs):
        col = plant.control_derivatives[:, j] * scale
        i = int(np.argmax(np.abs(col)))
        out[name] = ControlDerivative(input=name, component=be.WRENCH[i], value=float(plant.control_derivatives[i, j]),
                                      normalised=dict(zip(be.WRENCH, map(float, col))))
    return out
