"""The report's vehicle-level pages: summary and verdict, vehicle data, derivatives, modes,
mode shapes, plant; and the page, table and pole-map helpers the controller pages share.

Each page function takes pyplot and the :class:`~mavctl.evidence.ReportData` and returns
one A4 figure; :func:`mavctl.report.render` numbers and writes them.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np

from . import __version__
from . import closed_form as cf
from . import paper
from .evidence import ReportData
from .formatting import fmt_eigenvalue, fmt_number, fmt_relative, fmt_si, passed_count
from .modes import phase_deg
from .plant import dominant_control_derivatives
from .report_comparison_pages import (COMPARISON_HEADER, comparison_rows, output_feedback_summary, provenance_block,
                                      provenance_height, settings_lines)
from .report_layout import CONTENT_TOP, FOOTER_TOP, page, table, wrap
from .signals import MODE_NAMES, STATES

# -- layout helpers ---------------------------------------------------------------------------

def finish_pole_axes(ax, title: str) -> None:
    """The axes of a pole map per wingbeat: the imaginary axis, labels, ``title``, grid and legend."""
    ax.axvline(0, color="k", lw=0.6)
    ax.axhline(0, color="k", lw=0.4)
    ax.set_xlabel("Re λ / n  [per wingbeat]")
    ax.set_ylabel("Im λ / n  [rad per wingbeat]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="best")


def pole_map(ax, d: ReportData, controllers: list[tuple[str, np.ndarray]]):
    """Open-loop poles (both models, Table IV) and closed-loop poles ``(name, s/n)`` per wingbeat."""
    n = d.vehicle.flap_frequency
    for analysis, marker, label in ((d.analytical, "x", "open loop, closed forms"),
                                    (d.blade_element, "+", "open loop, blade element")):
        ev = np.concatenate([np.linalg.eigvals(analysis.subsystem_matrix(s)) for s in ("longitudinal", "lateral")]) / n
        ax.plot(ev.real, ev.imag, marker, ms=9, mew=1.6, label=label)
    ref = paper.TABLE_IV.get(d.vehicle.name)
    if ref:
        z = np.array([complex(x) for x in ref.values()] + [complex(x).conjugate() for x in ref.values()
                                                          if complex(x).imag]) / n
        ax.plot(z.real, z.imag, "o", mfc="none", ms=12, color="0.4", label="paper, Table IV")
    for name, s in controllers:
        ax.plot(s.real, s.imag, ".", ms=8, label=f"closed loop: {name}")
    finish_pole_axes(ax, "Pole map (right of the line: unstable)")


# -- summary ----------------------------------------------------------------------------------

def _controller_lines(d: ReportData) -> list[str]:
    lines = []
    for c in d.controllers:
        if c.verification is None:
            lines.append(f"• {c.spec}: design FAILED — {c.error}")
            continue
        runs = c.verification.runs
        fails = [f"{r.scenario} [{r.fidelity}]" for r in runs if not r.passed]
        text = f"• {c.spec}: {'passes' if c.passed else 'FAILS'} {passed_count(runs)} closed-loop runs"
        if fails:
            text += " — failed: " + ", ".join(fails[:6]) + (" …" if len(fails) > 6 else "")
        lines.append(text + output_feedback_summary(d, c))
    return lines


def _facts(d: ReportData) -> list[str]:
    ol = [m for m in d.analytical.modes if not m.stable]
    t = d.plant.trim
    return [
        f"Open loop (closed forms, the paper's kinematics): {len(ol)} unstable modes — "
        + "; ".join(f"mode {m.number} λ = {fmt_eigenvalue(m.eigenvalue)} 1/s" for m in ol),
        f"Hover trim (blade element): {t.trim_variable} = {math.degrees(t.value):.2f}°"
        if t.trim_variable == "stroke_amplitude" else f"Hover trim: {t.trim_variable} = {t.value:.3f} Hz",
        f"Mean lift / weight at the paper's kinematics: {t.lift_over_weight_untrimmed:.3f}",
        *_averaging_facts(d),
        f"Scenarios: {len(d.scenarios)} (page “Scenarios”) × fidelities {', '.join(d.fidelities)}; criteria: "
        + _criteria_text(d),
    ]


def _criteria_text(d: ReportData) -> str:
    """The pass/fail criteria of the scenarios run, each with its range of values."""
    def span(values, fmt) -> str:
        vals = sorted(set(values))
        return fmt(vals[0]) if len(vals) == 1 else f"{fmt(vals[0])} – {fmt(vals[-1])}"
    cs = [s.criteria for s in d.scenarios]
    settle = [c.settle_wingbeats for c in cs if c.settle_wingbeats is not None]
    return (f"|φ_b|, |θ_b| ≤ {span([math.degrees(c.attitude_limit) for c in cs], lambda x: f'{x:.3g}°')}; "
            + (f"settled within {span(settle, lambda x: f'{x:.3g}')} wingbeats of the onset; " if settle else "")
            + f"inputs saturated in ≤ {span([c.max_saturation_fraction for c in cs], lambda x: f'{x:.0%}')} "
            "of the beats.")


def _averaging_facts(d: ReportData) -> list[str]:
    """The Floquet verdict and its warnings (mode, both answers, the fidelity to trust)."""
    if d.floquet is None:
        return []
    if d.floquet.averaging_valid:
        return [f"Averaging valid: every mode's Floquet exponent agrees with the averaged eigenvalue on stability "
                f"and within {d.floquet.threshold:.0%} (page “Averaging validity”)."]
    return ["Averaging NOT valid (page “Averaging validity”): " + " ".join(f"Warning — {w}." for w in
                                                                          d.floquet.warnings)]


def _pass_rows(d: ReportData) -> list[list[str]]:
    rows = []
    for c in d.controllers:
        if c.verification is None:
            rows.append([c.spec] + ["design failed"] * len(d.fidelities) + ["–", "–"])
            continue
        row = [c.spec]
        for f in d.fidelities:
            row.append(f"{passed_count([r for r in c.verification.runs if r.fidelity == f])} pass")
        m = c.verification.margins
        mc = c.verification.monte_carlo
        row.append(fmt_number(m.disk_margin, 4) if m else "–")
        row.append(f"{mc.fraction_stable:.1%}" if mc else "–")
        rows.append(row)
    return rows


def summary_page(plt, d: ReportData):
    v = d.vehicle
    fig = page(plt, f"mavctl design report: {v.label or v.name}",
               f"vehicle file: {v.name}    mavctl {__version__}    model: Cheng & Deng (2011) closed forms "
               "and a quasi-steady blade-element model")
    fig.text(0.07, 0.90, f"Verdict: {'PASS' if d.passed else 'FAIL'}", fontsize=22, weight="bold",
             color="tab:green" if d.passed else "tab:red", va="top")
    body = "\n".join(textwrap.fill(x, 110, subsequent_indent="   ") for x in _controller_lines(d))
    facts = "\n".join(textwrap.fill(x, 110) for x in _facts(d))
    fig.text(0.07, 0.85, body + "\n\n" + facts, fontsize=8.5, va="top", family="DejaVu Sans")
    lines = body.count("\n") + facts.count("\n") + 3
    rows = _pass_rows(d)
    top = 0.85 - 0.0125 * lines - 0.03
    height = 0.024 * (len(rows) + 1)
    header = ["controller"] + list(d.fidelities) + ["disk margin", "MC stable"]
    table(fig.add_axes([0.07, top - height, 0.86, height]), rows, header, fontsize=8.5,
          title="Closed-loop runs passed (scenario × fidelity), margins, Monte Carlo")
    top -= height + 0.05
    settings = settings_lines(d) if d.provenance is not None else []
    # the provenance block ends above the footer; the side-by-side table (the comparison page's) gives way to it
    need = provenance_height(d.provenance, settings) + FOOTER_TOP + 0.01 if d.provenance is not None else 0.0
    rows = comparison_rows(d)
    height = 0.022 * (len(rows) + 1)
    if top - height - 0.06 >= need:
        table(fig.add_axes([0.07, top - height, 0.86, height]), rows, COMPARISON_HEADER, fontsize=7,
              title="Side by side (page “Comparison of the controllers”)")
        top -= height
    if d.provenance is not None:
        provenance_block(fig, d.provenance, min(top - 0.06, max(0.36, need)), settings)
    return fig


# -- vehicle ----------------------------------------------------------------------------------

def _morphology_rows(v) -> list[list[str]]:
    deg = math.degrees
    return [
        ["mass m", f"{v.mass * 1e3:.4g} g", f"{v.mass:.4g} kg"],
        ["body length L", f"{v.body_length * 1e3:.4g} mm", f"{v.body_length:.4g} m"],
        ["wing base above CoM l1", f"{v.wing_base_height / v.body_length:.3g} L", f"{v.wing_base_height:.4g} m"],
        ["free body angle χ0", f"{deg(v.free_body_angle):.4g}°", f"{v.free_body_angle:.4g} rad"],
        ["Ixx, Iyy, Izz", f"{v.Ixx:.3g}, {v.Iyy:.3g}, {v.Izz:.3g}", "kg·m²"],
        ["Ixz", f"{v.Ixz:.3g}", "kg·m²"],
        ["wing length R", f"{v.wing_length * 1e3:.4g} mm", f"{v.wing_length:.4g} m"],
        ["mean chord c̄", f"{v.mean_chord * 1e3:.4g} mm", f"{v.mean_chord:.4g} m"],
        ["aspect ratio 2R/c̄", f"{v.aspect_ratio:.4g}", "–"],
        ["r̂1, r̂2, r̂3", f"{v.r1:.3g}, {v.r2:.3g}, {v.r3:.3g}", "–"],
        ["flap frequency n", f"{v.flap_frequency:.4g} Hz", f"wingbeat {1e3 / v.flap_frequency:.4g} ms"],
        ["stroke amplitude Φ (file)", f"{deg(v.stroke_amplitude):.4g}°", f"{v.stroke_amplitude:.4g} rad"],
        ["rotation amplitude η", f"{deg(v.rotation_amplitude):.4g}°", "α = 90° − η|sin θ|"],
        ["mean flapping speed U", f"{v.mean_flapping_speed:.4g} m/s", "2ΦnR r̂2"],
        ["air density ρ, gravity g", f"{v.air_density:g} kg/m³", f"{v.gravity:g} m/s²"],
    ]


def vehicle_page(plt, d: ReportData):
    v = d.vehicle
    fig = page(plt, "Vehicle data", v.source)
    ax = fig.add_axes([0.07, CONTENT_TOP - 0.45, 0.86, 0.45])
    table(ax, _morphology_rows(v), ["quantity", "value", "SI / note"], fontsize=9, col_widths=[0.4, 0.3, 0.3],
          title="Morphology and kinematics (the paper's Table II for the bundled species)")
    t = d.plant.trim
    k = t.kinematics
    deg = math.degrees
    ax2 = fig.add_axes([0.07, 0.08, 0.86, 0.28])
    rows2 = [["trim variable", t.trim_variable],
             ["trimmed stroke amplitude Φ", f"{deg(k.left.stroke_amplitude):.4f}°"],
             ["trimmed stroke offset φ0", f"{deg(k.left.stroke_offset):.2e}°"],
             ["flap frequency", f"{k.flap_frequency:.4g} Hz"],
             ["lift/weight at the file's kinematics", f"{t.lift_over_weight_untrimmed:.4f}"],
             ["trim residual (max, normalised)", f"{np.max(np.abs(t.residual)):.1e}"],
             ["Newton iterations", str(t.iterations)]]
    table(ax2, rows2, ["hover trim (blade-element model, conventions §6)", "value"], fontsize=9,
          col_widths=[0.6, 0.4])
    return fig


# -- derivatives ------------------------------------------------------------------------------

def _derivative_rows(d: ReportData, ref) -> list[list[str]]:
    an, be0, be = d.analytical.nondimensional, d.blade_element_neglect.nondimensional, d.blade_element.nondimensional
    rows = []
    for k in cf.DERIVATIVE_NAMES:
        row = [f"{k}⁺", f"{an[k]:.3f}", f"{be0[k]:.3f}", f"{(be0[k] / an[k] - 1) * 100:+.1f}%", f"{be[k]:.3f}"]
        row.append(f"{ref[k]:.2f}" if ref else "–")
        row.append(f"{(an[k] / ref[k] - 1) * 100:+.1f}%" if ref else "–")
        rows.append(row)
    return rows


def _derivative_bars(ax, d: ReportData, ref) -> None:
    an, be0, be = d.analytical.nondimensional, d.blade_element_neglect.nondimensional, d.blade_element.nondimensional
    names = cf.DERIVATIVE_NAMES
    x = np.arange(len(names))
    w = 0.2
    ax.bar(x - 1.5 * w, [an[k] for k in names], w, label="closed form")
    ax.bar(x - 0.5 * w, [be0[k] for k in names], w, label="strip model, base fixed")
    ax.bar(x + 0.5 * w, [be[k] for k in names], w, label="strip model, with base translation")
    if ref:
        ax.bar(x + 1.5 * w, [ref[k] for k in names], w, label="paper, Table III", color="0.5")
    ax.set_xticks(x, [f"{k}⁺" for k in names])
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("nondimensional derivative [-]")
    ax.set_title("Flapping counter-forces and counter-torques", fontsize=10)
    ax.legend(fontsize=8)


def derivatives_page(plt, d: ReportData):
    fig = page(plt, "Stability derivatives (nondimensional)",
               "closed forms (Table I) at the paper's kinematics; the blade-element model with and without the "
               "wing-base translation; the paper's Table III")
    ref = paper.TABLE_III.get(d.vehicle.name)
    ax = fig.add_axes([0.07, 0.55, 0.86, 0.36])
    table(ax, _derivative_rows(d, ref), ["", "closed form", "strip, base fixed", "Δ vs closed", "strip, full",
                                         "paper III", "closed vs paper"], fontsize=9)
    _derivative_bars(fig.add_axes([0.1, 0.1, 0.82, 0.38]), d, ref)
    extras = d.blade_element.blade_element
    bt = extras.base_translation if extras is not None else None
    if bt:
        fig.text(0.07, 0.51, wrap(f"Wing-base translation adds {bt.M_q_change_vs_closed_form:+.4f} to M_q⁺ "
                                  f"(paper's eq. 34 estimate {bt.M_q_change_eq34:+.4f}) and "
                                  f"{bt.L_p_change_vs_closed_form:+.4f} to L_p⁺ (eq. 35: {bt.L_p_change_eq35:+.4f}).",
                                  110), fontsize=9)
    return fig


# -- modes ------------------------------------------------------------------------------------

def modes_page(plt, d: ReportData):
    fig = page(plt, "Open-loop hover modes", "eigenvalues of eq. (27) (closed forms) and of the blade-element "
                                           "linearization, at the paper's kinematics; Table IV where it exists")
    ref = paper.TABLE_IV.get(d.vehicle.name, {})
    rows = []
    for m in d.analytical.modes:
        mb = next((x for x in d.blade_element.modes if x.number == m.number), None)
        t = m.time_to_half if m.stable else m.time_to_double
        rows.append([str(m.number), MODE_NAMES.get(m.number, m.subsystem), fmt_eigenvalue(m.eigenvalue, 4),
                     fmt_eigenvalue(ref[m.number], 4) if m.number in ref else "–",
                     fmt_eigenvalue(mb.eigenvalue, 4) if mb else "–", fmt_eigenvalue(m.eigenvalue_nondimensional, 3),
                     ("t½ " if m.stable else "t×2 ") + f"{t * 1e3:.3g} ms" if t else "–",
                     f"{m.period * 1e3:.3g} ms" if m.period else "–"])
    ax = fig.add_axes([0.05, 0.62, 0.9, 0.28])
    table(ax, rows, ["mode", "kind", "λ closed [1/s]", "λ paper [1/s]", "λ strip [1/s]", "λ/n", "half/double",
                     "period"], fontsize=7.5, col_widths=[0.06, 0.24, 0.13, 0.13, 0.13, 0.11, 0.11, 0.09])
    pole_map(fig.add_axes([0.12, 0.1, 0.8, 0.45]), d, [])
    return fig


def _averaging_rows(fa) -> list[list[str]]:
    return [[str(m.number) if m.number is not None else "–", m.name, fmt_eigenvalue(m.averaged_nondimensional, 4),
             fmt_eigenvalue(m.exponent_nondimensional, 4), f"{m.speed:.3f}", f"{m.relative_difference:.1%}",
             ("stable" if m.averaged_stable else "UNSTABLE") + " / " + ("stable" if m.stable else "UNSTABLE"),
             "valid" if m.valid else "NOT VALID"] for m in fa.modes]


def _averaging_pole_map(ax, fa) -> None:
    """Averaged λ/n against Floquet λ/n (with conjugates), a line joining each pair."""
    for m in fa.modes:
        for sign in ((1, -1) if m.averaged_nondimensional.imag else (1,)):
            a, f = m.averaged_nondimensional, m.exponent_nondimensional
            ax.plot([a.real, f.real], [sign * a.imag, sign * f.imag], "-", color="0.6", lw=0.8)
    avg = np.array([z for m in fa.modes for z in (m.averaged_nondimensional, m.averaged_nondimensional.conjugate())])
    flo = np.array([z for m in fa.modes for z in (m.exponent_nondimensional, m.exponent_nondimensional.conjugate())])
    ax.plot(avg.real, avg.imag, "x", ms=9, mew=1.6, label="averaged model (strip, cycle-averaged)")
    ax.plot(flo.real, flo.imag, "o", mfc="none", ms=9, mew=1.4, label="Floquet exponent (wingbeat-resolved)")
    for m in fa.modes:
        z = m.averaged_nondimensional
        ax.annotate(str(m.number), (z.real, abs(z.imag)), textcoords="offset points", xytext=(5, 4), fontsize=7)
    finish_pole_axes(ax, "Averaged eigenvalues vs Floquet exponents (right of the line: unstable)")


def _in_beat_plot(fig, pt, rect) -> None:
    """u, w [m/s], q [rad/s] and θ_b [deg] over one beat of the periodic orbit."""
    x0, y0, w, h = rect
    tr = pt.in_beat
    curves = (("u", "u  [m/s]", 1.0), ("w", "w  [m/s]", 1.0), ("q", "q  [rad/s]", 1.0),
              ("theta_b", "θ_b  [deg]", 180 / math.pi))
    for k, (state, label, factor) in enumerate(curves):
        ax = fig.add_axes([x0 + (k % 2) * w / 2 + 0.04, y0 + (1 - k // 2) * h / 2 + 0.03, w / 2 - 0.08, h / 2 - 0.06])
        ax.plot(tr.phases, tr.states[:, STATES.index(state)] * factor, ".-", ms=3, lw=1)
        ax.set_xlabel("phase in the wingbeat t̂  [-]", fontsize=7)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    fig.text(x0, y0 + h + 0.01, wrap(f"Periodic hover orbit over one beat: {pt.variable} "
                                     f"{fmt_si(pt.variable, pt.value)}, Δ from the averaged trim "
                                     f"{fmt_si(pt.variable, pt.delta)}; residual {pt.residual:.1e}", 95),
             fontsize=9, weight="bold")


def averaging_page(plt, d: ReportData):
    """Averaged eigenvalues against the Floquet exponents of the periodic hover, and the verdict."""
    fa = d.floquet
    fig = page(plt, "Averaging validity", "Floquet analysis: the wingbeat-resolved model linearized along its "
               f"periodic hover orbit ({fa.steps_per_beat} RK4 steps per beat), its exponents λ = n ln μ matched to "
               "the cycle-averaged strip model's modes by eigenvector overlap. Averaging is valid for a mode when "
               f"both agree on stability and differ by at most {fa.threshold:.0%}.")
    table(fig.add_axes([0.05, 0.74, 0.9, 0.16]), _averaging_rows(fa),
          ["mode", "kind", "averaged λ/n", "Floquet λ/n", "|λ|/n", "rel. diff", "stability avg / Floquet",
           "verdict"], fontsize=7, col_widths=[0.05, 0.21, 0.14, 0.14, 0.07, 0.08, 0.19, 0.1])
    verdict = ("Verdict: averaging VALID for every mode" if fa.averaging_valid else
               "Verdict: averaging NOT valid — " + " ".join(w.split(": ", 1)[1] + "." for w in fa.warnings))
    used = "; ".join(f"{c.spec}: {c.controller.design_model_name if c.controller else 'design failed'}"
                     for c in d.controllers)
    fig.text(0.07, 0.72, wrap(verdict, 120) + "\n" + wrap(f"Design model of each controller — {used}", 120),
             fontsize=8, va="top", color="tab:green" if fa.averaging_valid else "tab:red")
    _averaging_pole_map(fig.add_axes([0.12, 0.38, 0.8, 0.25]), fa)
    _in_beat_plot(fig, fa.periodic_trim, (0.07, 0.04, 0.86, 0.27))
    return fig


def mode_shapes_page(plt, d: ReportData):
    fig = page(plt, "Mode shapes", "nondimensional eigenvectors (velocities ÷ U, rates ÷ n), normalised to a "
                                   "unit attitude angle — the paper's Table V convention (closed forms)")
    modes = [m for m in d.analytical.modes if m.number is not None]
    for i, m in enumerate(sorted(modes, key=lambda m: m.number)):
        ax = fig.add_axes([0.1 + (i % 2) * 0.45, 0.68 - (i // 2) * 0.28, 0.36, 0.2])
        states = list(m.eigenvector)
        mags = [abs(m.eigenvector[s]) for s in states]
        phases = [phase_deg(m.eigenvector[s]) for s in states]
        bars = ax.bar(states, mags, color="tab:blue")
        for b, ph, mg in zip(bars, phases, mags):
            if mg > 1e-3:
                ax.text(b.get_x() + b.get_width() / 2, b.get_height(), f"{ph:.0f}°", ha="center", va="bottom",
                        fontsize=7)
        ax.set_title(f"mode {m.number}: {MODE_NAMES[m.number]}", fontsize=9)
        ax.set_ylabel("magnitude [-]", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.set_ylim(0, max(mags) * 1.25 + 1e-9)
    return fig


# -- plant ------------------------------------------------------------------------------------

def _control_rows(p) -> list[list[str]]:
    rows = []
    dom = dominant_control_derivatives(p)
    for j, name in enumerate(p.inputs):
        col = dom[name].normalised
        lo, hi, rate = p.limits.lower[j], p.limits.upper[j], p.limits.rate[j]
        unit = "°" if name != "split_cycle_differential" else ""
        conv = math.degrees if unit else (lambda x: x)
        rows.append([name, dom[name].component] + [f"{col[c]:+.3g}" for c in ("X", "Y", "Z", "L", "M", "N")]
                    + [f"[{conv(lo):.3g}, {conv(hi):+.3g}]{unit}", f"{conv(rate) * p.dt:.3g}{unit}/beat"])
    return rows


def control_page(plt, d: ReportData):
    p = d.plant
    fig = page(plt, "Plant: control inputs and derivatives",
               f"linearized at the hover trim; A from the {p.method} model, B from the blade-element model")
    ax = fig.add_axes([0.03, 0.66, 0.94, 0.24])
    table(ax, _control_rows(p), ["input", "axis", "X/W", "Y/W", "Z/W", "L/WR", "M/WR", "N/WR", "range", "rate"],
          fontsize=7, col_widths=[0.25, 0.05, 0.08, 0.08, 0.08, 0.08, 0.08, 0.08, 0.1, 0.12],
          title="Control derivatives per unit input (forces ÷ weight, moments ÷ weight·R) and actuator limits")
    rows2 = [[f"A[{e.row}, {e.col}]", f"{e.analytical:.4g}", f"{e.blade_element:.4g}", fmt_relative(e.relative)]
             for e in p.a_matrix_differences().entries[:8]]
    ax2 = fig.add_axes([0.07, 0.33, 0.86, 0.26])
    table(ax2, rows2, ["entry (SI)", "analytical", "blade element", "difference"], fontsize=8,
          title="Where the design model (closed forms) and the blade-element A differ most, at trim")
    rows3 = [[m.name, fmt_eigenvalue(m.eigenvalue, 4), "yes" if m.controllable else "NO"] for m in p.controllability]
    ax3 = fig.add_axes([0.07, 0.05, 0.86, 0.24])
    table(ax3, rows3, ["mode (PBH test)", "λ [1/s]", "controllable"], fontsize=8)
    return fig


#: The vehicle-level pages, in order.
PAGES = (summary_page, vehicle_page, derivatives_page, modes_page, averaging_page, mode_shapes_page, control_page)
