"""Continuous turbulence at hover: Dryden-form shaping filters in time, one sample per wingbeat.

The spatial Dryden model shapes turbulence by L/V, the time an eddy of scale L takes to
pass at airspeed V; at hover V → 0 and that time scale is undefined.  The time-domain
model here takes the correlation time τ directly (in wingbeats) and applies Dryden's
spectral shapes in time: the along-wind component through σ·√(2τ)/(1 + τs), the two
cross components through σ·√τ·(1 + √3 τs)/(1 + τs)², each driven by unit white noise and
normalised so its stationary standard deviation is exactly σ (the stated intensity).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .errors import ArgumentError

#: the correlation times τ the filters are discretised for [wingbeats]: below half a beat the
#: one-beat discretisation (and the beat-frozen wind) means nothing, above it the series is constant
TAU_RANGE: tuple[float, float] = (0.5, 100000.0)


def _shaping_filters(tau: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(A, B, C) of the along-wind and cross-wind Dryden shapes with time constant τ [beats]."""
    along = (np.array([[-1 / tau]]), np.array([[1.0]]), np.array([[math.sqrt(2 * tau) / tau]]))
    # √τ (1 + √3 τ s)/(1 + τ s)² in controllable canonical form
    a1, a0 = 2 / tau, 1 / tau**2
    b1, b0 = math.sqrt(tau) * math.sqrt(3) * tau / tau**2, math.sqrt(tau) / tau**2
    cross = (np.array([[0.0, 1.0], [-a0, -a1]]), np.array([[0.0], [1.0]]), np.array([[b0, b1]]))
    return [along, cross, cross]


def dryden_turbulence(beats: int, sigma: float, tau: float, seed: int) -> np.ndarray:
    """Three components of Dryden-form turbulence, one sample per wingbeat, std σ each.

    beats : number of samples [wingbeats]
    sigma : intensity, the standard deviation of every component [m/s]
    tau : correlation time [wingbeats]
    seed : random seed (the same seed gives the same series)
    Returns (beats, 3): along-wind, cross-wind, cross-wind [m/s].

    Exact discretisation (one beat) of each shaping filter driven by continuous unit white
    noise; each is normalised by its stationary standard deviation, so the stated
    intensity σ is the standard deviation of every component.  Starts in the stationary
    distribution.
    """
    lo, hi = TAU_RANGE
    if not (isinstance(tau, (int, float)) and lo <= tau <= hi):
        raise ArgumentError(f"turbulence correlation time {tau!r} wingbeats is out of range [{lo:g}, {hi:g}]")
    if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma >= 0):
        raise ArgumentError(f"turbulence intensity must be a finite number >= 0 m/s, got {sigma!r}")
    rng = np.random.default_rng(seed)
    out = np.zeros((beats, 3))
    for c, (A, B, C) in enumerate(_shaping_filters(tau)):
        n = A.shape[0]
        Ad = scipy.linalg.expm(A)
        # covariance of the discretised noise over one beat: ∫ e^{As} B Bᵀ e^{Aᵀs} ds (Van Loan)
        M = np.block([[-A, B @ B.T], [np.zeros((n, n)), A.T]])
        E = scipy.linalg.expm(M)
        Qd = E[n:, n:].T @ E[:n, n:]
        Qd = 0.5 * (Qd + Qd.T)
        P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)  # stationary covariance
        std = math.sqrt(float((C @ P @ C.T)[0, 0]))
        Lq = np.linalg.cholesky(Qd + 1e-300 * np.eye(n))
        x = np.linalg.cholesky(P) @ rng.standard_normal(n)
        for k in range(beats):
            out[k, c] = float((C @ x)[0]) / std * sigma
            x = Ad @ x + Lq @ rng.standard_normal(n)
    return out
