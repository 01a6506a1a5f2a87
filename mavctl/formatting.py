"""Text formatting, defined once: the shared pieces and the command line's tables.

Eigenvalues, plain numbers, trim values, matrices, the per-wingbeat view of closed-loop
poles and the verdict cells of closed-loop runs print the same way on the terminal
(:mod:`mavctl.cli`) and on the report's pages (:mod:`mavctl.report_pages`); the
``format_*`` functions build the text each ``mavctl`` command prints.  Only light imports
here: the CLI imports this module before it knows which command runs.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np

from . import paper
from .signals import FIDELITIES

#: Trim variables that are angles [rad]; the others are printed in their SI unit.
_ANGLES = ("stroke_amplitude", "stroke_offset", "rotation_amplitude")


def fmt_eigenvalue(z: complex, digits: int = 4) -> str:
    """``-39.1`` for a real eigenvalue, ``14.2 ± 30.6i`` for a pair, ``digits`` significant figures."""
    if abs(z.imag) < 1e-12:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g} ± {abs(z.imag):.{digits}g}i"


def fmt_number(x: float | None, digits: int = 4) -> str:
    """``x`` to ``digits`` significant figures; "–" for None, "∞"/"−∞" for infinities."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–" if x is None else ("∞" if x > 0 else "−∞")
    return f"{x:.{digits}g}"


def fmt_si(variable: str, value: float) -> str:
    """A kinematic parameter in its unit: angles [rad] as degrees and radians, frequency [Hz]."""
    if variable in _ANGLES:
        return f"{math.degrees(value):.4f} deg ({value:.6f} rad)"
    if variable == "flap_frequency":
        return f"{value:.4f} Hz"
    return f"{value:.6g}"


def fmt_relative(relative: float | None, new: str = "new") -> str:
    """A relative difference as a signed percentage, or ``new`` where the reference is zero."""
    return new if relative is None else f"{relative:+.1%}"


def matrix_lines(M: np.ndarray, rows: Sequence[str], cols: Sequence[str], width: int = 11) -> list[str]:
    """A matrix as text lines: a header of column names, then one named line per row."""
    lines = ["  " + " " * 9 + "".join(f"{c[:width - 1]:>{width}}" for c in cols)]
    for name, row in zip(rows, np.asarray(M)):
        lines.append(f"  {name:9}" + "".join(f"{x:{width}.3g}" for x in row))
    return lines


def per_wingbeat(eigenvalues, flap_frequency: float, dt: float | None = None) -> np.ndarray:
    """Closed-loop poles as s/n [per wingbeat]: z-plane poles (sample time ``dt`` [s]) via ln z / dt."""
    ev = np.asarray(eigenvalues, dtype=complex)
    if dt is not None:
        return np.log(ev) / dt / flap_frequency
    return ev / flap_frequency


def runs_by_scenario(runs: Iterable) -> tuple[list[str], dict[tuple[str, str], object]]:
    """Scenario names in order of first appearance, and the runs keyed by (scenario, fidelity)."""
    runs = list(runs)
    names = list(dict.fromkeys(r.scenario for r in runs))
    return names, {(r.scenario, r.fidelity): r for r in runs}


def verdict_cell(run, plain: bool = False) -> str:
    """One closed-loop run as "pass 12.3° 40": verdict, peak attitude [deg], settling time [wingbeats].

    plain : the terminal's spelling ("inf", "-", "40b") instead of the report's ("∞", "–", "40")
    """
    m = run.metrics
    if not math.isfinite(m.peak_attitude):
        att = "inf" if plain else "∞"
    else:
        att = f"{math.degrees(m.peak_attitude):.1f}°"
    if m.settling_beats is None:
        settle = "-" if plain else "–"
    else:
        settle = f"{m.settling_beats:.0f}" + ("b" if plain else "")
    return f"{'pass' if run.passed else 'FAIL'} {att} {settle}"


def passed_count(runs: Sequence) -> str:
    """"3/4": runs passed out of runs."""
    return f"{sum(r.passed for r in runs)}/{len(runs)}"


# -- the command line's tables ------------------------------------------------------------

def _derivative_lines(result) -> list[str]:
    ref = paper.TABLE_III.get(result.vehicle.name)
    lines = ["Stability derivatives (hover)",
             f"  {'':5} {'nondim':>9} " + (f"{'paper':>7} " if ref else "") + f"{'dimensional':>12}  unit"]
    dimensional = result.derivatives.as_dict()
    for k, nd in result.nondimensional.items():
        row = f"  {k:5} {nd:9.3f} " + (f"{ref[k]:7.2f} " if ref else "")
        row += f"{dimensional[k]:12.4e}  {result.derivative_units[k]}"
        lines.append(row)
    if result.trim is not None:
        t = result.trim
        lines.append(f"  at hover trim: {t.trim_variable} = {fmt_si(t.trim_variable, t.value)}")
    ex = result.blade_element
    if ex is not None:
        lines.append(f"  mean lift / weight at these kinematics: {ex.lift_over_weight:.4f}")
        name, worst = ex.largest_closed_form_difference
        lines.append(f"  vs closed forms: largest difference {name} {worst.relative_difference:+.2%}"
                     f" (base translation {'neglected' if ex.neglect_base_translation else 'included'})")
        lines.append(f"  largest coupling the closed forms call zero: {ex.largest_coupling}+ = "
                     f"{ex.couplings[ex.largest_coupling]:.3g}")
        bt = ex.base_translation
        if bt is not None:
            lines.append(f"  base translation adds {bt.M_q_change_vs_closed_form:+.4f} to M_q+ "
                         f"(paper eq. 34 estimate {bt.M_q_change_eq34:+.4f}) and "
                         f"{bt.L_p_change_vs_closed_form:+.4f} to L_p+ (eq. 35: {bt.L_p_change_eq35:+.4f})")
    return lines


def _mode_lines(result) -> list[str]:
    ref4 = paper.TABLE_IV.get(result.vehicle.name)
    lines = ["Modes (λ in 1/s; λ/n per wingbeat)",
             f"  {'#':>2} {'subsystem':12} {'λ':>20} {'λ/n':>18} " + (f"{'paper λ':>18} " if ref4 else "")
             + f"{'kind':12} {'stable':6} {'t_half/t_double':>15} {'period':>9}"]
    for m in result.modes:
        t = m.time_to_half if m.stable else m.time_to_double
        num = "-" if m.number is None else str(m.number)
        row = (f"  {num:>2} {m.subsystem:12} {fmt_eigenvalue(m.eigenvalue, 4):>20} "
               f"{fmt_eigenvalue(m.eigenvalue_nondimensional, 3):>18} ")
        if ref4:
            row += f"{fmt_eigenvalue(ref4[m.number], 4) if m.number in ref4 else '':>18} "
        row += f"{m.kind:12} {'yes' if m.stable else 'NO':6} "
        row += f"{(f'{t:.4g} s' if t is not None else '-'):>15} {(f'{m.period:.4g} s' if m.period else '-'):>9}"
        lines.append(row)
    return lines


def format_analysis(result) -> str:
    """The text ``mavctl analyze`` prints for an :class:`~mavctl.analysis.Analysis`."""
    v = result.vehicle
    lines = [f"{v.name}: {v.label}", f"method: {result.method}", f"source: {v.source}", ""]
    return "\n".join(lines + _derivative_lines(result) + [""] + _mode_lines(result))


def format_trim(vehicle_name: str, result) -> str:
    """The text ``mavctl trim`` prints for a :class:`~mavctl.trim.Trim`."""
    k = result.kinematics
    lines = [f"{vehicle_name}: hover trim (blade-element model)",
             f"  trim variable: {result.trim_variable} = {fmt_si(result.trim_variable, result.value)}",
             f"  lift / weight at the file's kinematics: {result.lift_over_weight_untrimmed:.4f}",
             f"  stroke amplitude {fmt_si('stroke_amplitude', k.left.stroke_amplitude)}, "
             f"stroke offset {fmt_si('stroke_offset', k.left.stroke_offset)}, "
             f"flap frequency {k.flap_frequency:.4f} Hz, split cycle {k.left.split_cycle:g}",
             "  residual (forces / weight, moments / (weight * R)): "
             + ", ".join(f"{n} {val:.1e}" for n, val in result.to_dict()["residual"].items()),
             f"  Newton iterations: {result.iterations}"]
    return "\n".join(lines)


def _plant_analysis_lines(plant, dominant) -> list[str]:
    lines = ["", "Dominant control derivatives (forces / weight, moments / (weight * R) per unit input)"]
    for name, d in dominant.items():
        lines.append(f"  {name:30} -> {d.component}: {d.normalised[d.component]:+.4g}")
    lines += ["", "Controllability (PBH, per mode)"]
    for m in plant.controllability:
        z = m.eigenvalue
        lines.append(f"  {m.name:40} λ = {z.real:9.4g}{z.imag:+9.4g}j  x{m.multiplicity}  "
                     f"{'controllable' if m.controllable else 'UNCONTROLLABLE'}"
                     f"{'' if m.stable else (', marginal' if abs(z) < 1e-9 else ', unstable')}")
    lines.append(f"  controllable: {plant.controllable}; stabilizable: {plant.stabilizable}")
    lines += ["", "Analytical vs blade-element A (largest relative differences)"]
    for e in plant.a_matrix_differences().entries[:6]:
        lines.append(f"  A[{e.row}, {e.col}]: analytical {e.analytical:.4g}, "
                     f"blade-element {e.blade_element:.4g}  ({fmt_relative(e.relative, 'new (closed forms: 0)')})")
    return lines


def format_plant(plant, data: dict, dominant: dict, discrete: bool = False) -> str:
    """The text ``mavctl plant`` prints: ``data`` is ``plant.to_dict(...)``, ``dominant`` the
    plant's :func:`~mavctl.plant.dominant_control_derivatives`."""
    A, B = np.asarray(data["A"]), np.asarray(data["B"])
    kind = f"discrete, dt = 1 wingbeat = {plant.dt:.6g} s" if discrete else "continuous"
    lines = [f"{plant.vehicle.name}: hover plant ({kind}; A from the {plant.method} model, "
             "B from the blade-element model)",
             f"  trim: {plant.trim.trim_variable} = {fmt_si(plant.trim.trim_variable, plant.trim.value)}", "",
             "A (SI)"]
    lines += matrix_lines(A, data["states"], data["states"])
    lines += ["", "B (SI)"] + matrix_lines(B, data["states"], plant.inputs, width=14)
    return "\n".join(lines + _plant_analysis_lines(plant, dominant))


# -- tables ------------------------------------------------------------------------

#: entries below this share of a table's largest |entry| are round-off and print as 0
ROUNDOFF: float = 1e-12

def roundoff_zero(values, relative: float = ROUNDOFF) -> np.ndarray:
    """``values`` with every entry below ``relative`` × the largest |entry| replaced by 0 (round-off).

    Complex arrays: the real and the imaginary parts are judged against the largest |entry|."""
    a = np.asarray(values)
    scale = float(np.max(np.abs(a))) if a.size else 0.0
    cut = lambda x: np.where(np.abs(x) < relative * scale, 0.0, x)  # noqa: E731
    return cut(a.real) + 1j * cut(a.imag) if np.iscomplexobj(a) else cut(a.astype(float))


def aligned_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str | None = None,
                  indent: str = "  ") -> list[str]:
    """``header`` and ``rows`` as aligned lines: each column as wide as its widest cell, two
    spaces apart, aligned as ``align`` says per column ("l" left, "r" right; default: the first
    column left, the others right); no trailing spaces."""
    table = [list(header)] + [list(r) for r in rows]
    align = align or "l" + "r" * (len(header) - 1)
    widths = [max(len(r[k]) for r in table) for k in range(len(header))]
    return [(indent + "  ".join(c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(r, widths, align))).rstrip()
            for r in table]


def _run_table_lines(result) -> tuple[list[str], int]:
    fids = sorted({r.fidelity for r in result.runs}, key=FIDELITIES.index)
    names, table = runs_by_scenario(result.runs)
    width = max(len(n) for n in names) + 2
    lines = [f"  {'scenario':{width}}" + "".join(f"{f:>22}" for f in fids)]
    for n in names:
        cells = [table.get((n, f)) for f in fids]
        lines.append(f"  {n:{width}}" + "".join(f"{'-' if r is None else verdict_cell(r, plain=True):>22}"
                                                for r in cells))
    lines.append("  (each cell: verdict, peak attitude, settling time in wingbeats)")
    return lines, width


def _robustness_lines(result) -> list[str]:
    lines = []
    if result.margins is not None:
        m = result.margins
        lines += ["", "Margins at the plant input",
                  f"  disk margin {m.disk_margin:.3f}: gain ×{m.disk_gain_margin:.2f}, phase ±{m.disk_phase_margin:.1f}°"]
        for name, lm in m.loops.items():
            lines.append(f"  {name:30} gain ×[{lm.gain_reduction_margin:.3g}, {lm.gain_margin:.3g}], "
                         f"phase ±{lm.phase_margin_deg:.1f}°")
    if result.monte_carlo is not None:
        mc = result.monte_carlo
        lines += ["", f"Monte Carlo (±{mc.spread:.0%} on mass, inertia, stability and control derivatives; "
                      f"{mc.samples} samples, seed {mc.seed})",
                  f"  fraction stable: {mc.fraction_stable:.1%}; worst {mc.measure}: {mc.worst:.4f}"]
    return lines


def _fallback_lines(runs) -> list[str]:
    """The runs whose controller fell back from its solver, with the count per kind."""
    fell = [r for r in runs if r.metrics.fallbacks]
    if not fell:
        return []
    lines = ["", "Solver fallbacks (samples in which the controller did not use its solver's answer)"]
    for r in fell:
        kinds = ", ".join(f"{n} {kind}" for kind, n in r.metrics.fallbacks.items())
        lines.append(f"  {r.scenario} [{r.fidelity}]: {sum(r.metrics.fallbacks.values())} of {r.run.samples} "
                     f"samples ({r.metrics.fallback_share:.1%}): {kinds}")
    return lines


def format_verification(result) -> str:
    """The text ``mavctl verify`` prints for a :class:`~mavctl.verify.Verification`."""
    table, width = _run_table_lines(result)
    lines = [f"{result.plant}: closed-loop verification of '{result.controller}'", ""] + table
    failed = [r for r in result.runs if not r.passed]
    if failed:
        lines += ["", "Failures"]
        lines += [f"  {r.scenario} [{r.fidelity}]: {'; '.join(map(str, r.failures))}" for r in failed]
    lines += _fallback_lines(result.runs)
    if result.fidelity_comparison:
        lines += ["", "Averaged vs wingbeat-resolved response (max scaled difference ÷ max scaled response)"]
        for c in result.fidelity_comparison:
            lines.append(f"  {c.scenario:{width}} {c.difference:7.1%}  verdicts "
                         f"{'agree' if c.agree else 'DISAGREE'}")
    lines += _robustness_lines(result)
    lines += ["", f"verdict: {'PASS' if result.passed else 'FAIL'} ({passed_count(result.runs)} runs passed)"]
    return "\n".join(lines)


def format_floquet(analysis) -> str:
    """The ``--floquet`` part of ``mavctl analyze``: a :class:`~mavctl.floquet.FloquetAnalysis`."""
    pt = analysis.periodic_trim
    lines = [f"Floquet analysis of the periodic hover ({analysis.steps_per_beat} RK4 steps per beat; "
             f"n = {analysis.flap_frequency:.6g} Hz)",
             f"  periodic trim: {pt.variable} = {fmt_si(pt.variable, pt.value)} "
             f"(averaged trim {fmt_si(pt.variable, pt.averaged_value)}), scaled residual {pt.residual:.1e}",
             f"  {'#':>2} {'mode':28} {'averaged λ/n':>18} {'Floquet λ/n':>18} {'|λ|/n':>7} "
             f"{'rel. diff':>9} {'stable':>7} {'agrees':>6} {'valid':>5}"]
    for m in analysis.modes:
        num = "-" if m.number is None else str(m.number)
        stable = "yes" if m.stable else "NO"
        lines.append(f"  {num:>2} {m.name:28} {fmt_eigenvalue(m.averaged_nondimensional, 4):>18} "
                     f"{fmt_eigenvalue(m.exponent_nondimensional, 4):>18} {m.speed:7.4f} "
                     f"{m.relative_difference:9.1%} {stable:>7} {'yes' if m.agrees else 'NO':>6} "
                     f"{'yes' if m.valid else 'NO':>5}")
    lines.append(f"  averaging valid (every mode agrees on stability and within {analysis.threshold:.0%}): "
                 f"{'yes' if analysis.averaging_valid else 'NO'}")
    lines += [f"  warning: {w}" for w in analysis.warnings]
    return "\n".join(lines)


def format_periodic_trim(pt) -> str:
    """The text ``mavctl trim --periodic`` prints for a :class:`~mavctl.periodic.PeriodicTrim`."""
    lines = [f"{pt.vehicle}: periodic hover trim (wingbeat-resolved model, {pt.steps_per_beat} RK4 steps per beat)",
             f"  {'variable':18} {'value':>28} {'Δ from the averaged trim':>28}",
             f"  {pt.variable:18} {fmt_si(pt.variable, pt.value):>28} {fmt_si(pt.variable, pt.delta):>28}",
             f"  {'stroke_offset':18} {fmt_si('stroke_offset', pt.stroke_offset):>28} "
             f"{fmt_si('stroke_offset', pt.stroke_offset - pt.averaged_stroke_offset):>28}",
             f"  scaled residual (state / U, n, 1 rad; mean velocity / U): {pt.residual:.1e}"
             f"  ({pt.iterations} Gauss-Newton iterations)",
             "  in-beat peak-to-peak of the body states (SI: m/s, rad/s, rad):"]
    lines += [f"    {s:8} {v:12.4g}" for s, v in pt.peak_to_peak.items()]
    return "\n".join(lines)


def format_export(result) -> str:
    """The text ``mavctl export`` prints for a :class:`~mavctl.export.ExportResult`."""
    lines = [f"{result.directory}: {result.kind} controller exported ({result.fmt}, {result.precision} precision)"]
    lines += [f"  {name}" for name in result.files]
    lines += [f"spec_hash {result.spec_hash}"]
    if result.fmt == "c":
        lines += [f"build: make -C {result.directory}   (gcc -std=c99 -Wall -Wextra -Werror; links with -lm)"]
    return "\n".join(lines)


def format_implementation_comparison(differences: Sequence) -> str:
    """``mavctl verify --compare-impl``: per run, the largest |u_C − u_Python| (a list of
    :class:`~mavctl.sil.ImplementationDifference`)."""
    width = max([len(d.scenario) for d in differences] + [8])
    lines = ["C against Python, stepped on the same states (largest input difference; share of the tolerance)"]
    for d in differences:
        lines.append(f"  {d.scenario:{width}} {d.fidelity:9} {d.largest_input_difference:9.2e}  "
                     f"{d.largest_share:7.1%}  {'equal' if d.agrees else 'DIFFERENT'}")
    worst = max(differences, key=lambda d: d.largest_share)
    lines.append(f"implementations {'agree' if all(d.agrees for d in differences) else 'DIFFER'} "
                 f"(worst {worst.largest_input_difference:.2e} in {worst.scenario} [{worst.fidelity}])")
    return "\n".join(lines)
