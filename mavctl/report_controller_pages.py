"""The report's three pages per controller: gains and poles, step and gust responses, and
margins, robustness and verdicts."""

from __future__ import annotations

import numpy as np

from .evidence import ControllerEvidence, ReportData
from .formatting import fmt_number, per_wingbeat, runs_by_scenario, verdict_cell
from .report_pages import page, pole_map, table, wrap
from .signals import STATE_INDEX

#: Line colour and style of each fidelity in the response plots.
_FID_STYLE = {"linear": ("tab:blue", "-"), "averaged": ("tab:orange", "--"), "resolved": ("tab:green", ":")}

#: Response panels: (scenario, state, unit: "R" for wing lengths or "deg").
_PANELS = (("step_x", "x", "R"), ("step_z", "z", "R"), ("step_heading", "psi_b", "deg"),
           ("gust_head_on", "theta_b", "deg"), ("gust_side", "phi_b", "deg"), ("gust_vertical", "z", "R"))


def _failed_page(plt, c: ControllerEvidence):
    fig = page(plt, f"Controller '{c.spec}': design failed")
    fig.text(0.07, 0.85, wrap(c.error or "", 95), fontsize=10, va="top")
    return fig


def _gains_page(plt, d: ReportData, c: ControllerEvidence):
    ctl = c.controller
    p = ctl.plant
    kind = f"{ctl.kind}, {'discrete, dt = 1 wingbeat' if ctl.dt else 'continuous'}, design model {p.method}, " \
           f"integral action {'on' if ctl.integral else 'off'}"
    fig = page(plt, f"Controller '{c.spec}': gains and poles — {'PASS' if c.passed else 'FAIL'}", kind)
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
    s = per_wingbeat(ctl.closed_loop_eigenvalues, ctl.plant.flap_frequency, ctl.dt)
    pole_map(fig.add_axes([0.12, 0.08, 0.8, 0.44]), d, [(c.spec, s)])
    osc = sorted([z for z in s if z.imag > 1e-9], key=lambda z: -z.real)
    fig.text(0.07, 0.555, "closed-loop oscillatory poles (per wingbeat): "
             + ", ".join(f"{z.real:.3f} ± {z.imag:.3f}i" for z in osc[:4]), fontsize=8)
    return fig


def _responses_page(plt, d: ReportData, c: ControllerEvidence):
    fig = page(plt, f"Controller '{c.spec}': step and gust responses",
               "wingbeat-averaged states; linear plant, averaged and wingbeat-resolved nonlinear models")
    runs = {(r.scenario, r.fidelity): r.run for r in c.verification.runs}
    for i, (scen, state, unit) in enumerate(_PANELS):
        ax = fig.add_axes([0.1 + (i % 2) * 0.46, 0.68 - (i // 2) * 0.29, 0.36, 0.2])
        idx = STATE_INDEX[state]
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
    return fig


def _margin_rows(m) -> list[list[str]]:
    rows = [[name, f"×[{lm.gain_reduction_margin:.3g}, {fmt_number(lm.gain_margin, 3)}]",
             f"±{fmt_number(lm.phase_margin_deg, 3)}°"] for name, lm in m.loops.items()]
    rows.append(["all inputs at once (disk margin "
                 f"{m.disk_margin:.3f})", f"×[{1 / m.disk_gain_margin:.3g}, {m.disk_gain_margin:.3g}]",
                 f"±{m.disk_phase_margin:.3g}°"])
    return rows


def _verdict_rows(d: ReportData, ver) -> list[list[str]]:
    names, by_key = runs_by_scenario(ver.runs)
    rows = []
    for nme in names:
        row = [nme]
        for f in d.fidelities:
            r = by_key.get((nme, f))
            row.append("–" if r is None else verdict_cell(r))
        comp = next((x for x in ver.fidelity_comparison if x.scenario == nme), None)
        row.append(f"{comp.difference:.1%}" if comp else "–")
        rows.append(row)
    return rows


def _evidence_page(plt, d: ReportData, c: ControllerEvidence):
    ver = c.verification
    fig = page(plt, f"Controller '{c.spec}': margins, robustness and verdicts")
    ax = fig.add_axes([0.07, 0.74, 0.86, 0.17])
    table(ax, _margin_rows(ver.margins), ["loop broken at the plant input", "gain margin", "phase margin"],
          fontsize=8, col_widths=[0.5, 0.25, 0.25])
    mc = ver.monte_carlo
    text = (f"Monte Carlo: {mc.samples} samples, ±{mc.spread:.0%} on mass, inertia, stability and control derivatives "
            f"(blade-element plant), seed {mc.seed}: {mc.fraction_stable:.1%} stable; worst {mc.measure} "
            f"{mc.worst:.4f}.") if mc else "Monte Carlo: not run."
    fig.text(0.07, 0.71, wrap(text, 110), fontsize=8.5, va="top")
    ax = fig.add_axes([0.03, 0.05, 0.94, 0.6])
    table(ax, _verdict_rows(d, ver), ["scenario"] + list(d.fidelities) + ["avg vs resolved"], fontsize=7,
          title=wrap("Pass/fail per scenario and fidelity — each cell: verdict, peak attitude, settling time "
                     "in wingbeats; last column: difference of the averaged and resolved responses", 100))
    return fig


def controller_pages(plt, d: ReportData, c: ControllerEvidence) -> list:
    """The controller's pages: one when its design failed, else gains, responses, evidence."""
    if c.controller is None:
        return [_failed_page(plt, c)]
    return [_gains_page(plt, d, c), _responses_page(plt, d, c), _evidence_page(plt, d, c)]
