"""The outputs of a sweep: the table (CSV, and Parquet when pyarrow is installed) and a PDF.

The PDF (:func:`write_pdf`) has a summary page; maps over the two plot parameters of the
largest growth rate max Re λ/n and of the control effort (the default LQR's worst-case
input use for the default gusts, and its cost), each with the stability boundaries drawn —
where the vehicle turns passively stable (max Re λ = 0) and where modes 2 and 5 turn stable
(Re λ = 0) — and the bundled species marked at their own values; and the Pareto front of
passive stability against control effort.  Every file is written atomically.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ._output import write_atomically
from .sweep import SweepResult
from .vehicle import bundled_vehicles, load_vehicle

#: display unit and factor from SI, per parameter
DISPLAY: dict[str, tuple[str, float]] = {
    "stroke_amplitude": ("deg", 180 / math.pi), "stroke_offset": ("deg", 180 / math.pi),
    "rotation_amplitude": ("deg", 180 / math.pi), "mass": ("mg", 1e6), "body_length": ("mm", 1e3),
    "wing_base_height": ("mm", 1e3), "wing_base_height_per_body_length": ("body lengths", 1.0),
    "wing_length": ("mm", 1e3), "mean_chord": ("mm", 1e3), "flap_frequency": ("Hz", 1.0),
}


def write_table(result: SweepResult, path: Path) -> Path:
    """The per-design table as CSV (one row per design; ``trim_problem`` is text)."""
    names = ["design", *result.columns, "trim_problem"]

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(names)
            cols = [np.asarray(c) for c in result.columns.values()]
            for i in range(result.size):
                w.writerow([i, *(_cell(c[i]) for c in cols), result.trim_problem[i]])

    return write_atomically(Path(path), write) or Path(path)


def _cell(x) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return "" if not np.isfinite(x) else repr(float(x))


def write_parquet(result: SweepResult, path: Path) -> Path | None:
    """The table as Parquet, or None when pyarrow is not installed (the optional extra ``parquet``)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({"design": np.arange(result.size), **{k: np.asarray(v) for k, v in result.columns.items()},
                      "trim_problem": list(result.trim_problem)})
    write_atomically(Path(path), lambda tmp: pq.write_table(table, str(tmp)))
    return Path(path)


def write_outputs(result: SweepResult, folder: Path) -> list[Path]:
    """``<name>.csv``, ``<name>.parquet`` (with pyarrow) and ``<name>.pdf`` in ``folder`` (created
    when missing, in an existing directory)."""
    folder = Path(folder)
    folder.mkdir(exist_ok=True)
    name = result.spec.name
    out = [write_table(result, folder / f"{name}.csv")]
    parquet = write_parquet(result, folder / f"{name}.parquet")
    if parquet is not None:
        out.append(parquet)
    out.append(write_pdf(result, folder / f"{name}.pdf"))
    return out


# -- the PDF ---------------------------------------------------------------------------------

def _axis(result: SweepResult, field: str) -> tuple[str, np.ndarray, str, float]:
    """(column, values in display units, label, factor) of a plot parameter."""
    q = result.spec.parameter(field)
    col = field + ("_per_body_length" if q.per_body_length else "")
    unit, factor = DISPLAY.get(col, ("SI", 1.0))
    return col, np.asarray(result.columns[col]) * factor, f"{field.replace('_', ' ')} [{unit}]", factor


def _plane(result: SweepResult) -> np.ndarray:
    """Designs in the plotted plane: all of them, or for a grid with more than two parameters the
    slice through the middle value of the others."""
    keep = np.ones(result.size, bool)
    if result.spec.sampling == "grid":
        for q in result.spec.parameters:
            if q.field not in result.spec.plot:
                col = np.asarray(result.columns[q.field + ("_per_body_length" if q.per_body_length else "")])
                values = np.unique(col)
                keep &= col == values[len(values) // 2]
    return keep


def species_points(result: SweepResult) -> list[tuple[str, float, float]]:
    """(label, x, y) of each bundled species at its own parameter values, display units."""
    out = []
    x_field, y_field = result.spec.plot
    for name in bundled_vehicles():
        v = load_vehicle(name)
        xy = []
        for field in (x_field, y_field):
            q = result.spec.parameter(field)
            col, _, _, factor = _axis(result, field)
            value = getattr(v, field) / (v.body_length if q.per_body_length else 1.0)
            xy.append(value * factor)
        out.append((v.label or v.name, xy[0], xy[1]))
    return out


def _map(ax, fig, result, keep, values, title, cmap, boundaries=True) -> None:
    import matplotlib.tri as mtri

    _, x, xlabel, _ = _axis(result, result.spec.plot[0])
    _, y, ylabel, _ = _axis(result, result.spec.plot[1])
    x, y, z = x[keep], y[keep], np.asarray(values, float)[keep]
    good = np.isfinite(z)
    if good.sum() >= 3:
        tri = mtri.Triangulation(x[good], y[good])
        cs = ax.tricontourf(tri, z[good], levels=24, cmap=cmap)
        fig.colorbar(cs, ax=ax, shrink=0.9)
    if result.spec.sampling != "grid":
        ax.plot(x[good], y[good], "k.", ms=1.5)  # the sampled designs
    if (~good).any():
        ax.scatter(x[~good], y[~good], s=6, c="0.6", marker="x", label="no trim / no LQR")
    if boundaries:
        for col, style, label in (("growth_rate", "k-", "passively stable beyond (max Re λ = 0)"),
                                  ("mode2_re", "w--", "mode 2 turns stable (Re λ₂ = 0)"),
                                  ("mode5_re", "c:", "mode 5 turns stable (Re λ₅ = 0)")):
            _boundary(ax, x, y, np.asarray(result.columns[col], float)[keep], style, label)
    shown = [p for p in species_points(result) if x.min() <= p[1] <= x.max() and y.min() <= p[2] <= y.max()]
    span_x, span_y = max(np.ptp(x), 1e-300), max(np.ptp(y), 1e-300)
    for k, (label, sx, sy) in enumerate(shown):
        ax.plot(sx, sy, "r*", ms=12, mec="k", label="bundled species (own values)" if k == 0 else None)
        near = sum(abs(ox - sx) < 0.2 * span_x and abs(oy - sy) < 0.05 * span_y for _, ox, oy in shown[:k])
        ax.annotate(label.split(" (")[0], (sx, sy), xytext=(5, 4 + 10 * near), textcoords="offset points",
                    fontsize=8)  # labels of neighbouring species stacked
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)


def _boundary(ax, x, y, z, style, label) -> None:
    """The zero contour of ``z`` if it changes sign in the plotted designs."""
    import matplotlib.tri as mtri

    good = np.isfinite(z)
    if good.sum() < 3 or not (np.nanmin(z) < 0 < np.nanmax(z)):
        return
    tri = mtri.Triangulation(x[good], y[good])
    ax.tricontour(tri, z[good], levels=[0.0], colors=style[0], linestyles=style[1:] or "-", linewidths=1.6)
    ax.plot([], [], style, label=label)


def pareto_front(stability: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """Indices of the designs no other design beats on both (lower growth rate, lower effort),
    by increasing growth rate."""
    good = np.flatnonzero(np.isfinite(stability) & np.isfinite(effort))
    order = good[np.lexsort((effort[good], stability[good]))]
    front, best = [], math.inf
    for i in order:
        if effort[i] < best:
            front.append(i)
            best = effort[i]
    return np.array(front, int)


def write_pdf(result: SweepResult, path: Path) -> Path:
    """The sweep's PDF (module docstring), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    def write(tmp: Path) -> None:
        with PdfPages(tmp) as pdf:
            pdf.savefig(_summary_page(plt, result))
            if result.spec.plot is not None:
                keep = _plane(result)
                c = result.columns
                fig, ax = plt.subplots(figsize=(8.5, 6.5))
                _map(ax, fig, result, keep, c["growth_rate_per_n"], "largest growth rate max Re λ / n", "RdYlBu_r")
                pdf.savefig(fig)
                for col, title in (("gust_input_use", "control effort: LQR input use, default gusts (÷ limit)"),
                                   ("lqr_cost", "LQR cost of the default spec (Bryson-scaled, per state)")):
                    if np.isfinite(np.asarray(c[col], float)).any():
                        fig, ax = plt.subplots(figsize=(8.5, 6.5))
                        _map(ax, fig, result, keep, c[col], title, "viridis")
                        pdf.savefig(fig)
            pdf.savefig(_pareto_page(plt, result))
            plt.close("all")

    write_atomically(Path(path), write)
    return Path(path)


def _summary_page(plt, result: SweepResult):
    d = result.to_dict()
    fig = plt.figure(figsize=(8.5, 6.5))
    lines = [f"Sweep {result.spec.name}: {result.spec.description}", "",
             f"base vehicle {result.spec.vehicle.label or result.spec.vehicle.name}, method {result.method}, "
             f"sampling {result.spec.sampling}, trim variable {result.spec.trim}",
             f"{d['designs']} designs, {d['trimmed']} trimmed, {d['passively_stable']} passively stable", ""]
    for q in result.spec.parameters:
        unit, factor = DISPLAY.get(q.field + ("_per_body_length" if q.per_body_length else ""), ("SI", 1.0))
        lines.append(f"  {q.field}: {q.low * factor:g} … {q.high * factor:g} {unit}"
                     + (f", {q.points} points" if q.points else ""))
    for h in result.spec.holds:
        lines.append(f"  rule: {h.parameters[0]}·{h.parameters[1]} held at the base value ({h.adjust} follows)")
    lines.append("")
    for k, s in d["summary"].items():
        lines.append(f"  {k}: {s['min']:.4g} … {s['max']:.4g}")
    problems = [p for p in result.trim_problem if p]
    if problems:
        lines += ["", f"{len(problems)} designs cannot trim, e.g.: {problems[0]}"]
    fig.text(0.05, 0.95, "\n".join(lines), va="top", family="monospace", fontsize=8)
    return fig


def _pareto_page(plt, result: SweepResult):
    c = result.columns
    stab, effort = np.asarray(c["growth_rate_per_n"], float), np.asarray(c["gust_input_use"], float)
    fig, ax = plt.subplots(figsize=(8.5, 6.5))
    ax.scatter(stab, effort, s=4, c="0.7", label="designs")
    front = pareto_front(stab, effort)
    if len(front):
        ax.plot(stab[front], effort[front], "r.-", label=f"Pareto front ({len(front)} designs)")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set(xlabel="largest growth rate max Re λ / n  (< 0: passively stable)",
           ylabel="LQR input use, default gusts (÷ limit)", title="passive stability vs control effort")
    ax.legend(fontsize=8)
    return fig
