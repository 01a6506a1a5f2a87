"""The report with sensors, an estimator and actuators (issue 16): the settings in the provenance and
on the controller pages, and full state against output feedback on the comparison page — every number
shown is the Verification's own, and a report without sensor data says output feedback was not run."""

import dataclasses
import math
from importlib import resources

import matplotlib
import pytest
from pypdf import PdfReader

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mavctl.actuators import parse_actuators  # noqa: E402
from mavctl.evidence import gather  # noqa: E402
from mavctl.output_feedback import output_feedback  # noqa: E402
from mavctl.provenance import SENSORS_ROLE, provenance  # noqa: E402
from mavctl.report import figures, render  # noqa: E402
from mavctl.report_comparison_pages import no_output_feedback_reason  # noqa: E402
from mavctl.report_layout import layout_problems  # noqa: E402
from mavctl.scenarios import load_scenarios  # noqa: E402
from mavctl.sensors import DEFAULT_SENSORS, load_sensors  # noqa: E402
from mavctl.verify import verify  # noqa: E402

#: step_x must settle within this many wingbeats: the fruit fly's LQR settles in 51 on the full state
#: and in about 71 on the default sensors (README "Sensors, estimator and actuators"), so its
#: output-feedback run fails settle_wingbeats while the full-state run passes
TIGHT_SETTLE = 60.0
FIDELITIES = ("linear",)
ACTUATORS = {"schema": 1, "actuators": {
    "stroke_amplitude": {"order": 2, "bandwidth": {"value": 40, "unit": "Hz"}, "damping": 0.6, "rate_limit": 50.0,
                         "deadband": 0.001},
    "stroke_offset": {"order": 1, "bandwidth_per_beat": 0.25}}}


def _scenarios():
    by = {s.name: s for s in load_scenarios()}
    step = by["step_x"]
    step = dataclasses.replace(step, criteria=dataclasses.replace(step.criteria, settle_wingbeats=TIGHT_SETTLE))
    return [step, by["gust_head_on"]]


@pytest.fixture(scope="module")
def plain():
    return gather("fruit_fly", specs=["lqr"], fidelities=FIDELITIES, scenarios=_scenarios(), monte_carlo_samples=0,
                  performance_samples=0, envelope=False, time_steps=False)


@pytest.fixture(scope="module")
def hardware(plain):
    """The plain report's data with output feedback on the default sensors computed here, the sensor file
    among the inputs, and an actuator table (rendered only: the runs are those of ideal actuators)."""
    sensors = load_sensors(None)
    evidence = []
    for c in plain.controllers:
        law = output_feedback(c.controller, sensors)
        ver = verify(law, plain.scenarios, FIDELITIES, margins=False)
        evidence.append(dataclasses.replace(c, output_feedback=ver, kalman=law.kalman))
    src = resources.files("mavctl.data").joinpath(DEFAULT_SENSORS)
    extra = provenance([(SENSORS_ROLE, f"mavctl/data/{DEFAULT_SENSORS}", src)], {}).inputs
    prov = dataclasses.replace(plain.provenance, inputs=plain.provenance.inputs + extra)
    return dataclasses.replace(plain, controllers=evidence, sensors=sensors, provenance=prov,
                               actuators=parse_actuators(ACTUATORS))


def _pages(data, path):
    render(data, path)
    return [p.extract_text() for p in PdfReader(str(path)).pages]


@pytest.fixture(scope="module")
def hardware_pages(hardware, tmp_path_factory):
    return _pages(hardware, tmp_path_factory.mktemp("hw") / "fruit_fly.pdf")


def _page(pages, title: str) -> str:
    """The page with a line opening with ``title``."""
    return next(t for t in pages if any(line.startswith(title) for line in t.splitlines()))


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_the_fixture_discriminates(hardware):
    """The tightened step passes on the full state and fails settle_wingbeats on output feedback."""
    c = hardware.controllers[0]
    full = {r.scenario: r for r in c.verification.runs}
    of = {r.scenario: r for r in c.output_feedback.runs}
    assert full["step_x"].passed
    assert not of["step_x"].passed
    assert [f.criterion for f in of["step_x"].failures] == ["settle_wingbeats"]


def test_provenance_names_sensors_estimator_and_actuators(hardware, hardware_pages):
    first = _flat(hardware_pages[0])
    s, k = hardware.sensors, hardware.controllers[0].kalman
    assert f"Sensors: {s.name} ({s.source})" in first
    sha = hardware.provenance.input_file(SENSORS_ROLE).sha256
    assert sha in first and f"mavctl/data/{DEFAULT_SENSORS}" in first
    assert f"gyro {s.gyro.rate:g} Hz" in first and f"motion capture {s.motion_capture.rate:g} Hz" in first
    assert f"latency {s.motion_capture.latency_time * 1e3:g} ms" in first
    assert f"{1 / k.dt:.4g} Hz" in first                      # the estimator's rate: once per controller sample
    n_bias = sum(x.startswith("bias_") for x in k.states)
    n_lag = sum("_lag" in x for x in k.states)
    assert f"{len(k.states)} = 12 plant + 3 wind + {n_bias} sensor bias + {n_lag} latency delay" in first
    assert n_bias == 3 and n_lag == 6                          # three gyro biases; one sample of mocap latency
    assert "stroke_amplitude order 2, bandwidth 40 Hz, damping 0.6, rate limit 50 rad/s, deadband 0.001 rad" in first
    assert "stroke_offset order 1, bandwidth 0.25 per beat, no rate limit, deadband 0 rad" in first


def test_summary_names_the_output_feedback_failure(hardware_pages):
    first = _flat(hardware_pages[0])
    assert ("lqr: passes 2/2 closed-loop runs; on output feedback (mocap_gyro): FAILS (passes 1/2) — failed: "
            "step_x [linear]") in first


def test_controller_page_holds_the_settings_and_both_verdicts(hardware, hardware_pages):
    c = hardware.controllers[0]
    raw = _page(hardware_pages, f"Controller '{c.name}': output feedback")
    assert f"Controller '{c.name}': output feedback — FAIL" in raw.splitlines()  # the title carries the verdict
    text = _flat(raw)
    for stage in ("sensors", "estimator", "law", "actuators"):
        assert stage in text
    assert f"{1 / c.kalman.dt:.4g} Hz" in text and "1000 Hz" in text and "500 Hz" in text
    assert "order 2, bandwidth 40 Hz" in text
    full = {r.scenario: r for r in c.verification.runs}
    for r in c.output_feedback.runs:
        a = full[r.scenario]
        verdict = "pass" if r.passed else "FAIL: " + r.failures[0].criterion
        peak = f"{math.degrees(a.metrics.peak_attitude):.3g} / {math.degrees(r.metrics.peak_attitude):.3g}"
        assert f"{r.scenario} linear {'pass' if a.passed else 'FAIL'} {verdict} {peak}" in text, r.scenario
    assert "FAIL: settle_wingbeats" in text
    assert str(c.output_feedback.runs[0].failures[0]) in text  # the failure's own sentence


def test_comparison_page_shows_full_state_against_output_feedback(hardware, hardware_pages):
    c = hardware.controllers[0]
    text = _flat(_page(hardware_pages, "Comparison of the controllers"))
    full = {r.scenario: r.metrics for r in c.verification.runs}
    of = {r.scenario: r.metrics for r in c.output_feedback.runs}
    settle = f"{full['step_x'].settling_beats:.3g} / {of['step_x'].settling_beats:.3g} " \
             f"({of['step_x'].settling_beats - full['step_x'].settling_beats:+.3g})"
    gust_f, gust_o = (math.degrees(m["gust_head_on"].peak_attitude) for m in (full, of))
    gust = f"{gust_f:.3g} / {gust_o:.3g} ({gust_o - gust_f:+.3g})"
    assert f"lqr linear {settle} {gust} 2/2 / 1/2" in text
    assert of["step_x"].settling_beats > full["step_x"].settling_beats  # output feedback costs settling time


def test_a_report_without_sensor_data_says_output_feedback_was_not_run(plain, tmp_path):
    assert plain.sensors is None and plain.controllers[0].output_feedback is None
    raw = _pages(plain, tmp_path / "plain.pdf")
    pages = [_flat(t) for t in raw]
    assert not any(line.startswith("Controller 'lqr': output feedback") for t in raw for line in t.splitlines())
    first = pages[0]
    assert "Sensors: none" in first and "Output feedback: not run — no sensor set given." in first
    assert "Estimator: none" in first
    assert "Actuators: ideal: commands applied at once within the vehicle file's range and rate limits" in first
    assert "Output feedback: not run — no sensor set given." in _flat(_page(raw, "Comparison of the controllers"))
    verdicts = _flat(_page(raw, "Controller 'lqr': verdicts and metrics"))
    assert "Closed loop of these runs: full state → lqr → ideal actuators" in verdicts
    assert "Full state / output feedback" not in " ".join(pages)


def test_the_reason_for_no_output_feedback_is_the_evidence_note(plain):
    note = "the controller already runs on an estimate"
    d = dataclasses.replace(plain, controllers=[dataclasses.replace(plain.controllers[0], output_feedback_note=note)])
    assert no_output_feedback_reason(d) == note
    assert no_output_feedback_reason(d, d.controllers[0]) == note
    assert no_output_feedback_reason(plain) == "no sensor set given"


def test_pages_with_output_feedback_have_no_layout_problem(hardware):
    """The pages as the layout test checks them (its fonts), now with the output-feedback table and page."""
    found = {}
    with matplotlib.rc_context({"font.size": 9, "axes.titlesize": 10, "figure.max_open_warning": 0}):
        for number, fig in enumerate(figures(plt, hardware), 1):
            found[number] = layout_problems(fig)
            plt.close(fig)
    assert not any(found.values()), {k: v for k, v in found.items() if v}
