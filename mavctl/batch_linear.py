"""Hover matrices and modes for a batch of designs (the second half of :mod:`mavctl.batch`).

:func:`analyze` is :func:`mavctl.analysis.analyze` (analytical method, at the hover trim) for
every design of a :class:`~mavctl.batch.Designs` at once: the batch trim and closed forms of
:mod:`mavctl.batch`, then eq. (27) (:func:`mavctl.linear.hover_matrix`) and the paper's mode
numbering (:func:`mavctl.modes.modal_analysis`) over the leading axis, numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .batch import BatchTrim, Designs, damping, inertia_matrices, jacobians, reference_scales, trim, trimmed
from .signals import STATE_INDEX, SUBSYSTEMS


# -- hover matrix ---------------------------------------------------------------------------

def hover_matrices(d: Designs, J: np.ndarray) -> np.ndarray:
    """(B, 12, 12) :func:`mavctl.linear.hover_matrix` for each design and (B, 6, 6) Jacobian."""
    i = STATE_INDEX
    A = np.zeros((len(d), 12, 12))
    A[:, 0:3, 0:6] = J[:, 0:3, :] / d.mass[:, None, None]
    A[:, 3:6, 0:6] = np.linalg.solve(inertia_matrices(d), J[:, 3:6, :])
    A[:, i["u"], i["theta_b"]] = d.gravity
    A[:, i["v"], i["phi_b"]] = -d.gravity
    for angle, rate in (("phi_b", "p"), ("theta_b", "q"), ("psi_b", "r")):
        A[:, i[angle], i[rate]] = 1.0
    for pos, vel in (("x", "u"), ("y", "v"), ("z", "w")):
        A[:, i[pos], i[vel]] = 1.0
    return A


# -- modes ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class BatchModes:
    """The paper's six modes of each design (see :func:`mavctl.modes.modal_analysis`).

    eigenvalues : (B, 6) complex — λ of modes 1…6 [1/s] (one of each pair, Im λ > 0);
        NaN where a subsystem's structure differs from the paper's (no number, as in modes)
    all_eigenvalues : (B, 8) complex — longitudinal then lateral block [1/s]
    growth_rate : (B,) — the largest Re λ of the eight [1/s] (> 0: unstable)
    """

    eigenvalues: np.ndarray
    all_eigenvalues: np.ndarray
    growth_rate: np.ndarray

    def nondimensional(self, flap_frequency: np.ndarray) -> np.ndarray:
        """(B, 6) λ/n [-]."""
        return self.eigenvalues / flap_frequency[:, None]


def block(A: np.ndarray, subsystem: str) -> np.ndarray:
    """(B, 4, 4) the subsystem's block of (B, 12, 12) matrices (:func:`mavctl.linear.submatrix`)."""
    idx = [STATE_INDEX[s] for s in SUBSYSTEMS[subsystem]]
    return A[:, idx][:, :, idx]


def _numbered(values: np.ndarray, key_real: np.ndarray) -> np.ndarray:
    """(B, 3): [the real mode with the smaller key, the pair (Im > 0), the real mode with the larger
    key]; NaN rows where the block is not one pair and two real modes."""
    tol = 1e-9 * np.maximum(1.0, np.abs(values).max(axis=1, keepdims=True))
    is_complex = np.abs(values.imag) > tol
    regular = is_complex.sum(axis=1) == 2
    rows = np.arange(len(values))
    pair = values[rows, np.argmax(np.where(is_complex, values.imag, -np.inf), axis=1)]
    order = np.argsort(np.where(is_complex, np.inf, key_real), axis=1)
    real = values.real
    out = np.stack([real[rows, order[:, 0]] + 0j, pair, real[rows, order[:, 1]] + 0j], axis=1)
    out[~regular] = np.nan
    return out


def modes(d: Designs, A: np.ndarray) -> BatchModes:
    """The modes of (B, 12, 12) hover matrices, numbered as :func:`mavctl.modes.modal_analysis`."""
    lon_vals, lon_vecs = np.linalg.eig(block(A, "longitudinal"))
    U, n = d.mean_flapping_speed, d.flap_frequency
    scale = np.stack([U, U, n, np.ones(len(d))], axis=1)[:, :, None]  # u w q θ
    v = np.abs(lon_vecs / scale)
    heave_share = v[:, 1, :] / v.max(axis=1)
    lon = _numbered(lon_vals, -heave_share)  # [heave (largest w share) = 3, pair = 2, other = 1]
    lat_vals = np.linalg.eigvals(block(A, "lateral"))
    lat = _numbered(lat_vals, lat_vals.real)  # [fast = 4, pair = 5, slow = 6]
    eig = np.stack([lon[:, 2], lon[:, 1], lon[:, 0], lat[:, 0], lat[:, 1], lat[:, 2]], axis=1)
    both = np.concatenate([lon_vals, lat_vals], axis=1)
    return BatchModes(eigenvalues=eig, all_eigenvalues=both, growth_rate=both.real.max(axis=1))


# -- everything at once ---------------------------------------------------------------------

@dataclass(frozen=True)
class BatchAnalysis:
    """Trim, derivatives, hover matrices and modes of a batch (:func:`analyze`).

    designs : Designs — at the trimmed kinematics (untrimmable ones at their own)
    trim : BatchTrim
    derivatives : (B, 8) SI, :data:`mavctl.closed_form.DERIVATIVE_NAMES`
    nondimensional : (B, 8) [-]
    A : (B, 12, 12)
    modes : BatchModes
    """

    designs: Designs
    trim: BatchTrim
    derivatives: np.ndarray
    nondimensional: np.ndarray
    A: np.ndarray
    modes: BatchModes


def analyze(d: Designs, trim_first: bool = True) -> BatchAnalysis:
    """Trim (unless ``trim_first`` is False), closed forms, A and modes for every design."""
    t = trim(d) if trim_first else None
    at = trimmed(d, t) if t is not None else d
    D = damping(at)
    A = hover_matrices(at, jacobians(D))
    if t is None:
        t = BatchTrim(at.base.trim_variable, np.full(len(d), np.nan), at.stroke_offset,
                      np.full(len(d), np.nan), np.full((len(d), 6), np.nan), np.ones(len(d), bool), ("",) * len(d))
    return BatchAnalysis(designs=at, trim=t, derivatives=D, nondimensional=D / reference_scales(at), A=A,
                         modes=modes(at, A))
