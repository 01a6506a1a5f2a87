"""Reference trajectories (issue 16 part 4): the ``trajectory`` scenario kind, its tracking
metrics and criteria, and the MPC/NMPC preview of the future reference.

What is asserted: the sampled reference is the path and its velocity feed-forward the path's
derivative (finite differences), the minimum-jerk transfer starts and ends at rest, every bad
trajectory table gets one line naming the key, each tracking criterion fails a run that exceeds
it (named), the lag of a shifted signal is the shift, preview lowers the tracking error of MPC
and NMPC (MPC without preview is the LQR), and the circle's tracking error at the linear
fidelity is the bound from the closed loop's sensitivity.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from mavctl.closed_loop import simulate
from mavctl.controllers import design
from mavctl.controllers.base import Controller
from mavctl.controllers.spec import parse_spec
from mavctl.errors import ArgumentError, SpecFileError
from mavctl.metrics import compute_metrics, tracking_lag, verdict
from mavctl.scenarios import TrajectoryScenario, load_scenarios, parse_scenarios
from mavctl.signals import STATE_INDEX

from conftest import ROOT

I = STATE_INDEX
POS = [I["x"], I["y"], I["z"]]
VEL = [I["u"], I["v"], I["w"]]


def trajectory(beats=300, start_beat=0, criteria=None, **table):
    entry = {"name": "t", "kind": "trajectory", "beats": beats, "start_beat": start_beat, "trajectory": table}
    if criteria:
        entry["criteria"] = criteria
    return parse_scenarios({"scenario": [entry]}, "<trajectory>")[0]


def circle(radius=1.0, period=300, plane="xy", **kw):
    return trajectory(path="circle", radius={"value": radius, "unit": "R"},
                      period={"value": period, "unit": "beats"}, plane=plane, **kw)


@pytest.fixture(scope="module")
def fly(plants):
    return plants("fruit_fly")


@pytest.fixture(scope="module")
def laws(fly):
    return {name: design(fly, name) for name in ("lqr", "mpc", "nmpc")}


# -- the reference -------------------------------------------------------------------------

@pytest.mark.parametrize("table", [
    dict(path="circle", radius={"value": 1.0, "unit": "R"}, period={"value": 200, "unit": "beats"}),
    dict(path="circle", radius={"value": 2.0, "unit": "mm"}, period={"value": 0.9, "unit": "s"}, plane="xz"),
    dict(path="figure_eight", size={"value": 1.5, "unit": "R"}, period={"value": 300, "unit": "beats"}),
    dict(path="transfer", to=[2.0, -1.0, 0.5], duration={"value": 120, "unit": "beats"}),
    dict(path="waypoints", points=[[0, 0, 0, 0], [60, 1, 0, 0], [150, 1, 1, 0.5, 90]]),
    dict(path="waypoints", points=[[0, 0, 0, 0], [60, 1, 0, 0]], interpolation="linear"),
])
def test_velocity_feed_forward_is_the_derivative_of_the_sampled_path(fly, table):
    s = trajectory(beats=400, start_beat=5, **table)
    v = fly.vehicle
    refs = np.array([s.reference(v, k) for k in range(401)])
    dt = 1.0 / v.flap_frequency
    # central differences of the world position against the (heading-frame) body velocity at ψ_ref
    dp = (refs[2:, POS] - refs[:-2, POS]) / (2 * dt)
    psi = refs[1:-1, I["psi_b"]]
    c, sn = np.cos(psi), np.sin(psi)
    vel = refs[1:-1][:, VEL]
    world = np.stack([c * vel[:, 0] - sn * vel[:, 1], sn * vel[:, 0] + c * vel[:, 1], vel[:, 2]], axis=1)
    smooth = table.get("interpolation") != "linear"
    inner = slice(6, None)                     # from the start on (the start itself is a corner)
    scale = np.abs(world).max()
    assert scale > 0
    if smooth:   # second-order differences of a smooth path: within 0.3% of the peak speed
        assert np.max(np.abs(dp[inner] - world[inner])) <= 3e-3 * scale
    else:        # piecewise linear: exact but at the beats next to a corner
        off = np.abs(dp - world).max(axis=1) > 1e-9 * scale
        assert off.sum() <= 2 * len(table["points"])
    assert np.all(refs[:6, POS] == refs[0, POS])  # held at the start before start_beat


def test_the_transfer_is_min_jerk_from_rest_to_rest_and_holds_the_end(fly):
    s = trajectory(beats=300, start_beat=10, path="transfer", to=[2.0, 0.0, 0.0], duration={"value": 100, "unit": "beats"})
    R = fly.vehicle.wing_length
    x = np.array([s.reference(fly.vehicle, k)[I["x"]] for k in range(301)]) / R
    u = np.array([s.reference(fly.vehicle, k)[I["u"]] for k in range(301)])
    assert x[10] == 0 and x[110] == pytest.approx(2.0) and np.all(x[110:] == x[110])
    assert x[60] == pytest.approx(1.0)                           # symmetric: halfway at half time
    assert u[10] == 0 and u[110] == 0 and np.all(np.diff(x) >= 0)
    # peak speed of 10σ³ − 15σ⁴ + 6σ⁵ is 15/8 × the mean speed, at σ = ½
    assert u.max() == pytest.approx(15 / 8 * 2 * R / (100 / fly.vehicle.flap_frequency), rel=1e-12)


def test_waypoints_pass_each_point_at_its_time_and_the_vehicle_starts_at_the_first(fly):
    s = trajectory(beats=200, start_beat=0, path="waypoints", length_unit="m", time_unit="beats",
                   points=[[10, 0.001, 0, 0], [50, 0.002, 0.001, 0, 45], [90, 0.002, 0.002, 0.001]])
    refs = {k: s.reference(fly.vehicle, k) for k in (0, 10, 50, 90, 150)}
    assert refs[0][POS] == pytest.approx([0.001, 0, 0]) and refs[10][POS] == pytest.approx([0.001, 0, 0])
    assert refs[50][POS] == pytest.approx([0.002, 0.001, 0]) and refs[50][I["psi_b"]] == pytest.approx(math.radians(45))
    assert refs[150][POS] == pytest.approx([0.002, 0.002, 0.001]) and refs[150][I["psi_b"]] == 0
    assert s.initial_state(fly)[POS] == pytest.approx([0.001, 0, 0])


def test_the_circle_starts_at_the_hover_point_and_keeps_its_radius(fly):
    s = circle(radius=1.0, period=100)
    R = fly.vehicle.wing_length
    p = np.array([s.reference(fly.vehicle, k)[POS] for k in range(201)]) / R
    assert p[0] == pytest.approx([0, 0, 0], abs=1e-15)
    assert np.linalg.norm(p - [0, 1, 0], axis=1) == pytest.approx(np.ones(201))
    assert p[50] == pytest.approx([0, 2, 0], abs=1e-12)


# -- bad tables ----------------------------------------------------------------------------

BAD = {
    "unknown path": (dict(path="spiral"), "trajectory.path: 'spiral' is not allowed"),
    "no table": (None, "expected a [trajectory] table"),
    "missing period": (dict(path="circle", radius={"value": 1, "unit": "R"}), "trajectory.period: missing"),
    "negative radius": (dict(path="circle", radius={"value": -1, "unit": "R"}, period={"value": 100, "unit": "beats"}),
                        "trajectory.radius: -1 R must be > 0"),
    "negative period": (dict(path="figure_eight", size={"value": 1, "unit": "R"}, period={"value": -5, "unit": "beats"}),
                        "trajectory.period: -5 beats must be > 0"),
    "bad unit": (dict(path="circle", radius={"value": 1, "unit": "furlong"}, period={"value": 100, "unit": "beats"}),
                 "unit 'furlong' is not allowed here: a length"),
    "period in metres": (dict(path="circle", radius={"value": 1, "unit": "R"}, period={"value": 1, "unit": "m"}),
                         "unit 'm' is not allowed here: a period"),
    "unknown key": (dict(path="transfer", to=[1, 0, 0], duration={"value": 50, "unit": "beats"}, radius=3),
                    "trajectory.radius: unknown key for path 'transfer'"),
    "too few waypoints": (dict(path="waypoints", points=[[0, 0, 0, 0]]), "at least 2 waypoints"),
    "non-increasing times": (dict(path="waypoints", points=[[0, 0, 0, 0], [50, 1, 0, 0], [50, 2, 0, 0]]),
                             "points[2]: time 50 beats is not after the previous waypoint's"),
    "negative time": (dict(path="waypoints", points=[[-1, 0, 0, 0], [50, 1, 0, 0]]), "is negative"),
    "short waypoint": (dict(path="waypoints", points=[[0, 0, 0], [50, 1, 0, 0]]), "points[0]: expected 4 or 5"),
    "far waypoint": (dict(path="waypoints", points=[[0, 0, 0, 0], [1e7, 2e4, 0, 0]]), "out of reach: at most 10000 R"),
    "too fast": (dict(path="waypoints", points=[[0, 0, 0, 0], [2, 5, 0, 0]]), "out of reach (at most 0.5 R per wingbeat"),
    "fast circle": (dict(path="circle", radius={"value": 10, "unit": "R"}, period={"value": 20, "unit": "beats"}),
                    "out of reach"),
    "transfer that stays": (dict(path="transfer", to=[0, 0, 0], duration={"value": 50, "unit": "beats"}),
                            "a transfer must move"),
    "bad time unit": (dict(path="waypoints", time_unit="days", points=[[0, 0, 0, 0], [50, 1, 0, 0]]),
                      "time_unit: 'days' is not allowed"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_trajectory_tables_get_one_line_naming_the_key(case):
    table, needle = BAD[case]
    entry = {"name": "t", "kind": "trajectory", "beats": 300}
    if table is not None:
        entry["trajectory"] = table
    with pytest.raises(SpecFileError) as err:
        parse_scenarios({"scenario": [entry]}, "traj.toml")
    msg = str(err.value)
    assert msg.startswith("traj.toml: scenario 't'") and "\n" not in msg and needle in msg, msg


def test_a_trajectory_table_on_another_kind_and_a_late_scoring_start_are_refused():
    with pytest.raises(SpecFileError, match="only a 'trajectory' scenario takes a trajectory table"):
        parse_scenarios({"scenario": [{"name": "s", "kind": "position_step", "axis": "x",
                                       "distance": {"value": 1, "unit": "R"}, "beats": 50,
                                       "trajectory": {"path": "circle"}}]})
    with pytest.raises(SpecFileError, match="score_from_beat: 400 is not before the end of the run"):
        parse_scenarios({"scenario": [{"name": "s", "kind": "trajectory", "beats": 300, "score_from_beat": 400,
                                       "trajectory": {"path": "transfer", "to": [1, 0, 0],
                                                      "duration": {"value": 50, "unit": "beats"}}}]})


def test_a_path_in_seconds_out_of_reach_for_the_vehicle_is_refused_when_the_run_starts(fly, laws):
    s = trajectory(path="circle", radius={"value": 0.5, "unit": "m"}, period={"value": 1, "unit": "s"})
    with pytest.raises(Exception, match="out of reach"):
        simulate(laws["lqr"], s, "linear")


def test_the_example_file_loads():
    names = [s.name for s in load_scenarios("scenarios/trajectories.toml")]
    assert names == ["circle_vertical", "figure_eight", "transfer_2R", "box"]


# -- metrics and criteria ------------------------------------------------------------------

def test_the_lag_of_a_delayed_signal_is_its_delay():
    k = np.arange(400)
    ref = np.stack([np.sin(2 * np.pi * k / 100), 1 - np.cos(2 * np.pi * k / 100), 0 * k], axis=1)
    for delay in (0.0, 3.0, 7.4, -2.5):
        resp = np.stack([np.sin(2 * np.pi * (k - delay) / 100), 1 - np.cos(2 * np.pi * (k - delay) / 100), 0 * k], 1)
        assert tracking_lag(ref, resp) == pytest.approx(delay, abs=0.05)
    assert tracking_lag(np.zeros((50, 3)), np.zeros((50, 3))) == 0.0


@pytest.mark.parametrize("criterion,metric", [("max_rms_tracking_error", "rms_tracking_error_R"),
                                              ("max_peak_tracking_error", "peak_tracking_error_R")])
def test_each_tracking_criterion_fails_a_run_beyond_it_by_name(fly, laws, criterion, metric):
    loose, tight = circle(), circle(criteria={criterion: 1e-3})
    run = simulate(laws["lqr"], loose, "linear")
    m = compute_metrics(run, fly)
    assert verdict(m, run).passed
    value = getattr(m, metric)
    assert 1e-3 < value < 0.5
    run_t = simulate(laws["lqr"], tight, "linear")
    failures = [f for f in verdict(compute_metrics(run_t, fly), run_t).failures if f.criterion == criterion]
    assert len(failures) == 1 and failures[0].value == pytest.approx(value) and failures[0].unit == "R"
    assert criterion in failures[0].message
    d = m.to_dict()
    assert d[metric] == value and d["units"][metric] == "R" and d["units"]["tracking_lag_beats"] == "wingbeats"
    assert m.rms_tracking_error == pytest.approx(m.rms_tracking_error_R * fly.vehicle.wing_length)
    assert m.tracking_lag == pytest.approx(m.tracking_lag_beats * fly.dt)


def test_other_kinds_have_no_tracking_metrics(fly, laws):
    step = next(s for s in load_scenarios() if s.name == "step_x")
    m = compute_metrics(simulate(laws["lqr"], step, "linear"), fly)
    assert m.rms_tracking_error is None and m.tracking_lag_beats is None
    assert step.criteria.max_rms_tracking_error is None and step.criteria.max_peak_tracking_error is None
    assert "max_rms_tracking_error" not in step.criteria.checked() and circle().criteria.max_rms_tracking_error == 0.5


# -- preview -------------------------------------------------------------------------------

def rms(law, scenario, fly):
    return compute_metrics(simulate(law, scenario, "linear"), fly).rms_tracking_error_R


def test_mpc_preview_tracks_better_than_without_and_than_lqr_and_without_it_is_the_lqr(fly, laws):
    s = circle()
    mpc, lqr = laws["mpc"], laws["lqr"]
    assert mpc.preview_samples == mpc.qp.horizon and not hasattr(lqr, "preview_samples")
    with_preview = simulate(mpc, s, "linear")
    assert with_preview.fallbacks == {} and not with_preview.saturated.any()     # constraints inactive
    mpc.preview = False
    try:
        assert mpc.preview_samples == 0
        without = simulate(mpc, s, "linear")
    finally:
        mpc.preview = True
    by_lqr = simulate(lqr, s, "linear")
    e = {name: compute_metrics(r, fly).rms_tracking_error_R for name, r in
         (("preview", with_preview), ("current", without), ("lqr", by_lqr))}
    assert e["preview"] < 0.5 * e["current"] and e["preview"] < 0.5 * e["lqr"], e
    # without preview and with the constraints inactive the MPC (solved tightly) is its LQR, sample by
    # sample on the same states
    data = tomllib.loads((ROOT / "controllers" / "mpc.toml").read_text())
    tight = design(fly, parse_spec({**data, "mpc": {**data["mpc"], "tolerance": 1e-10}}, path="<tight mpc>"))
    tight.preview = False
    current = simulate(tight, s, "linear")
    gain = Controller.from_gain(fly, tight.K, dt=tight.dt)
    half = 0.5 * (fly.limits.upper - fly.limits.lower)         # OSQP's 1e-10 is of the scaled input u / half
    for k in range(s.beats):
        u = gain.step(current.x[k], current.reference[k])
        assert np.linalg.norm(current.u_command[k] - u) <= 1e-6 * np.linalg.norm(u) + 1e-7 * half.max(), k


def test_nmpc_preview_tracks_better_than_without(fly, laws):
    s = circle(period=200, beats=120)
    nmpc = laws["nmpc"]
    assert nmpc.preview_samples == nmpc.horizon
    a = rms(nmpc, s, fly)
    nmpc.preview = False
    try:
        b = rms(nmpc, s, fly)
    finally:
        nmpc.preview = True
    assert a < 0.5 * b, (a, b)


class PreviewSpy:
    """A user's law that asks for 4 reference samples ahead and records them."""

    name, dt, preview_samples = "spy", None, 4

    def __init__(self, plant):
        self.inputs, self.plant, self.seen = plant.inputs, plant, []

    def reset(self):
        self.seen = []

    def step(self, x, reference=None, *, preview=None):
        self.seen.append((np.array(reference), np.array(preview)))
        return np.zeros(len(self.inputs))


class FourMembers:
    """A user's 4-member ControlLaw: no preview, unchanged."""

    name, dt = "plain", None

    def __init__(self, plant):
        self.inputs, self.plant = plant.inputs, plant

    def reset(self):
        pass

    def step(self, x, reference=None):
        return np.zeros(len(self.inputs))


def test_simulate_passes_the_next_reference_samples_only_to_a_law_that_asks(fly):
    s = circle(beats=20, period=100)
    spy = PreviewSpy(fly)
    run = simulate(spy, s, "linear")
    assert len(spy.seen) == 20
    for k, (ref, ahead) in enumerate(spy.seen):
        assert np.array_equal(ref, run.reference[k]) and ahead.shape == (4, 12)
        assert np.array_equal(ahead, [s.reference(fly.vehicle, k + j) for j in range(1, 5)])   # beyond the run too
    assert not simulate(FourMembers(fly), s, "linear").diverged


# -- acceptance: the slow circle against the closed loop's sensitivity ----------------------

def test_slow_circle_error_at_the_linear_fidelity_is_within_the_sensitivity_bound(fly, laws):
    """Bound on the tracking error of a slow circle from the closed loop's frequency response.

    Derivation.  The discrete LQR with integral action on the design plant (A, B, one wingbeat
    T) closes z⁺ = A_cl z + B_r r on z = (x, ξ), with u = −K_x (x − r) − K_ξ ξ and
    ξ⁺ = ξ + T C_p (x − r):  A_cl = [[A − B K_x, −B K_ξ], [T C_p, I]],  B_r = [[B K_x], [−T C_p]].
    The tracking error e = C_p (x − r) is then e = S(z) r with the sensitivity (reference to
    tracking error) S(z) = [C_p 0] (zI − A_cl)⁻¹ B_r − C_p.  The circle's reference is
    r_k = r_c + Re(r̂ e^{jωkT}) with r_c = (0, ρ, 0) in position, a constant that integral action
    removes (S(1) r_c = 0), and the phasor r̂ = ρ (x: −j, y: −1, u: ω, v: −jω) (position and the
    velocity feed-forward), ω = 2π / period.  Once the transient of the start has decayed the
    error is e_k = Re(S(e^{jωT}) r̂ e^{jωkT}), so ‖e_k‖ ≤ ‖S(e^{jωT}) r̂‖ (‖Re(w e^{jθ})‖ ≤ ‖w‖
    for a complex vector w): the bound, computed here from the closed-loop state space.  For
    ω well below the closed loop's bandwidth |S| is small.  The run's peak error over the
    second lap must be below the bound (to 1%); and since e_k traces an ellipse whose mean square
    over a lap is ‖w‖²/2, its RMS must be the bound ÷ √2 (to 2%): the bound is the error, not loose.
    """
    lqr = laws["lqr"]
    period, radius = 300, 1.0
    s = trajectory(beats=2 * period, start_beat=0, path="circle", radius={"value": radius, "unit": "R"},
                   period={"value": period, "unit": "beats"})
    s = TrajectoryScenario(name=s.name, beats=s.beats, path=s.path, start_beat=0, score_from_beat=period,
                           criteria=s.criteria)
    T = lqr.sample_time
    sysd = fly.discrete(dt=T)
    A, B = np.asarray(sysd.A), np.asarray(sysd.B)
    K = np.asarray(lqr.K)
    Kx, Kxi = K[:, :12], K[:, 12:]
    Cp = np.zeros((3, 12))
    Cp[[0, 1, 2], POS] = 1.0
    Acl = np.block([[A - B @ Kx, -B @ Kxi], [T * Cp, np.eye(3)]])
    Br = np.vstack([B @ Kx, -T * Cp])
    assert np.max(np.abs(np.linalg.eigvals(Acl))) < 1

    def S(zeta):
        return np.hstack([Cp, np.zeros((3, 3))]) @ np.linalg.solve(zeta * np.eye(15) - Acl, Br) - Cp

    assert np.max(np.abs(S(1.0) @ np.eye(12)[:, POS])) < 1e-9          # integral action: no steady offset
    R, n = fly.vehicle.wing_length, fly.vehicle.flap_frequency
    w = 2 * np.pi / (period / n)                                       # [rad/s]
    rho = radius * R
    r_hat = np.zeros(12, complex)
    r_hat[I["x"]], r_hat[I["y"]], r_hat[I["u"]], r_hat[I["v"]] = -1j * rho, -rho, rho * w, -1j * rho * w
    bound = np.linalg.norm(S(np.exp(1j * w * T)) @ r_hat)
    run = simulate(lqr, s, "linear")
    m = compute_metrics(run, fly)
    assert m.peak_tracking_error <= 1.01 * bound, (m.peak_tracking_error / R, bound / R)
    assert m.rms_tracking_error == pytest.approx(bound / math.sqrt(2), rel=0.02), (m.rms_tracking_error / R, bound / R)
    assert bound < 0.2 * rho                                           # slow: well inside the bandwidth


@pytest.mark.parametrize("name", ["mpc", "nmpc"])
def test_a_bad_preview_is_refused_with_one_line(laws, name):
    law = laws[name]
    law.reset()
    x = np.zeros(12)
    with pytest.raises(ArgumentError, match=r"preview must have shape \(samples, 12\), got \(3, 5\)"):
        law.step(x, np.zeros(12), preview=np.zeros((3, 5)))
    bad = np.zeros((4, 12))
    bad[2, 0] = np.nan
    with pytest.raises(ArgumentError, match="preview reference u = nan is not finite"):
        law.step(x, np.zeros(12), preview=bad)
    law.reset()
    # a still preview is the held reference: the same input as without preview
    ref = np.zeros(12)
    ref[I["x"]] = 1e-4
    u_held = law.step(x, ref)
    law.reset()
    assert law.step(x, ref, preview=np.tile(ref, (3, 1))) == pytest.approx(u_held, rel=1e-6, abs=1e-12)
    law.reset()
