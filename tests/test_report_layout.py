"""The report as a reader sees it: every page inside its margins, in its own section, holding the
specs, the scenario sizes, captions of what was run, and the provenance; and a margin checker
that catches a page that overflows."""

import hashlib
import os
import re
import shutil
import subprocess

import matplotlib
import numpy as np
import pytest
from pypdf import PdfReader

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mavctl import __version__  # noqa: E402
from mavctl.cli_parser import build_parser  # noqa: E402
from mavctl.controllers import load_spec  # noqa: E402
from mavctl.errors import SpecFileError  # noqa: E402
from mavctl.evidence import gather  # noqa: E402
from mavctl.formatting import fmt_number  # noqa: E402
from mavctl.provenance import PYTHON_API, cli_command_line, dependency_versions  # noqa: E402
from mavctl.report import figures, render, write_report  # noqa: E402
from mavctl.report_layout import A4, MARGIN_MM, CellTable, layout_problems, page, table  # noqa: E402
from mavctl.report_scenario_pages import scenario_size  # noqa: E402

from conftest import ROOT, run_cli  # noqa: E402

SPECS = ("lqr", "pole_placement")


@pytest.fixture(scope="module")
def data():
    return gather("fruit_fly", specs=SPECS, fidelities=("linear",), monte_carlo_samples=10, performance_samples=2,
                  workers=1)


@pytest.fixture(scope="module")
def pdf(data, tmp_path_factory):
    path = tmp_path_factory.mktemp("layout") / "fruit_fly.pdf"
    render(data, path)
    return path


@pytest.fixture(scope="module")
def pages(pdf):
    return [p.extract_text() for p in PdfReader(str(pdf)).pages]


VEHICLE_TITLES = ("mavctl design report", "Vehicle data", "Stability derivatives", "Open-loop hover modes",
                  "Averaging validity", "Mode shapes", "Plant: control inputs", "Scenarios",
                  "Comparison of the controllers")
_TITLE = re.compile("^(" + "|".join(re.escape(t) for t in VEHICLE_TITLES) + r"|Controller '[^']+': )")


def _title(text: str) -> str:
    """The page's title: its first line that opens like a section title ("" if none does)."""
    return next((line for line in text.splitlines() if _TITLE.match(line)), "")


# -- sections -----------------------------------------------------------------------------


def test_every_page_is_in_its_own_section(pages):
    titles = [_title(t) for t in pages]
    assert all(t.startswith(want) for t, want in zip(titles, VEHICLE_TITLES)), titles
    rest = titles[len(VEHICLE_TITLES):]
    sections = [re.match(r"Controller '([^']+)'", t) for t in rest]
    assert all(sections), rest  # every later page belongs to one controller ...
    names = [m.group(1) for m in sections]
    assert names == sorted(names, key=SPECS.index)  # ... and each controller's pages are together
    for spec in SPECS:
        kinds = [t.split(": ", 1)[1] for t, n in zip(rest, names) if n == spec]
        for want in ("spec, gains and poles", "step and gust responses", "inputs against their limits",
                     "frequency domain", "verdicts and metrics"):
            assert any(k.startswith(want) for k in kinds), (spec, want, kinds)
    assert any("Monte Carlo on performance" in t for t, n in zip(rest, names) if n == "lqr")


def test_no_layout_problem_on_any_page(data):
    with matplotlib.rc_context({"font.size": 9, "axes.titlesize": 10, "figure.max_open_warning": 0}):
        figs = figures(plt, data)
        try:
            problems = {_i: layout_problems(f) for _i, f in enumerate(figs, 1)}
        finally:
            for f in figs:
                plt.close(f)
    assert {k: v for k, v in problems.items() if v} == {}


# -- ink inside the margins -------------------------------------------------------------------

def _ink_outside_margins(pdf_path, tmp_path, dpi: int = 50) -> list[int]:
    """Numbers of the pages of a PDF with dark pixels within MARGIN_MM of the paper's edge."""
    from PIL import Image

    prefix = tmp_path / "page"
    subprocess.run(["pdftoppm", "-r", str(dpi), "-png", str(pdf_path), str(prefix)], check=True)
    bad = []
    m = int(MARGIN_MM / 25.4 * dpi) - 1  # a pixel of slack for anti-aliasing
    for k, png in enumerate(sorted(tmp_path.glob("page-*.png")), 1):
        a = np.asarray(Image.open(png).convert("L"))
        edge = np.concatenate([a[:m].ravel(), a[-m:].ravel(), a[:, :m].ravel(), a[:, -m:].ravel()])
        if (edge < 160).any():
            bad.append(k)
    return bad


needs_pdftoppm = pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="pdftoppm (poppler-utils) not installed")


@needs_pdftoppm
def test_no_ink_outside_the_margins(pdf, tmp_path):
    assert _ink_outside_margins(pdf, tmp_path) == []


def _overflowing_pdf(path):
    from matplotlib.backends.backend_pdf import PdfPages

    fig = page(plt, "An overflowing page")
    fig.text(0.9, 0.5, "this sentence runs off the right edge of the paper", fontsize=12)
    table(fig.add_axes([0.1, 0.2, 0.1, 0.1]), [["a cell text far too long for so narrow a column " * 3]],
          ["header"], fontsize=8)
    problems = layout_problems(fig)
    with PdfPages(path) as out:
        out.savefig(fig)
    plt.close(fig)
    return problems


@needs_pdftoppm
@pytest.mark.slow
@needs_pdftoppm
@pytest.mark.parametrize("species", ["hawkmoth", "bumblebee", "stalk_eyed_fly"])
def test_every_bundled_vehicles_report_opens_and_stays_inside_its_margins(species, tmp_path):
    """The other bundled vehicles' reports (one controller, linear, small campaigns): pypdf opens
    them, their pages carry the section titles, and no ink or text leaves the margins."""
    path = tmp_path / f"{species}.pdf"
    write_report(species, specs=["lqr"], path=path, fidelities=("linear",), monte_carlo_samples=10,
                 performance_samples=0, envelope=False, time_steps=False)
    texts = [p.extract_text() for p in PdfReader(str(path)).pages]
    assert [_title(t) for t in texts][:len(VEHICLE_TITLES)] == [
        next(line for line in t.splitlines() if line.startswith(w)) for t, w in zip(texts, VEHICLE_TITLES)]
    assert _ink_outside_margins(path, tmp_path) == []


@needs_pdftoppm
def test_the_margin_checker_catches_an_overflowing_page(tmp_path):
    problems = _overflowing_pdf(tmp_path / "bad.pdf")
    assert any("outside the margins" in p for p in problems)
    assert any("overflows its table cell" in p for p in problems)
    assert _ink_outside_margins(tmp_path / "bad.pdf", tmp_path) == [1]


def test_the_layout_checker_catches_a_subtitle_overlapping_a_table_title():
    fig = page(plt, "A page", "a subtitle long enough to take two lines of the page's width, " * 3)
    table(fig.add_axes([0.05, 0.80, 0.9, 0.105]), [["a", "b"]], ["x", "y"], title="A table title")
    problems = layout_problems(fig)
    plt.close(fig)
    assert any("overlaps axes" in p for p in problems), problems


# -- tables: the font size of the old shrink loop, from one measurement ----------------------------

def _old_loop_fontsize(rect, texts, widths, row_scale: float, fontsize: float) -> float:
    """The font size the report's tables had before CellTable: matplotlib's Table, laid out and every
    text measured again at each 0.5-pt step down from ``fontsize`` until each fits its cell less 1 px."""
    fig = plt.figure(figsize=A4)
    try:
        ax = fig.add_axes(rect)
        ax.axis("off")
        t = ax.table(cellText=texts[1:], colLabels=texts[0], loc="upper left", cellLoc="center", colLoc="center",
                     colWidths=widths)
        t.auto_set_font_size(False)
        t.set_fontsize(fontsize)
        t.scale(1.0, row_scale)
        renderer = fig.canvas.get_renderer()

        def overflowing() -> bool:
            t.get_window_extent(renderer)
            return any(c.get_text().get_window_extent(renderer).width > c.get_window_extent(renderer).width - 1.0
                       for c in t.get_celld().values() if c.get_text().get_text().strip())
        size = fontsize
        while size > 5 and overflowing():
            size -= 0.5
            t.set_fontsize(size)
        return size
    finally:
        plt.close(fig)


def _old_and_new_sizes(tab: CellTable) -> tuple[float, float]:
    ax = tab.axes
    cells = tab.get_celld()
    rows, cols = max(cells)[0] + 1, max(cells)[1] + 1
    texts = [[cells[i, j].get_text().get_text() for j in range(cols)] for i in range(rows)]
    widths = [cells[0, j].box[2] for j in range(cols)]
    row_scale = cells[0, 0].box[3] / (10 / 72.0 * ax.figure.dpi / ax.bbox.height * 1.2)
    old = _old_loop_fontsize(ax.get_position().bounds, texts, widths, row_scale, tab.requested_fontsize)
    return old, tab.get_fontsize()


def test_table_font_size_is_the_old_shrink_loops_on_the_reports_tables(data):
    """Every table of the report, and narrowed copies of them that must shrink by several steps: the font
    size from one measurement and one check is the one the old loop (measure everything at every step)
    chose, and the narrow copies do shrink (so the shrinking path is the one compared)."""
    with matplotlib.rc_context({"figure.max_open_warning": 0}):
        _compare_table_sizes(data)


def _compare_table_sizes(data):
    figs = figures(plt, data)
    try:
        tabs = [t for f in figs for t in f.findobj(CellTable)]
        pairs = [_old_and_new_sizes(t) for t in tabs]
        narrow = []
        for tab, share in ((t, s) for t in tabs[::2] for s in (0.9, 0.78, 0.66)):
            ax = tab.axes
            x0, y0, w, h = ax.get_position().bounds
            cells = tab.get_celld()
            rows, cols = max(cells)[0] + 1, max(cells)[1] + 1
            texts = [[cells[i, j].get_text().get_text() for j in range(cols)] for i in range(rows)]
            fig = page(plt, "narrowed")
            new = table(fig.add_axes([x0, y0, w * share, h]), texts[1:], texts[0], fontsize=tab.requested_fontsize,
                        col_widths=[cells[0, j].box[2] for j in range(cols)])
            narrow.append(_old_and_new_sizes(new))
            plt.close(fig)
    finally:
        for f in figs:
            plt.close(f)
    assert len(tabs) >= 15
    assert [new for _, new in pairs] == [old for old, _ in pairs]
    assert [new for _, new in narrow] == [old for old, _ in narrow]
    shrunk = [(old, t.requested_fontsize) for (old, _), t in zip(pairs, tabs) if old < t.requested_fontsize]
    assert sum(new < 5.5 for new, _ in narrow) >= 3 and len({new for new, _ in narrow}) >= 5, (narrow, shrunk)


def test_the_layout_checker_catches_a_table_running_into_the_footer():
    fig = page(plt, "A page")
    table(fig.add_axes([0.07, 0.06, 0.86, 0.1]), [[str(i), "x"] for i in range(8)], ["n", "value"])
    problems = layout_problems(fig)
    plt.close(fig)
    assert "a table runs into the footer" in problems, problems


def test_table_keeps_matplotlibs_layout_of_rows_and_columns():
    """Rows of row_scale × 12 pt from 2% below the axes' top, columns from 2% in, the widths given (shares of
    the 96% between): the geometry of matplotlib's ``ax.table(loc="upper left")``."""
    fig = page(plt, "geometry")
    ax = fig.add_axes([0.1, 0.3, 0.8, 0.4])
    tab = table(ax, [["a", "b", "c"], ["d", "e", "f"]], ["x", "y", "z"], col_widths=[1, 2, 1], row_scale=1.1)
    cells = tab.get_celld()
    h_pt = 0.4 * A4[1] * 72
    assert cells[0, 0].box[0] == pytest.approx(0.02) and cells[0, 0].box[1] + cells[0, 0].box[3] == pytest.approx(0.98)
    assert [cells[0, j].box[2] for j in range(3)] == pytest.approx([0.24, 0.48, 0.24])
    assert all(c.box[3] * h_pt == pytest.approx(13.2) for c in cells.values())
    assert cells[2, 1].box[1] == pytest.approx(0.98 - 3 * 13.2 / h_pt)
    assert sorted(cells) == [(i, j) for i in range(3) for j in range(3)]
    plt.close(fig)


# -- content ----------------------------------------------------------------------------------

def test_text_holds_each_specs_horizon_and_weights(pages):
    text = "\n".join(pages)
    w = load_spec("lqr").weights
    for value in (f"{fmt_number(w.velocity, 3)} U", f"{fmt_number(w.rate, 3)} rad/beat",
                  f"{fmt_number(np.degrees(w.attitude), 3)}°", f"{fmt_number(w.position, 3)} R",
                  f"{fmt_number(w.input, 3)} × half range"):
        assert value in text, value
    assert "infinite (no constraints" in text  # the LQR's horizon
    pp = load_spec("pole_placement").poles
    assert f"{fmt_number(pp.heave.damping_ratio, 3)}, {fmt_number(pp.heave.natural_frequency, 3)} rad/beat" in text


def test_text_holds_each_scenarios_size(data, pages):
    scen_page = next(t for t in pages if _title(t).startswith("Scenarios"))
    for s in data.scenarios:
        assert scenario_size(s, data.vehicle) in scen_page, s.name
    assert "0.1 U = 0.139 m/s" in scen_page  # the default gusts: 0.1 U, U = 1.388 m/s for the fruit fly
    assert "1 R = 2.39 mm" in scen_page      # the default steps: one wing length, R = 2.39 mm


def test_captions_name_only_the_fidelities_run(pages):
    responses = [t for t in pages if "step and gust responses" in _title(t)]
    assert responses
    for t in responses:
        assert "linear = the linear plant" in t
        assert "averaged nonlinear" not in t and "resolved nonlinear" not in t


def test_comparison_page_quotes_the_envelope_at_20_beats(data, pages):
    text = next(t for t in pages if _title(t).startswith("Comparison of the controllers"))
    for c in data.controllers:
        p = c.worst_gust(20.0)
        assert p is not None and p.speed_U > 0
        assert f"{fmt_number(p.speed_U, 3)} U = {fmt_number(p.speed_m_per_s, 3)} m/s" in text, c.name
        assert fmt_number(c.step_time_us, 3) in text


def test_provenance_block_names_versions_hashes_and_command(pages):
    first = pages[0]
    assert __version__ in first and PYTHON_API in first
    for name, version in dependency_versions():
        assert version in first, name
    for path in (ROOT / "plants" / "fruit_fly.toml", ROOT / "controllers" / "lqr.toml",
                 ROOT / "mavctl" / "data" / "default_scenarios.toml"):
        assert hashlib.sha256(path.read_bytes()).hexdigest() in first.replace("\n", ""), path.name


def test_cli_command_line_is_the_shell_command():
    assert cli_command_line(["/x/__main__.py", "report", "fruit_fly", "-o", "a b.pdf"]) == \
        "mavctl report fruit_fly -o 'a b.pdf'"


# -- files and the command line ---------------------------------------------------------------

def _one_page_pdf(path) -> None:
    from matplotlib.backends.backend_pdf import PdfPages

    fig = page(plt, "One page")
    with PdfPages(path) as out:  # as render() writes the report's temporary file
        out.savefig(fig)
    plt.close(fig)


@pytest.mark.parametrize("umask, mode", [(0o027, 0o640), (0o022, 0o644), (0o077, 0o600)])
def test_report_is_written_with_the_users_umask(tmp_path, umask, mode):
    from mavctl._output import write_atomically

    old = os.umask(umask)
    try:
        target = tmp_path / "r.pdf"
        write_atomically(target, _one_page_pdf)
    finally:
        os.umask(old)
    assert target.stat().st_mode & 0o777 == mode


def test_report_cli_options_parse():
    args = build_parser().parse_args(["report", "fruit_fly", "--scenarios", "s.toml", "--no-envelope",
                                      "--performance-samples", "0", "--workers", "1"])
    assert (args.scenarios, args.envelope, args.performance_samples, args.workers) == ("s.toml", False, 0, 1)
    assert build_parser().parse_args(["report", "fruit_fly"]).envelope is True


def test_bad_scenario_file_is_refused_before_any_compute(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[scenario]]\nname = 'x'\nkind = 'gust'\nbeats = 10\n")  # a gust without its speed
    out = tmp_path / "out.pdf"
    proc = run_cli("report", "fruit_fly", "--scenarios", str(bad), "-o", str(out), timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "speed" in proc.stderr and not out.exists()
    with pytest.raises(SpecFileError):
        write_report("fruit_fly", specs=["lqr"], path=out, scenarios=tmp_path / "missing.toml")
    assert not out.exists()


def test_negative_performance_samples_is_a_usage_error():
    proc = run_cli("report", "fruit_fly", "--performance-samples", "-1")
    assert proc.returncode == 2 and "--performance-samples" in proc.stderr


pytestmark = pytest.mark.slow
