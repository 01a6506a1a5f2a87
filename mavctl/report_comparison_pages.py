"""The report's comparison pages: the controllers side by side (gust-tolerance envelope curve and
table, step response, input use, margins, Monte Carlo, solve time; full-state against output
feedback when the sensors were run), the Monte Carlo on performance of each controller, and the
provenance block (with the sensor, estimator and actuator settings)."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .design_text import actuator_lines, estimator_lines, sensor_lines
from .envelope import DURATIONS
from .evidence import ENVELOPE_DURATION, ENVELOPE_FIDELITY, ControllerEvidence, ReportData
from .formatting import fmt_number, passed_count
from .provenance import SENSORS_ROLE
from .report_layout import CONTENT_TOP, page, table, wrap
from .scenario_kinds import GustScenario, PositionStepScenario, TurbulenceScenario

_MAX_ROWS = 44
#: the columns of :func:`comparison_rows`
COMPARISON_HEADER = ["controller", f"worst gust, {ENVELOPE_DURATION:g} beats", "step overshoot", "settle [beats]",
                     "peak input", "disk margin", "MC stable", "MC perf. pass", "step [µs]"]


def _step_scenario(d: ReportData) -> str | None:
    names = [s.name for s in d.scenarios]
    if "step_x" in names:
        return "step_x"
    return next((s.name for s in d.scenarios if isinstance(s, PositionStepScenario)), None)


def _step_fidelity(d: ReportData) -> str:
    return "linear" if "linear" in d.fidelities else d.fidelities[0]


def _envelope_cell(c: ControllerEvidence, v) -> str:
    p = c.worst_gust()
    if p is None:
        return "–"
    return f"{fmt_number(p.speed_U, 3)} U = {fmt_number(p.speed_m_per_s, 3)} m/s ({p.direction})"


def comparison_rows(d: ReportData) -> list[list[str]]:
    step, fid = _step_scenario(d), _step_fidelity(d)
    rows = []
    for c in d.controllers:
        if c.verification is None:
            rows.append([c.name, "design failed"] + ["–"] * 8)
            continue
        ver = c.verification
        r = next((x for x in ver.runs if x.scenario == step and x.fidelity == fid), None)
        m = r.metrics if r else None
        over = "–" if m is None or m.overshoot is None else f"{fmt_number(100 * m.overshoot, 3)}%"
        settle = "–" if m is None or m.settling_beats is None else \
            f"{fmt_number(m.settling_beats, 3)} ({fmt_number(m.settling_time * 1e3, 3)} ms)"
        peak = max((x.metrics.peak_input for x in ver.runs if math.isfinite(x.metrics.peak_input)), default=math.nan)
        perf = getattr(c.performance, "pass_fraction", None)
        rows.append([c.name, _envelope_cell(c, d.vehicle), over, settle, f"{fmt_number(100 * peak, 3)}%",
                     fmt_number(ver.margins.disk_margin, 4) if ver.margins else "–",
                     f"{ver.monte_carlo.fraction_stable:.1%}" if ver.monte_carlo else "–",
                     "–" if perf is None else f"{perf:.1%}", fmt_number(c.step_time_us, 3)])
    return rows


# -- full state against output feedback -------------------------------------------------------

def _first(d: ReportData, kind: type, preferred: str) -> str | None:
    names = [x.name for x in d.scenarios]
    if preferred in names:
        return preferred
    return next((x.name for x in d.scenarios if type(x) is kind), None)


def output_feedback_columns(d: ReportData) -> list[tuple[str, str, Callable]]:
    """(header, scenario, metric of a run's Metrics) of the full-state vs output-feedback table: the
    position step's settling, the gust's and the turbulence's peak attitude, the turbulence's peak position."""
    step, gust = _step_scenario(d), _first(d, GustScenario, "gust_head_on")
    turb = _first(d, TurbulenceScenario, "turbulence")
    cols = [(f"{step} settle [beats]", step, lambda m: m.settling_beats),
            (f"{gust} peak att. [°]", gust, peak_attitude_deg),
            (f"{turb} peak att. [°]", turb, peak_attitude_deg),
            (f"{turb} peak pos. [mm]", turb, lambda m: 1e3 * m.peak_position_deviation)]
    return [c for c in cols if c[1] is not None]


def peak_attitude_deg(m) -> float:
    """A run's peak attitude [deg], round-off (below 1e-9°) shown as 0."""
    deg = math.degrees(m.peak_attitude)
    return deg if not math.isfinite(deg) or abs(deg) > 1e-9 else 0.0


def full_vs_output_cell(full: float | None, output: float | None) -> str:
    """"full / output (difference)", three significant figures each ("–" for a missing value)."""
    text = f"{fmt_number(full, 3)} / {fmt_number(output, 3)}"
    ok = full is not None and output is not None and math.isfinite(full) and math.isfinite(output)
    return text + (f" ({output - full:+.3g})" if ok else "")


def output_feedback_rows(d: ReportData) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of full-state against output-feedback numbers, a row per controller and fidelity run
    both ways (empty rows: no output feedback run)."""
    cols = output_feedback_columns(d)
    rows = []
    for c in d.controllers:
        if c.verification is None or c.output_feedback is None:
            continue
        full = {(r.scenario, r.fidelity): r for r in c.verification.runs}
        out = {(r.scenario, r.fidelity): r for r in c.output_feedback.runs}
        for f in dict.fromkeys(r.fidelity for r in c.output_feedback.runs):
            row = [c.name, f]
            for _, scen, metric in cols:
                a, b = full.get((scen, f)), out.get((scen, f))
                row.append(full_vs_output_cell(metric(a.metrics) if a else None, metric(b.metrics) if b else None))
            row.append(f"{passed_count([r for r in c.verification.runs if r.fidelity == f])} / "
                       f"{passed_count([r for r in c.output_feedback.runs if r.fidelity == f])}")
            rows.append(row)
    return ["controller", "fidelity"] + [h for h, _, _ in cols] + ["passed"], rows


def no_output_feedback_reason(d: ReportData, c: ControllerEvidence | None = None) -> str:
    """Why ``c`` (None: every controller) was not run on output feedback: its note(s), else "no sensor set given"."""
    notes = sorted({x.output_feedback_note for x in ([c] if c is not None else d.controllers)
                    if x.output_feedback_note})
    return "; ".join(notes) if notes else "no sensor set given"


def output_feedback_note(d: ReportData) -> str:
    """"Output feedback: not run — why." when no controller was run on output feedback (else empty)."""
    if any(c.output_feedback is not None for c in d.controllers):
        return ""
    return f"Output feedback: not run — {no_output_feedback_reason(d)}."


def output_feedback_summary(d: ReportData, c: ControllerEvidence) -> str:
    """"; on output feedback (sensors): passes k/n" or "FAILS (passes k/n) — failed: …" (empty: not run)."""
    of = c.output_feedback
    if of is None:
        return ""
    fails = [f"{r.scenario} [{r.fidelity}]" for r in of.runs if not r.passed]
    return (f"; on output feedback ({d.sensors.name if d.sensors else 'sensors'}): "
            + (f"passes {passed_count(of.runs)}" if of.passed else f"FAILS (passes {passed_count(of.runs)})")
            + (" — failed: " + ", ".join(fails[:4]) + (" …" if len(fails) > 4 else "") if fails else ""))


def _output_feedback_table(fig, d: ReportData, top: float) -> None:
    header, rows = output_feedback_rows(d)
    height = 0.018 * (len(rows) + 1) + 0.01
    table(fig.add_axes([0.03, top - height, 0.94, height]), rows, header, fontsize=7, row_scale=1.1,
          title=f"Full state / output feedback (sensors {d.sensors.name if d.sensors else '?'}), and the difference")
    fig.text(0.05, top - height - 0.015, wrap(
        "Each cell: full state / output feedback (output − full). Output feedback: the same law on the Kalman "
        "estimate from the sensors (page “output feedback” of each controller); passed: runs passed at that "
        "fidelity.", 125), fontsize=7, va="top")


def _envelope_curves(ax, d: ReportData) -> bool:
    drawn = False
    for k, c in enumerate(d.controllers):
        pts = c.envelope_points()
        if not pts:
            continue
        durations = sorted({p.duration_beats for p in pts})
        worst = [min(p.speed_U for p in pts if p.duration_beats == t) for t in durations]
        ax.semilogx(durations, worst, "o-", color=f"C{k}", label=c.name, lw=1.3, ms=4)
        drawn = True
    U = d.vehicle.mean_flapping_speed
    ax.set_xlabel("gust duration [wingbeats]")
    ax.set_ylabel("largest survived peak gust [U]")
    sec = ax.secondary_yaxis("right", functions=(lambda x: x * U, lambda y: y / U))
    sec.set_ylabel("[m/s]")
    ax.set_xticks(list(DURATIONS), [f"{t:g}" for t in DURATIONS])
    ax.grid(True, lw=0.3, which="both")
    ax.set_title(f"Gust-tolerance envelope, worst of ±x, ±y, ±z ({ENVELOPE_FIDELITY} fidelity, 1-cosine gusts)",
                 fontsize=9)
    if drawn:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "envelope not computed", ha="center", va="center", transform=ax.transAxes, color="0.5")
    return drawn


def _direction_bars(ax, d: ReportData) -> None:
    """The envelope at the headline duration per gust direction, a bar per controller."""
    shown = [c for c in d.controllers if c.envelope_points(ENVELOPE_DURATION)]
    dirs = [p.direction for p in shown[0].envelope_points(ENVELOPE_DURATION)] if shown else []
    width = 0.8 / max(len(shown), 1)
    for k, c in enumerate(shown):
        by = {p.direction: p.speed_U for p in c.envelope_points(ENVELOPE_DURATION)}
        ax.bar(np.arange(len(dirs)) + (k - (len(shown) - 1) / 2) * width, [by.get(x, np.nan) for x in dirs], width,
               color=f"C{d.controllers.index(c)}", label=c.name)
    ax.set_xticks(range(len(dirs)), [f"gust along {x}" for x in dirs], fontsize=7)
    ax.set_ylabel("largest survived peak gust [U]", fontsize=8)
    ax.set_title(f"Envelope per direction at {ENVELOPE_DURATION:g} wingbeats", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.grid(True, axis="y", lw=0.3)
    if shown:
        ax.legend(fontsize=7)


def comparison_page(plt, d: ReportData):
    step, fid = _step_scenario(d), _step_fidelity(d)
    notes = {c.envelope_note for c in d.controllers if c.envelope_note}
    fig = page(plt, "Comparison of the controllers",
               f"{d.vehicle.label or d.vehicle.name}; envelope: the largest peak of a 1-cosine gust whose run still "
               "passes its scenario's criteria (a bracket verified to 2%); " + "; ".join(sorted(notes)))
    of_rows = output_feedback_rows(d)[1]
    rows = comparison_rows(d)
    height = 0.022 * (len(rows) + 1) + 0.01
    # the side-by-side table's top: with output feedback, its table (a row per controller and fidelity)
    # goes below it and the plots above shrink to the room left
    top = 0.24 if not of_rows else 0.06 + 0.018 * (len(of_rows) + 1) + 0.01 + 0.06 + height + 0.07
    k = (0.86 - top - 0.17) / 0.45   # the plots' share of their full size (1 without output feedback)
    _envelope_curves(fig.add_axes([0.12, 0.86 - 0.25 * k, 0.74, 0.25 * k]), d)
    _direction_bars(fig.add_axes([0.12, top + 0.08, 0.74, 0.2 * k]), d)
    table(fig.add_axes([0.03, top - height, 0.94, height]), rows, COMPARISON_HEADER, fontsize=7,
          title="Side by side")
    text = (f"Step columns: {step or 'no position step'} at the {fid} fidelity (settling from the onset). Peak input: "
            "the largest applied input ÷ its limit over every run. MC stable: share of the eigenvalue Monte Carlo's "
            "samples stable; MC perf. pass: share of the performance Monte Carlo's samples passing every criterion. "
            "Step: median wall time of one controller step on this machine. " + output_feedback_note(d))
    fig.text(0.05, top - height - 0.02, wrap(text, 125), fontsize=7, va="top")
    if of_rows:
        _output_feedback_table(fig, d, top - height - 0.08)
    return fig


#: the metrics the performance page shows, of every scenario and fidelity (the JSON has them all)
_KEY_METRICS: tuple[str, ...] = ("peak_attitude", "settling_beats", "overshoot", "peak_input", "rms_input",
                                 "peak_position_deviation")


def _distribution_rows(perf) -> tuple[list[list[str]], int]:
    rows = [[x.scenario, x.fidelity, x.metric, x.unit, fmt_number(x.median, 3), fmt_number(x.p5, 3),
             fmt_number(x.p95, 3), fmt_number(x.worst, 3)] for x in perf.distributions if x.metric in _KEY_METRICS]
    return rows[:_MAX_ROWS], max(0, len(rows) - _MAX_ROWS)


def performance_page(plt, d: ReportData, c: ControllerEvidence):
    perf = c.performance
    fig = page(plt, f"Controller '{c.name}': Monte Carlo on performance",
               f"{perf.samples} perturbed vehicles (mass, inertia, morphology, kinematics; trim and plant rebuilt per "
               f"sample), seed {perf.seed}; scenarios {', '.join(perf.scenarios)} at the "
               f"{', '.join(perf.fidelities)} fidelit{'y' if len(perf.fidelities) == 1 else 'ies'}")
    worst = perf.worst
    params = ", ".join(f"{n} {fmt_number(v, 4)}" for n, v in worst.parameters) if worst else ""
    text = (f"Passing every criterion: {perf.pass_fraction:.1%} of the samples.  The table: the key metrics of "
            "every scenario and fidelity (every metric: mavctl verify --performance-samples N --json).")
    if worst is not None:
        text += (f"  Worst sample #{worst.index} ({'passed' if worst.passed else 'failed'}): {params}."
                 + (" Fails: " + "; ".join(str(f) for f in worst.failures) if worst.failures else ""))
    fig.text(0.05, CONTENT_TOP, wrap(text, 125), fontsize=8, va="top")
    rows, more = _distribution_rows(perf)
    height = min(0.018 * (len(rows) + 1) + 0.01, CONTENT_TOP - 0.16)
    table(fig.add_axes([0.03, CONTENT_TOP - 0.09 - height, 0.94, height]), rows,
          ["scenario", "fidelity", "metric", "unit", "median", "5th pct", "95th pct", "worst"], fontsize=7,
          row_scale=1.1)
    if more:
        fig.text(0.05, CONTENT_TOP - 0.1 - height, f"({more} more rows: see the JSON of the campaign)", fontsize=7,
                 va="top")
    return fig


def _short(path: str, width: int = 48) -> str:
    return path if len(path) <= width else "…" + path[-(width - 1):]


def settings_lines(d: ReportData) -> list[str]:
    """The sensor set (name, source, file and hash), the estimator (kind, rate, states) of each controller
    run on one, and the actuator model, as the provenance block prints them."""
    s = d.sensors
    if s is None:
        sens = "Sensors: none — the controllers see the full state; " + (output_feedback_note(d) or
                                                                        "Output feedback: not run.")
    else:
        f = d.provenance.input_file(SENSORS_ROLE) if d.provenance is not None else None
        where = f"file {_short(f.path)} (SHA-256 {f.sha256[:16]}…)" if f is not None and f.sha256 else \
            "not from a file"
        sens = (f"Sensors: {s.name}" + (f" ({s.source})" if s.source else "") + f"; {where}. "
                + "; ".join(f"{k} {v}" for k, v in sensor_lines(s)) + ".")
    by_text: dict[str, list[str]] = {}
    for c in d.controllers:
        if c.kalman is not None:
            text = "; ".join(v for _, v in estimator_lines(c.kalman)[1:3])
            by_text.setdefault(text, []).append(c.name)
    est = ("Estimator: " + estimator_lines(None)[0][1] if not by_text else
           f"Estimator: {estimator_lines(next(c.kalman for c in d.controllers if c.kalman is not None))[0][1]}; "
           + "; ".join(f"{', '.join(names)}: {text}" for text, names in by_text.items()) + ".")
    act = "Actuators: " + "; ".join(v if k == "actuators" else f"{k} {v}" for k, v in actuator_lines(d.actuators))
    return [sens, est, act]


def _provenance_text(p, settings) -> str:
    seeds = "; ".join(f"{k} {v}" for k, v in p.seeds) or "none"
    return wrap("\n".join([f"Command line: {p.command_line}", f"Seeds: {seeds}", *settings]), 125)


def provenance_height(p, settings: list[str] = ()) -> float:
    """The height of :func:`provenance_block` (figure coordinates, from its ``top``)."""
    return 0.04 + 0.02 + 0.018 * (len(p.inputs) + 1) + 0.025 + 0.0115 * (_provenance_text(p, settings).count("\n") + 1)


def provenance_block(fig, p, top: float, settings: list[str] = ()) -> None:
    """The provenance (versions, input-file hashes, command line, seeds, then the ``settings`` lines:
    sensors, estimator, actuators) from ``top`` down."""
    fig.text(0.07, top + 0.012, "Provenance", fontsize=9.5, weight="bold")
    versions = [["mavctl", p.mavctl_version], ["python", p.python_version]] + [list(x) for x in p.dependencies]
    names = [x[0] for x in versions]
    h1 = 0.04
    table(fig.add_axes([0.07, top - h1, 0.86, h1]), [[x[1] for x in versions]], names, fontsize=7.5)
    files = [[f.role, _short(f.path), f.sha256 or "– (not a file)"] for f in p.inputs]
    top2 = top - h1 - 0.02
    h2 = 0.018 * (len(files) + 1)
    table(fig.add_axes([0.07, top2 - h2, 0.86, h2]), files, ["input", "path", "SHA-256"], fontsize=6.5)
    fig.text(0.07, top2 - h2 - 0.025, _provenance_text(p, settings), fontsize=7, va="top")
