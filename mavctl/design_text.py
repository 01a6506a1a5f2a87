"""The text and the spec summary ``mavctl design`` prints for a designed controller.

:func:`design_summary` gathers what a controller was designed from — type, design model,
sample time, integral action, Bryson weights (the spec's value and unit and the SI
excursion), the input ranges and rate limits, and for MPC and NMPC the horizon, bounds and
solver settings — as JSON-ready data; :func:`format_design` prints it with the gain and the
closed-loop eigenvalues as aligned tables (:func:`mavctl.formatting.aligned_table`), numbers
by :func:`mavctl.formatting.fmt_number`, round-off shown as 0
(:func:`mavctl.formatting.roundoff_zero`).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .controllers.base import bryson_weights
from .formatting import ROUNDOFF, aligned_table, fmt_eigenvalue, fmt_number, per_wingbeat, roundoff_zero
from .signals import INPUT_UNITS

__all__ = ["ESTIMATOR_KIND", "IDEAL_ACTUATORS", "actuator_lines", "closed_loop_chain", "design_summary",
           "estimator_lines", "estimator_states", "format_design", "sensor_lines"]

#: what each design model is, in a few words
_DESIGN_MODELS = {"analytical": "A from the paper's closed forms at trim",
                  "blade-element": "A: the strip model's exact Jacobian at trim",
                  "floquet": "the resolved model's once-per-wingbeat monodromy plant"}
#: the Bryson groups of the spec's [weights]: (first design state, the spec's unit)
_WEIGHT_GROUPS = {"velocity": ("u", "U"), "rate": ("p", "rad/beat"), "attitude": ("phi_b", "deg"),
                  "heading": ("psi_b", "deg"), "position": ("x", "R"), "position_integral": ("integral_x", "R·beats")}
_SI_UNITS = {"velocity": "m/s", "rate": "rad/s", "attitude": "rad", "heading": "rad", "position": "m",
             "position_integral": "m·s"}


def _field_lines(pairs: Sequence[tuple[str, str]], indent: str = "  ") -> list[str]:
    """Name-value lines, the values starting in one column."""
    width = max(len(k) for k, _ in pairs)
    return [f"{indent}{k:<{width}}  {v}" for k, v in pairs]


def _spec_weights(controller, spec) -> dict:
    """The spec's Bryson excursions: the spec's value and unit, and in SI (from Q and R)."""
    Q, R = bryson_weights(controller.plant, spec, controller.integral)
    states = controller.states
    out = {}
    for group, (state, unit) in _WEIGHT_GROUPS.items():
        if state not in states:
            continue
        value = getattr(spec.weights, group)
        out[group] = {"value": math.degrees(value) if unit == "deg" else value, "unit": unit,
                      "si": float(1 / math.sqrt(Q[states.index(state), states.index(state)])),
                      "si_unit": _SI_UNITS[group]}
    out["input"] = {"value": spec.weights.input, "unit": "× half range",
                    "si": {n: float(1 / math.sqrt(R[j, j])) for j, n in enumerate(controller.inputs)}}
    return out


def _solver_fields(controller, data: dict) -> dict:
    """The MPC's or NMPC's horizon, bounds and solver settings (empty for a linear law)."""
    if controller.kind == "mpc":
        s = controller.design.settings
        return {"mpc": {"horizon": data["horizon"], "attitude_bound_deg": math.degrees(data["attitude_bound"]),
                        "soft_constraints": data["soft_constraints"], "soft_penalty": data["soft_penalty"],
                        "rate_limits": data["rate_limits"], "solver": data["solver"],
                        "eps_abs": float(s["eps_abs"]), "eps_rel": float(s["eps_rel"]),
                        "max_iterations": int(s["max_iter"]), "qp_variables": data["qp_variables"],
                        "qp_rows": data["qp_rows"]}}
    if controller.kind == "nmpc":
        o = controller.design.options
        return {"nmpc": {"horizon": int(o.horizon), "attitude_bound_deg": math.degrees(o.attitude_bound),
                         "soft_penalty": float(o.soft_penalty), "rate_limits": bool(o.rate_limits),
                         "solver": o.solver, "qpsol": data["qpsol"], "hessian": data["hessian"],
                         "max_iterations": int(o.max_iterations), "tolerance": float(o.tolerance),
                         "prediction_model": data["prediction_model"], "wrench_model": o.wrench_model,
                         "integrator": o.integrator, "substeps": int(o.substeps), "jit": bool(data["jit"])}}
    return {}


def design_summary(controller) -> dict:
    """The spec behind a designed controller, JSON-ready, as ``mavctl design`` shows it: type,
    design model, sample time, integral action, Bryson weights (the spec's value and unit and
    the SI excursion), the input ranges and rate limits, and for MPC and NMPC the horizon,
    bounds and solver settings.  ``spec`` is None for a gain designed elsewhere."""
    data = controller.to_dict()
    spec = controller.spec
    out = {"type": spec.type if spec is not None else controller.kind, "design_model": controller.design_model_name,
           "sample_wingbeats": controller.sample_wingbeats, "sample_time_s": controller.dt,
           "integral_action": controller.integral, "spec": None if spec is None else spec.path,
           "inputs": controller.plant.limits.to_dict()}
    if spec is not None:
        out["weights"] = _spec_weights(controller, spec)
        for name, si in out["weights"]["input"]["si"].items():
            out["inputs"][name]["bryson_excursion"] = si
        if controller.kind == "pole_placement":
            out["poles"] = {"placement": spec.poles.placement,
                            **{a: dict(vars(spec.axis(a))) for a in ("heave", "longitudinal", "lateral")}}
    kalman = getattr(controller, "kalman", None)
    if kalman is not None and getattr(controller, "sensors", None) is not None:   # a law on its estimate (lqg)
        out["estimator"] = {"kind": getattr(controller, "estimator", "kalman"), "sensors": controller.sensors.to_dict(),
                            "rate_hz": 1.0 / kalman.dt, "states": list(kalman.states)}
    return {**out, **_solver_fields(controller, data)}


def _spec_lines(controller, summary: dict) -> list[str]:
    plant = controller.plant
    dt = controller.dt
    beats = summary["sample_wingbeats"]
    timing = (f"{beats} wingbeat{'s' if beats != 1 else ''} = {fmt_number(dt)} s (discrete)" if dt is not None
              else f"continuous design, run once per wingbeat ({fmt_number(plant.dt)} s)")
    model = summary["design_model"]
    pairs = [("type", summary["type"]), ("design model", f"{model} ({_DESIGN_MODELS.get(model, model)})"),
             ("sample time", timing), ("integral action", "yes (x, y, z)" if summary["integral_action"] else "no"),
             ("spec file", summary["spec"] or "none (a gain designed elsewhere)")]
    lines = ["Spec"] + _field_lines(pairs)
    weights = summary.get("weights")
    if weights is None:
        return lines
    if controller.kind == "pole_placement":
        lines += ["", "Bryson weights: not used by pole placement (its targets below)"]
    else:
        rows = [[g, f"{fmt_number(w['value'])} {w['unit']}", fmt_number(w["si"]), w["si_unit"]]
                for g, w in weights.items() if g != "input"]
        rows.append(["input", f"{fmt_number(weights['input']['value'])} {weights['input']['unit']}",
                     "per input:", "Inputs table"])
        lines += ["", "Bryson weights (largest allowed excursion; Q = 1/x², R = 1/u²)"]
        lines += aligned_table(["group", "spec", "SI", "unit"], rows, align="lrrl")
    return lines


def _input_lines(controller, summary: dict) -> list[str]:
    limits = summary["inputs"]
    enforced = summary.get("mpc", summary.get("nmpc", {})).get("rate_limits")
    note = "" if enforced is None else f"; rate limits {'enforced' if enforced else 'not enforced'} by the solver"
    header = ["input", "min", "max", "rate limit", "unit", "Bryson excursion"]
    rows = []
    for name, lim in limits.items():
        rate = "none" if not math.isfinite(lim["rate"]) else fmt_number(lim["rate"])
        rows.append([name, fmt_number(lim["min"]), fmt_number(lim["max"]), rate, lim["unit"] or "-",
                     fmt_number(lim.get("bryson_excursion"))])
    return [f"Inputs: range about trim and rate limit (per s), SI{note}"] + aligned_table(header, rows, "lrrrlr")


def _solver_lines(summary: dict) -> list[str]:
    if "mpc" in summary:
        m = summary["mpc"]
        return ["MPC (linear, condensed QP, OSQP)"] + _field_lines([
            ("horizon", f"{m['horizon']} samples; terminal cost: the discrete LQR Riccati solution"),
            ("attitude bound", f"|phi_b|, |theta_b| ≤ {fmt_number(m['attitude_bound_deg'])} deg, "
                               + (f"soft (penalty {fmt_number(m['soft_penalty'])})" if m["soft_constraints"]
                                  else "hard")),
            ("input bounds", "the input ranges above" + (" and rate limits" if m["rate_limits"] else "")),
            ("solver", f"{m['solver']}: eps_abs {fmt_number(m['eps_abs'])}, eps_rel {fmt_number(m['eps_rel'])}, "
                       f"at most {m['max_iterations']} iterations per sample"),
            ("QP size", f"{m['qp_variables']} variables, {m['qp_rows']} constraint rows")])
    if "nmpc" in summary:
        m = summary["nmpc"]
        solver = m["solver"] + (f" (QP solver {m['qpsol']})" if m["qpsol"] else "")
        iters = "1 per sample (real-time iteration)" if m["max_iterations"] == 1 else f"at most {m['max_iterations']}"
        return ["NMPC (nonlinear, multiple shooting, CasADi)"] + _field_lines([
            ("horizon", f"{m['horizon']} samples; terminal cost: the discrete LQR Riccati solution"),
            ("prediction", m["prediction_model"]),
            ("attitude bound", f"|phi_b|, |theta_b| ≤ {fmt_number(m['attitude_bound_deg'])} deg, soft "
                               f"(penalty {fmt_number(m['soft_penalty'])})"),
            ("input bounds", "the input ranges above" + (" and rate limits" if m["rate_limits"] else "")),
            ("solver", f"{solver}, Hessian {m['hessian']}, tolerance {fmt_number(m['tolerance'])}"),
            ("iterations", iters), ("jit", "yes" if m["jit"] else "no")])
    return []


def _pole_lines(summary: dict) -> list[str]:
    poles = summary.get("poles")
    if poles is None:
        return []
    rows = [[axis, fmt_number(a["damping_ratio"]), fmt_number(a["natural_frequency"]),
             fmt_number(a["settling_wingbeats"]), fmt_number(a["position_frequency"]), fmt_number(a["spread"])]
            for axis, a in poles.items() if axis != "placement"]
    header = ["axis", "ζ", "ω_n [rad/beat]", "settling [beats]", "position [rad/beat]", "spread"]
    return [f"Pole targets (placement: {poles['placement']}; – = from the open loop)"] + aligned_table(header, rows)


def _gain_lines(controller) -> list[str]:
    K = roundoff_zero(controller.K)
    rows = [[state] + [fmt_number(float(x)) for x in K[:, j]] for j, state in enumerate(controller.states)]
    return (["Gain K (u = -K x, SI), one row per state, one column per input; "
             f"|entries| < {ROUNDOFF:g} × the largest shown as 0"]
            + aligned_table(["state"] + list(controller.inputs), rows))


def _eigenvalue_lines(controller, plane: str) -> list[str]:
    ev = np.asarray(controller.closed_loop_eigenvalues, dtype=complex)
    ev = roundoff_zero(ev)
    ev = sorted((z for z in ev if z.imag >= 0), key=lambda z: (-abs(z) if plane == "z" else z.real, z.imag))
    dt = controller.dt if plane == "z" else None
    per_beat = roundoff_zero(per_wingbeat(ev, controller.plant.flap_frequency, dt)) if ev else []
    rows = [[fmt_eigenvalue(z), fmt_number(abs(z)), fmt_eigenvalue(s)] for z, s in zip(ev, per_beat)]
    return ([f"Closed-loop eigenvalues ({plane}-plane; conjugate pairs once; s/n per wingbeat)"]
            + aligned_table([f"{plane}", f"|{plane}|", "s/n"], rows, align="rrr"))


def _estimator_block(controller, summary: dict) -> list[str]:
    """The sensors and the estimator of a law that runs on its estimate (an ``lqg`` spec), else nothing."""
    est = summary.get("estimator")
    if est is None:
        return []
    pairs = sensor_lines(controller.sensors) + estimator_lines(controller.kalman, est["kind"])
    return ["Estimator (the law runs on the estimate from these sensors)"] + _field_lines(pairs)


def format_design(controller, data: dict) -> str:
    """The text ``mavctl design`` prints: ``data`` is ``controller.to_dict()`` with the
    :func:`design_summary` under ``"spec"`` (computed here if missing)."""
    summary = data.get("spec") or design_summary(controller)
    plane = data["eigenvalue_plane"]
    lines = [f"{controller.plant.vehicle.name}: {summary['type']} controller '{data['controller']}' "
             f"(stable: {'yes' if controller.stable else 'NO'})", ""]
    for block in (_spec_lines(controller, summary), _estimator_block(controller, summary), _pole_lines(summary),
                  _input_lines(controller, summary),
                  _solver_lines(summary), _gain_lines(controller),
                  _eigenvalue_lines(controller, plane)):
        if block:
            lines += block + [""]
    lines += [f"{key.replace('_', ' ')}: {fmt_number(data[key], 3)}" for key in ("riccati_residual", "placement_error")
              if key in data]
    return "\n".join(lines).rstrip("\n")


# -- sensors, estimator and actuators -----------------------------------------------------------

#: what the estimator is, in a few words (mavctl.estimator, mavctl.output_feedback)
ESTIMATOR_KIND = "steady-state Kalman filter (dlqe) on the ZOH plant, time-varying from a wide initial covariance"
#: the extended Kalman filter (mavctl.ekf)
EKF_KIND = "extended Kalman filter on the averaged nonlinear model (CasADi Jacobians), from a wide initial covariance"
#: the actuator model of a closed loop without an actuator table
IDEAL_ACTUATORS = "ideal: commands applied at once within the vehicle file's range and rate limits"


def _deg(x: float) -> str:
    return fmt_number(math.degrees(x), 3)


def sensor_lines(sensors) -> list[tuple[str, str]]:
    """(sensor, its settings) of a :class:`~mavctl.sensors.SensorSet`: rate, noise, bias, latency, dropout
    (angles in degrees, lengths in mm); one ("sensors", "none: full state") for None."""
    if sensors is None:
        return [("sensors", "none: the controller sees the full state")]
    out = []
    g = sensors.gyro
    if g is not None:
        out.append(("gyro", f"{fmt_number(g.rate, 4)} Hz, noise {_deg(g.noise_density)} °/s/√Hz, bias "
                            f"{_deg(g.bias)} °/s, walk {_deg(g.bias_random_walk)} °/s/√s"))
    a = sensors.accelerometer
    if a is not None:
        out.append(("accelerometer", f"{fmt_number(a.rate, 4)} Hz, noise {fmt_number(a.noise_density, 3)} m/s²/√Hz, "
                                     f"bias {fmt_number(a.bias, 3)} m/s², walk {fmt_number(a.bias_random_walk, 3)} "
                                     "m/s²/√s"))
    m = sensors.motion_capture
    if m is not None:
        lag = (f"{m.latency_beats} beats" if m.latency_beats is not None
               else f"{fmt_number(m.latency_time * 1e3, 3)} ms")
        out.append(("motion capture", f"{fmt_number(m.rate, 4)} Hz, noise {fmt_number(m.position_noise * 1e3, 3)} mm "
                                      f"and {_deg(m.attitude_noise)}°, latency {lag}, dropout {m.dropout:.0%}"))
    return out


def estimator_states(kalman) -> str:
    """The estimator's states by kind: "24 = 12 plant + 3 wind + 3 bias + 6 delay"."""
    states = kalman.states
    wind = sum(s.startswith("wind_") for s in states)
    bias = sum(s.startswith("bias_") for s in states)
    delay = sum("_lag" in s for s in states)
    parts = [f"{len(states) - wind - bias - delay} plant"] + [f"{n} {what}" for n, what in
                                                              ((wind, "wind"), (bias, "sensor bias"),
                                                               (delay, "latency delay")) if n]
    return f"{len(states)} = " + " + ".join(parts)


def estimator_lines(kalman, kind: str = "kalman") -> list[tuple[str, str]]:
    """(item, value) of a :class:`~mavctl.estimator.KalmanDesign` run as ``kind`` ("kalman" or "ekf"):
    kind, rate, states, each sensor's sampling (every k samples, latency in samples)."""
    if kalman is None:
        return [("estimator", "none")]
    mm = kalman.measurement
    sampling = "; ".join(f"{g} every {mm.every[g]}, latency {mm.latency[g]}" for g in mm.groups)
    return [("estimator", ESTIMATOR_KIND if kind == "kalman" else EKF_KIND),
            ("estimator rate", f"{fmt_number(1.0 / kalman.dt, 4)} Hz (every {fmt_number(kalman.dt * 1e3, 4)} ms)"),
            ("estimator states", estimator_states(kalman)),
            ("sensor samples", f"{sampling} (in estimator samples)")]


def actuator_lines(actuators) -> list[tuple[str, str]]:
    """(input, its model) of an :class:`~mavctl.actuators.ActuatorSet`: order, bandwidth, damping, rate
    limit, deadband (in the input's SI unit); one ("actuators", :data:`IDEAL_ACTUATORS`) for None."""
    if actuators is None:
        return [("actuators", IDEAL_ACTUATORS)]
    out = [("model", actuators.source)] if actuators.source else []
    for a in actuators.actuators:
        unit = INPUT_UNITS.get(a.input, "")
        bw = (f"{fmt_number(a.bandwidth, 4)} Hz" if a.bandwidth is not None
              else f"{fmt_number(a.bandwidth_per_beat, 4)} per beat")
        text = f"order {a.order}, bandwidth {bw}" + (f", damping {fmt_number(a.damping, 3)}" if a.order == 2 else "")
        text += (", no rate limit" if a.rate_limit is None else f", rate limit {fmt_number(a.rate_limit, 4)} {unit}/s")
        text += f", deadband {fmt_number(a.deadband, 3)} {unit}"
        out.append((a.input, text))
    return out


def closed_loop_chain(sensors, kalman, law: str, actuators) -> str:
    """The closed loop in one line: sensors → estimator → law → actuators."""
    sens = "full state" if sensors is None else f"sensors {sensors.name}"
    est = "" if kalman is None else \
        f" → Kalman filter at {fmt_number(1.0 / kalman.dt, 4)} Hz ({len(kalman.states)} states)"
    act = "ideal actuators" if actuators is None else \
        "actuators on " + ", ".join(a.input for a in actuators.actuators) + \
        (f" (the {actuators.origin}'s model)" if actuators.origin else "")
    return f"{sens}{est} → {law} → {act}"
