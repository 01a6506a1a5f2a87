"""A controller's spec as the report prints it: the design (type, update rate, design model,
integral action, horizon, bounds, solver) and the weights or target poles."""

from __future__ import annotations

import math

from .controllers import Controller
from .formatting import fmt_number


def _deg(x: float) -> str:
    return f"{fmt_number(math.degrees(x), 3)}°"


def design_rows(c: Controller) -> list[list[str]]:
    """(quantity, value) of what was designed and how it runs."""
    spec, p = c.spec, c.plant
    if c.dt:
        rate = f"every {c.sample_wingbeats} wingbeat{'s' if c.sample_wingbeats > 1 else ''} " \
               f"({fmt_number(p.flap_frequency / c.sample_wingbeats, 4)} Hz)"
    else:
        rate = "continuous design, applied once per wingbeat"
    kalman = getattr(c, "kalman", None) if getattr(c, "sensors", None) is not None else None
    kind = c.kind if spec is None or spec.type == c.kind else f"{spec.type} ({c.kind} on the Kalman estimate)"
    rows = [["type", kind], ["update rate", rate], ["design model", c.design_model_name],
            ["integral action", "on (x, y, z)" if c.integral else "off"]]
    if kalman is not None:
        rows.append(["estimator", f"sensors {c.sensors.name}, {fmt_number(1.0 / kalman.dt, 4)} Hz, "
                                  f"{len(kalman.states)} states"])
    if spec is None:
        return rows + [["spec", "none (gain designed elsewhere)"]]
    if spec.type == "mpc":
        o = spec.mpc
        rows += [["horizon", f"{o.horizon} samples"], ["attitude bound", _deg(o.attitude_bound)
                                                        + (" (soft, ρ = " + fmt_number(o.soft_penalty, 3) + ")"
                                                           if o.soft_constraints else " (hard)")],
                 ["input bounds", "range" + (" and rate" if o.rate_limits else "") + " limits"],
                 ["solver", f"OSQP, tol {fmt_number(o.tolerance, 2)}, ≤ {o.max_iterations} iterations"]]
    elif spec.type == "nmpc":
        o = spec.nmpc
        rows += [["horizon", f"{o.horizon} samples"],
                 ["attitude bound", f"{_deg(o.attitude_bound)} (soft, ρ = {fmt_number(o.soft_penalty, 3)})"],
                 ["input bounds", "range" + (" and rate" if o.rate_limits else "") + " limits"],
                 ["solver", f"{o.solver} / {o.qpsol}, {o.hessian}, {o.max_iterations} iteration(s)"],
                 ["prediction", f"{o.wrench_model} wrench, {o.integrator} × {o.substeps}"]]
    else:
        rows += [["horizon", "infinite (no constraints; saturated by the plant)"]]
    return rows


def weight_rows(c: Controller) -> list[list[str]]:
    """Bryson excursions (LQR, MPC, NMPC) or target poles (pole placement)."""
    spec = c.spec
    if spec is None:
        return []
    if spec.type == "pole_placement":
        if spec.poles.placement == "direct":
            return [["poles (per wingbeat)", ", ".join(fmt_number(z.real, 3) + (f"±{fmt_number(abs(z.imag), 3)}i"
                                                                                if z.imag else "")
                                                       for z in spec.poles.values or ())]]
        rows = []
        for axis in ("heave", "longitudinal", "lateral"):
            a = spec.axis(axis)
            wn = ("open-loop |λ|" if a.natural_frequency is None and a.settling_wingbeats is None else
                  f"{fmt_number(a.natural_frequency, 3)} rad/beat" if a.natural_frequency is not None else
                  f"from T_s {fmt_number(a.settling_wingbeats, 3)} beats")
            rows.append([f"{axis}: ζ, ω_n", f"{fmt_number(a.damping_ratio, 3)}, {wn}"])
            rows.append([f"{axis}: position poles", f"{fmt_number(a.position_frequency, 3)} rad/beat, "
                                                    f"spread ×{fmt_number(a.spread, 3)}"])
        return rows
    w = spec.weights
    rows = [["velocity", f"{fmt_number(w.velocity, 3)} U"], ["body rate", f"{fmt_number(w.rate, 3)} rad/beat"],
            ["attitude", _deg(w.attitude)], ["heading", _deg(w.heading)],
            ["position", f"{fmt_number(w.position, 3)} R"]]
    if c.integral:
        rows.append(["position integral", f"{fmt_number(w.position_integral, 3)} R·beats"])
    rows.append(["input", f"{fmt_number(w.input, 3)} × half range"])
    return rows
