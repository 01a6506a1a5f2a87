"""The batched analytical model equals the per-design model: closed forms, trim, A, B, modes,
PBH, the default LQR and its gust response."""

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from mavctl import batch, batch_control, batch_linear
from mavctl import closed_form as cf
from mavctl import linear, modes
from mavctl import trim as trim_mod
from mavctl.errors import TrimError
from mavctl.plant import MIXER
from mavctl.signals import SUBSYSTEMS
from mavctl.vehicle import load_vehicle

from conftest import SPECIES

TOL = 1e-12


def _design(name, mass, l1, wing, chord, amplitude, frequency, eta):
    v = load_vehicle(name)
    return v.with_kinematics(mass=v.mass * mass, wing_base_height=l1 * v.body_length,
                             wing_length=v.wing_length * wing, mean_chord=v.mean_chord * chord,
                             stroke_amplitude=math.radians(amplitude), flap_frequency=v.flap_frequency * frequency,
                             rotation_amplitude=math.radians(eta))


design = st.builds(_design, st.sampled_from(SPECIES), st.floats(0.5, 2.0), st.floats(-0.6, 0.6),
                   st.floats(0.7, 1.4), st.floats(0.7, 1.4), st.floats(60.0, 175.0), st.floats(0.5, 2.0),
                   st.floats(30.0, 80.0))
designs = st.lists(design, min_size=1, max_size=6)
few_designs = st.lists(design, min_size=1, max_size=3)  # each trimmed on its own strip model


def _close(a, b, tol=TOL):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) <= tol * max(np.max(np.abs(b)), 1e-300)


@settings(max_examples=40, deadline=None)
@given(vehicles=designs)
def test_batch_equals_per_design_closed_forms_matrices_and_modes(vehicles):
    d = batch.Designs.from_vehicles(vehicles)
    res = batch_linear.analyze(d, trim_first=False)
    for i, v in enumerate(vehicles):
        per = cf.flapping_damping(v)
        assert _close(res.derivatives[i], [getattr(per, k) for k in cf.DERIVATIVE_NAMES])
        nd = cf.nondimensionalise(per, v)
        assert _close(res.nondimensional[i], [nd[k] for k in cf.DERIVATIVE_NAMES])
        A = linear.hover_matrix(v, per.jacobian())
        for sub in SUBSYSTEMS:  # rows of different units: compare each block row by row
            Ab, Ap = linear.submatrix(res.A[i], sub), linear.submatrix(A, sub)
            for r in range(4):
                assert _close(Ab[r], Ap[r])
        numbered = {m.number: m.eigenvalue for sub in SUBSYSTEMS
                    for m in modes.modal_analysis(linear.submatrix(A, sub), sub, v) if m.number}
        for k in range(1, 7):
            if k in numbered:
                assert abs(res.modes.eigenvalues[i, k - 1] - numbered[k]) <= TOL * abs(numbered[k])
            else:
                assert np.isnan(res.modes.eigenvalues[i, k - 1])


@pytest.mark.slow
@settings(max_examples=5, deadline=None)
@given(vehicles=few_designs)
def test_batch_trim_equals_the_strip_model_trim(vehicles):
    d = batch.Designs.from_vehicles(vehicles)
    t = batch.trim(d)
    for i, v in enumerate(vehicles):
        try:
            ref = trim_mod.trim(v)
        except TrimError as exc:
            assert not t.ok[i] and t.reason[i], str(exc)
            continue
        assert t.ok[i] and t.reason[i] == ""
        assert t.value[i] == pytest.approx(ref.value, rel=TOL)
        assert abs(t.stroke_offset[i] - ref.kinematics.left.stroke_offset) <= TOL
        assert t.lift_over_weight_untrimmed[i] == pytest.approx(ref.lift_over_weight_untrimmed, rel=TOL)


def test_batch_trim_by_frequency_and_with_a_stroke_offset():
    v = load_vehicle("hawkmoth").with_kinematics(stroke_offset=0.2, trim_variable="flap_frequency")
    t = batch.trim(batch.Designs.from_vehicle(v))
    ref = trim_mod.trim(v)
    assert t.value[0] == pytest.approx(ref.value, rel=TOL)
    assert abs(t.stroke_offset[0] - ref.kinematics.left.stroke_offset) <= TOL


def test_untrimmable_designs_are_reported_per_design():
    """Trim criteria: the limit of [trim] and an x force the trim variables cannot balance."""
    v = load_vehicle("fruit_fly")
    d = batch.Designs.from_vehicle(v, mass=v.mass * np.array([1.0, 3.0, 1.0]),
                                   split_cycle=np.array([0.5, 0.5, 0.4]))
    t = batch.trim(d)
    assert t.ok.tolist() == [True, False, False]
    assert "above the limit 180 deg" in t.reason[1] and np.isnan(t.value[1])
    assert "cannot balance" in t.reason[2]
    for i in (1, 2):  # the per-design trim refuses the same designs
        with pytest.raises(TrimError):
            trim_mod.trim(d.vehicle(i))
    assert t.value[0] == pytest.approx(trim_mod.trim(v).value, rel=TOL)


def test_results_do_not_depend_on_the_batch():
    vehicles = [load_vehicle(n) for n in SPECIES]
    together = batch_linear.analyze(batch.Designs.from_vehicles(vehicles))
    for i, v in enumerate(vehicles):
        alone = batch_linear.analyze(batch.Designs.from_vehicle(v))
        assert np.array_equal(alone.A[0], together.A[i])
        assert np.array_equal(alone.modes.eigenvalues[0], together.modes.eigenvalues[i])


@pytest.fixture(scope="module")
def fruit_fly_batch(plants):
    p = plants("fruit_fly")
    d = batch.Designs.from_vehicle(p.vehicle)
    res = batch_linear.analyze(d)
    return p, d, res, batch.control_matrices(res.designs, [MIXER[k] for k in p.inputs])


def test_input_matrix_equals_the_plants(plants, species):
    p = plants(species)
    res = batch_linear.analyze(batch.Designs.from_vehicle(p.vehicle))
    B = batch.control_matrices(res.designs, [MIXER[k] for k in p.inputs])[0]
    scale = (p.limits.upper - p.limits.lower)[None, :] / p.state_scales()[:, None]  # dimensionless B
    assert np.max(np.abs(B - p.B) * scale) <= TOL * np.max(np.abs(p.B) * scale)
    assert np.max(np.abs(res.A[0] - p.A)) <= TOL * np.max(np.abs(p.A))


def test_expm_and_riccati_equal_scipy():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(5, 7, 7)) * np.array([0.1, 1.0, 3.0, 10.0, 30.0])[:, None, None]
    for i in range(5):
        assert _close(batch_control.expm(M)[i], scipy.linalg.expm(M[i]), 1e-12)
    A, B = rng.normal(size=(3, 6, 6)), rng.normal(size=(3, 6, 2))
    q, r = rng.uniform(0.5, 2.0, (3, 6)), rng.uniform(0.5, 2.0, (3, 2))
    X = batch_control.dare(A, B, q, r)
    for i in range(3):
        ref = scipy.linalg.solve_discrete_are(A[i], B[i], np.diag(q[i]), np.diag(r[i]))
        assert _close(X[i], ref, 1e-9)


def test_riccati_fails_where_no_stabilising_solution_exists():
    """An unstable mode no input reaches: no solution (NaN), and the LQR says not ok."""
    A = np.diag([1.5, 0.5])[None]
    B = np.array([[[0.0], [1.0]]])
    assert np.isnan(batch_control.dare(A, B, np.ones((1, 2)), np.ones((1, 1)))).all()


def test_lqr_and_gust_input_use_equal_design_and_simulate(fruit_fly_batch):
    from mavctl.closed_loop import simulate
    from mavctl.controllers import design
    from mavctl.controllers.spec import load_spec
    from mavctl.metrics import compute_metrics
    from mavctl.scenarios import load_scenarios

    p, d, res, Bm = fruit_fly_batch
    spec = load_spec("lqr")
    n = res.designs.flap_frequency
    control = batch_control.lqr(d, res.A, Bm, spec, n)
    reference = design(p, spec)
    assert control.ok[0]
    assert _close(control.K[0], reference.design.K, 1e-9)
    assert control.spectral_radius[0] == pytest.approx(np.abs(reference.design.closed_loop_eigenvalues).max(),
                                                       rel=1e-9)
    gusts = [s for s in load_scenarios() if s.kind == "gust"]
    lo, hi = batch_control.input_ranges(d, p.inputs, n)
    use = batch_control.gust_input_use(d, control, gusts, np.maximum(np.abs(lo), np.abs(hi)))
    runs = [simulate(reference, g, "linear") for g in gusts]
    assert not any(r.saturated.any() for r in runs)  # the comparison holds while nothing saturates
    assert use[0] == pytest.approx(max(compute_metrics(r, p).peak_command for r in runs), rel=1e-9)


def test_pbh_equals_the_plants_and_finds_uncontrollable_modes(fruit_fly_batch):
    """PBH criterion: with the stroke amplitude alone the lateral modes cannot be reached."""
    p, d, res, Bm = fruit_fly_batch
    n = res.designs.flap_frequency
    scales = batch_control.state_scales(d, n)
    lo, hi = batch_control.input_ranges(d, p.inputs, n)
    full = batch_control.controllability(res.A, Bm, scales, hi - lo, res.modes.eigenvalues)
    assert full.controllable[0] == p.controllable and full.stabilizable[0] == p.stabilizable
    one = batch_control.controllability(res.A, Bm[:, :, :1], scales, (hi - lo)[:, :1], res.modes.eigenvalues)
    ref = modes.pbh(p.A, p.B[:, :1], p.state_scales(), (p.limits.upper - p.limits.lower)[:1], p.vehicle)
    assert not one.controllable[0] and not one.stabilizable[0]
    assert one.stabilizable[0] == all(m.controllable or m.stable for m in ref)
