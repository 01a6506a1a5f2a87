"""Frequency-domain evidence of a closed loop, with python-control.

The plant P is the controller's design plant (or a given one) with the 12 states as
outputs — continuous, or zero-order hold at the controller's dt for a discrete design
(then every response is in the z-domain, z = e^{jωdt}, up to the Nyquist frequency
π/dt).  The controller C is the linear law of :meth:`Controller.as_iosystem` (u = C y, with the
x, y, z integrators as its states under integral action; for MPC and NMPC the gain of
their unconstrained law, which they follow while no constraint is active, as in
:mod:`mavctl.robustness`), so the negative-feedback compensator is −C.  The loops:

- at the plant input, L_i = (−C) P (m × m): for a static law K (sI − A)⁻¹ B;
- at the plant output, L_o = P (−C) (12 × 12);
- sensitivity S = (I + L)⁻¹ and complementary sensitivity T = L (I + L)⁻¹ at each,
  built with ``control.feedback`` (S + T = I); their singular values over frequency;
- the main loops, each input's loop at a time with the others closed:
  L_j = K_j (sI − A + B_{−j} K_{−j})⁻¹ b_j on the design model (A, B with the
  integrators), as Bode magnitude and phase;
- the bandwidth at the plant input: the lowest frequency at which σ̄(S_i) rises through
  −3 dB (1/√2) from below (``bandwidth_from = "S"``), or, where S starts above −3 dB,
  the highest frequency at which σ̄(T_i) is still above −3 dB (``"T"``);
- the disk and loop-at-a-time margins of :func:`mavctl.margins.loop_margins`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from .controllers.base import Controller, linear_design_model
from .plant import Plant
from .margins import Margins, loop_margins
from .signals import STATES

__all__ = ["FrequencyEvidence", "LoopBode", "default_omega", "format_frequency", "frequency_evidence", "loop_systems",
           "plot_frequency"]

_MINUS_3DB = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class LoopBode:
    """One input's loop at a time: magnitude [-] and unwrapped phase [deg] per frequency."""

    input: str
    magnitude: np.ndarray
    phase_deg: np.ndarray


@dataclass(frozen=True)
class FrequencyEvidence:
    """The frequency-domain evidence of a controller (see the module docstring).

    omega : (W,) frequencies [rad/s]; dt : sample time of the z-domain responses (None: s-domain)
    sigma_S_input, sigma_T_input : (W, m) singular values of S_i, T_i, largest first [-]
    sigma_S_output, sigma_T_output : (W, 12) singular values of S_o, T_o, largest first [-]
    sigma_L_input, sigma_L_output : (W, m) / (W, 12) singular values of the loop transfers L_i, L_o [-]
    loops : per input name, its :class:`LoopBode`
    bandwidth : [rad/s] (NaN if undefined); bandwidth_from : "S", "T" or "" (undefined)
    bandwidth_S, bandwidth_T : both definitions [rad/s] (NaN where undefined)
    margins : :class:`mavctl.margins.Margins`
    """

    controller: str
    dt: float | None
    inputs: tuple[str, ...]
    omega: np.ndarray
    sigma_S_input: np.ndarray
    sigma_T_input: np.ndarray
    sigma_S_output: np.ndarray
    sigma_T_output: np.ndarray
    sigma_L_input: np.ndarray
    sigma_L_output: np.ndarray
    loops: dict[str, LoopBode]
    bandwidth: float
    bandwidth_from: str
    bandwidth_S: float
    bandwidth_T: float
    margins: Margins

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "dt": self.dt, "domain": "z" if self.dt is not None else "s",
                "inputs": list(self.inputs), "omega_rad_per_s": self.omega.tolist(),
                "sigma_S_input": self.sigma_S_input.tolist(), "sigma_T_input": self.sigma_T_input.tolist(),
                "sigma_S_output": self.sigma_S_output.tolist(), "sigma_T_output": self.sigma_T_output.tolist(),
                "sigma_L_input": self.sigma_L_input.tolist(), "sigma_L_output": self.sigma_L_output.tolist(),
                "loops": {n: {"magnitude": b.magnitude.tolist(), "phase_deg": b.phase_deg.tolist()}
                          for n, b in self.loops.items()},
                "bandwidth_rad_per_s": self.bandwidth, "bandwidth_from": self.bandwidth_from,
                "bandwidth_S_rad_per_s": self.bandwidth_S, "bandwidth_T_rad_per_s": self.bandwidth_T,
                "margins": self.margins.to_dict()}


def _design_dt(controller: Controller, plant: Plant) -> float | None:
    return None if controller.dt is None else controller.sample_wingbeats * plant.dt


def default_omega(controller: Controller, plant: Plant | None = None, points: int = 300) -> np.ndarray:
    """A log grid from 10⁻⁴ n to the Nyquist frequency (discrete) or 50 × 2πn [rad/s]."""
    plant = controller.plant if plant is None else plant
    dt = _design_dt(controller, plant)
    fn = plant.flap_frequency
    top = 0.999 * math.pi / dt if dt is not None else 50 * 2 * math.pi * fn
    return np.logspace(math.log10(1e-4 * fn), math.log10(top), points)


def loop_systems(controller: Controller, plant: Plant | None = None) -> dict[str, control.StateSpace]:
    """python-control systems: ``L_i``, ``L_o``, ``S_i``, ``T_i``, ``S_o``, ``T_o`` and the
    closed loop ``closed`` (plant with the law, inputs the plant's, outputs the states)."""
    plant = controller.plant if plant is None else plant
    dt = _design_dt(controller, plant)
    P = plant.continuous() if dt is None else plant.discrete(dt)
    C = Controller.as_iosystem(controller)  # the linear law u = −K x̃ (MPC/NMPC: their unconstrained gain)
    m, n = len(plant.inputs), len(STATES)
    L_i, L_o = (-C) * P, P * (-C)
    I_m, I_n = control.ss([], [], [], np.eye(m), dt or 0), control.ss([], [], [], np.eye(n), dt or 0)
    return {"L_i": L_i, "L_o": L_o, "S_i": control.feedback(I_m, L_i), "T_i": control.feedback(L_i, I_m),
            "S_o": control.feedback(I_n, L_o), "T_o": control.feedback(L_o, I_n), "closed": control.feedback(P, -C)}


def _sigma(sys: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    """(W, k) singular values of ``sys`` at each frequency, largest first (python-control)."""
    return np.asarray(control.singular_values_response(sys, omega).magnitude)[:, 0, :].T


def _crossing(omega: np.ndarray, y: np.ndarray, rising: bool) -> float:
    """Frequency where ``y`` crosses 1/√2 (log-interpolated): the first rise from below, or
    the last fall from above; NaN if there is none."""
    above = y >= _MINUS_3DB
    if rising:
        if above[0]:
            return math.nan
        k = int(np.argmax(above)) if above.any() else -1
        if k < 0:
            return math.nan
        k0, k1 = k - 1, k
    else:
        if not above.any():
            return math.nan
        k0 = int(np.nonzero(above)[0][-1])
        if k0 == len(y) - 1:
            return math.nan
        k1 = k0 + 1
    a, b = math.log(y[k0]), math.log(y[k1])
    f = (math.log(_MINUS_3DB) - a) / (b - a) if b != a else 0.0
    return float(math.exp(math.log(omega[k0]) + f * (math.log(omega[k1]) - math.log(omega[k0]))))


def _loop_at_a_time(controller: Controller, plant: Plant, omega: np.ndarray) -> dict[str, LoopBode]:
    A, B, dt = linear_design_model(plant, _design_dt(controller, plant), controller.integral)
    K = np.asarray(controller.K, dtype=float)
    out = {}
    for j, name in enumerate(plant.inputs):
        others = [k for k in range(B.shape[1]) if k != j]
        Lj = control.ss(A - B[:, others] @ K[others], B[:, [j]], K[[j]], [[0.0]], dt or 0)
        resp = np.asarray(control.frequency_response(Lj, omega).complex).reshape(-1)
        out[name] = LoopBode(input=name, magnitude=np.abs(resp), phase_deg=np.degrees(np.unwrap(np.angle(resp))))
    return out


def frequency_evidence(controller: Controller, plant: Plant | None = None,
                       omega: np.ndarray | None = None) -> FrequencyEvidence:
    """Loop transfers, S/T singular values, loop-at-a-time Bode data, bandwidth and disk
    margins of ``controller`` on ``plant`` (default its design plant)."""
    plant = controller.plant if plant is None else plant
    omega = default_omega(controller, plant) if omega is None else np.asarray(omega, dtype=float)
    sys = loop_systems(controller, plant)
    sv = {k: _sigma(sys[k], omega) for k in ("S_i", "T_i", "S_o", "T_o", "L_i", "L_o")}
    w_s = _crossing(omega, sv["S_i"][:, 0], rising=True)
    w_t = _crossing(omega, sv["T_i"][:, 0], rising=False)
    bandwidth, source = (w_s, "S") if math.isfinite(w_s) else ((w_t, "T") if math.isfinite(w_t) else (math.nan, ""))
    return FrequencyEvidence(controller=controller.name, dt=_design_dt(controller, plant), inputs=tuple(plant.inputs),
                             omega=omega, sigma_S_input=sv["S_i"], sigma_T_input=sv["T_i"],
                             sigma_S_output=sv["S_o"], sigma_T_output=sv["T_o"],
                             sigma_L_input=sv["L_i"], sigma_L_output=sv["L_o"],
                             loops=_loop_at_a_time(controller, plant, omega), bandwidth=bandwidth,
                             bandwidth_from=source, bandwidth_S=w_s, bandwidth_T=w_t,
                             margins=loop_margins(controller, plant))


def _g4(x: float) -> str:
    """Four significant figures, as everywhere in this evidence."""
    return f"{x:.4g}"


def format_frequency(ev: FrequencyEvidence) -> str:
    """The evidence's numbers as text (four significant figures throughout)."""
    m = ev.margins
    lines = [f"frequency evidence of {ev.controller} ({'z' if ev.dt is not None else 's'}-domain)",
             f"bandwidth {_g4(ev.bandwidth)} rad/s (from {ev.bandwidth_from or 'neither S nor T'}); "
             f"S: {_g4(ev.bandwidth_S)} rad/s, T: {_g4(ev.bandwidth_T)} rad/s",
             f"peak |S_i| {_g4(float(ev.sigma_S_input[:, 0].max()))}, "
             f"peak |T_i| {_g4(float(ev.sigma_T_input[:, 0].max()))}",
             f"disk margin {_g4(m.disk_margin)} (gain ×{_g4(m.disk_gain_margin)}, phase {_g4(m.disk_phase_margin)}°) "
             f"at {_g4(m.disk_margin_frequency)} rad/s"]
    for name, loop in m.loops.items():
        lines.append(f"  {name}: gain margin ×{_g4(loop.gain_margin)} / ×{_g4(loop.gain_reduction_margin)}, "
                     f"phase margin {_g4(loop.phase_margin_deg)}°")
    return "\n".join(lines)


def _db(x: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.maximum(x, 1e-300))


def plot_frequency(ev: FrequencyEvidence, ax_sigma, ax_magnitude, ax_phase=None) -> None:
    """Draw σ̄ and σ_min of S_i and T_i (dB) onto ``ax_sigma`` and the loop-at-a-time Bode
    magnitude (dB) and phase (deg) onto ``ax_magnitude`` and ``ax_phase`` (matplotlib axes)."""
    w = ev.omega
    for key, sig, colour in (("S", ev.sigma_S_input, "C0"), ("T", ev.sigma_T_input, "C1")):
        ax_sigma.semilogx(w, _db(sig[:, 0]), color=colour, label=f"σ̄({key}ᵢ)")
        ax_sigma.semilogx(w, _db(sig[:, -1]), color=colour, ls="--", label=f"σ_min({key}ᵢ)")
    ax_sigma.axhline(-3.0, color="0.5", lw=0.8, ls=":")
    if math.isfinite(ev.bandwidth):
        ax_sigma.axvline(ev.bandwidth, color="0.3", lw=0.8, label=f"bandwidth ({ev.bandwidth_from})")
    ax_sigma.set(xlabel="ω [rad/s]", ylabel="singular value [dB]", title="sensitivity at the plant input")
    ax_sigma.legend(fontsize="small")
    for k, (name, loop) in enumerate(ev.loops.items()):
        ax_magnitude.semilogx(w, _db(loop.magnitude), color=f"C{k}", label=name)
        if ax_phase is not None:
            ax_phase.semilogx(w, loop.phase_deg, color=f"C{k}", label=name)
    ax_magnitude.axhline(0.0, color="0.5", lw=0.8, ls=":")
    ax_magnitude.set(xlabel="ω [rad/s]", ylabel="|L_j| [dB]", title="loops one at a time")
    ax_magnitude.legend(fontsize="small")
    if ax_phase is not None:
        ax_phase.set(xlabel="ω [rad/s]", ylabel="phase [deg]")
