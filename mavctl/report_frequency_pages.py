"""The report's frequency-domain page per controller: S and T singular values at the plant input,
Bode plots of the main loops (one loop broken at a time), bandwidth, disk and loop margins —
every number to four significant figures (:func:`mavctl.formatting.fmt_number`)."""

from __future__ import annotations

from .evidence import ControllerEvidence, ReportData
from .formatting import fmt_number
from .frequency import plot_frequency
from .report_layout import CONTENT_TOP, page, table

_DIGITS = 4


def _n(x) -> str:
    return fmt_number(x, _DIGITS)


def margin_rows(ev) -> list[list[str]]:
    m = ev.margins
    rows = [[name.replace("_", " "), f"×[{_n(lm.gain_reduction_margin)}, {_n(lm.gain_margin)}]",
             f"±{_n(lm.phase_margin_deg)}°"] for name, lm in m.loops.items()]
    rows.append([f"all inputs at once (disk margin {_n(m.disk_margin)} at {_n(m.disk_margin_frequency)} rad/s)",
                 f"×[{_n(1 / m.disk_gain_margin)}, {_n(m.disk_gain_margin)}]", f"±{_n(m.disk_phase_margin)}°"])
    return rows


def frequency_page(plt, d: ReportData, c: ControllerEvidence):
    ev = c.frequency
    domain = f"z-domain at dt = {_n(ev.dt * 1e3)} ms (up to the Nyquist frequency)" if ev.dt else "s-domain"
    fig = page(plt, f"Controller '{c.name}': frequency domain",
               f"loops broken at the plant input of the design plant ({c.controller.plant.method} A), {domain}; "
               "MPC and NMPC through their unconstrained gain")
    n = d.vehicle.flap_frequency * 2 * 3.141592653589793
    bw = (f"bandwidth {_n(ev.bandwidth)} rad/s = {_n(ev.bandwidth / n)} × 2πn (from σ̄({ev.bandwidth_from}ᵢ) at "
          f"−3 dB)" if ev.bandwidth_from else "bandwidth: undefined (σ̄(S) never crosses −3 dB)")
    peaks = (f"peak σ̄(Sᵢ) {_n(float(ev.sigma_S_input[:, 0].max()))}, peak σ̄(Tᵢ) "
             f"{_n(float(ev.sigma_T_input[:, 0].max()))}")
    fig.text(0.07, CONTENT_TOP, f"{bw};  {peaks}", fontsize=8.5, va="top")
    rows = margin_rows(ev)
    height = 0.022 * (len(rows) + 1) + 0.01
    top = CONTENT_TOP - 0.03
    table(fig.add_axes([0.07, top - height, 0.86, height]), rows,
          ["loop broken at the plant input (others closed)", "gain margin", "phase margin"], fontsize=8)
    y = top - height - 0.06
    h = (y - 0.08) / 3 - 0.05
    ax_s = fig.add_axes([0.12, y - h, 0.8, h])
    ax_m = fig.add_axes([0.12, y - 2 * h - 0.06, 0.8, h])
    ax_p = fig.add_axes([0.12, y - 3 * h - 0.12, 0.8, h])
    plot_frequency(ev, ax_s, ax_m, ax_p)
    for ax in (ax_s, ax_m, ax_p):
        ax.grid(True, lw=0.3, which="both")
        ax.title.set_fontsize(9)
        ax.tick_params(labelsize=7)
        ax.axvline(n, color="0.6", lw=0.6, ls="-.")
    ax_m.set_title("Bode magnitude of each input's loop, the others closed", fontsize=9)
    ax_p.set_title("Bode phase", fontsize=9)
    ax_p.legend(fontsize=6)
    return fig
