"""The job graph: a report, verify() and the envelope give the same numbers wherever their jobs run
(this process, a local pool of 2, a Dask LocalCluster), bit for bit; the executor's persistent pool;
the sources workers rebuild laws from (actuators, sensors) pickle; bad report inputs get one error."""

from __future__ import annotations

import dataclasses
import math
import os
import pickle

import numpy as np
import pytest

from mavctl.errors import ArgumentError, MavctlError
from mavctl.jobs import Executor, JobGraph

SPECS = ["lqr", "mpc"]
SCENARIOS = ("mode2_pitch_oscillation", "step_x", "gust_side")
#: fields that hold built objects (CasADi, solvers: compared through what they produced) or the
#: provenance (the command line, versions): not numbers of the report
SKIP = {"controller", "plant", "model", "provenance"}


def _scenarios():
    from mavctl.scenarios import load_scenarios

    return [s for s in load_scenarios() if s.name in SCENARIOS]


def _small_report(**where):
    from mavctl.evidence import gather

    return gather("fruit_fly", specs=SPECS, fidelities=("linear", "averaged"), scenarios=_scenarios(),
                  monte_carlo_samples=20, performance_samples=2, time_steps=False, envelope_directions=("+y",),
                  sensors="default", **where)


def assert_same(a, b, where="report", rtol=0.0, atol=0.0):
    """``a`` and ``b`` equal field by field: dataclasses recursively, arrays and floats exactly (NaN = NaN;
    ``rtol`` > 0: floats to that relative tolerance, arrays to ``rtol`` of their largest entry, and both
    to ``atol`` absolutely, everything else exactly)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            if f.name not in SKIP:
                assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}", rtol, atol)
    elif isinstance(a, np.ndarray):
        assert a.shape == b.shape and a.dtype == b.dtype, where
        if a.dtype.kind in "fc":
            if rtol == 0:
                assert np.array_equal(a, b, equal_nan=True), where
            else:   # to rtol of the array's largest entry (a state that is 1e-20 at hover has no digits to match)
                finite = np.isfinite(a)
                scale = float(np.max(np.abs(a[finite]))) if finite.any() else 0.0
                assert np.array_equal(finite, np.isfinite(b)) and np.allclose(
                    a, b, rtol=rtol, atol=max(rtol * scale, atol), equal_nan=True), where
        else:
            assert np.array_equal(a, b), where
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]", rtol, atol)
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]", rtol, atol)
    elif isinstance(a, float):
        assert a == b or (math.isnan(a) and math.isnan(b)) or (rtol > 0 and math.isclose(a, b, rel_tol=rtol, abs_tol=atol)), \
            f"{where}: {a!r} != {b!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def test_assert_same_finds_a_difference():
    """The comparison can fail: one changed bit in one array, one changed float."""
    x = np.linspace(0, 1, 5)
    y = x.copy()
    y[3] = np.nextafter(y[3], 2)
    with pytest.raises(AssertionError, match="report"):
        assert_same({"a": [x]}, {"a": [y]})
    with pytest.raises(AssertionError):
        assert_same((1.0,), (1.0 + 1e-16 * 2,))
    z = x.copy()
    z[3] *= 1 + 1e-9                                  # beyond 1e-12 of the largest entry: fails the tolerant mode
    with pytest.raises(AssertionError):
        assert_same({"a": [x]}, {"a": [z]}, rtol=1e-12)
    assert_same({"a": [x]}, {"a": [y]}, rtol=1e-12)   # one bit passes it
    # the absolute floor passes round-off about zero, and nothing larger
    assert_same((1.0152e-13,), (9.9314e-14,), rtol=1e-6, atol=1e-9)
    with pytest.raises(AssertionError):
        assert_same((1.0152e-13,), (9.9314e-14,), rtol=1e-6)
    with pytest.raises(AssertionError):
        assert_same((2e-9,), (0.0,), rtol=1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def pool_report():
    return _small_report(workers=2)


@pytest.mark.slow
def test_a_small_report_on_two_workers_equals_the_serial_one(pool_report):
    serial = _small_report(workers=1)
    assert [c.error for c in serial.controllers] == [None, None]
    for c in serial.controllers:        # the graph had every kind of job in it
        assert c.verification.runs and c.envelope.points and c.performance.samples == 2
        assert c.output_feedback is not None and c.kalman is not None
        assert {r.fidelity for r in c.output_feedback.runs} == {"linear", "averaged"}
    assert serial.sensors is not None and serial.sensors == pool_report.sensors
    assert_same(serial, pool_report)


@pytest.mark.slow
def test_the_same_report_on_a_local_dask_cluster_equals_the_pool_one(pool_report):
    distributed = pytest.importorskip("distributed")
    import dask

    # Dask's nanny pins OpenBLAS/MKL/OMP to one thread in its workers by default; a BLAS product on
    # another thread count rounds differently in the last bit (the MPC's condensed matrices), so the
    # workers get this process's BLAS settings: same machine, same library, same threads, same bits
    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()
               if not k.endswith("_NUM_THREADS")}
    environ.update({k: os.environ[k] for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
                    if k in os.environ})
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=None) as cluster:
        on_cluster = _small_report(scheduler=cluster.scheduler_address)
    # every verdict, count and name exactly; the floats to 1e-6: a Dask worker is a fresh process whose
    # BLAS may split a product over other threads than a forked pool worker's, and a last-bit difference
    # in the MPC's matrices grows through a closed-loop run and OSQP's iterations to the solver's own
    # tolerance (measured in CI: 2e-11 of a performance percentile with the newest releases, 1.7e-8 of an
    # MPC final error with the lower bounds), which the report's printed digits never show; and a value
    # that is round-off about zero (CI: a percentile of 1.02e-13 against 9.93e-14 with the lower bounds)
    # has no relative digits, so floats also agree to 1e-9 absolutely, in the report's units (R, degrees,
    # beats, fractions), three orders below anything the report prints as non-zero
    assert_same(on_cluster, pool_report, rtol=1e-6, atol=1e-9)


def test_verify_on_two_workers_equals_verify_serial_run_by_run():
    from mavctl.controllers import design_for
    from mavctl.verify import verify

    c = design_for("fruit_fly", "lqr")
    scenarios = [s for s in _scenarios() if s.name in ("mode2_pitch_oscillation", "gust_side")]
    fids = ("linear", "averaged", "resolved")
    serial = verify(c, scenarios, fids, margins=False, workers=1)
    pool = verify(c, scenarios, fids, margins=False, workers=2)
    assert [(r.scenario, r.fidelity) for r in serial.runs] == [(r.scenario, r.fidelity) for r in pool.runs]
    for a, b in zip(serial.runs, pool.runs):
        for name in ("t", "x", "x_mean", "u", "u_command", "wind", "reference", "saturated"):
            assert np.array_equal(getattr(a.run, name), getattr(b.run, name), equal_nan=True), (a.scenario, name)
        assert_same(a.metrics, b.metrics) and (a.passed, a.failures) == (b.passed, b.failures)
    assert len(serial.fidelity_comparison) == 2          # the resolved hover baseline ran as a job too
    assert_same(serial.fidelity_comparison, pool.fidelity_comparison)


def test_a_law_behind_actuators_on_the_estimate_is_rebuilt_from_a_picklable_source():
    from mavctl.actuators import WithActuators, parse_actuators
    from mavctl.controllers import design_for
    from mavctl.output_feedback import output_feedback
    from mavctl.sensors import load_sensors
    from mavctl.sources import LawSource, LoopSource

    c = design_for("fruit_fly", "lqr")
    actuators = parse_actuators({"schema": 1, "actuators": {"stroke_offset": {"bandwidth_per_beat": 0.5}}})
    law = output_feedback(WithActuators(c, actuators), load_sensors(None), seed=7)
    source = LawSource.of(law)
    assert source is not None
    copy = pickle.loads(pickle.dumps(source))   # it travels to a worker by pickle
    assert (copy.actuators, source.sensors, source.seed) == (actuators, load_sensors(None), 7)
    assert LoopSource.of(law) is None           # a wrapped law is not its controller: no loop source for it
    rebuilt, plant = copy._build()
    from mavctl.closed_loop import simulate

    gust = next(s for s in _scenarios() if s.name == "gust_side")
    a, b = simulate(law, gust, "linear", plant=c.plant), simulate(rebuilt, gust, "linear", plant=plant)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert rebuilt.name == law.name


def test_a_law_without_a_spec_has_no_source_and_verify_runs_it_here():
    from mavctl.controllers import Controller, design_for
    from mavctl.sources import LawSource
    from mavctl.verify import verify

    lqr = design_for("fruit_fly", "lqr")
    mine = Controller.from_gain(lqr.plant, lqr.K, dt=lqr.dt)
    assert LawSource.of(mine) is None
    scenario = [s for s in _scenarios() if s.name == "step_x"]
    here = verify(mine, scenario, ("linear",), margins=False, workers=2)   # no source: in this process
    assert np.array_equal(here.runs[0].run.x, verify(mine, scenario, ("linear",), margins=False).runs[0].run.x)


def _pid(_x: int) -> int:
    return os.getpid()


def test_a_persistent_pool_serves_several_calls_and_nested_with_blocks_keep_it_open():
    with Executor(workers=2, progress=False) as ex:
        first = set(ex.map(_pid, range(8)))
        with ex:                                    # e.g. verify() given this executor
            jobs = [ex.submit(_pid, i) for i in range(8)]
        second = {j.result() for j in jobs}         # still open after the inner block
        assert os.getpid() not in first | second
        assert len(first | second) <= 2             # the same two worker processes
    assert ex._open == []                           # closed by the outer block


def test_a_graph_counts_its_jobs_and_a_serial_job_runs_when_collected():
    ran = []
    graph = JobGraph(Executor(workers=1), progress=False)
    job = graph.here(lambda: ran.append(1) or 5)
    other = graph.submit(_pid, 0)
    assert (graph.total, graph.finished, ran) == (2, 0, [])
    assert job.result() == 5 and other.result() == os.getpid() and job.result() == 5
    assert (graph.finished, ran) == (2, [1])


def test_envelope_on_two_workers_equals_serial():
    from mavctl.controllers import design_for
    from mavctl.envelope import envelope

    c = design_for("fruit_fly", "lqr")
    kw = dict(families=("gust",), directions=("+x", "-z"), tolerance=0.1)
    assert envelope(c, workers=1, **kw) == envelope(c, workers=2, **kw)


# -- bad input: one error each, before any compute ---------------------------------------------

@pytest.mark.parametrize("kw, match", [
    ({"sensors": "/no/such/sensors.toml"}, "no such file"),
    ({"actuators": "/no/such/actuators.toml"}, "no such file"),
    ({"fidelities": ("linear", "exact")}, "fidelity 'exact' is not known"),
    ({"fidelities": ()}, r"fidelity '\(none\)' is not known"),
])
def test_bad_report_inputs_are_refused_before_any_compute(kw, match, monkeypatch):
    import mavctl.evidence as evidence

    monkeypatch.setattr(evidence, "build_plant", lambda *a, **k: pytest.fail("computed before the check"))
    with pytest.raises(MavctlError, match=match):
        evidence.gather("fruit_fly", specs=["lqr"], **kw)


def test_a_bad_sensor_table_is_one_error_naming_the_key(tmp_path):
    from mavctl.evidence import gather

    bad = tmp_path / "sensors.toml"
    bad.write_text("schema = 1\n[sensors]\nname = 3\n")
    with pytest.raises(MavctlError, match="sensors") as info:
        gather("fruit_fly", specs=["lqr"], sensors=bad)
    assert "\n" not in str(info.value)


def test_the_cli_refuses_a_bad_sensor_file_with_exit_2(capsys):
    from mavctl.cli import main

    assert main(["report", "fruit_fly", "--sensors", "/no/such.toml", "-o", "/tmp/never.pdf"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no such file" in err and "\n" not in err


def test_bad_worker_counts_are_refused_by_the_report():
    from mavctl.evidence import gather

    with pytest.raises(ArgumentError, match="workers must be a whole number"):
        gather("fruit_fly", specs=["lqr"], workers=0)


# -- early exit in the envelope's survival runs ----------------------------------------------

def _gust_with(**criteria):
    from mavctl.scenario_kinds import Scaled

    gust = next(s for s in _scenarios() if s.name == "gust_side")
    return dataclasses.replace(gust, criteria=dataclasses.replace(gust.criteria, **criteria)), Scaled


@pytest.mark.parametrize("size_U, criteria, failing", [
    (0.1, {}, None),                                             # passes: the whole run, the same verdict
    (0.1, {"attitude_limit": math.radians(0.2)}, "attitude_limit"),
    (0.45, {"input_excess": 0.0, "attitude_limit": math.radians(89)}, "input_excess"),
    (8.0, {}, "diverged"),
])
def test_an_early_exit_run_has_the_full_runs_verdict(size_U, criteria, failing):
    from mavctl.closed_loop import simulate
    from mavctl.controllers import design_for
    from mavctl.envelope import survives
    from mavctl.metrics import compute_metrics, verdict

    c = design_for("fruit_fly", "lqr")
    template, Scaled = _gust_with(**criteria)
    scenario = dataclasses.replace(template, speed=Scaled(size_U, "U"))
    run = simulate(c, scenario, "linear", c.plant)
    failures = [f.criterion for f in verdict(compute_metrics(run, c.plant), run).failures]
    assert (failing is None and not failures) or failing in failures     # the point fails the criterion named
    full = survives(c, scenario, "linear", c.plant)
    early = survives(c, scenario, "linear", c.plant, early_exit=True)
    assert full == (not failures, failures[0] if failures else None)
    assert early[0] == full[0]
    if failing in ("attitude_limit", "input_excess"):
        assert early[1] is None                                   # it did stop early (named by the full run)


def test_an_envelope_searched_with_early_exit_equals_the_full_search():
    from mavctl.controllers import design_for
    from mavctl.envelope import envelope

    c = design_for("fruit_fly", "lqr")
    template, _ = _gust_with(attitude_limit=math.radians(2.0))   # failures by attitude: early exits happen
    kw = dict(families=("gust",), directions=("+x", "+y"), scenarios=[template], tolerance=0.05)
    full, early = envelope(c, search="bisect", **kw), envelope(c, early_exit=True, search="bisect", **kw)
    assert {p.criterion for p in full.points} == {"attitude_limit"}
    assert early == full
    # the guided search (the default): a stopped run has no ratios to guide by, so it probes
    # elsewhere, and finds the same boundary to the search's tolerance, failing by the same criterion
    guided_early = envelope(c, early_exit=True, **kw)
    for g, f in zip(guided_early.points, full.points):
        assert g.criterion == f.criterion and abs(g.speed_U - f.speed_U) <= 0.05 * max(g.speed_U, f.speed_U)
