"""Closed-loop simulation of a plant with a controller, at three model fidelities.

1. ``linear``: the linear plant (by default the controller's design plant), exact
   zero-order hold over each wingbeat, wind entering through the airspeed derivatives;
2. ``averaged``: the nonlinear 6-DOF model with the cycle-averaged blade-element wrench;
3. ``resolved``: the nonlinear 6-DOF model with the wingbeat-resolved (time-periodic)
   wrench.

The controller samples once per wingbeat (or every ``sample_wingbeats`` beats) and its
output is held for the beat(s) — the wing kinematics change once per beat.  Actuator
saturation (range and rate limits of the vehicle file) always applies; one beat of
input delay and sensor noise are options.  States are perturbations from the hover
trim (the trim state is zero: body aligned with the stroke plane, at rest).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.linalg

from . import dynamics as dyn
from .linear import submatrix
from .modes import modal_analysis
from .controllers.base import Controller
from .errors import ArgumentError
from .plant import Plant, kinematic_parameters
from .scenarios import Scenario
from .signals import STATES

FIDELITIES: tuple[str, ...] = ("linear", "averaged", "resolved")
_I = {s: i for i, s in enumerate(STATES)}


@dataclass(frozen=True)
class SimulationOptions:
    """input_delay : apply each command one wingbeat late
    sensor_noise : std of the state measurement noise, as a fraction of each state's
        Bryson scale (0.1 U, 0.05 rad/beat, 10°, 1 R) [-]
    seed : random seed of the noise
    resolved_steps_per_beat : RK4 steps per beat of the resolved model (None: its default)
    """

    input_delay: bool = False
    sensor_noise: float = 0.0
    seed: int = 0
    resolved_steps_per_beat: int | None = None


@dataclass(frozen=True)
class Run:
    """One closed-loop run.  Arrays are per wingbeat; K = scenario.beats.

    t : (K+1,) — beat start times [s]
    x : (K+1, 12) — states at beat starts (NaN after a divergence)
    x_mean : (K, 12) — wingbeat-averaged states
    u_command : (K, m) — controller outputs;  u : (K, m) — inputs applied after saturation
    saturated : (K,) bool — any input at its range or rate limit
    reference : (K+1, 12); wind : (K, 3) world frame [m/s]
    diverged : bool — the attitude passed 90° or the state became non-finite
    """

    scenario: Scenario
    fidelity: str
    controller: str
    t: np.ndarray
    x: np.ndarray
    x_mean: np.ndarray
    u_command: np.ndarray
    u: np.ndarray
    saturated: np.ndarray
    reference: np.ndarray
    wind: np.ndarray
    diverged: bool
    inputs: tuple[str, ...]
    info: dict[str, Any] = field(default_factory=dict)


def initial_state(scenario: Scenario, plant: Plant) -> np.ndarray:
    """The initial state perturbation a scenario prescribes."""
    x0 = np.zeros(len(STATES))
    v = plant.vehicle
    if scenario.kind == "initial":
        x0[_I[scenario.state]] = scenario.amplitude.si(v)
    elif scenario.kind == "mode":
        x0 = mode_perturbation(plant, scenario.mode, scenario.amplitude.si(v))
    return x0


def mode_perturbation(plant: Plant, number: int, amplitude: float) -> np.ndarray:
    """Real part of mode ``number``'s eigenvector of the design plant's A, with its attitude
    angle (θ_b for 1–2, φ_b for 4–6) — or w/U for the heave mode 3 — equal to ``amplitude``."""

    sub = "longitudinal" if number <= 3 else "lateral"
    for m in modal_analysis(submatrix(plant.A, sub), sub, plant.vehicle):
        if m.number == number:
            break
    else:
        raise ArgumentError(f"{plant.vehicle.name}: the design plant has no mode numbered {number}")
    x0 = np.zeros(len(STATES))
    U, n = plant.vehicle.mean_flapping_speed, plant.flap_frequency
    for s, z in m.eigenvector.items():
        scale = U if s in ("u", "v", "w") else (n if s in ("p", "q", "r") else 1.0)
        x0[_I[s]] = z.real * scale
    key = "w" if number == 3 else ("theta_b" if number <= 3 else "phi_b")
    ref = x0[_I[key]] / (U if key == "w" else 1.0)
    return x0 * (amplitude / ref) if ref != 0 else x0


class _LinearStepper:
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

    def __call__(self, x, u, wind):
        g = np.concatenate([u, wind])
        return self.Ad @ x + self.Gd @ g, self.Psi @ x + self.Gamma @ g


#: cycle-average nodes per half-stroke of the averaged fidelity (see BladeElementModel)
AVERAGED_POINTS_PER_HALFSTROKE = 12


class _AveragedStepper:
    def __init__(self, plant: Plant):
        model = replace(plant.model, points_per_halfstroke=AVERAGED_POINTS_PER_HALFSTROKE)
        self.f = dyn.AveragedDynamics(model).beat
        self.plant = plant

    def __call__(self, x, u, wind):
        params = kinematic_parameters(self.plant.trim_params, self.plant.inputs, u)
        x_next = np.array(self.f(x, params, wind)).ravel()
        return x_next, 0.5 * (x + x_next)


def periodic_orbit(beat, params: np.ndarray, tol: float = 1e-13, max_iterations: int = 30) -> np.ndarray:
    """The hover's periodic orbit of the wingbeat-resolved model at phase 0.

    The state x* (velocities, rates, attitude; position and heading zero) that one beat
    maps back onto itself: Newton's method on x* = F(x*) with a finite-difference
    Jacobian of the one-beat map ``beat``.  The orbit is unstable open loop; it is the
    reference the resolved fidelity starts from and measures perturbations against.
    """
    idx = list(range(8))  # u v w p q r phi_b theta_b; psi_b and position drift freely
    x = np.zeros(len(STATES))
    wind = np.zeros(3)

    def residual(z):
        xx = np.zeros(len(STATES))
        xx[idx] = z
        return np.array(beat(xx, params, wind)[0]).ravel()[idx] - z

    z = x[idx]
    for _ in range(max_iterations):
        r = residual(z)
        if np.max(np.abs(r)) < tol:
            break
        h = 1e-7
        J = np.empty((len(idx), len(idx)))
        for j in range(len(idx)):
            dz = np.zeros(len(idx))
            dz[j] = h
            J[:, j] = (residual(z + dz) - residual(z - dz)) / (2 * h)
        z = z - np.linalg.solve(J, r)
    x[idx] = z
    return x


class _ResolvedStepper:
    """One beat of the resolved model.  The state it takes and returns is the beat-start
    state minus the *ripple* of the hover's periodic orbit — the orbit's phase-0 state
    minus its wingbeat mean — so a vehicle on the orbit reads as its mean motion and the
    controller is not fed the intra-beat oscillation (e.g. the pitch-rate swing)."""

    def __init__(self, plant: Plant, steps: int | None):
        d = dyn.ResolvedDynamics(plant.model) if steps is None else dyn.ResolvedDynamics(plant.model, steps_per_beat=steps)
        self.f = d.beat
        self.plant = plant
        self.orbit = periodic_orbit(self.f, plant.trim_params)
        mean = np.array(self.f(self.orbit, plant.trim_params, np.zeros(3))[1]).ravel()
        self.ripple = np.zeros(len(STATES))
        self.ripple[:8] = self.orbit[:8] - mean[:8]
        #: mean motion of the orbit (e.g. a slow climb where the averaged trim is not exact)
        self.orbit_mean = mean

    def __call__(self, x, u, wind):
        params = kinematic_parameters(self.plant.trim_params, self.plant.inputs, u)
        x_next, x_mean = self.f(x + self.ripple, params, wind)
        return np.array(x_next).ravel() - self.ripple, np.array(x_mean).ravel()


def _stepper(plant: Plant, fidelity: str, options: SimulationOptions):
    """Build (and keep with the plant, for its lifetime) the one-beat map of a fidelity."""
    key = (fidelity, options.resolved_steps_per_beat)
    cache = plant.simulation_cache
    if key not in cache:
        if fidelity == "linear":
            cache[key] = _LinearStepper(plant)
        elif fidelity == "averaged":
            cache[key] = _AveragedStepper(plant)
        else:
            cache[key] = _ResolvedStepper(plant, options.resolved_steps_per_beat)
    return cache[key]


def noise_scales(plant: Plant) -> np.ndarray:
    v = plant.vehicle
    U, n, R = v.mean_flapping_speed, plant.flap_frequency, v.wing_length
    return np.array([0.1 * U] * 3 + [0.05 * n] * 3 + [np.radians(10)] * 3 + [R] * 3)


def simulate(controller: Controller, scenario: Scenario, fidelity: str = "linear", plant: Plant | None = None,
             options: SimulationOptions = SimulationOptions()) -> Run:
    """Run ``scenario`` in closed loop with ``controller`` at ``fidelity``.

    Parameters
    ----------
    controller : Controller — reset before the run
    scenario : Scenario
    fidelity : str — "linear", "averaged" or "resolved"
    plant : Plant, optional — the simulated plant (default: the controller's design plant;
        the nonlinear fidelities use its blade-element model and trim)
    options : SimulationOptions
    """
    if fidelity not in FIDELITIES:
        raise ArgumentError(f"fidelity {fidelity!r} is not known (allowed: {', '.join(FIDELITIES)})")
    plant = controller.plant if plant is None else plant
    if tuple(plant.inputs) != tuple(controller.inputs):
        raise ArgumentError(f"controller inputs {controller.inputs} differ from the plant's {plant.inputs}")
    step = _stepper(plant, fidelity, options)
    K, m, v = scenario.beats, len(plant.inputs), plant.vehicle
    dt = plant.dt
    every = max(1, int(round(controller.sample_time / dt)))
    lower, upper = plant.limits.lower, plant.limits.upper
    rate = plant.limits.per_beat(dt)
    rng = np.random.default_rng(options.seed)
    scales = noise_scales(plant)
    wind = scenario.wind(v)
    x = np.full((K + 1, len(STATES)), np.nan)
    x_mean = np.full((K, len(STATES)), np.nan)
    refs = np.array([scenario.reference(v, k) for k in range(K + 1)])
    u_cmd = np.full((K, m), np.nan)
    u_app = np.full((K, m), np.nan)
    sat = np.zeros(K, dtype=bool)
    x[0] = initial_state(scenario, plant)
    controller.reset()
    held = np.zeros(m)
    previous = np.zeros(m)   # the input applied in the previous beat (trim = 0)
    pending = np.zeros(m)    # for the one-beat delay
    diverged = False
    for k in range(K):
        if k % every == 0:
            measured = x[k] + (options.sensor_noise * scales * rng.standard_normal(len(STATES))
                               if options.sensor_noise > 0 else 0.0)
            held = np.asarray(controller.step(measured, refs[k]), dtype=float)
        u_cmd[k] = held
        wanted = pending if options.input_delay else held
        pending = held
        u = np.clip(wanted, lower, upper)
        u = np.clip(u, previous - rate, previous + rate)
        sat[k] = bool(np.any(np.abs(u - wanted) > 1e-12 * np.maximum(1.0, np.abs(wanted))))
        u_app[k] = u
        previous = u
        x_next, xm = step(x[k], u, wind[k])
        x_mean[k] = xm
        if not np.all(np.isfinite(x_next)) or max(abs(x_next[_I["phi_b"]]), abs(x_next[_I["theta_b"]])) > np.pi / 2:
            diverged = True
            break
        x[k + 1] = x_next
    return Run(scenario=scenario, fidelity=fidelity, controller=controller.name,
               t=np.arange(K + 1) * dt, x=x, x_mean=x_mean, u_command=u_cmd, u=u_app, saturated=sat,
               reference=refs, wind=wind, diverged=diverged, inputs=tuple(plant.inputs),
               info={"sample_wingbeats": every, "input_delay": options.input_delay,
                     "sensor_noise": options.sensor_noise, "seed": options.seed})


def open_loop(plant: Plant):
    """A controller that does nothing (u = 0): the open-loop vehicle, for comparison."""
    from .controllers.spec import parse_spec

    spec = parse_spec({"name": "open_loop", "type": "lqr", "integral_action": False}, "<open loop>")
    return Controller(name="open_loop", kind="open_loop", plant=plant, spec=spec, dt=plant.dt,
                      K=np.zeros((len(plant.inputs), len(STATES))),
                      closed_loop_eigenvalues=np.linalg.eigvals(np.asarray(plant.discrete().A)), integral=False)
