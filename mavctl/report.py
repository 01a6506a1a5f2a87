"""PDF design reports: the vehicle, its open-loop dynamics, the controllers and the evidence.

:func:`write_report` gathers everything with the library's own functions — analysis
(closed forms and blade element), trim, plant, each controller's design, verification at
the three fidelities, margins and Monte Carlo — and lays it out with matplotlib on A4
pages: titled, axes labelled with units, page numbers, and a first page with the verdict.

The file is written atomically (to a temporary file beside the target, then renamed), so
a failed run leaves nothing half-written; the PDF carries no creation date, so the same
inputs give the same numbers and the same file content.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from . import __version__
from . import closed_form as cf
from . import paper
from .analysis import Analysis, analyze
from .closed_loop import FIDELITIES, SimulationOptions
from .controllers import Controller, bundled_specs, design_for, load_spec
from .errors import ArgumentError, MavctlError
from .modes import phase_deg
from .plant import Plant, build_plant, dominant_control_derivatives
from .scenarios import Scenario, load_scenarios
from .signals import STATES
from .verify import Verification, verify
from .vehicle import Vehicle, load_vehicle

A4 = (8.27, 11.69)
_FID_STYLE = {"linear": ("tab:blue", "-"), "averaged": ("tab:orange", "--"), "resolved": ("tab:green", ":")}
_MODE_NAMES = {1: "fast longitudinal subsidence", 2: "longitudinal oscillation", 3: "heave subsidence",
               4: "fast lateral subsidence", 5: "lateral oscillation", 6: "slow lateral subsidence"}


@dataclass
class ControllerEvidence:
    spec: str
    controller: Controller | None
    verification: Verification | None
    error: str | None = None

    @property
    def passed(self) -> bool:
        return self.verification is not None and self.verification.passed


@dataclass
class ReportData:
    vehicle: Vehicle
    analytical: Analysis
    blade_element: Analysis
    blade_element_neglect: Analysis
    plant: Plant
    controllers: list[ControllerEvidence]
    scenarios: list[Scenario]
    fidelities: tuple[str, ...]

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.controllers)


def gather(vehicle: Vehicle | str, specs: Sequence[str] | None = None, fidelities: Sequence[str] = FIDELITIES,
           scenarios: Sequence[Scenario] | None = None, monte_carlo_samples: int = 200, progress: bool = False,
           workers: int | None = None) -> ReportData:
    """Compute everything a report shows (no plotting)."""
    v = load_vehicle(vehicle)
    specs = list(specs) if specs else bundled_specs()
    if not specs:
        raise ArgumentError("no controller specs to report on (none bundled, none given)")
    for s in specs:
        load_spec(s)  # validate every spec before any work is done
    scenarios = load_scenarios() if scenarios is None else list(scenarios)
    steps = ["analysis"] + [f"controller {s}" for s in specs]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(steps), desc=f"report {v.name}", unit="step")
    plant = build_plant(v)
    an = analyze(v, "analytical")
    be = analyze(v, "blade-element", model=plant.model)
    be0 = analyze(v, "blade-element", neglect_base_translation=True)
    if bar:
        bar.update(1)
    evidence = []
    for s in specs:
        if bar:
            bar.set_postfix_str(str(s))
        try:
            c = design_for(v, s, plant=plant)
            ver = verify(c, scenarios, tuple(fidelities), SimulationOptions(), margins=True,
                         monte_carlo_samples=monte_carlo_samples, workers=workers)
            evidence.append(ControllerEvidence(str(s), c, ver))
        except MavctlError as exc:  # a design that fails is reported, not fatal
            evidence.append(ControllerEvidence(str(s), None, None, error=str(exc)))
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    return ReportData(vehicle=v, analytical=an, blade_element=be, blade_element_neglect=be0, plant=plant,
                      controllers=evidence, scenarios=scenarios, fidelities=tuple(fidelities))


# -- layout helpers ---------------------------------------------------------------------------

def _wrap(text: str, width: int = 105) -> str:
    import textwrap

    return "\n".join(textwrap.fill(line, width) for line in text.split("\n"))


def _page(plt, title: str, subtitle: str = ""):
    fig = plt.figure(figsize=A4)
    fig.text(0.07, 0.965, title, fontsize=15, weight="bold", va="top")
    if subtitle:
        fig.text(0.07, 0.94, _wrap(subtitle, 115), fontsize=8.5, va="top", color="0.3")
    return fig


def _table(ax, rows: list[list[str]], header: list[str], fontsize: float = 8, col_widths=None, title: str = ""):
    ax.axis("off")
    if title:
        ax.set_title(title, fontsize=10, loc="left", weight="bold")
    t = ax.table(cellText=rows, colLabels=header, loc="upper left", cellLoc="center", colLoc="center",
                 colWidths=col_widths)
    t.auto_set_font_size(False)
    t.set_fontsize(fontsize)
    t.scale(1.0, 1.25)
    for (r, _c), cell in t.get_celld().items():
        cell.set_linewidth(0.3)
        if r == 0:
            cell.set_facecolor("0.9")
    return t


def _fmt(x: float, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–" if x is None else ("∞" if x > 0 else "−∞")
    return f"{x:.{digits}g}"


def _fmt_eig(z: complex, digits: int = 4) -> str:
    if abs(z.imag) < 1e-12:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g} ± {abs(z.imag):.{digits}g}i"


def _s_per_beat(controller: Controller) -> np.ndarray:
    ev = np.asarray(controller.closed_loop_eigenvalues, dtype=complex)
    n = controller.plant.flap_frequency
    if controller.dt is not None:
        return np.log(ev) / controller.dt / n
    return ev / n


# -- pages ------------------------------------------------------------------------------------

def _summary_page(plt, d: ReportData):
    v = d.vehicle
    fig = _page(plt, f"mavctl design report: {v.label or v.name}",
                f"vehicle file: {v.name}    mavctl {__version__}    model: Cheng & Deng (2011) closed forms "
                "and a quasi-steady blade-element model")
    verdict = "PASS" if d.passed else "FAIL"
    fig.text(0.07, 0.90, f"Verdict: {verdict}", fontsize=22, weight="bold",
             color="tab:green" if d.passed else "tab:red", va="top")
    lines = []
    for c in d.controllers:
        if c.verification is None:
            lines.append(f"• {c.spec}: design FAILED — {c.error}")
            continue
        runs = c.verification.runs
        ok = sum(r.passed for r in runs)
        fails = [f"{r.scenario} [{r.fidelity}]" for r in runs if not r.passed]
        text = f"• {c.spec}: {'passes' if c.passed else 'FAILS'} {ok}/{len(runs)} closed-loop runs"
        if fails:
            text += " — failed: " + ", ".join(fails[:6]) + (" …" if len(fails) > 6 else "")
        lines.append(text)
    import textwrap
    body = "\n".join(textwrap.fill(x, 95, subsequent_indent="   ") for x in lines)
    fig.text(0.07, 0.85, body, fontsize=9, va="top", family="DejaVu Sans")
    ol = [m for m in d.analytical.modes if not m.stable]
    facts = [
        f"Open loop (closed forms, the paper's kinematics): {len(ol)} unstable modes — "
        + "; ".join(f"mode {m.number} λ = {_fmt_eig(m.eigenvalue)} 1/s" for m in ol),
        f"Hover trim (blade element): {d.plant.trim.trim_variable} = "
        f"{math.degrees(d.plant.trim.value):.2f}°" if d.plant.trim.trim_variable == "stroke_amplitude" else
        f"Hover trim: {d.plant.trim.trim_variable} = {d.plant.trim.value:.3f} Hz",
        f"Mean lift / weight at the paper's kinematics: {d.plant.trim.lift_over_weight_untrimmed:.3f}",
        f"Scenarios: {len(d.scenarios)} × fidelities {', '.join(d.fidelities)}; criteria: attitude within ±30°, "
        "settled within the stated wingbeats, inputs rarely saturated.",
    ]
    fig.text(0.07, 0.62, "\n".join(textwrap.fill(x, 100) for x in facts), fontsize=9, va="top")
    # pass table: controller × fidelity
    ax = fig.add_axes([0.07, 0.08, 0.86, 0.38])
    header = ["controller"] + list(d.fidelities) + ["disk margin", "MC stable"]
    rows = []
    for c in d.controllers:
        if c.verification is None:
            rows.append([c.spec] + ["design failed"] * len(d.fidelities) + ["–", "–"])
            continue
        row = [c.spec]
        for f in d.fidelities:
            rs = [r for r in c.verification.runs if r.fidelity == f]
            row.append(f"{sum(r.passed for r in rs)}/{len(rs)} pass")
        m = c.verification.margins
        mc = c.verification.monte_carlo
        row.append(_fmt(m.disk_margin, 3) if m else "–")
        row.append(f"{mc.fraction_stable:.1%}" if mc else "–")
        rows.append(row)
    _table(ax, rows, header, fontsize=9, title="Closed-loop runs passed (scenario × fidelity), margins, Monte Carlo")
    return fig


def _vehicle_page(plt, d: ReportData):
    v = d.vehicle
    fig = _page(plt, "Vehicle data", v.source)
    ax = fig.add_axes([0.07, 0.45, 0.86, 0.45])
    deg = math.degrees
    rows = [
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
    _table(ax, rows, ["quantity", "value", "SI / note"], fontsize=9, col_widths=[0.4, 0.3, 0.3],
           title="Morphology and kinematics (the paper's Table II for the bundled species)")
    t = d.plant.trim
    k = t.kinematics
    ax2 = fig.add_axes([0.07, 0.08, 0.86, 0.28])
    rows2 = [["trim variable", t.trim_variable],
             ["trimmed stroke amplitude Φ", f"{deg(k.left.stroke_amplitude):.4f}°"],
             ["trimmed stroke offset φ0", f"{deg(k.left.stroke_offset):.2e}°"],
             ["flap frequency", f"{k.flap_frequency:.4g} Hz"],
             ["lift/weight at the file's kinematics", f"{t.lift_over_weight_untrimmed:.4f}"],
             ["trim residual (max, normalised)", f"{np.max(np.abs(t.residual)):.1e}"],
             ["Newton iterations", str(t.iterations)]]
    _table(ax2, rows2, ["hover trim (blade-element model, conventions §6)", "value"], fontsize=9,
           col_widths=[0.6, 0.4])
    return fig


def _derivatives_page(plt, d: ReportData):
    v = d.vehicle
    fig = _page(plt, "Stability derivatives (nondimensional)",
                "closed forms (Table I) at the paper's kinematics; the blade-element model with and without the "
                "wing-base translation; the paper's Table III")
    ref = paper.TABLE_III.get(v.name)
    an, be0, be = d.analytical.nondimensional, d.blade_element_neglect.nondimensional, d.blade_element.nondimensional
    rows = []
    for k in cf.DERIVATIVE_NAMES:
        row = [f"{k}⁺", f"{an[k]:.3f}", f"{be0[k]:.3f}", f"{(be0[k] / an[k] - 1) * 100:+.1f}%", f"{be[k]:.3f}"]
        row.append(f"{ref[k]:.2f}" if ref else "–")
        row.append(f"{(an[k] / ref[k] - 1) * 100:+.1f}%" if ref else "–")
        rows.append(row)
    ax = fig.add_axes([0.07, 0.55, 0.86, 0.36])
    _table(ax, rows, ["", "closed form", "strip, base fixed", "Δ vs closed", "strip, full", "paper III",
                      "closed vs paper"], fontsize=9)
    ax2 = fig.add_axes([0.1, 0.1, 0.82, 0.38])
    x = np.arange(len(cf.DERIVATIVE_NAMES))
    w = 0.2
    ax2.bar(x - 1.5 * w, [an[k] for k in cf.DERIVATIVE_NAMES], w, label="closed form")
    ax2.bar(x - 0.5 * w, [be0[k] for k in cf.DERIVATIVE_NAMES], w, label="strip model, base fixed")
    ax2.bar(x + 0.5 * w, [be[k] for k in cf.DERIVATIVE_NAMES], w, label="strip model, with base translation")
    if ref:
        ax2.bar(x + 1.5 * w, [ref[k] for k in cf.DERIVATIVE_NAMES], w, label="paper, Table III", color="0.5")
    ax2.set_xticks(x, [f"{k}⁺" for k in cf.DERIVATIVE_NAMES])
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_ylabel("nondimensional derivative [-]")
    ax2.set_title("Flapping counter-forces and counter-torques", fontsize=10)
    ax2.legend(fontsize=8)
    bt = d.blade_element.extra.get("base_translation", {})
    if bt:
        fig.text(0.07, 0.51, f"Wing-base translation adds {bt['M_q_change_vs_closed_form']:+.4f} to M_q⁺ "
                              f"(paper's eq. 34 estimate {bt['M_q_change_eq34']:+.4f}) and "
                              f"{bt['L_p_change_vs_closed_form']:+.4f} to L_p⁺ (eq. 35: {bt['L_p_change_eq35']:+.4f}).",
                 fontsize=9)
    return fig


def _modes_page(plt, d: ReportData):
    v = d.vehicle
    fig = _page(plt, "Open-loop hover modes", "eigenvalues of eq. (27) (closed forms) and of the blade-element "
                                            "linearisation, at the paper's kinematics; Table IV where it exists")
    ref = paper.TABLE_IV.get(v.name, {})
    rows = []
    for m in d.analytical.modes:
        mb = next((x for x in d.blade_element.modes if x.number == m.number), None)
        t = m.time_to_half if m.stable else m.time_to_double
        rows.append([str(m.number), _MODE_NAMES.get(m.number, m.subsystem), _fmt_eig(m.eigenvalue, 4),
                     _fmt_eig(ref[m.number], 4) if m.number in ref else "–",
                     _fmt_eig(mb.eigenvalue, 4) if mb else "–", _fmt_eig(m.eigenvalue_nondimensional, 3),
                     ("t½ " if m.stable else "t×2 ") + f"{t * 1e3:.3g} ms" if t else "–",
                     f"{m.period * 1e3:.3g} ms" if m.period else "–"])
    ax = fig.add_axes([0.05, 0.62, 0.9, 0.28])
    _table(ax, rows, ["mode", "kind", "λ closed [1/s]", "λ paper [1/s]", "λ strip [1/s]", "λ/n", "half/double",
                      "period"], fontsize=7.5, col_widths=[0.06, 0.24, 0.13, 0.13, 0.13, 0.11, 0.11, 0.09])
    ax2 = fig.add_axes([0.12, 0.1, 0.8, 0.45])
    _pole_map(ax2, d, [])
    return fig


def _pole_map(ax, d: ReportData, controllers: list[tuple[str, np.ndarray]]):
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
    ax.axvline(0, color="k", lw=0.6)
    ax.axhline(0, color="k", lw=0.4)
    ax.set_xlabel("Re λ / n  [per wingbeat]")
    ax.set_ylabel("Im λ / n  [rad per wingbeat]")
    ax.set_title("Pole map (right of the line: unstable)", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="best")


def _mode_shapes_page(plt, d: ReportData):
    fig = _page(plt, "Mode shapes", "nondimensional eigenvectors (velocities ÷ U, rates ÷ n), normalised to a "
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
        ax.set_title(f"mode {m.number}: {_MODE_NAMES[m.number]}", fontsize=9)
        ax.set_ylabel("magnitude [-]", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.set_ylim(0, max(mags) * 1.25 + 1e-9)
    return fig


def _control_page(plt, d: ReportData):
    p = d.plant
    fig = _page(plt, "Plant: control inputs and derivatives",
                f"linearised at the hover trim; A from the {p.method} model, B from the blade-element model")
    rows = []
    dom = dominant_control_derivatives(p)
    for j, name in enumerate(p.inputs):
        col = dom[name]["normalised"]
        lo, hi, rate = p.limits.lower[j], p.limits.upper[j], p.limits.rate[j]
        unit = "°" if name != "split_cycle_differential" else ""
        conv = (lambda x: math.degrees(x)) if unit else (lambda x: x)
        rows.append([name, dom[name]["component"]] + [f"{col[c]:+.3g}" for c in ("X", "Y", "Z", "L", "M", "N")]
                    + [f"[{conv(lo):.3g}, {conv(hi):+.3g}]{unit}", f"{conv(rate) * p.dt:.3g}{unit}/beat"])
    ax = fig.add_axes([0.03, 0.66, 0.94, 0.24])
    _table(ax, rows, ["input", "axis", "X/W", "Y/W", "Z/W", "L/WR", "M/WR", "N/WR", "range", "rate"], fontsize=7,
           col_widths=[0.25, 0.05, 0.08, 0.08, 0.08, 0.08, 0.08, 0.08, 0.1, 0.12],
           title="Control derivatives per unit input (forces ÷ weight, moments ÷ weight·R) and actuator limits")
    diffs = p.a_matrix_differences()["entries"][:8]
    rows2 = [[f"A[{e['row']}, {e['col']}]", f"{e['analytical']:.4g}", f"{e['blade_element']:.4g}",
              "new" if e["relative"] is None else f"{e['relative']:+.1%}"] for e in diffs]
    ax2 = fig.add_axes([0.07, 0.33, 0.86, 0.26])
    _table(ax2, rows2, ["entry (SI)", "analytical", "blade element", "difference"], fontsize=8,
           title="Where the design model (closed forms) and the blade-element A differ most, at trim")
    ctrl = [m for m in p.controllability]
    rows3 = [[m.name, _fmt_eig(m.eigenvalue, 4), "yes" if m.controllable else "NO"] for m in ctrl]
    ax3 = fig.add_axes([0.07, 0.05, 0.86, 0.24])
    _table(ax3, rows3, ["mode (PBH test)", "λ [1/s]", "controllable"], fontsize=8)
    return fig


def _controller_pages(plt, d: ReportData, c: ControllerEvidence) -> list:
    pages = []
    if c.controller is None:
        fig = _page(plt, f"Controller '{c.spec}': design failed")
        fig.text(0.07, 0.85, _wrap(c.error or "", 95), fontsize=10, va="top")
        return [fig]
    ctl, ver = c.controller, c.verification
    p = ctl.plant
    kind = f"{ctl.kind}, {'discrete, dt = 1 wingbeat' if ctl.dt else 'continuous'}, design model {p.method}, " \
           f"integral action {'on' if ctl.integral else 'off'}"
    fig = _page(plt, f"Controller '{c.spec}': gains and poles — {'PASS' if c.passed else 'FAIL'}", kind)
    ax = fig.add_axes([0.3, 0.62, 0.64, 0.27])
    K = np.asarray(ctl.K)
    scale = np.concatenate([p.state_scales(), p.state_scales()[9:12] / p.flap_frequency])[:K.shape[1]]
    half = 0.5 * (p.limits.upper - p.limits.lower)
    Kn = K * scale[None, :] / half[:, None]
    im = ax.imshow(Kn, cmap="RdBu_r", aspect="auto", vmin=-np.abs(Kn).max(), vmax=np.abs(Kn).max())
    ax.set_xticks(range(K.shape[1]), ctl.states, rotation=60, fontsize=7)
    ax.set_yticks(range(K.shape[0]), ctl.inputs, fontsize=7)
    ax.set_title("Gain K, scaled: input (÷ half range) per state (÷ U, n, 1 rad, R)", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.03)
    ax2 = fig.add_axes([0.12, 0.08, 0.8, 0.44])
    s = _s_per_beat(ctl)
    _pole_map(ax2, d, [(c.spec, s)])
    osc = sorted([z for z in s if z.imag > 1e-9], key=lambda z: -z.real)
    fig.text(0.07, 0.555, "closed-loop oscillatory poles (per wingbeat): "
             + ", ".join(f"{z.real:.3f} ± {z.imag:.3f}i" for z in osc[:4]), fontsize=8)
    pages.append(fig)
    # responses
    fig = _page(plt, f"Controller '{c.spec}': step and gust responses",
                "wingbeat-averaged states; linear plant, averaged and wingbeat-resolved nonlinear models")
    runs = {(r.scenario, r.fidelity): r.run for r in ver.runs}
    panels = [("step_x", "x", "R"), ("step_z", "z", "R"), ("step_heading", "psi_b", "deg"),
              ("gust_head_on", "theta_b", "deg"), ("gust_side", "phi_b", "deg"), ("gust_vertical", "z", "R")]
    for i, (scen, state, unit) in enumerate(panels):
        ax = fig.add_axes([0.1 + (i % 2) * 0.46, 0.68 - (i // 2) * 0.29, 0.36, 0.2])
        idx = STATES.index(state)
        for f in d.fidelities:
            r = runs.get((scen, f))
            if r is None:
                continue
            y = r.x_mean[:, idx]
            y = np.degrees(y) if unit == "deg" else y / d.vehicle.wing_length
            color, ls = _FID_STYLE[f]
            ax.plot(np.arange(len(y)), y, ls, color=color, label=f, lw=1.2)
        ax.set_title(f"{scen}: {state}", fontsize=9)
        ax.set_xlabel("time [wingbeats]", fontsize=8)
        ax.set_ylabel(f"{state} [{'deg' if unit == 'deg' else 'wing lengths R'}]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
        if ax.get_lines():
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes, color="0.5")
    pages.append(fig)
    # evidence: margins, Monte Carlo, pass table
    fig = _page(plt, f"Controller '{c.spec}': margins, robustness and verdicts")
    m = ver.margins
    rows = [[name, f"×[{lm['gain_reduction_margin']:.3g}, {_fmt(lm['gain_margin'], 3)}]",
             f"±{_fmt(lm['phase_margin_deg'], 3)}°"] for name, lm in m.loops.items()]
    rows.append(["all inputs at once (disk margin "
                 f"{m.disk_margin:.3f})", f"×[{1 / m.disk_gain_margin:.3g}, {m.disk_gain_margin:.3g}]",
                 f"±{m.disk_phase_margin:.3g}°"])
    ax = fig.add_axes([0.07, 0.74, 0.86, 0.17])
    _table(ax, rows, ["loop broken at the plant input", "gain margin", "phase margin"], fontsize=8,
           col_widths=[0.5, 0.25, 0.25])
    mc = ver.monte_carlo
    text = (f"Monte Carlo: {mc.samples} samples, ±{mc.spread:.0%} on mass, inertia, stability and control derivatives "
            f"(blade-element plant), seed {mc.seed}: {mc.fraction_stable:.1%} stable; worst {mc.measure} "
            f"{mc.worst:.4f}.") if mc else "Monte Carlo: not run."
    fig.text(0.07, 0.71, _wrap(text, 110), fontsize=8.5, va="top")
    rows = []
    names = list(dict.fromkeys(r.scenario for r in ver.runs))
    table = {(r.scenario, r.fidelity): r for r in ver.runs}
    for nme in names:
        row = [nme]
        for f in d.fidelities:
            r = table.get((nme, f))
            if r is None:
                row.append("–")
                continue
            mt = r.metrics
            att = "∞" if not math.isfinite(mt.peak_attitude) else f"{math.degrees(mt.peak_attitude):.1f}°"
            st = "–" if mt.settling_beats is None else f"{mt.settling_beats:.0f}"
            row.append(f"{'pass' if r.passed else 'FAIL'} {att} {st}")
        comp = next((x for x in ver.fidelity_comparison if x["scenario"] == nme), None)
        row.append(f"{comp['difference']:.1%}" if comp else "–")
        rows.append(row)
    ax = fig.add_axes([0.03, 0.05, 0.94, 0.6])
    _table(ax, rows, ["scenario"] + list(d.fidelities) + ["avg vs resolved"], fontsize=7,
           title=_wrap("Pass/fail per scenario and fidelity — each cell: verdict, peak attitude, settling time "
                       "in wingbeats; last column: difference of the averaged and resolved responses", 100))
    pages.append(fig)
    return pages


def render(d: ReportData, path: Path) -> int:
    """Lay out the report and write it to ``path`` (not atomic: see :func:`write_report`). Pages written."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    with matplotlib.rc_context({"pdf.fonttype": 42, "font.size": 9, "axes.titlesize": 10,
                                "svg.hashsalt": "mavctl", "path.simplify": True}):
        figs = [_summary_page(plt, d), _vehicle_page(plt, d), _derivatives_page(plt, d), _modes_page(plt, d),
                _mode_shapes_page(plt, d), _control_page(plt, d)]
        for c in d.controllers:
            figs += _controller_pages(plt, d, c)
        total = len(figs)
        with PdfPages(path, metadata={"Title": f"mavctl design report: {d.vehicle.name}", "Creator": "mavctl",
                                      "Producer": "mavctl", "CreationDate": None, "ModDate": None}) as pdf:
            for i, fig in enumerate(figs, 1):
                fig.text(0.5, 0.015, f"{d.vehicle.name} — page {i} of {total}", ha="center", fontsize=8,
                         color="0.3")
                pdf.savefig(fig)
                plt.close(fig)
    return total


def default_path(vehicle: Vehicle) -> Path:
    return Path("reports") / f"{vehicle.name}.pdf"


def write_report(vehicle: Vehicle | str, specs: Sequence[str] | None = None, path: str | Path | None = None,
                 fidelities: Sequence[str] = FIDELITIES, scenarios: Sequence[Scenario] | None = None,
                 monte_carlo_samples: int = 200, progress: bool = False, workers: int | None = None) -> Path:
    """Compute the evidence and write the PDF atomically; returns its path.

    Parameters
    ----------
    vehicle : Vehicle or str — a vehicle, bundled name or path
    specs : controller specs (names or paths); default every bundled spec
    path : output file; default ``reports/<vehicle>.pdf``
    fidelities, scenarios : as :func:`mavctl.verify.verify`
    monte_carlo_samples : per controller (0: none)
    """
    v = load_vehicle(vehicle)
    out = Path(path) if path is not None else default_path(v)
    if out.suffix.lower() != ".pdf":
        raise ArgumentError(f"{out}: the report is a PDF; give a path ending in .pdf")
    data = gather(v, specs, fidelities, scenarios, monte_carlo_samples, progress, workers)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        render(data, Path(tmp))
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
