"""The report's scenario pages: the scenario definitions (sizes in U and m/s, R and mm, degrees;
durations, start, run length, criteria) and, per controller, the input traces of the key
scenarios against the actuator limits."""

from __future__ import annotations

import math

import numpy as np

from .evidence import ControllerEvidence, ReportData
from .formatting import fmt_number
from .report_layout import CONTENT_TOP, page, table
from .scenario_kinds import (GustScenario, HeadingStepScenario, InitialScenario, ModeScenario,
                             PositionStepScenario, Scenario, TurbulenceScenario, WindStepScenario)
from .scenarios import STATE_QUANTITIES
from .signals import INPUT_UNITS
from .vehicle import Vehicle

#: the scenarios whose input traces the report shows, when present (else the first four)
KEY_SCENARIOS: tuple[str, ...] = ("step_x", "gust_head_on", "gust_side", "gust_vertical")
#: line colour and style of each fidelity
FIDELITY_STYLE = {"linear": ("tab:blue", "-"), "averaged": ("tab:orange", "--"), "resolved": ("tab:green", ":")}


def _speed(value_U: float, v: Vehicle) -> str:
    return f"{fmt_number(value_U, 3)} U = {fmt_number(value_U * v.mean_flapping_speed, 3)} m/s"


def _length(value_R: float, v: Vehicle) -> str:
    return f"{fmt_number(value_R, 3)} R = {fmt_number(value_R * v.wing_length * 1e3, 3)} mm"


def scenario_size(s: Scenario, v: Vehicle) -> str:
    """The size of a scenario's disturbance or command, in the vehicle's units and SI."""
    if isinstance(s, (GustScenario, WindStepScenario, TurbulenceScenario)):
        text = _speed(s.speed.si(v) / v.mean_flapping_speed, v)
        return ("std " + text) if isinstance(s, TurbulenceScenario) else ("peak " + text if isinstance(
            s, GustScenario) else text)
    if isinstance(s, PositionStepScenario):
        return f"{s.axis} step {_length(s.distance.si(v) / v.wing_length, v)}"
    if isinstance(s, HeadingStepScenario):
        return f"ψ step {fmt_number(math.degrees(s.amplitude.si(v)), 3)}°"
    if isinstance(s, ModeScenario):
        a = s.amplitude.si(v)
        return f"mode {s.mode}, w = {fmt_number(a, 3)} U" if s.mode == 3 else \
            f"mode {s.mode}, {'θ' if s.mode <= 2 else 'φ'}_b {fmt_number(math.degrees(a), 3)}°"
    if isinstance(s, InitialScenario):
        a = s.amplitude.si(v)
        q = STATE_QUANTITIES[s.state]
        if q == "speed":
            return f"{s.state}0 = {_speed(a / v.mean_flapping_speed, v)}"
        if q == "length":
            return f"{s.state}0 = {_length(a / v.wing_length, v)}"
        return f"{s.state}0 = {fmt_number(math.degrees(a), 3)}°" if q == "angle" else f"{s.state}0 = {a:.3g} rad/s"
    return "none (hover)"


def _direction(s: Scenario) -> str:
    d = getattr(s, "direction", None)
    if d is None:
        return "–"
    d = np.asarray(d, float) / np.linalg.norm(d)
    return "(" + ", ".join(f"{x:+.2g}" if abs(x) > 1e-12 else "0" for x in d) + ")"


def _timing(s: Scenario) -> str:
    dur = getattr(s, "duration_beats", None)
    parts = [f"from beat {s.onset_beat}"]
    if dur is not None:
        parts.append(f"{fmt_number(dur, 3)} beats")
    if isinstance(s, TurbulenceScenario):
        parts.append(f"τ {fmt_number(s.correlation_beats, 3)} beats, seed {s.seed}")
    return ", ".join(parts)


def _criteria(s: Scenario) -> str:
    c = s.criteria
    settle = "–" if c.settle_wingbeats is None else f"{fmt_number(c.settle_wingbeats, 3)}"
    return (f"|att| ≤ {fmt_number(math.degrees(c.attitude_limit), 3)}°, settle ≤ {settle}, "
            f"sat ≤ {c.max_saturation_fraction:.0%}")


def scenario_rows(d: ReportData) -> list[list[str]]:
    return [[s.name, s.kind, scenario_size(s, d.vehicle), _direction(s), _timing(s), str(s.beats), _criteria(s)]
            for s in d.scenarios]


def scenarios_page(plt, d: ReportData):
    v = d.vehicle
    fig = page(plt, "Scenarios", f"{len(d.scenarios)} scenarios from {d.scenarios_source}, run at the "
               f"{', '.join(d.fidelities)} fidelit{'y' if len(d.fidelities) == 1 else 'ies'}. Speeds in the mean "
               f"flapping speed U = {fmt_number(v.mean_flapping_speed, 4)} m/s, lengths in the wing length "
               f"R = {fmt_number(v.wing_length * 1e3, 4)} mm; times in wingbeats (1/n = "
               f"{fmt_number(1e3 / v.flap_frequency, 4)} ms).")
    rows = scenario_rows(d)
    height = min(CONTENT_TOP - 0.08, 0.03 + 0.021 * (len(rows) + 1))
    table(fig.add_axes([0.03, CONTENT_TOP - height, 0.94, height]), rows,
          ["scenario", "kind", "size", "direction", "timing", "run [beats]", "criteria"], fontsize=7,
          title="Scenario definitions and pass/fail criteria (settling in wingbeats from the onset)")
    y = CONTENT_TOP - height - 0.04
    lines = [f"• {s.name}: {s.description}" for s in d.scenarios if s.description]
    fig.text(0.05, y, "\n".join(lines[:30]), fontsize=7.5, va="top")
    return fig


def key_scenarios(d: ReportData) -> list[str]:
    names = [s.name for s in d.scenarios]
    chosen = [n for n in KEY_SCENARIOS if n in names]
    return chosen or names[:4]


def _input_axes(fig, ax, run, j: int, name: str, lo: float, hi: float, style) -> None:
    deg = INPUT_UNITS.get(name) == "rad"
    f = math.degrees if deg else (lambda x: x)
    u = run.u[:, j]
    ax.plot(np.arange(len(u)), np.degrees(u) if deg else u, style[1], color=style[0], lw=1.0, label=run.fidelity)
    for lim in (lo, hi):
        ax.axhline(f(lim), color="tab:red", ls="--", lw=0.8)
    span = f(hi) - f(lo)
    ax.set_ylim(f(lo) - 0.08 * span, f(hi) + 0.08 * span)


def inputs_page(plt, d: ReportData, c: ControllerEvidence):
    """The applied inputs of the key scenarios (rows) per input (columns), dashed: the range limits."""
    p = c.controller.plant
    names = key_scenarios(d)
    fig = page(plt, f"Controller '{c.name}': inputs against their limits",
               "applied inputs (after range and rate saturation) of the key scenarios, at the "
               f"{', '.join(d.fidelities)} fidelit{'y' if len(d.fidelities) == 1 else 'ies'}; red dashed: the "
               "actuator range about trim (the vehicle file's [actuators])")
    runs = {(r.scenario, r.fidelity): r.run for r in c.verification.runs}
    m = len(p.inputs)
    rows = len(names)
    h = (CONTENT_TOP - 0.07) / rows
    w = 0.84 / m
    for i, scen in enumerate(names):
        for j, name in enumerate(p.inputs):
            ax = fig.add_axes([0.12 + j * w, CONTENT_TOP - (i + 1) * h + 0.04, w - 0.05, h - 0.07])
            for f in d.fidelities:
                run = runs.get((scen, f))
                if run is not None:
                    _input_axes(fig, ax, run, j, name, p.limits.lower[j], p.limits.upper[j], FIDELITY_STYLE[f])
            unit = "deg" if INPUT_UNITS.get(name) == "rad" else "-"
            if i == 0:
                ax.set_title(name.replace("_", " ").replace("differential", "diff."), fontsize=7.5)
            ax.set_ylabel((f"{scen}\n" if j == 0 else "") + f"[{unit}]", fontsize=7, labelpad=1)
            ax.set_xlabel("time [wingbeats]", fontsize=6, labelpad=1)
            ax.tick_params(labelsize=6, pad=1)
            ax.grid(True, lw=0.3)
            if i == 0 and j == 0 and ax.get_lines():
                ax.legend(fontsize=6, loc="lower right")
    return fig
