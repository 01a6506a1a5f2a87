"""Loop margins at the plant input.

Margins are those of the linear law u = −K x (for MPC and NMPC: the gain of their
unconstrained law, which they follow while no constraint is active), with the loop
broken at the plant input:

- disk margins of the MIMO loop L = K (sI − A)⁻¹ B (z-domain for discrete designs),
  with python-control's ``disk_margins`` (balanced skew);
- gain and phase margins loop by loop: input j's loop broken with the others closed,
  L_j = K_j (sI − A + B_{−j} K_{−j})⁻¹ b_j, with ``stability_margins``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from .controllers.base import Controller, linear_design_model
from .plant import Plant

__all__ = ["LoopMargins", "Margins", "loop_margins"]


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one input's loop, broken with the others closed.

    gain_margin : largest factor on the input that keeps the loop stable (inf if none) [-]
    gain_reduction_margin : smallest such factor [-]
    phase_margin_deg : smallest phase e^{±jφ} on the input that destabilises it [deg]
    """

    gain_margin: float
    gain_reduction_margin: float
    phase_margin_deg: float

    def to_dict(self) -> dict[str, float]:
        return {"gain_margin": self.gain_margin, "gain_reduction_margin": self.gain_reduction_margin,
                "phase_margin_deg": self.phase_margin_deg}


@dataclass(frozen=True)
class Margins:
    """disk_margin [-], disk_gain_margin (factor) [-], disk_phase_margin [deg] and the
    frequency of the smallest disk margin [rad/s]; ``loops``: per input name, its
    :class:`LoopMargins`."""

    disk_margin: float
    disk_gain_margin: float
    disk_phase_margin: float
    loops: dict[str, LoopMargins]
    disk_margin_frequency: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        return {"disk_margin": self.disk_margin, "disk_gain_margin": self.disk_gain_margin,
                "disk_phase_margin_deg": self.disk_phase_margin, "disk_margin_frequency": self.disk_margin_frequency,
                "loops": {name: loop.to_dict() for name, loop in self.loops.items()}}


def _loop_matrices(controller: Controller, plant: Plant | None = None):
    plant = controller.plant if plant is None else plant
    dt = None if controller.dt is None else controller.sample_wingbeats * plant.dt
    A, B, dt = (controller.design_model() if plant is controller.plant
                else linear_design_model(plant, dt, controller.integral))
    return A, B, np.asarray(controller.K), dt


def _disk_margins(L, omega_lo: float, omega_hi: float, points: int = 40, refine: int = 2):
    """python-control's MIMO disk margin (balanced skew), minimised over frequency by a
    coarse log grid refined twice around its minimum (μ is costly per frequency)."""
    grid = np.logspace(math.log10(omega_lo), math.log10(omega_hi), points)
    best = (math.inf, math.nan, math.nan, math.nan)
    for _ in range(refine + 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dm, dgm, dpm = control.disk_margins(L, grid, skew=0.0, returnall=True)
        dm = np.asarray(dm)
        k = int(np.nanargmin(dm))
        if dm[k] < best[0]:
            # python-control returns the disk gain margin in dB: as a factor here
            best = (float(dm[k]), float(10 ** (np.asarray(dgm)[k] / 20)), float(np.asarray(dpm)[k]), float(grid[k]))
        lo = grid[max(k - 1, 0)]
        hi = grid[min(k + 1, len(grid) - 1)]
        grid = np.logspace(math.log10(lo), math.log10(hi), 12)
    return best


def _stable_with(A: np.ndarray, B: np.ndarray, K: np.ndarray, j: int, factor: complex, discrete: bool) -> bool:
    D = np.ones(B.shape[1], dtype=complex)
    D[j] = factor
    ev = np.linalg.eigvals(A - (B * D) @ K)
    return bool(np.all(np.abs(ev) < 1.0)) if discrete else bool(np.all(ev.real < 0.0))


def _bisect(ok, lo: float, hi: float, iterations: int = 50) -> float:
    """Largest t in [lo, hi] with ok(t), given ok(lo) and not ok(hi)."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def loop_margins(controller: Controller, plant: Plant | None = None) -> Margins:
    """Disk margins and loop-at-a-time gain/phase margins at the plant input.

    Loop at a time, exactly: the gain margins are the smallest and largest real factors on
    one input (the others nominal) that keep the closed loop stable, and the phase margin
    the smallest phase e^{±jφ} on that input that destabilises it — found by bisection on
    the closed-loop eigenvalues, which needs no frequency grid and stays meaningful when
    the loop opened at one input is itself unstable (as it is here: hover is unstable).
    """
    A, B, K, dt = _loop_matrices(controller, plant)
    discrete = dt is not None
    n_in = B.shape[1]
    fn = controller.plant.flap_frequency
    top = math.pi / dt * 0.999 if dt else 50 * 2 * math.pi * fn
    L = control.ss(A, B, K, np.zeros((n_in, n_in)), dt) if dt else control.ss(A, B, K, np.zeros((n_in, n_in)))
    dm, dgm, dpm, w_dm = _disk_margins(L, 1e-4 * fn, top)
    loops = {}
    for j, name in enumerate(controller.inputs):
        ok = lambda f: _stable_with(A, B, K, j, f, discrete)  # noqa: E731
        upper = math.inf if ok(1e6) else _bisect(lambda t: ok(t), 1.0, 1e6)
        lower = 0.0 if ok(1e-9) else 1.0 / _bisect(lambda t: ok(1.0 / t), 1.0, 1e9)
        phase = math.inf
        for sign in (1.0, -1.0):
            rot = lambda phi: ok(np.exp(1j * sign * math.radians(phi)))  # noqa: E731
            if not rot(180.0):
                phase = min(phase, _bisect(rot, 0.0, 180.0))
        loops[name] = LoopMargins(gain_margin=upper, gain_reduction_margin=lower, phase_margin_deg=phase)
    return Margins(disk_margin=dm, disk_gain_margin=dgm, disk_phase_margin=dpm, loops=loops,
                   disk_margin_frequency=w_dm)


# -- Monte Carlo ------------------------------------------------------------------------

