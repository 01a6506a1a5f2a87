"""The report's pages per controller: spec, gains and poles; step and gust responses; inputs
against their limits; frequency-domain evidence; verdicts and metrics (with the closed loop's
sensors → estimator → law → actuators); output feedback beside full state (when run); Monte Carlo
on performance."""

from __future__ import annotations

import math

import numpy as np

from .design_text import actuator_lines, closed_loop_chain, estimator_lines, sensor_lines
from .evidence import ControllerEvidence, ReportData
from .formatting import fmt_number, fmt_si, per_wingbeat, runs_by_scenario
from .report_comparison_pages import full_vs_output_cell, no_output_feedback_reason, peak_attitude_deg, performance_page
from .report_frequency_pages import frequency_page
from .report_layout import CONTENT_TOP, page, table, wrap
from .report_pages import pole_map
from .report_scenario_pages import FIDELITY_STYLE, inputs_page, scenario_size
from .report_spec import design_rows, weight_rows
from .signals import STATE_INDEX

#: Response panels: (scenario, state, unit: "R" for wing lengths or "deg").
_PANELS = (("step_x", "x", "R"), ("step_z", "z", "R"), ("step_heading", "psi_b", "deg"),
           ("gust_head_on", "theta_b", "deg"), ("gust_side", "phi_b", "deg"), ("gust_vertical", "z", "R"))
#: what each fidelity simulates, for the captions
_FIDELITY_TEXT = {"linear": "the linear plant", "averaged": "the wingbeat-averaged nonlinear model",
                  "resolved": "the wingbeat-resolved nonlinear model"}


def fidelity_caption(fidelities) -> str:
    """What the curves of a response plot are, from the fidelities actually run."""
    parts = [f"{f} = {_FIDELITY_TEXT[f]}" for f in fidelities]
    return "; ".join(parts)


def _failed_page(plt, c: ControllerEvidence):
    fig = page(plt, f"Controller '{c.spec}': design failed")
    fig.text(0.07, 0.85, wrap(c.error or "", 95), fontsize=10, va="top")
    return fig


def _gain_map(fig, c: ControllerEvidence, rect) -> None:
    ctl = c.controller
    p = ctl.plant
    ax = fig.add_axes(rect)
    K = np.asarray(ctl.K)
    scale = np.concatenate([p.state_scales(), p.state_scales()[9:12] / p.flap_frequency])[:K.shape[1]]
    half = 0.5 * (p.limits.upper - p.limits.lower)
    Kn = K * scale[None, :] / half[:, None]
    top = float(np.abs(Kn).max()) or 1.0
    im = ax.imshow(Kn, cmap="RdBu_r", aspect="auto", vmin=-top, vmax=top)
    ax.set_xticks(range(K.shape[1]), ctl.states, rotation=60, fontsize=7)
    ax.set_yticks(range(K.shape[0]), [n.replace("_", " ") for n in ctl.inputs], fontsize=7)
    ax.set_title("Gain K, scaled: input (÷ half range) per state (÷ 0.1 U, 0.05 n, 10°, R)", fontsize=9)
    bar = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    bar.set_label("scaled gain [-]", fontsize=8)
    bar.ax.tick_params(labelsize=7)


def _gains_page(plt, d: ReportData, c: ControllerEvidence):
    ctl = c.controller
    spec = ctl.spec
    fig = page(plt, f"Controller '{c.name}': spec, gains and poles — {'PASS' if c.passed else 'FAIL'}",
               (spec.description if spec is not None and spec.description else ctl.kind)
               + (f" (spec file {spec.path})" if spec is not None and spec.path else ""))
    design = design_rows(ctl)
    weights = weight_rows(ctl)
    height = 0.019 * (max(len(design), len(weights)) + 1) + 0.01
    top = CONTENT_TOP - height
    table(fig.add_axes([0.05, top, 0.52, height]), design, ["design", "value"], fontsize=7.5,
          title="Design")
    if weights:
        head = "target poles" if spec is not None and spec.type == "pole_placement" else "Bryson excursion"
        table(fig.add_axes([0.6, top, 0.35, height]), weights, [head, "value"], fontsize=7.5,
              title="Weights" if head != "target poles" else "Poles")
    _gain_map(fig, c, [0.25, top - 0.30, 0.62, 0.24])
    s = per_wingbeat(ctl.closed_loop_eigenvalues, ctl.plant.flap_frequency, ctl.dt)
    osc = sorted([z for z in s if z.imag > 1e-9], key=lambda z: -z.real)
    fig.text(0.07, top - 0.37, wrap("closed-loop oscillatory poles (per wingbeat): "
                                     + ", ".join(f"{fmt_number(z.real, 3)} ± {fmt_number(z.imag, 3)}i"
                                                 for z in osc[:4]), 120), fontsize=8)
    pole_map(fig.add_axes([0.12, 0.07, 0.8, top - 0.47]), d, [(c.name, s)])
    return fig


def _panel(ax, d: ReportData, runs, scen: str, state: str, unit: str) -> None:
    idx = STATE_INDEX[state]
    for f in d.fidelities:
        r = runs.get((scen, f))
        if r is None:
            continue
        y = r.x_mean[:, idx]
        y = np.degrees(y) if unit == "deg" else y / d.vehicle.wing_length
        color, ls = FIDELITY_STYLE[f]
        ax.plot(np.arange(len(y)), y, ls, color=color, label=f, lw=1.2)
    sc = next((s for s in d.scenarios if s.name == scen), None)
    ax.set_title(f"{scen}: {state}" + (f" ({scenario_size(sc, d.vehicle)})" if sc else ""), fontsize=8)
    ax.set_xlabel("time [wingbeats]", fontsize=8)
    ax.set_ylabel(f"{state} [{'deg' if unit == 'deg' else 'wing lengths R'}]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, lw=0.3)
    if ax.get_lines():
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes, color="0.5")


def _responses_page(plt, d: ReportData, c: ControllerEvidence):
    t = d.plant.trim
    fig = page(plt, f"Controller '{c.name}': step and gust responses",
               f"{d.vehicle.label or d.vehicle.name}, kinematics trimmed for hover ({t.trim_variable.replace('_', ' ')} "
               f"{fmt_si(t.trim_variable, t.value)}); wingbeat-averaged states of " + fidelity_caption(d.fidelities))
    runs = {(r.scenario, r.fidelity): r.run for r in c.verification.runs}
    present = {r.scenario for r in c.verification.runs}
    panels = [p for p in _PANELS if p[0] in present] or [(n, "x", "R") for n in list(present)[:6]]
    rows = math.ceil(len(panels) / 2)
    h = (CONTENT_TOP - 0.06) / max(rows, 3)
    for i, (scen, state, unit) in enumerate(panels):
        _panel(fig.add_axes([0.1 + (i % 2) * 0.46, CONTENT_TOP - (i // 2 + 1) * h + 0.05, 0.36, h - 0.09]),
               d, runs, scen, state, unit)
    return fig


def _pct(x: float | None) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{fmt_number(100 * x, 3)}%"


def _metric_rows(d: ReportData, ver) -> list[list[str]]:
    names, by_key = runs_by_scenario(ver.runs)
    comp = {x.scenario: x for x in ver.fidelity_comparison}
    rows = []
    for nme in names:
        for f in d.fidelities:
            r = by_key.get((nme, f))
            if r is None:
                continue
            m = r.metrics
            deg = peak_attitude_deg(m)
            att = "∞" if not math.isfinite(deg) else f"{fmt_number(deg, 3)}°"
            settle = "–" if m.settling_beats is None else fmt_number(m.settling_beats, 3)
            cmp = comp.get(nme)
            rows.append([nme, f, "pass" if r.passed else "FAIL", att, settle, _pct(m.overshoot), _pct(m.peak_input),
                         _pct(m.rms_input), _pct(m.saturation_fraction),
                         _pct(cmp.difference) if cmp is not None and f == "resolved" else "–"])
    return rows


def _failure_lines(ver) -> list[str]:
    return [f"• {r.scenario} [{r.fidelity}]: " + "; ".join(str(x) for x in r.failures)
            for r in ver.runs if not r.passed]


def _evidence_page(plt, d: ReportData, c: ControllerEvidence):
    ver = c.verification
    fig = page(plt, f"Controller '{c.name}': verdicts and metrics",
               "each run's verdict and metrics: peak attitude, settling time from the onset [wingbeats], overshoot "
               "of a step, peak and RMS input ÷ its limit (worst input), share of beats saturated; last column: "
               "difference of the averaged and resolved responses")
    rows = _metric_rows(d, ver)
    fails = _failure_lines(ver)
    mc = ver.monte_carlo
    text = (f"Eigenvalue Monte Carlo: {mc.samples} samples, ±{mc.spread:.0%} on mass, inertia, stability and control "
            f"derivatives (blade-element plant), seed {mc.seed}: {mc.fraction_stable:.1%} stable; worst {mc.measure} "
            f"{fmt_number(mc.worst, 4)}.") if mc else "Eigenvalue Monte Carlo: not run."
    if c.step_time_us is not None:
        text += f"  Median controller step: {fmt_number(c.step_time_us, 3)} µs ({c.step_time_scenario}, linear)."
    text += f"\nClosed loop of these runs: {closed_loop_chain(None, None, c.name, d.actuators)}. " + (
        "Output feedback: page “output feedback”." if c.output_feedback is not None else
        f"Output feedback: not run — {no_output_feedback_reason(d, c)}.")
    fig.text(0.05, CONTENT_TOP, wrap(text, 125), fontsize=8, va="top")
    n_fail = min(len(fails), 12)
    height = min(0.018 * (len(rows) + 1) + 0.02, CONTENT_TOP - 0.1 - 0.014 * n_fail)
    top = CONTENT_TOP - 0.05
    table(fig.add_axes([0.03, top - height, 0.94, height]), rows,
          ["scenario", "fidelity", "verdict", "peak att.", "settle", "overshoot", "peak input", "RMS input",
           "saturated", "avg vs res"], fontsize=7, row_scale=1.1)
    if fails:
        fig.text(0.05, top - height - 0.02, wrap("Failures:\n" + "\n".join(fails[:12]), 125), fontsize=7, va="top",
                 color="tab:red")
    return fig


def settings_rows(d: ReportData, c: ControllerEvidence) -> list[list[str]]:
    """(stage, item, settings) of the closed loop on output feedback: sensors → estimator → law → actuators."""
    s = d.sensors
    rows = [["sensors", "set", s.name + (f" ({s.source})" if s.source else "")]] if s is not None else []
    rows += [["sensors", k, v] for k, v in sensor_lines(s)]
    rows += [["estimator", k.replace("estimator ", ""), v] for k, v in estimator_lines(c.kalman)]
    ctl = c.controller
    n = ctl.sample_wingbeats
    rate = f"every {n} wingbeat{'s' if n != 1 else ''}" if ctl.dt else "once per wingbeat"
    rows.append(["law", c.name, f"{ctl.kind}, {rate}, on the estimate's 12 plant states"])
    rows += [["actuators", k if k != "actuators" else "model", v] for k, v in actuator_lines(d.actuators)]
    return rows


def _verdict(r) -> str:
    if r is None:
        return "–"
    return "pass" if r.passed else "FAIL: " + ", ".join(dict.fromkeys(f.criterion for f in r.failures))


def output_feedback_verdict_rows(c: ControllerEvidence) -> list[list[str]]:
    """(scenario, fidelity, full-state verdict, output-feedback verdict, peak attitude and settling full /
    output) of each output-feedback run; a failing verdict names its criteria."""
    full = {(r.scenario, r.fidelity): r for r in c.verification.runs}
    rows = []
    for r in c.output_feedback.runs:
        a = full.get((r.scenario, r.fidelity))
        rows.append([r.scenario, r.fidelity, _verdict(a), _verdict(r),
                     full_vs_output_cell(peak_attitude_deg(a.metrics) if a else None, peak_attitude_deg(r.metrics)),
                     full_vs_output_cell(a.metrics.settling_beats if a else None, r.metrics.settling_beats)])
    return rows


def _output_feedback_page(plt, d: ReportData, c: ControllerEvidence):
    of = c.output_feedback
    fids = ", ".join(dict.fromkeys(r.fidelity for r in of.runs))
    fig = page(plt, f"Controller '{c.name}': output feedback — {'PASS' if of.passed else 'FAIL'}",
               f"the same scenarios with the law on the Kalman estimate from the sensors, at the {fids} "
               f"fidelit{'y' if ',' not in fids else 'ies'}, beside the full-state runs; the closed loop: "
               + closed_loop_chain(d.sensors, c.kalman, c.name, d.actuators))
    rows = settings_rows(d, c)
    height = 0.018 * (len(rows) + 1) + 0.01
    top = CONTENT_TOP - height
    table(fig.add_axes([0.03, top, 0.94, height]), rows, ["stage", "item", "settings"], fontsize=7,
          col_widths=[0.1, 0.14, 0.76], title="Sensors → estimator → law → actuators", row_scale=1.1)
    rows = output_feedback_verdict_rows(c)
    fails = [f"• {r.scenario} [{r.fidelity}]: " + "; ".join(str(x) for x in r.failures) for r in of.runs
             if not r.passed]
    n_fail = min(len(fails), 11)
    h2 = min(0.018 * (len(rows) + 1) + 0.01, top - 0.13 - 0.014 * n_fail)
    top -= 0.05
    table(fig.add_axes([0.03, top - h2, 0.94, h2]), rows,
          ["scenario", "fidelity", "full state", "output feedback", "peak att. [°] full / output (Δ)",
           "settle [beats] full / output (Δ)"], fontsize=7, row_scale=1.1,
          title="Verdicts and metrics: full state against output feedback")
    if fails:
        more = f"\n… and {len(fails) - 10} more (mavctl verify … --sensors FILE --json has them all)" \
            if len(fails) > 10 else ""
        fig.text(0.05, top - h2 - 0.02, wrap("Output-feedback failures:\n" + "\n".join(fails[:10]) + more, 125),
                 fontsize=7, va="top", color="tab:red")
    return fig


def controller_pages(plt, d: ReportData, c: ControllerEvidence) -> list:
    """The controller's pages: one when its design failed, else spec and gains, responses, inputs,
    frequency domain, verdicts, and (when run) output feedback and the Monte Carlo on performance."""
    if c.controller is None:
        return [_failed_page(plt, c)]
    pages = [_gains_page(plt, d, c), _responses_page(plt, d, c), inputs_page(plt, d, c)]
    if c.frequency is not None:
        pages.append(frequency_page(plt, d, c))
    pages.append(_evidence_page(plt, d, c))
    if c.output_feedback is not None:
        pages.append(_output_feedback_page(plt, d, c))
    if c.performance is not None:
        pages.append(performance_page(plt, d, c))
    return pages
