"""Controller synthesis (mavctl.controllers): LQR, pole placement, spec files, the common law, `mavctl design`.

Every assertion is an identity of the design or an acceptance point of the issue: the
Riccati equations and the LQR gain formula evaluated with the returned S, closed-loop
eigenvalues against eig(A − BK) of a design plant built here independently (matrix
exponential, integrators appended by hand), requested poles hit as multisets, the block
structure of per-axis gains, and errors that name what was wrong.  None compares with
stored output.  Each vehicle is built and trimmed once per module (~2 s each).
"""

from __future__ import annotations

import json
from pathlib import Path
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from mavctl.controllers import bundled_specs, design, load_spec
from mavctl.controllers.base import bryson_weights
from mavctl.controllers.lqr import lqr_gain

ROOT_SPECS = Path(__file__).resolve().parents[1] / "controllers"
from mavctl.controllers.pole_placement import target_poles
from mavctl.controllers.spec import parse_spec
from mavctl.errors import ArgumentError, NotStabilizableError, SpecFileError
from mavctl.linear import submatrix
from mavctl.modes import modal_analysis
from mavctl.signals import INPUTS, STATES

from conftest import SPECIES, run_cli

I = {s: k for k, s in enumerate(STATES)}
INTEGRAL_STATES = ["integral_x", "integral_y", "integral_z"]
TIMES = ("continuous", "discrete")

#: the decoupled axes of the per-axis specification: (input names, design states)
AXES = {
    "heave": (("stroke_amplitude",), ("w", "z", "integral_z")),
    "longitudinal": (("stroke_offset",), ("u", "q", "theta_b", "x", "integral_x")),
    "lateral": (("stroke_amplitude_differential", "split_cycle_differential"),
                ("v", "p", "r", "phi_b", "psi_b", "y", "integral_y")),
}

#: 12 distinct stable poles per wingbeat (conjugates are added by the spec parser) and 3 more
DIRECT = [[-0.10, 0.10], [-0.15, 0.05], [-0.20, 0.20], [-0.05, 0.0], [-0.07, 0.0], [-0.09, 0.0],
          [-0.12, 0.0], [-0.30, 0.0], [-0.50, 0.0]]
DIRECT_INTEGRAL = [[-0.06, 0.0], [-0.08, 0.0], [-0.11, 0.0]]


# -- helpers ----------------------------------------------------------------------------

def make_spec(**fields):
    return parse_spec({"name": "test", "type": "lqr", **fields}, "<test spec>")


def design_plant(plant, discrete, integral):
    """(A, B, dt) of the design model, built here: ZOH over one beat by one matrix exponential,
    integrators ξ̇ = (x, y, z) or ξ⁺ = ξ + dt·(x, y, z) appended by hand."""
    A, B = plant.A, plant.B
    n, m = B.shape
    dt = plant.dt if discrete else None
    if discrete:
        M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
        A, B = M[:n, :n], M[:n, n:]
    if integral:
        C = np.zeros((3, n))
        C[[0, 1, 2], [I["x"], I["y"], I["z"]]] = 1.0
        lower = [dt * C, np.eye(3)] if discrete else [C, np.zeros((3, 3))]
        A = np.block([[A, np.zeros((n, 3))], lower])
        B = np.vstack([B, np.zeros((3, m))])
    return A, B, dt


def assert_same_multiset(actual, expected, rel=1e-6):
    """Eigenvalues equal as multisets: the best one-to-one matching is within ``rel``."""
    actual = np.asarray(actual, dtype=complex)
    expected = np.asarray(expected, dtype=complex)
    assert actual.shape == expected.shape, f"{actual.size} values, expected {expected.size}"
    cost = np.abs(actual[:, None] - expected[None, :]) / np.abs(expected)[None, :]
    rows, cols = linear_sum_assignment(cost)
    worst = cost[rows, cols].max()
    assert worst <= rel, f"eigenvalues differ by {worst:.2e} (relative):\n{np.sort_complex(actual)}\n" \
                         f"vs\n{np.sort_complex(expected)}"


def per_wingbeat(eigenvalues, plant, discrete):
    """s/n of closed-loop eigenvalues (z-plane values mapped back by s = ln z / dt)."""
    ev = np.asarray(eigenvalues, dtype=complex)
    s = np.log(ev) / plant.dt if discrete else ev
    return s / plant.flap_frequency


def open_loop_modes(plant):
    """The paper's modes 1–6 of the design plant's A: number -> eigenvalue [1/s]."""
    out = {}
    for sub in ("longitudinal", "lateral"):
        for m in modal_analysis(submatrix(plant.A, sub), sub, plant.vehicle):
            out[m.number] = m.eigenvalue
    assert sorted(k for k in out if k is not None) == [1, 2, 3, 4, 5, 6]
    return out


# -- LQR ----------------------------------------------------------------------------------

@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
@pytest.mark.parametrize("time", TIMES)
@pytest.mark.parametrize("species", SPECIES)
def test_lqr_riccati_gain_and_closed_loop(plants, species, time, integral):
    p = plants(species)
    spec = make_spec(time=time, integral_action=integral)
    discrete = time == "discrete"
    A, B, dt = design_plant(p, discrete, integral)
    n = 15 if integral else 12
    assert A.shape == (n, n) and B.shape == (n, 4)
    Q, R = bryson_weights(p, spec)
    assert Q.shape == (n, n)
    res = lqr_gain(A, B, Q, R, dt)
    S, K = res.S, res.K
    assert res.riccati_residual() < 1e-9

    # independent check of the CARE / DARE and of the gain formula, in the Bryson-scaled
    # coordinates x = Tx·x̃, u = Tu·ũ where Q̃ = R̃ = I (SI entries span ~20 decades)
    Tx, Tu = np.diag(1 / np.sqrt(np.diag(Q))), np.diag(1 / np.sqrt(np.diag(R)))
    if discrete:
        G = R + B.T @ S @ B
        residual = A.T @ S @ A - S - A.T @ S @ B @ np.linalg.solve(G, B.T @ S @ A) + Q
        K_formula = np.linalg.solve(G, B.T @ S @ A)
    else:
        residual = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T @ S) + Q
        K_formula = np.linalg.solve(R, B.T @ S)
    S_scaled = Tx @ S @ Tx
    assert np.abs(Tx @ residual @ Tx).max() < 1e-8 * np.abs(S_scaled).max()
    K_scaled = np.linalg.inv(Tu) @ K @ Tx
    assert np.abs(np.linalg.inv(Tu) @ K_formula @ Tx - K_scaled).max() < 1e-9 * np.abs(K_scaled).max()
    # S is the (symmetric, positive definite) cost matrix
    assert np.abs(S_scaled - S_scaled.T).max() < 1e-9 * np.abs(S_scaled).max()
    assert np.linalg.eigvalsh(0.5 * (S_scaled + S_scaled.T)).min() > 0

    # the controller the spec designs: same gain, its eigenvalues are eig(A − BK), stable
    c = design(p, spec)
    assert c.kind == "lqr" and c.integral is integral
    assert c.K.shape == (4, n)
    assert c.states == list(STATES) + (INTEGRAL_STATES if integral else [])
    assert c.dt == (pytest.approx(1 / p.flap_frequency, rel=1e-12) if discrete else None)
    assert np.abs(np.linalg.inv(Tu) @ c.K @ Tx - K_scaled).max() < 1e-9 * np.abs(K_scaled).max()
    cl = np.linalg.eigvals(A - B @ c.K)
    assert_same_multiset(c.closed_loop_eigenvalues, cl)
    assert_same_multiset(res.eigenvalues, cl)
    assert c.stable and res.stable
    if discrete:
        assert np.abs(cl).max() < 1
    else:
        assert cl.real.max() < 0


# -- pole placement -------------------------------------------------------------------------

def _direct_cases():
    for species in SPECIES:
        for time in TIMES:
            for integral in (False, True):
                yield pytest.param(species, time, integral,
                                   id=f"{species}-{time}-{'integral' if integral else 'plain'}")


@pytest.mark.parametrize("species, time, integral", list(_direct_cases()))
def test_pole_placement_direct_targets(plants, species, time, integral):
    p = plants(species)
    values = DIRECT + (DIRECT_INTEGRAL if integral else [])
    spec = make_spec(type="pole_placement", time=time, integral_action=integral,
                     poles={"placement": "direct", "values": values})
    c = design(p, spec)
    discrete = time == "discrete"
    A, B, _dt = design_plant(p, discrete, integral)
    s = [complex(*v) for v in values]
    s = np.array(s + [z.conjugate() for z in s if z.imag != 0]) * p.flap_frequency
    targets = np.exp(s * p.dt) if discrete else s
    assert len(targets) == (15 if integral else 12)
    assert_same_multiset(np.linalg.eigvals(A - B @ c.K), targets)
    assert_same_multiset(c.closed_loop_eigenvalues, targets)
    assert c.stable


def axis_spec(time, integral, **axes):
    poles = {"heave": {"damping_ratio": 0.7, "natural_frequency": 0.1},
             "longitudinal": {"damping_ratio": 0.6}, "lateral": {"damping_ratio": 0.8}}
    for k, v in axes.items():
        poles[k] = v
    return make_spec(type="pole_placement", time=time, integral_action=integral, poles=poles)


@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
@pytest.mark.parametrize("time", TIMES)
@pytest.mark.parametrize("species", SPECIES)
def test_pole_placement_specification_hits_targets(plants, species, time, integral):
    p = plants(species)
    spec = axis_spec(time, integral)
    c = design(p, spec)
    discrete = time == "discrete"
    A, B, _dt = design_plant(p, discrete, integral)
    _s, targets = target_poles(p, spec)
    assert len(targets) == (15 if integral else 12)
    assert_same_multiset(np.linalg.eigvals(A - B @ c.K), targets)
    assert c.stable


@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
@pytest.mark.parametrize("time", TIMES)
@pytest.mark.parametrize("species", SPECIES)
def test_pole_placement_specification_replaces_oscillations(plants, species, time, integral):
    """Each axis's closed loop has one damped pair at the requested ζ: modes 2 and 5 at their
    open-loop |λ| (the default), heave at the requested ω_n; the unstable modes are gone."""
    p = plants(species)
    c = design(p, axis_spec(time, integral))
    discrete = time == "discrete"
    A, B, _dt = design_plant(p, discrete, integral)
    Acl = A - B @ c.K
    names = c.states
    ol = open_loop_modes(p)
    n = p.flap_frequency
    expected = {"heave": (0.7, 0.1), "longitudinal": (0.6, abs(ol[2]) / n), "lateral": (0.8, abs(ol[5]) / n)}
    for axis, (zeta, omega) in expected.items():
        idx = [names.index(s) for s in AXES[axis][1] if s in names]
        s = per_wingbeat(np.linalg.eigvals(Acl[np.ix_(idx, idx)]), p, discrete)
        pairs = s[s.imag > 1e-9 * np.abs(s).max()]
        assert len(pairs) == 1, f"{axis}: {s}"
        assert abs(pairs[0]) == pytest.approx(omega, rel=1e-6)
        assert -pairs[0].real / abs(pairs[0]) == pytest.approx(zeta, rel=1e-6)
    s_all = per_wingbeat(np.linalg.eigvals(Acl), p, discrete)
    assert s_all.real.max() < 0
    assert ol[2].real > 0 and ol[5].real > 0  # they were unstable open loop


@pytest.mark.parametrize("time", TIMES)
@pytest.mark.parametrize("species", SPECIES)
def test_pole_placement_specification_keeps_subsidences(plants, species, time):
    """Modes 1, 4, 6 stay where they are, unless slower than ρ³ × position_frequency
    (then they go there, to stay distinct from the position poles): the documented rule."""
    p = plants(species)
    discrete = time == "discrete"
    spec = axis_spec(time, True)
    c = design(p, spec)
    ol = open_loop_modes(p)
    cl = np.asarray(c.closed_loop_eigenvalues)
    for k in (1, 4, 6):
        axis = spec.axis("longitudinal" if k == 1 else "lateral")
        floor = -axis.position_frequency * p.flap_frequency * axis.spread ** 3
        target = min(ol[k].real, floor)
        want = np.exp(target * p.dt) if discrete else target
        assert ol[k].imag == 0 and ol[k].real < 0
        assert np.min(np.abs(cl - want)) <= 1e-6 * abs(want), f"mode {k} ({ol[k] / p.flap_frequency:.4f}/beat) moved"


@pytest.mark.parametrize("time", TIMES)
def test_pole_placement_settling_time_sets_the_pair(plants, time):
    """settling_wingbeats T sets ω_n = 4/(ζ T): the pair decays as e^{−4 t/T}."""
    p = plants("hawkmoth")
    discrete = time == "discrete"
    spec = axis_spec(time, False, lateral={"damping_ratio": 0.8, "settling_wingbeats": 40.0})
    c = design(p, spec)
    A, B, _dt = design_plant(p, discrete, False)
    idx = [I[s] for s in AXES["lateral"][1] if s in I]
    s = per_wingbeat(np.linalg.eigvals((A - B @ c.K)[np.ix_(idx, idx)]), p, discrete)
    pair = s[s.imag > 1e-9][0]
    assert -pair.real == pytest.approx(4.0 / 40.0, rel=1e-6)
    assert -pair.real / abs(pair) == pytest.approx(0.8, rel=1e-6)


@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
@pytest.mark.parametrize("species", SPECIES)
def test_pole_placement_gain_is_block_diagonal(plants, species, integral):
    p = plants(species)
    c = design(p, axis_spec("discrete", integral))
    names = c.states
    assert tuple(c.inputs) == INPUTS
    for axis, (inputs, states) in AXES.items():
        for name in inputs:
            row = c.K[c.inputs.index(name)]
            inside = [names.index(s) for s in states if s in names]
            outside = [k for k in range(len(names)) if k not in inside]
            assert np.all(row[outside] == 0.0), f"{name} answers states outside the {axis} axis"
            assert np.any(row[inside] != 0.0)


def _direct(poles, integral=False, time="continuous"):
    return make_spec(type="pole_placement", time=time, integral_action=integral,
                     poles={"placement": "direct", "values": poles})


@pytest.mark.parametrize("time", TIMES)
def test_pole_multiplicity_above_input_count(plants, time):
    p = plants("fruit_fly")
    values = [[-0.1, 0.0]] * 5 + [[-0.2 - 0.01 * k, 0.0] for k in range(7)]
    with pytest.raises(ArgumentError) as err:
        design(p, _direct(values, time=time))
    msg = str(err.value)
    assert "-0.1" in msg and "per wingbeat" in msg  # named as the spec gives it
    assert "5 times" in msg and "4 independent inputs" in msg


def test_wrong_number_of_direct_poles(plants):
    p = plants("fruit_fly")
    with pytest.raises(ArgumentError, match=r"needs 12 poles .* gives 5"):
        design(p, _direct([[-0.1 - 0.01 * k, 0.0] for k in range(5)]))
    with pytest.raises(ArgumentError, match=r"needs 15 poles .* gives 12"):
        design(p, _direct(DIRECT, integral=True))


@pytest.mark.parametrize("bad", [[0.1, 0.0], [0.0, 0.2]], ids=["positive", "imaginary_axis"])
def test_unstable_requested_poles(plants, bad):
    p = plants("fruit_fly")
    values = [bad] + [[-0.1 - 0.01 * k, 0.0] for k in range(12 - (1 if bad[1] == 0 else 2))]
    with pytest.raises(ArgumentError, match="stable") as err:
        design(p, _direct(values))
    assert f"{complex(*bad):.4g}" in str(err.value)


def test_uncontrollable_plant_is_refused(plants):
    q = plants("fruit_fly", inputs=("stroke_amplitude",))
    assert not q.controllable
    with pytest.raises(NotStabilizableError) as err:
        design(q, axis_spec("discrete", False))
    msg = str(err.value)
    assert "stroke_amplitude" in msg and "mode 2" in msg and "mode 5" in msg
    with pytest.raises(NotStabilizableError) as err:
        design(q, make_spec())
    assert "mode 2" in str(err.value) and "mode 5" in str(err.value)


# -- spec files -------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["lqr", "pole_placement"])
def test_bundled_specs_load(name):
    assert name in bundled_specs()
    s = load_spec(name)
    assert s.type == name and s.name == name
    assert s.discrete and s.sample_wingbeats == 1 and s.integral_action
    assert s.path.endswith(f"{name}.toml")
    # the LQR family allows 15° (README, "Default criteria"); pole placement has the schema's 10°
    assert s.weights.attitude == pytest.approx(math.radians(10 if name == "pole_placement" else 15))
    if name == "pole_placement":
        assert s.poles.placement == "specification"
        assert s.axis("lateral").damping_ratio == 0.7


BASE = 'name = "bad"\ntype = "lqr"\n'
BAD_SPECS = {
    "unknown_key": (BASE + 'colour = "red"\n', ["colour", "allowed", "integral_action", "sample_wingbeats"]),
    "unknown_table_key": (BASE + '[poles.heave]\nzeta = 0.7\n', ["poles.heave.zeta", "damping_ratio"]),
    "wrong_type": (BASE + 'integral_action = "yes"\n', ["integral_action", "true or false"]),
    "wrong_type_number": (BASE + '[weights]\nvelocity = "fast"\n', ["weights.velocity", "number"]),
    "unknown_type": ('name = "bad"\ntype = "pid"\n', ["type", "'pid'", "lqr", "pole_placement", "mpc", "nmpc"]),
    "mpc_continuous": ('name = "bad"\ntype = "mpc"\ntime = "continuous"\n', ["time", "continuous", "discrete"]),
    "both_frequency_and_settling": (BASE + '[poles.lateral]\nnatural_frequency = 0.2\nsettling_wingbeats = 30\n',
                                    ["poles.lateral", "natural_frequency", "settling_wingbeats"]),
    "direct_without_values": (BASE + '[poles]\nplacement = "direct"\n', ["poles.values", "direct", "[re, im]"]),
    "malformed_values": (BASE + '[poles]\nplacement = "direct"\nvalues = [[-0.1, 0.1], [-0.2]]\n',
                         ["poles.values[1]", "[re, im]"]),
    "values_not_a_list": (BASE + '[poles]\nplacement = "direct"\nvalues = "fast"\n', ["poles.values", "list"]),
}


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_spec_file(tmp_path, case):
    text, needles = BAD_SPECS[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(SpecFileError) as err:
        load_spec(path)
    msg = str(err.value)
    assert str(path) in msg
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


def test_unknown_spec_name_lists_the_bundled_ones():
    with pytest.raises(SpecFileError, match="no_such_spec") as err:
        load_spec("no_such_spec")
    assert "lqr" in str(err.value) and "pole_placement" in str(err.value)


# -- the common law ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fly_lqr(plants):
    """The fruit fly's discrete LQR without and with integral action."""
    p = plants("fruit_fly")
    return design(p, make_spec(integral_action=False)), design(p, make_spec(integral_action=True))


def small_state(plant, rng, heading=0.0):
    """A random perturbation, small enough that the command stays inside the actuator range."""
    U, n, R = plant.vehicle.mean_flapping_speed, plant.flap_frequency, plant.vehicle.wing_length
    scale = np.array([U, U, U, n, n, n, 1, 1, 1, R, R, R]) * np.array([0.01] * 6 + [0.01] * 3 + [0.1] * 3)
    x = rng.standard_normal(12) * scale
    x[I["psi_b"]] = heading
    return x


def test_step_is_minus_K_times_error(fly_lqr):
    c, _ = fly_lqr
    rng = np.random.default_rng(0)
    x, ref = small_state(c.plant, rng), small_state(c.plant, rng)
    assert np.allclose(c.step(x), -c.K @ x, rtol=1e-12, atol=0)
    assert np.allclose(c.step(x, ref), -c.K @ (x - ref), rtol=1e-12, atol=1e-15)
    assert np.allclose(c.step(x, ref), c.step(x - ref), rtol=1e-12, atol=1e-15)


def test_heading_error_is_wrapped(fly_lqr):
    c, _ = fly_lqr
    x, ref = np.zeros(12), np.zeros(12)
    x[I["psi_b"]], ref[I["psi_b"]] = math.pi - 0.01, -math.pi + 0.01
    e = np.zeros(12)
    e[I["psi_b"]] = -0.02
    assert np.allclose(c.step(x, ref), -c.K @ e, rtol=1e-9)


@pytest.mark.parametrize("heading", [0.7, -2.5, math.pi])
@pytest.mark.parametrize("which", [0, 1], ids=["plain", "integral"])
def test_position_error_in_heading_frame(fly_lqr, heading, which):
    """At heading ψ a world-frame position error gives the input the rotated error gives at ψ = 0."""
    c = fly_lqr[which]
    rng = np.random.default_rng(1)
    x0 = small_state(c.plant, rng)                       # at heading 0: heading-frame error
    ex, ey = x0[I["x"]], x0[I["y"]]
    x1 = x0.copy()
    x1[I["psi_b"]] = heading
    cs, sn = math.cos(heading), math.sin(heading)
    x1[I["x"]], x1[I["y"]] = cs * ex - sn * ey, sn * ex + cs * ey   # the same error in world axes
    ref1 = np.zeros(12)
    ref1[I["psi_b"]] = heading
    c.reset()
    u0 = [c.step(x0) for _ in range(3)]
    c.reset()
    u1 = [c.step(x1, ref1) for _ in range(3)]
    assert np.allclose(u1, u0, rtol=1e-9, atol=1e-15)
    if which:  # the integrators hold the heading-frame error too: the law changes step to step
        assert not np.allclose(u0[0], u0[2], rtol=1e-6, atol=0)


def test_integrators_and_conditional_integration(fly_lqr):
    _, c = fly_lqr
    p = c.plant
    R = p.vehicle.wing_length
    Kx, Kxi = c.K[:, :12], c.K[:, 12:]
    dt = c.sample_time
    assert dt == pytest.approx(1 / p.flap_frequency, rel=1e-12)
    # a small position error: each step adds dt·e to the integrators
    x = np.zeros(12)
    x[I["x"]], x[I["y"]], x[I["z"]] = 0.05 * R, -0.03 * R, 0.02 * R
    e_pos = x[[I["x"], I["y"], I["z"]]]
    c.reset()
    u = [c.step(x) for _ in range(4)]
    for k in range(4):
        expected = -Kx @ x - Kxi @ (k * dt * e_pos)
        assert np.allclose(u[k], expected, rtol=1e-12, atol=1e-15)
        assert np.all(u[k] <= p.limits.upper) and np.all(u[k] >= p.limits.lower)
    c.reset()
    assert np.allclose(c.step(x), u[0], rtol=1e-12, atol=0)   # reset() cleared the integrators

    # a command outside the actuator range: the integrators hold
    big = np.zeros(12)
    big[I["x"]] = 50 * R
    c.reset()
    ub = [c.step(big) for _ in range(3)]
    assert np.any(ub[0] > p.limits.upper) or np.any(ub[0] < p.limits.lower)
    assert np.array_equal(ub[0], ub[1]) and np.array_equal(ub[1], ub[2])
    # back inside the range they integrate again, from where they were (zero)
    assert np.allclose(c.step(x), u[0], rtol=1e-12, atol=0)
    assert np.allclose(c.step(x), u[1], rtol=1e-12, atol=1e-15)


# -- mavctl design -----------------------------------------------------------------------------------

def test_design_cli_json(plants):
    proc = run_cli("design", "fruit_fly", "lqr", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["controller"] == "lqr"
    assert data["dt"] == pytest.approx(1 / 218, rel=1e-12)
    assert data["inputs"] == list(INPUTS)
    assert data["states"] == list(STATES) + INTEGRAL_STATES
    K = np.array(data["K"])
    assert K.shape == (4, 15)
    ev = np.array([complex(re, im) for re, im in data["closed_loop_eigenvalues"]])
    assert len(ev) == 15 and data["eigenvalue_plane"] == "z"
    assert np.abs(ev).max() < 1
    assert data["stable"] is True
    # the reported eigenvalues are those of the reported gain on the discrete design plant (the spec's model)
    assert data["design_model"] == load_spec("lqr").design_model
    A, B, _dt = design_plant(plants("fruit_fly", data["design_model"]), True, True)
    assert_same_multiset(np.linalg.eigvals(A - B @ K), ev)


@pytest.mark.parametrize("kind", ["missing", "malformed"])
def test_design_cli_bad_spec(tmp_path, kind):
    path = tmp_path / "spec.toml"
    if kind == "malformed":
        path.write_text(BASE + "colour = 1\n")
    proc = run_cli("design", "fruit_fly", str(path), "--json")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and str(path) in lines[0]
    assert proc.stdout == ""
    if kind == "malformed":
        assert "colour" in lines[0]


# -- the reference filter (reference_filter_wingbeats) -----------------------------------------

def test_the_reference_filter_is_a_first_order_lag_of_the_command():
    """r_f after k samples of a unit step is 1 − (1 − α)^k with α = 1 − exp(−T/τ): the sampled
    first-order response; the heading follows the wrapped difference; reset starts it at the origin."""
    import dataclasses
    import math

    from mavctl.controllers import design_for
    from mavctl.controllers.spec import load_spec
    from mavctl.signals import STATE_INDEX

    c = design_for("fruit_fly", dataclasses.replace(load_spec("lqr"), reference_filter_wingbeats=10.0))
    alpha = c.reference_filter_gain
    assert alpha == pytest.approx(1 - math.exp(-1 / 10), rel=1e-15)
    ref = np.zeros(12)
    ref[STATE_INDEX["x"]] = 1e-3
    ref[STATE_INDEX["psi_b"]] = math.pi - 0.1          # the filter turns the short way round
    seen = [c._filtered_reference(ref).copy() for _ in range(30)]
    k = np.arange(1, 31)
    np.testing.assert_allclose([s[STATE_INDEX["x"]] for s in seen], 1e-3 * (1 - (1 - alpha) ** k), rtol=1e-12)
    assert all(0 < s[STATE_INDEX["psi_b"]] < math.pi for s in seen)
    c.reset()
    np.testing.assert_allclose(c._filtered_reference(ref)[STATE_INDEX["x"]], alpha * 1e-3, rtol=1e-15)
    assert design_for("fruit_fly", "lqr").reference_filter_gain == 1.0   # no filter: the reference as given


def test_mpc_specs_refuse_a_reference_filter(tmp_path):
    from mavctl.controllers.spec import load_spec
    from mavctl.errors import SpecFileError

    text = (ROOT_SPECS / "mpc.toml").read_text().replace("integral_action = true", "integral_action = true\nreference_filter_wingbeats = 5")
    path = tmp_path / "mpc_filtered.toml"
    path.write_text(text)
    with pytest.raises(SpecFileError, match="reference_filter_wingbeats: mpc previews the reference"):
        load_spec(path)
