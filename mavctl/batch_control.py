"""Controllability, the default LQR and its gust response for a batch of hover plants.

Given the hover matrices A (B, 12, 12) and B (B, 12, m) of many designs (from
:mod:`mavctl.batch_linear`, or per design from the strip model), numpy over the leading axis:

- :func:`controllability` — the PBH test of :func:`mavctl.modes.pbh` at each eigenvalue of
  A (the eight of the two blocks and the position/heading integrators at 0), in the same
  scaled coordinates (states by :func:`mavctl.scales.state_scales`, inputs by their range);
- :func:`lqr` — the discrete LQR of a spec (:func:`mavctl.controllers.lqr.lqr_gain` with
  :func:`mavctl.controllers.base.bryson_weights`, integral action and one-beat sampling as
  the spec says) by the structure-preserving doubling algorithm, in Bryson-scaled
  coordinates;
- :func:`gust_input_use` — the largest commanded input ÷ its limit over the default gusts,
  the ``peak_command`` of :func:`mavctl.metrics.compute_metrics` for the LQR on the linear
  fidelity (:class:`mavctl.simulators.LinearStepper`) while no input saturates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .batch import Designs
from .controllers.base import INTEGRATED
from .controllers.spec import ControllerSpec
from .scenario_kinds import GustScenario
from .signals import STATE_INDEX

#: PBH rank tolerance (as :func:`mavctl.modes.pbh`)
PBH_RTOL = 1e-9


def state_scales(d: Designs, flap_frequency: np.ndarray) -> np.ndarray:
    """(B, 12) :func:`mavctl.scales.state_scales` per design (U of the design's own kinematics)."""
    U, R = d.mean_flapping_speed, d.wing_length
    one = np.ones(len(d))
    return np.stack([U, U, U] + [flap_frequency] * 3 + [one] * 3 + [R, R, R], axis=1)


def input_ranges(d: Designs, inputs: tuple[str, ...], flap_frequency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, m) lower and upper input limits (:meth:`mavctl.vehicle.Vehicle.limits`; ±10% of n for
    a flap-frequency input without limits in the file)."""
    lo, hi = np.zeros((len(d), len(inputs))), np.zeros((len(d), len(inputs)))
    for j, name in enumerate(inputs):
        given = [e for e in d.base.actuator_limits if e[0] == name]
        if name == "flap_frequency" and not given:
            lo[:, j], hi[:, j] = -0.1 * flap_frequency, 0.1 * flap_frequency
        else:
            lo[:, j], hi[:, j] = d.base.limits(name)[:2]
    return lo, hi


@dataclass(frozen=True)
class BatchControllability:
    """controllable, stabilizable : (B,) bool — every mode / every unstable mode controllable;
    uncontrollable : (B,) int — how many of the tested eigenvalues are not."""

    controllable: np.ndarray
    stabilizable: np.ndarray
    uncontrollable: np.ndarray


def controllability(A: np.ndarray, B: np.ndarray, scales: np.ndarray, input_range: np.ndarray,
                    eigenvalues: np.ndarray) -> BatchControllability:
    """PBH test at ``eigenvalues`` (B, k) (one of each pair suffices) and at 0."""
    As = A * scales[:, None, :] / scales[:, :, None]
    Bs = B * input_range[:, None, :] / scales[:, :, None]
    lam = np.concatenate([eigenvalues, np.zeros((len(A), 1))], axis=1)  # (B, k+1)
    n = A.shape[1]
    M = lam[:, :, None, None] * np.eye(n) - As[:, None]
    M = np.concatenate([M, np.broadcast_to(Bs[:, None], M.shape[:2] + Bs.shape[1:]).astype(complex)], axis=3)
    s = np.linalg.svd(M, compute_uv=False)
    rank_ok = s[..., -1] > PBH_RTOL * np.maximum(s[..., 0], 1.0)
    unstable = lam.real >= 0
    bad = ~rank_ok
    return BatchControllability(controllable=~bad.any(axis=1), stabilizable=~(bad & unstable).any(axis=1),
                                uncontrollable=bad.sum(axis=1))


def expm(M: np.ndarray, terms: int = 18) -> np.ndarray:
    """(B, n, n) matrix exponentials: Taylor series after scaling each to ‖M/2^s‖₁ ≤ 1/2, then s
    squarings (per design, so a design's result does not depend on the others in the batch)."""
    norm = np.abs(M).sum(axis=1).max(axis=1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    X = M / (2.0 ** s)[:, None, None]
    E = np.broadcast_to(np.eye(M.shape[1]), M.shape).copy()
    term = E.copy()
    for k in range(1, terms + 1):
        term = term @ X / k
        E = E + term
    for i in range(int(s.max(initial=0))):
        more = s > i
        E[more] = E[more] @ E[more]
    return E


def zero_order_hold(A: np.ndarray, G: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Gd) of ẋ = A x + G g with g held over dt (B,): one batched :func:`expm`."""
    n, k = A.shape[1], G.shape[2]
    M = np.zeros((len(A), n + k, n + k))
    M[:, :n, :n], M[:, :n, n:] = A, G
    E = expm(M * dt[:, None, None])
    return E[:, :n, :n], E[:, :n, n:]


def bryson(d: Designs, spec: ControllerSpec, scales: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           flap_frequency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, 12 [+3]) diag Q and (B, m) diag R of :func:`mavctl.controllers.base.bryson_weights`."""
    w = spec.weights
    fraction = np.array([w.velocity] * 3 + [w.rate] * 3 + [w.attitude] * 2 + [w.heading] + [w.position] * 3)
    q = 1.0 / (fraction * scales) ** 2
    if spec.integral_action:
        qi = 1.0 / (w.position_integral * d.wing_length / flap_frequency) ** 2
        q = np.concatenate([q, np.repeat(qi[:, None], len(INTEGRATED), axis=1)], axis=1)
    return q, 1.0 / (w.input * 0.5 * (hi - lo)) ** 2


def augment(Ad: np.ndarray, Bd: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Append the x, y, z integrators ξ⁺ = ξ + dt·(x, y, z) (:func:`augment_with_integrators`)."""
    b, n, m = Bd.shape
    k = len(INTEGRATED)
    A = np.zeros((b, n + k, n + k))
    A[:, :n, :n] = Ad
    A[:, n:, n:] = np.eye(k)
    for i, s in enumerate(INTEGRATED):
        A[:, n + i, STATE_INDEX[s]] = dt
    return A, np.concatenate([Bd, np.zeros((b, k, m))], axis=1)


def dare(A: np.ndarray, B: np.ndarray, q: np.ndarray, r: np.ndarray, tol: float = 1e-13,
         max_iterations: int = 100) -> np.ndarray:
    """(B, n, n) stabilising solutions of the discrete Riccati equations (diagonal Q, R given as
    (B, n), (B, m)), by the structure-preserving doubling algorithm; NaN where it fails."""
    Ak = A.copy()
    G = B @ (B.transpose(0, 2, 1) / r[:, :, None])
    H = np.zeros_like(A)
    H[:, np.arange(A.shape[1]), np.arange(A.shape[1])] = q
    eye = np.eye(A.shape[1])
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        return _doubling(Ak, G, H, eye, tol, max_iterations)


def _doubling(Ak, G, H, eye, tol, max_iterations) -> np.ndarray:
    n = Ak.shape[1]
    converged = np.zeros(len(Ak), bool)
    for _ in range(max_iterations):
        W = eye + G @ H
        rhs = np.concatenate([Ak, G], axis=2)
        try:
            sol = np.linalg.solve(W, rhs)
        except np.linalg.LinAlgError:  # some design's W is singular: it has no solution
            sol = np.full_like(rhs, np.nan)
            for i in range(len(W)):
                try:
                    sol[i] = np.linalg.solve(W[i], rhs[i])
                except np.linalg.LinAlgError:
                    pass
        WA, WG = sol[:, :, :n], sol[:, :, n:]
        H_new = H + Ak.transpose(0, 2, 1) @ H @ WA
        G = G + Ak @ WG @ Ak.transpose(0, 2, 1)
        Ak = Ak @ WA
        change = np.abs(H_new - H).max(axis=(1, 2)) / np.maximum(np.abs(H_new).max(axis=(1, 2)), 1e-300)
        H = 0.5 * (H_new + H_new.transpose(0, 2, 1))
        converged = change <= tol
        if converged.all() or not np.isfinite(change).any():
            break
    H[~converged] = np.nan
    return H


@dataclass(frozen=True)
class BatchLQR:
    """The spec's LQR per design.

    K : (B, m, n) — u = −K x̃, SI (n = 15 with integral action)
    S : (B, n, n) — Riccati solution, SI
    cost : (B,) — trace of S in Bryson-scaled coordinates ÷ n: the mean cost-to-go from an
        initial error of one allowed excursion in a random direction [-]
    spectral_radius : (B,) — max |eig(Ad − Bd K)| (< 1: stable)
    Ad, Bd, Ed : the ZOH plant (with integrators) and its wind input, for :func:`gust_input_use`
    ok : (B,) bool — solved and stable
    """

    K: np.ndarray
    S: np.ndarray
    cost: np.ndarray
    spectral_radius: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Ed: np.ndarray
    ok: np.ndarray


def lqr(d: Designs, A: np.ndarray, B: np.ndarray, spec: ControllerSpec, flap_frequency: np.ndarray) -> BatchLQR:
    """The discrete LQR of ``spec`` (``time = "discrete"``) for each design's (A, B) at trim."""
    if not spec.discrete or spec.type != "lqr":
        raise ValueError("batch LQR: the spec must be a discrete lqr spec")
    dt = spec.sample_wingbeats / flap_frequency
    E = np.zeros((len(A), 12, 3))
    E[:, 0:6] = -A[:, 0:6, 0:3]  # wind: aerodynamics sees ν − wind (LinearStepper)
    scales = state_scales(d, flap_frequency)
    lo, hi = input_ranges(d, d.base.inputs, flap_frequency)
    q, r = bryson(d, spec, scales, lo, hi, flap_frequency)
    sx, su = 1.0 / np.sqrt(q), 1.0 / np.sqrt(r)
    # the hold in Bryson-scaled coordinates, where A·dt is of order one (SI entries span 1e20)
    sg = np.concatenate([su, scales[:, :3]], axis=1)
    s12 = sx[:, :12]
    Ad, Gd = zero_order_hold(A * s12[:, None, :] / s12[:, :, None],
                             np.concatenate([B, E], axis=2) * sg[:, None, :] / s12[:, :, None], dt)
    Ad, Gd = Ad * s12[:, :, None] / s12[:, None, :], Gd * s12[:, :, None] / sg[:, None, :]
    m = B.shape[2]
    Bd, Ed = Gd[:, :, :m], Gd[:, :, m:]
    if spec.integral_action:
        Ad, BE = augment(Ad, np.concatenate([Bd, Ed], axis=2), dt)
        Bd, Ed = BE[:, :, :m], BE[:, :, m:]
    As = Ad * sx[:, None, :] / sx[:, :, None]
    Bs = Bd * su[:, None, :] / sx[:, :, None]
    Ss = dare(As, Bs, np.ones_like(q), np.ones_like(r))
    BtS = Bs.transpose(0, 2, 1) @ Ss
    Ks = np.linalg.solve(np.eye(m) + BtS @ Bs, BtS @ As)
    K = su[:, :, None] * Ks / sx[:, None, :]
    S = Ss / sx[:, :, None] / sx[:, None, :]
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(K).all(axis=(1, 2))
        rho = np.full(len(A), np.nan)
        rho[finite] = np.abs(np.linalg.eigvals(Ad[finite] - Bd[finite] @ K[finite])).max(axis=1)
    ok = finite & (rho < 1 - 1e-9)
    cost = np.trace(Ss, axis1=1, axis2=2) / Ss.shape[1]
    return BatchLQR(K=K, S=S, cost=np.where(ok, cost, np.nan), spectral_radius=rho, Ad=Ad, Bd=Bd, Ed=Ed, ok=ok)


def gust_input_use(d: Designs, control: BatchLQR, gusts: list[GustScenario], input_limit: np.ndarray) -> np.ndarray:
    """(B,) the largest |commanded input| ÷ max(|min|, |max|) over ``gusts`` on the linear closed loop.

    All gusts run at once: the state is (B, n, gusts), u_k = −K x_k, x_{k+1} = Ad x_k + Bd u_k + Ed w_k.
    """
    if not gusts:
        return np.full(len(d), math.nan)
    U = d.mean_flapping_speed
    beats = max(g.beats for g in gusts)
    wind = np.zeros((beats, 3, len(gusts)))  # per unit of each gust's speed
    speed = np.zeros((len(d), len(gusts)))
    for j, g in enumerate(gusts):
        wind[:g.beats, :, j] = g.wind(d.base) / (g.speed.si(d.base) or 1.0)
        speed[:, j] = g.speed.value * U if g.speed.unit == "U" else g.speed.value
    running = np.array([[k < g.beats for g in gusts] for k in range(beats)])
    closed = control.Ad - control.Bd @ control.K
    x = np.zeros(control.Ad.shape[:2] + (len(gusts),))
    worst = np.zeros(len(d))
    limit = input_limit[:, :, None]
    for k in range(beats):
        u = -(control.K @ x)
        worst = np.maximum(worst, np.abs(np.where(running[k], u / limit, 0.0)).max(axis=(1, 2)))
        x = closed @ x + (control.Ed @ wind[k]) * speed[:, None, :]
    return np.where(control.ok, worst, math.nan)
