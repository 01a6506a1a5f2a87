"""One-beat maps of the closed-loop fidelities, and the resolved model's periodic hover orbit.

Each simulator maps the beat-start state perturbation x [12], the input held over the beat
u [m] (perturbation of the trim kinematics) and the world-frame wind w [3, m/s] onto
(x at the next beat start, the state averaged over the beat):

1. :class:`LinearStepper` — the linear plant, exact zero-order hold over the beat, wind
   entering through the airspeed derivatives;
2. :class:`AveragedStepper` — the nonlinear 6-DOF model with the cycle-averaged
   blade-element wrench;
3. :class:`ResolvedStepper` — the nonlinear 6-DOF model with the wingbeat-resolved
   (time-periodic) wrench, measured against its periodic hover orbit
   (:func:`mavctl.periodic.periodic_trim`).

:func:`stepper` builds one and keeps it with the plant (``plant.simulation_cache``) for
the plant's lifetime.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import replace
from typing import Callable, Union

import casadi as ca
import numpy as np
import scipy.linalg

from . import blade_element as be
from . import dynamics as dyn
from . import periodic as per
from .errors import ArgumentError
from .plant import Plant, mixer_matrix
from .signals import FIDELITIES, STATES

#: cycle-average nodes per half-stroke of the averaged fidelity (see BladeElementModel), whose
#: rhs carries the defect correction of :func:`averaged_beat` (the trim stays its equilibrium).
#: The study: ``_averaged_error`` of tests/test_speed_invariants.py, 20 open-loop beats from
#: 0.1 U / 0.1 rad (every state; "mirrored": all signs flipped) against 48 nodes and 8 RK4
#: steps, at the fidelity's own steps per beat (1; hawkmoth 2), without / with the correction::
#:
#:     nodes  fruit fly        hawkmoth         bumblebee        stalk-eyed fly (0.05)
#:     6      1.2e-2/1.3e-2    1.8e-2/2.1e-2    3.6e-3/4.0e-3    1.1e-2/1.1e-2
#:     7      1.9e-3/1.7e-3    3.6e-3/2.0e-3    8.8e-4/9.1e-4    1.7e-3/1.1e-3
#:     8      1.9e-3/1.9e-3    4.8e-3/4.8e-3    1.4e-3/1.4e-3    5.6e-4/3.7e-4
#:     12     5.3e-4/5.3e-4    1.9e-3/1.9e-3    7.3e-4/7.3e-4    9.8e-4/9.8e-4
#:     mirrored start:
#:     6      1.1e-2/1.2e-2    2.5e-2/2.8e-2    1.5e-3/1.5e-3    8.0e-3/8.6e-3
#:     7      2.8e-3/2.3e-3    5.2e-3/4.0e-3    1.0e-3/9.7e-4    2.9e-3/1.4e-3
#:     8      1.2e-3/1.2e-3    3.2e-3/4.2e-3    6.0e-4/5.6e-4    7.4e-4/2.5e-4
#:     12     5.3e-4/5.3e-4    3.5e-3/3.5e-3    3.7e-4/3.7e-4    4.2e-4/4.2e-4
#:
#: The stalk-eyed fly starts from 0.05 U / 0.05 rad: from 0.1 it tumbles (3.4 rad of roll and
#: 44 rad/s of roll rate by beat 20) and no resolution converges over 20 beats (0.94 at 12
#: nodes, also with 4 RK4 steps); over its first 10 beats 6.2e-2, 3.3e-2, 4.3e-2 and 7.0e-3 at
#: 6, 7, 8 and 12 nodes, with or without the correction.  Odd node counts put a node at
#: mid-stroke: 7 is no worse than 8 in the worst case of each vehicle (4.0e-3 against 4.8e-3,
#: the hawkmoth; a margin of 2.5 on the 1% tolerance) at 7/8 of the cost, 6 fails.
#: Hover drift, the largest |x_next| in state scales after one beat from the trim (fruit fly,
#: hawkmoth, stalk-eyed fly, bumblebee): uncorrected 6 nodes 1.6e-5, 6.2e-5, 1.4e-5, 5.9e-6;
#: 7 nodes 8.2e-6, 3.1e-5, 7.3e-6, 3.0e-6; 8 nodes 2.9e-6, 1.1e-5, 2.6e-6, 1.0e-6; 12 nodes
#: 2.0e-9, 7.6e-9, 1.8e-9, 7.2e-10; corrected ≤ 3.2e-16 at every node count.  The correction
#: changes the responses above by little either way (it is a constant ẋ of 1e-6 to 1e-5 of the
#: scales a beat).
AVERAGED_POINTS_PER_HALFSTROKE = 7

#: the dynamic states of the periodic orbit: u v w p q r phi_b theta_b (psi_b and the
#: position drift freely)
ORBIT_STATES = 8


class LinearStepper:
    """Exact zero-order hold of (A, B) over one beat, and the beat mean (1/dt) ∫ x ds."""

    def __init__(self, plant: Plant):
        A, B = plant.A, plant.B
        n, m = B.shape
        E = np.zeros((n, 3))
        E[0:6] = -A[0:6, 0:3]  # aerodynamics sees ν − wind (zero attitude at trim)
        G = np.hstack([B, E])
        dt = plant.dt
        M = scipy.linalg.expm(np.block([[A, G], [np.zeros((G.shape[1], n + G.shape[1]))]]) * dt)
        self.Ad, self.Gd = M[:n, :n], M[:n, n:]
        # mean over the beat: (1/dt) ∫0^dt x(s) ds = Ψ x0 + Γ g, from one larger expm
        N = np.zeros((2 * n + G.shape[1], 2 * n + G.shape[1]))
        N[:n, n:2 * n] = np.eye(n) / dt
        N[n:2 * n, n:2 * n] = A
        N[n:2 * n, 2 * n:] = G
        Mm = scipy.linalg.expm(N * dt)
        self.Psi, self.Gamma = Mm[:n, n:2 * n], Mm[:n, 2 * n:]

    def __call__(self, x: np.ndarray, u: np.ndarray, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = np.concatenate([u, wind])
        return self.Ad @ x + self.Gd @ g, self.Psi @ x + self.Gamma @ g

    def many(self, X: np.ndarray, U: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beat of N vehicles at once: rows of X (N, 12), U (N, m), W (N, 3); one matrix
        product per output (round-off from :meth:`__call__`: another order of the sums)."""
        G = np.hstack([U, W])
        return X @ self.Ad.T + G @ self.Gd.T, X @ self.Psi.T + G @ self.Gamma.T


@functools.lru_cache(maxsize=32)
def averaged_beat(model: be.BladeElementModel, steps_per_beat: int, trim_params: tuple[float, ...],
                  points_per_halfstroke: int = AVERAGED_POINTS_PER_HALFSTROKE,
                  corrected: bool = True) -> ca.Function:
    """The averaged fidelity's one-beat map ``(x[12], params[9], wind[3]) -> x_next[12]``:
    ``steps_per_beat`` RK4 steps of the cycle average on ``points_per_halfstroke`` nodes of
    ``model`` (the plant's model, whose trim ``trim_params`` is), with the defect correction
    (``corrected``): ẋ = f_N(x, params, wind) − [f_N(0, trim, 0) − f_model(0, trim, 0)]
    (:func:`mavctl.dynamics.hover_defect`), so that the trim is this map's equilibrium to
    round-off.  Built once per (equal) model and trim: plants of one vehicle (one per
    controller) share it."""
    coarse = replace(model, points_per_halfstroke=points_per_halfstroke)
    offset = tuple(float(c) for c in dyn.hover_defect(coarse, model, np.asarray(trim_params, float))) \
        if corrected else None
    return dyn.AveragedDynamics(coarse, steps_per_beat=steps_per_beat, rhs_offset=offset).beat


class NumericCall:
    """A CasADi function evaluated on numpy arrays through its own buffers
    (``Function.buffer``): no DM is made per call, which costs more than a small
    function itself.  ``call(*args)`` copies the arguments (1-D, a matrix argument in
    column-major order) in and returns fresh copies of the outputs (1-D, likewise).
    Each thread gets its own buffers."""

    def __init__(self, f: ca.Function):
        self.f = f
        self._local = threading.local()

    def _buffers(self):
        b = getattr(self._local, "b", None)
        if b is None:
            f = self.f
            args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
            res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
            buf, trigger = f.buffer()
            for i, a in enumerate(args):
                buf.set_arg(i, memoryview(a))
            for i, r in enumerate(res):
                buf.set_res(i, memoryview(r))
            b = self._local.b = (args, res, trigger, buf)
        return b

    def __call__(self, *values) -> list[np.ndarray]:
        try:
            args, res, trigger, _buf = self._local.b
        except AttributeError:
            args, res, trigger, _buf = self._buffers()
        for a, v in zip(args, values):
            a[:] = v
        trigger()
        return [r.copy() for r in res]


def numeric(f: ca.Function):
    """:class:`NumericCall` of ``f`` where CasADi has ``Function.buffer``, else a plain call
    returning numpy arrays (the same values)."""
    try:
        call = NumericCall(f)
        call._buffers()
        return call
    except (AttributeError, TypeError, NotImplementedError, RuntimeError):
        return lambda *values: [np.array(r).ravel(order="F") for r in
                                f.call([ca.reshape(ca.DM(v), *f.size_in(i)) for i, v in enumerate(values)])]


class _Mapped:
    """What the nonlinear steppers share: numeric calls of their beat ``f``, one and mapped."""

    def _params(self, u) -> np.ndarray:
        """The kinematic parameters of input ``u``: params0 + mixer·u.  ``ndarray.dot`` costs half
        of ``@`` on these small arrays, with the same values: a mixer row has at most two entries,
        each ±1, so every order of the sum rounds once, alike."""
        return self.params0 + self.mixer.dot(u)

    def _many(self, X: np.ndarray, U: np.ndarray, W: np.ndarray) -> list[np.ndarray]:
        """``f`` on the rows of X (N, 12), U (N, m), W (N, 3): one mapped call (``f.map(N)``,
        serial: each column runs the instructions of one call, so the values are a single
        call's), outputs as (N, 12) arrays."""
        n = len(X)
        call = self._maps.get(n)
        if call is None:
            call = self._maps[n] = numeric(self.f.map(n))
        P = self.params0 + U @ self.mixer.T
        return [r.reshape(n, -1) for r in call(np.ravel(X), np.ravel(P), np.ravel(W))]


class AveragedStepper(_Mapped):
    """One beat of the cycle-averaged nonlinear model; the beat mean is the trapezoid of the ends.
    RK4 steps per beat: :func:`mavctl.dynamics.steps_for` of the plant's hover matrix."""

    def __init__(self, plant: Plant):
        self.steps_per_beat = dyn.steps_for(plant.A, plant.flap_frequency)
        self.f = averaged_beat(plant.model, self.steps_per_beat, tuple(plant.trim_params))
        self.plant = plant
        #: kinematic parameters at trim, and the mixer of the plant's inputs
        self.params0, self.mixer = np.asarray(plant.trim_params, float), mixer_matrix(tuple(plant.inputs))
        self._call, self._maps = numeric(self.f), {}

    def __call__(self, x: np.ndarray, u: np.ndarray, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x_next, = self._call(x, self._params(u), wind)
        mean = x + x_next
        mean *= 0.5  # 0.5 * (x + x_next), one temporary fewer
        return x_next, mean

    def many(self, X: np.ndarray, U: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beat of N vehicles at once: rows of X (N, 12), U (N, m), W (N, 3); one mapped
        CasADi call, each row equal to :meth:`__call__` of it."""
        X_next, = self._many(X, U, W)
        return X_next, 0.5 * (X + X_next)


def periodic_orbit(beat: Callable, params: np.ndarray) -> np.ndarray:
    """The periodic orbit of the wingbeat-resolved model at phase 0 at *fixed* kinematics [12].

    The state x* (velocities, rates, attitude; position and heading zero) that one beat
    ``beat(x, params, wind) -> (x_next, x_mean)`` maps back onto itself, by
    :func:`mavctl.periodic.periodic_orbit` (Newton on the exact Jacobian, SI residual
    ≤ 1e-9).  At the averaged trim kinematics this orbit climbs or sinks slowly; the
    resolved fidelity uses :func:`mavctl.periodic.periodic_trim` instead, which also trims
    the kinematics so that the orbit's mean velocity is zero.
    """
    wind = np.zeros(3)
    mean = np.array(beat(np.zeros(len(STATES)), params, wind)[1]).ravel()
    guess = np.zeros(len(STATES))
    guess[:ORBIT_STATES] = -mean[:ORBIT_STATES]
    scale = np.zeros(len(STATES))
    scale[:ORBIT_STATES] = 1.0
    return per.periodic_orbit(lambda x: beat(x, params, ca.DM(wind))[0], guess, scale)


class ResolvedStepper(_Mapped):
    """One beat of the resolved model about its periodic hover orbit
    (:func:`mavctl.periodic.periodic_trim`: trimmed kinematics and phase-0 state, zero mean
    velocity).  The state it takes and returns is the beat-start state minus the orbit's
    phase-0 state, and the beat mean it returns is the mean minus the orbit's mean, so the
    unperturbed vehicle reads as zero and the controller is not fed the intra-beat
    oscillation (e.g. the pitch-rate swing).  The input u is a perturbation of the periodic
    trim's kinematics (``self.trim.params``)."""

    def __init__(self, plant: Plant, steps: int | None = None):
        self.f, trim = _resolved_parts(plant, steps)
        self.plant = plant
        #: the periodic hover the perturbations are measured against
        self.trim = trim
        self.params0, self.mixer = np.asarray(trim.params, float), mixer_matrix(tuple(plant.inputs))
        self._call, self._maps = numeric(self.f), {}

    def __call__(self, x: np.ndarray, u: np.ndarray, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        trim = self.trim
        x_next, x_mean = self._call(x + trim.orbit_state, self._params(u), wind)
        x_next -= trim.orbit_state  # the call's outputs are fresh arrays
        x_mean -= trim.mean_state
        return x_next, x_mean

    def many(self, X: np.ndarray, U: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The beat of N vehicles at once (see :meth:`AveragedStepper.many`)."""
        X_next, X_mean = self._many(X + self.trim.orbit_state, U, W)
        return X_next - self.trim.orbit_state, X_mean - self.trim.mean_state


#: (model, trim parameters, trim variable, steps) -> (beat, periodic trim), shared by the
#: plants of one vehicle (one per controller)
_RESOLVED_PARTS: dict = {}


def _resolved_parts(plant: Plant, steps: int | None) -> tuple[ca.Function, per.PeriodicTrim]:
    key = (plant.model, tuple(plant.trim_params), plant.trim.trim_variable, steps)
    if key not in _RESOLVED_PARTS:
        if len(_RESOLVED_PARTS) >= 32:
            _RESOLVED_PARTS.pop(next(iter(_RESOLVED_PARTS)))
        d = per.resolved_dynamics(plant, steps)
        _RESOLVED_PARTS[key] = (d.beat, per.periodic_trim(plant, steps_per_beat=d.steps_per_beat))
    return _RESOLVED_PARTS[key]


Stepper = Union[LinearStepper, AveragedStepper, ResolvedStepper]


def stepper(plant: Plant, fidelity: str, resolved_steps_per_beat: int | None = None) -> Stepper:
    """The one-beat map of ``fidelity`` (one of :data:`mavctl.signals.FIDELITIES`) for
    ``plant``, built once and kept with the plant for its lifetime.

    resolved_steps_per_beat : RK4 steps per beat of the resolved model (None: its default)
    """
    if fidelity not in FIDELITIES:
        raise ArgumentError(f"fidelity {fidelity!r} is not known (allowed: {', '.join(FIDELITIES)})")
    key = (fidelity, resolved_steps_per_beat)
    cache = plant.simulation_cache
    if key not in cache:
        if fidelity == "linear":
            cache[key] = LinearStepper(plant)
        elif fidelity == "averaged":
            cache[key] = AveragedStepper(plant)
        else:
            cache[key] = ResolvedStepper(plant, resolved_steps_per_beat)
    return cache[key]
