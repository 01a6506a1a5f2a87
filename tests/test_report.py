"""Generated PDF reports: they open, have the pages they should, and hold the library's numbers."""

import pytest
from pypdf import PdfReader

from mavctl.analysis import analyze
from mavctl.errors import SpecFileError, VehicleFileError
from mavctl.formatting import fmt_eigenvalue
from mavctl.report import write_report
from mavctl.scenarios import load_scenarios

from conftest import run_cli

pytestmark = pytest.mark.slow

SCENARIOS = [s for s in load_scenarios() if s.name in ("mode2_pitch_oscillation", "gust_side")]


def _text(path):
    reader = PdfReader(str(path))
    return reader, [p.extract_text() for p in reader.pages]


@pytest.fixture(scope="module")
def fruit_fly_report(tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "fruit_fly.pdf"
    write_report("fruit_fly", specs=["lqr", "pole_placement"], path=path, fidelities=("linear", "averaged"),
                 scenarios=SCENARIOS, monte_carlo_samples=20, workers=1, performance_samples=0, time_steps=False,
                 envelope=False)
    return path


def test_report_opens_with_the_expected_pages(fruit_fly_report):
    reader, pages = _text(fruit_fly_report)
    # summary, vehicle, derivatives, modes, averaging validity, mode shapes, plant, scenarios, comparison
    # + 6 pages per controller (spec and gains, responses, inputs, frequency domain, verdicts, and its
    # runs on the Kalman estimate of the default sensors: write_report's sensors="default")
    assert len(reader.pages) == 9 + 6 * 2
    for i, text in enumerate(pages, 1):
        assert f"page {i} of {len(pages)}" in text
    assert "Verdict" in pages[0]
    for title in ("Vehicle data", "Stability derivatives", "Open-loop hover modes", "Averaging validity", "Mode shapes",
                  "Plant: control inputs", "Controller 'lqr'", "Controller 'pole_placement'"):
        assert any(title in t for t in pages), title


def test_report_holds_the_librarys_numbers(fruit_fly_report):
    _reader, pages = _text(fruit_fly_report)
    text = "\n".join(pages)
    result = analyze("fruit_fly")
    for mode in result.modes:  # the open-loop mode eigenvalues, as the mode table prints them
        assert fmt_eigenvalue(mode.eigenvalue, 4) in text, mode.number
    for name, value in result.nondimensional.items():  # Table III comparison
        assert f"{value:.3f}" in text, name
    assert "-1.48" in text and "-0.92" in text  # the paper's Table III beside them (X_u, M_u)


def test_report_is_reproducible(fruit_fly_report, tmp_path):
    again = tmp_path / "again.pdf"
    write_report("fruit_fly", specs=["lqr", "pole_placement"], path=again, fidelities=("linear", "averaged"),
                 scenarios=SCENARIOS, monte_carlo_samples=20, workers=1, performance_samples=0, time_steps=False,
                 envelope=False)
    assert _text(again)[1] == _text(fruit_fly_report)[1]


def test_failed_verification_still_gets_a_report_that_says_so(tmp_path):
    strict = tmp_path / "strict.toml"
    strict.write_text(
        '[[scenario]]\nname = "impossible_settling"\nkind = "mode"\nmode = 2\n'
        'amplitude = { value = 5, unit = "deg" }\nbeats = 60\n'
        '[scenario.criteria]\nsettle_wingbeats = 1\n')
    path = tmp_path / "hawkmoth.pdf"
    write_report("hawkmoth", specs=["lqr"], path=path, fidelities=("linear",),
                 scenarios=load_scenarios(strict), monte_carlo_samples=0, envelope=False, performance_samples=0)
    _reader, pages = _text(path)
    assert "Verdict: FAIL" in pages[0]
    assert "impossible_settling" in pages[0]


def test_a_failing_run_leaves_no_file(tmp_path):
    target = tmp_path / "out.pdf"
    with pytest.raises(SpecFileError):
        write_report("fruit_fly", specs=[str(tmp_path / "missing.toml")], path=target)
    bad = tmp_path / "bad.toml"
    bad.write_text("not [toml")
    with pytest.raises(VehicleFileError):
        write_report(bad, path=target)
    assert list(tmp_path.iterdir()) == [bad]


def test_cli_report_bad_input_is_one_line_exit_2(tmp_path):
    proc = run_cli("report", "fruit_fly", "-o", str(tmp_path / "x.txt"))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.txt").exists()
