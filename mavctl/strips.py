"""The wings' spanwise strips: a chord distribution that reproduces the vehicle's r̂1, r̂2, r̂3.

Strips sit at the nodes of a Gauss–Jacobi rule whose weights are a chord distribution
that reproduces the vehicle's r̂1, r̂2 and r̂3 exactly (a beta distribution tilted by the
exponential of a cubic), so derivatives about hover — which depend on the chord only through
those moments — come out exact with four strips or more (:mod:`mavctl.blade_element`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from .errors import ArgumentError
from .vehicle import Vehicle, unit_gauss_legendre

__all__ = ["MAX_STRIPS", "TABLE_STRIPS", "ChordShape", "Strips", "chord_shape", "strips"]


# -- chord distribution -----------------------------------------------------------------

@dataclass(frozen=True)
class Strips:
    """Spanwise strips of one wing.

    radii : (N,) array — strip radius from the wing base [m]
    areas : (N,) array — strip area c(r)·dr [m²]; sums to the wing area c̄R
    shape : ChordShape | None — the continuous chord distribution the strips sample (None:
        the vehicle file's measured chord table)
    """

    radii: np.ndarray
    areas: np.ndarray
    shape: "ChordShape | None"

    def moment_radius(self, k: int, wing_length: float) -> float:
        """r̂_k(S) of the strips: (Σ A r^k / (S R^k))^(1/k) [-]."""
        S = self.areas.sum()
        return float((np.dot(self.areas, self.radii**k) / (S * wing_length**k)) ** (1.0 / k))


@dataclass(frozen=True)
class ChordShape:
    """ĉ(r̂) = r̂^(p−1) (1 − r̂)^(q−1) · exp(λ0 + λ1 r̂ + λ2 r̂² + λ3 r̂³), ∫ĉ dr̂ = 1.

    Ellington's (1984) beta distribution fitted to r̂1 and r̂2, tilted by the exponential
    of a cubic so that r̂1, r̂2 and r̂3 all hold: the distribution closest to the beta (in
    relative entropy) with those three moments.  Positive everywhere, zero at root and tip.
    """

    p: float
    q: float
    tilt: tuple[float, float, float, float]

    def __call__(self, rhat):
        rhat = np.asarray(rhat, dtype=float)
        return rhat ** (self.p - 1) * (1 - rhat) ** (self.q - 1) * np.exp(np.polyval(self.tilt[::-1], rhat))


def _beta_fit(r1: float, r2: float) -> tuple[float, float]:
    """Ellington's beta parameters (p, q) from r̂1 and r̂2."""
    spread = r2**2 - r1**2
    p = r1 * (r1 * (1 - r1) / spread - 1)
    q = (1 - r1) * (r1 * (1 - r1) / spread - 1)
    if not (p > 0 and q > 0):
        raise ArgumentError(f"r1={r1:g}, r2={r2:g} admit no beta chord distribution (need r2^2 - r1^2 < r1(1 - r1))")
    return p, q


def _tilt(nodes: np.ndarray, weights: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """λ1..λ3 with Σ w exp(λ·φ(r)) φ(r) / Σ w exp(λ·φ(r)) = target, φ = (r, r², r³); and log-normaliser.

    Newton's method on the convex dual log Σ w exp(λ·φ) − λ·target.  The moments are
    accepted to their rounding level (:func:`_moment_tolerance`), not to an absolute
    figure: how close Newton gets depends on the nodes' last bits (and so on the scipy
    release that computed them).  Refused only when the moments cannot be carried —
    the target outside what positive weights on these nodes reach, where λ runs off.
    """
    phi = np.stack([nodes, nodes**2, nodes**3], axis=1)
    lam = np.zeros(3)
    eps = np.finfo(float).eps

    def dual(l):
        z = phi @ l
        zmax = z.max()
        e = weights * np.exp(z - zmax)
        value = np.log(e.sum()) + zmax - l @ target
        # the rounding level of that value: its terms' size times a few ulps
        noise = 8 * eps * (abs(np.log(e.sum())) + abs(zmax) + abs(l @ target) + 1.0)
        return value, noise, e / e.sum()

    f, noise, prob = dual(lam)
    for _ in range(200):
        mean = prob @ phi
        grad = mean - target
        if np.max(np.abs(grad)) < 1e-14:
            break
        cov = (phi - mean).T @ ((phi - mean) * prob[:, None])
        step = np.linalg.lstsq(cov, grad, rcond=None)[0]
        t = 1.0
        while True:  # backtracking; a decrease hidden by rounding counts as one (near the optimum)
            f_new, noise_new, prob_new = dual(lam - t * step)
            if (f_new <= f - 1e-4 * t * grad @ step + noise + noise_new or np.max(np.abs(grad)) < 1e-9
                    or t < 1e-12):
                break
            t *= 0.5
        lam, f, noise, prob = lam - t * step, f_new, noise_new, prob_new
    if not np.all(np.isfinite(lam)) or np.max(np.abs(prob @ phi - target)) > _moment_tolerance(nodes):
        raise ArgumentError(f"no positive chord distribution on {len(nodes)} nodes has the area moments "
                            f"(r1, r2², r3³) = {np.round(target, 6).tolist()}")
    z = phi @ lam
    return lam, -float(np.log(np.dot(weights, np.exp(z))))


def _moment_tolerance(nodes: np.ndarray) -> float:
    """How close the tilted moments Σ p φ(r) must come to their target [-]: their rounding
    level — each is a sum over the nodes of terms below 1, about one eps per node — with a
    margin of 1000 for the rounding in the weights exp(λ·φ).  Moments that cannot be
    carried miss by far more (λ runs off and the moments stall at the nodes' hull)."""
    return 1000 * np.finfo(float).eps * len(nodes)


def chord_shape(r1: float, r2: float, r3: float, n_points: int = 200) -> ChordShape:
    """The continuous chord distribution with area moments r̂1, r̂2, r̂3 (see :class:`ChordShape`)."""
    p, q = _beta_fit(r1, r2)
    x, w = special.roots_jacobi(n_points, q - 1.0, p - 1.0)
    nodes = 0.5 * (1.0 + x)
    weights = w * 0.5 ** (p + q - 1.0)  # ∫0^1 r^(p−1)(1−r)^(q−1) f(r) dr
    lam, lam0 = _tilt(nodes, weights, np.array([r1, r2**2, r3**3]))
    return ChordShape(float(p), float(q), (lam0, *map(float, lam)))


#: the most strips :func:`strips` tries before it gives up on a set of moments
MAX_STRIPS = 64
#: the least strips on a measured chord table
TABLE_STRIPS = 8


def _table_strips(vehicle: Vehicle, n: int) -> Strips:
    """Strips on a measured chord: Gauss–Legendre nodes over the span, areas from the
    piecewise-linear chord, tilted (as for the beta shape) so that the strips carry the
    table's own area moments exactly — the table's kinks would otherwise cost accuracy."""
    from .vehicle import chord_table_moments

    radius, chord = (np.asarray(a, float) for a in vehicle.chord_table)
    _area, r1, r2, r3 = chord_table_moments(radius, chord)
    rhat, w = unit_gauss_legendre(n)
    base = w * np.interp(rhat, radius, chord)
    if np.any(base <= 0):
        raise ArgumentError(f"{vehicle.name}: wing.chord_table: the chord must be > 0 inside the span "
                            f"(a strip at r/R = {rhat[np.argmin(base)]:.3g} has none)")
    lam, lam0 = _tilt(rhat, base, np.array([r1, r2**2, r3**3]))
    weights = base * np.exp(lam0 + rhat * lam[0] + rhat**2 * lam[1] + rhat**3 * lam[2])
    weights /= weights.sum()
    S = vehicle.mean_chord * vehicle.wing_length
    return Strips(radii=rhat * vehicle.wing_length, areas=weights * S, shape=None)


def strips(vehicle: Vehicle, n_strips: int) -> Strips:
    """Gauss–Jacobi strips whose areas reproduce r̂1, r̂2, r̂3 exactly (n_strips ≥ 4).

    The nodes are those of the beta distribution's Gauss rule; the tilt is solved on these
    very nodes, so the strips' own moments are exact at any resolution and converge to
    :func:`chord_shape` as the strips refine.  ``n_strips`` is a minimum: moments far from
    the beta distribution's (a chord strongly tilted toward the tip, say) cannot be carried
    by positive areas on too few nodes, and then the count grows — one strip at a time, up
    to :data:`MAX_STRIPS` — until they can.  ``len(result.radii)`` is the count used.
    """
    if n_strips < 4:
        raise ArgumentError(f"need at least 4 strips to match three area moments exactly, got {n_strips}")
    if vehicle.chord_table is not None:
        return _table_strips(vehicle, max(n_strips, TABLE_STRIPS))
    p, q = _beta_fit(vehicle.r1, vehicle.r2)
    target = np.array([vehicle.r1, vehicle.r2**2, vehicle.r3**3])
    shape = chord_shape(vehicle.r1, vehicle.r2, vehicle.r3)  # raises if no positive chord has the moments
    for n in range(n_strips, max(n_strips, MAX_STRIPS) + 1):
        x, w = special.roots_jacobi(n, q - 1.0, p - 1.0)
        rhat = 0.5 * (1.0 + x)
        try:
            lam, lam0 = _tilt(rhat, w, target)
        except ArgumentError:
            continue
        weights = w * np.exp(lam0 + rhat * lam[0] + rhat**2 * lam[1] + rhat**3 * lam[2])
        weights /= weights.sum()
        S = vehicle.mean_chord * vehicle.wing_length
        return Strips(radii=rhat * vehicle.wing_length, areas=weights * S, shape=shape)
    raise ArgumentError(f"{vehicle.name}: no positive chord on up to {MAX_STRIPS} strips has r1={vehicle.r1:g}, "
                        f"r2={vehicle.r2:g}, r3={vehicle.r3:g}")
