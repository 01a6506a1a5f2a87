"""The hover plant (mavctl.plant): B from the strip model, A from both sources, python-control models.

Every assertion is a physical structure or a mathematical identity: symmetries of the
kinematics, exact scalings of the quasi-steady wrench at hover, finite differences,
matrix exponentials, PBH invariants under feedback. None compares with stored output.
Each of the four vehicles is built and trimmed once per session (the conftest ``plants`` fixture).
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import control
import numpy as np
import pytest
import scipy.linalg

from mavctl import blade_element as be
from mavctl import closed_form as cf
from mavctl import kinematics as kin
from mavctl import linear
from mavctl import plant as pl
from mavctl.errors import NotStabilizableError
from mavctl.signals import INPUTS, METHODS, MODE_NAMES, STATES

from conftest import run_cli

WRENCH = ("X", "Y", "Z", "L", "M", "N")
LONGITUDINAL_INPUTS = ("stroke_amplitude", "stroke_offset")
LATERAL_INPUTS = ("stroke_amplitude_differential", "split_cycle_differential")
LONGITUDINAL = ("u", "w", "q", "theta_b", "x", "z")
LATERAL = ("v", "p", "r", "phi_b", "y", "psi_b")

#: The dominant wrench component of each input (conventions §5).
DOMINANT = {"stroke_amplitude": "Z", "stroke_amplitude_differential": "L", "stroke_offset": "M",
            "split_cycle_differential": "N"}

#: Wrench components forced to zero at the symmetric trim (σ = 0.5, φ0 = 0, both wings alike),
#: and the symmetry that forces them:
#:   lr   left–right mirror (y → −y): a symmetric input moves only X, Z, M; an antisymmetric
#:        (differential) input moves only Y, L, N.
#:   ud   up/down-stroke: with σ = 0.5 the half-strokes are time mirrors at the same φ and α,
#:        so the chordwise (horizontal) force of each wing cancels over the beat: no X, Y, N
#:        and no l1·(X, Y) moment. Changing σ keeps the vertical force and its moments
#:        (Z; r·cos φ·Fz in L; r·sin φ·Fz in M) stationary: σ ↔ 1 − σ is a time reversal,
#:        which leaves the vertical force unchanged.
#:   fa   fore–aft: the wing bases sit on the z axis above the CoM, so with φ0 = 0 the stroke
#:        is symmetric about φ = 0 (φ → −φ within each half-stroke): Z is even and M odd in
#:        φ0, and the lateral (sin φ) part of the horizontal force averages to zero.
FORCED_ZERO = {
    "stroke_amplitude": {"X": "ud", "Y": "lr", "L": "lr", "M": "fa", "N": "lr"},
    "stroke_amplitude_differential": {"X": "lr", "Y": "ud", "Z": "lr", "M": "lr", "N": "ud"},
    "stroke_offset": {"X": "ud", "Y": "lr", "Z": "fa", "L": "lr", "N": "lr"},
    "split_cycle_differential": {"X": "lr", "Y": "fa", "Z": "lr", "L": "ud+fa", "M": "lr"},
}


# -- helpers ----------------------------------------------------------------------------

def wrench_scale(v) -> np.ndarray:
    """Forces by the weight, moments by weight·R."""
    R = v.wing_length
    return np.array([1, 1, 1, 1 / R, 1 / R, 1 / R]) / v.weight


def normalised_control_derivatives(p: pl.Plant) -> np.ndarray:
    return p.control_derivatives * wrench_scale(p.vehicle)[:, None]


def one_wing_mean(p: pl.Plant, side: str) -> np.ndarray:
    """Cycle-averaged wrench of one wing at trim, from the numpy path of the strip model."""
    v, k = p.vehicle, p.trim.kinematics
    wing, s = (k.left, +1) if side == "left" else (k.right, -1)
    nodes, weights = kin.stroke_quadrature(wing.split_cycle, 64)
    parts = be.wing_wrench(nodes, np.zeros(6), wing, k.flap_frequency, s, p.model.strips.radii,
                           p.model.strips.areas, wing_base_height=v.wing_base_height, air_density=v.air_density)
    return np.array([np.dot(weights, f) for f in parts])


def scaled(p: pl.Plant, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A, B in the plant's state and input scales (a similarity: eigenvalues unchanged)."""
    T = np.diag(1.0 / p.state_scales())
    return T @ A @ np.linalg.inv(T), T @ B @ np.diag(p.limits.upper - p.limits.lower)


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ad = expm(A dt), Bd = ∫0^dt expm(A s) ds B, by the block-matrix exponential."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def idx(names) -> list[int]:
    return [STATES.index(s) for s in names]


# -- 1. structure and signs of B ------------------------------------------------------------

def test_trim_is_symmetric(plants, species):
    """Precondition of the symmetry arguments: both wings alike, σ = 0.5, φ0 = 0 (CoM under the bases)."""
    k = plants(species).trim.kinematics
    assert k.left == k.right
    assert k.left.split_cycle == 0.5
    assert abs(k.left.stroke_offset) < 1e-12


def test_each_input_acts_only_on_its_own_axis(plants, species):
    p = plants(species)
    cd = normalised_control_derivatives(p)
    reported = pl.dominant_control_derivatives(p)
    for j, name in enumerate(INPUTS):
        col = cd[:, j]
        dominant = WRENCH.index(DOMINANT[name])
        assert int(np.argmax(np.abs(col))) == dominant, name
        assert reported[name].component == DOMINANT[name]
        np.testing.assert_allclose([reported[name].normalised[c] for c in WRENCH], col, rtol=1e-12, atol=0)
        for comp, why in FORCED_ZERO[name].items():
            assert abs(col[WRENCH.index(comp)]) <= 1e-9 * abs(col[dominant]), (name, comp, why)
        # the forced zeros are all the other components: the normalised B is diagonal
        assert set(FORCED_ZERO[name]) | {DOMINANT[name]} == set(WRENCH)


def test_stroke_amplitude_lift_scales_as_amplitude_squared(plants, species):
    """More stroke → more lift. At hover α = α_geo does not depend on Φ and U² ∝ Φ², so the
    lift is ∝ Φ² exactly and ∂Z/∂Φ = 2·W/Φ_trim (the lift equals the weight at trim)."""
    p = plants(species)
    dZ = p.control_derivatives[2, INPUTS.index("stroke_amplitude")]
    assert dZ > 0
    assert dZ == pytest.approx(2 * p.vehicle.weight / p.trim.kinematics.left.stroke_amplitude, rel=1e-9)


def test_flap_frequency_scales_the_whole_wrench_quadratically(plants, species):
    """Optional input: U² ∝ n² at hover with α unchanged, so ∂wrench/∂n = 2·wrench/n
    = (0, 0, 2W/n, 0, 0, 0)."""
    p = plants(species, inputs=("flap_frequency",))
    col = p.control_derivatives[:, 0] * wrench_scale(p.vehicle)
    expected = np.array([0, 0, 2 / p.flap_frequency, 0, 0, 0])
    np.testing.assert_allclose(col, expected, rtol=1e-9, atol=1e-9 * expected[2])


def test_larger_left_stroke_rolls_the_left_wing_up(plants, species):
    """Φ_left + δ, Φ_right − δ: more lift on the left wing (+y), L = y·Fz > 0, and positive L
    (about +x, y to the left) lifts the left wing. The extra lift acts at a lateral arm
    between 0 and the lift-weighted arm of the trim lift: the added stroke goes to larger |φ|
    where cos φ is smaller, so ∂L_left/∂Φ < 2 L_left/Φ."""
    p = plants(species)
    Phi = p.trim.kinematics.left.stroke_amplitude
    dL = p.control_derivatives[3, INPUTS.index("stroke_amplitude_differential")]  # = 2 ∂L_left/∂Φ_left
    L_left = one_wing_mean(p, "left")[3]
    assert L_left > 0
    assert 0 < dL < 4 * L_left / Phi


def test_stroke_offset_moves_the_lift_aft_and_pitches_nose_down(plants, species):
    """φ0 + δ sweeps both wings toward dorsal (−x): the lift moves behind the CoM, M = r sin φ·Fz > 0,
    which is nose-down (rotation about +y, y to the left). Since Fz does not depend on φ0 at
    hover, ∂M/∂φ0 = Σ_wings ⟨r cos φ dFz⟩ = L_left − L_right: exactly the roll moments of the
    two wings' own lift."""
    p = plants(species)
    dM = p.control_derivatives[4, INPUTS.index("stroke_offset")]
    left, right = one_wing_mean(p, "left"), one_wing_mean(p, "right")
    W = p.vehicle.weight
    assert left[2] == pytest.approx(W / 2, rel=1e-9) and right[2] == pytest.approx(W / 2, rel=1e-9)
    assert dM > 0
    assert dM == pytest.approx(left[3] - right[3], rel=1e-9)


def test_split_cycle_pushes_the_longer_downstroke_wing_forward(plants, species):
    """σ_left = 0.5 + δ: the left upstroke (sweeping aft) becomes shorter and faster; its drag
    pushes the wing forward and the time-integrated drag of a half-stroke scales as 1/duration,
    so the left wing gets a net forward force X > 0. At y > 0 that gives N = −y·X < 0 (nose to
    the right); the right wing (σ = 0.5 − δ) is pushed aft at y < 0: also N < 0."""
    p = plants(species)
    x = p.trim_params.copy()
    x[be.PARAMETERS.index("left_split_cycle")] += 1e-3
    d = (p.model.mean_wrench(be.kinematics_from_vector(x)) - p.model.mean_wrench(p.trim.kinematics))
    assert d[0] > 0 and d[5] < 0
    assert p.control_derivatives[5, INPUTS.index("split_cycle_differential")] < 0


def test_B_rows_are_the_wrench_through_mass_and_inertia(plants, species):
    """B[u v w] = (X, Y, Z)/m, B[q] = M/Iyy, (B[p], B[r]) = I⁻¹ (L, N) with the product of inertia,
    and nothing reaches the kinematic rows phi_b..z within one step."""
    p = plants(species)
    v, B, cd = p.vehicle, p.B, p.control_derivatives
    i = {s: STATES.index(s) for s in STATES}
    np.testing.assert_array_equal(B[6:], 0.0)
    np.testing.assert_allclose(B[0:3], cd[0:3] / v.mass, rtol=1e-12, atol=0)
    np.testing.assert_allclose(B[i["q"]], cd[4] / v.Iyy, rtol=1e-12, atol=0)
    det = v.Ixx * v.Izz - v.Ixz**2
    L, N = cd[3], cd[5]
    B_p = (v.Izz * L + v.Ixz * N) / det
    B_r = (v.Ixz * L + v.Ixx * N) / det
    scale = np.abs(B[3:6]).max()
    np.testing.assert_allclose(B[i["p"]], B_p, rtol=1e-12, atol=1e-14 * scale)
    np.testing.assert_allclose(B[i["r"]], B_r, rtol=1e-12, atol=1e-14 * scale)
    # Ixz ≠ 0 for all four species: the split cycle (pure N) also rolls, the differential
    # amplitude (pure L) also yaws.
    assert v.Ixz != 0
    split, diff = INPUTS.index("split_cycle_differential"), INPUTS.index("stroke_amplitude_differential")
    assert B[i["p"], split] == pytest.approx(v.Ixz * N[split] / det, rel=1e-9) and B[i["p"], split] != 0
    assert B[i["r"], diff] == pytest.approx(v.Ixz * L[diff] / det, rel=1e-9) and B[i["r"], diff] != 0


# -- 2. B against finite differences of the averaged wrench ---------------------------------

@pytest.mark.parametrize("inputs", [INPUTS, INPUTS + ("flap_frequency",)], ids=["default", "with_frequency"])
def test_control_derivatives_match_central_differences(plants, species, inputs):
    p = plants(species, inputs=inputs)
    x0, m = p.trim_params, len(inputs)
    fd = np.zeros((6, m))
    for j, name in enumerate(inputs):
        h = 1e-5 * (p.flap_frequency if name == "flap_frequency" else 1.0)
        e = np.zeros(m)
        e[j] = h
        plus = p.model.mean_wrench(be.kinematics_from_vector(pl.kinematic_parameters(x0, inputs, e)))
        minus = p.model.mean_wrench(be.kinematics_from_vector(pl.kinematic_parameters(x0, inputs, -e)))
        fd[:, j] = (plus - minus) / (2 * h)
    s = wrench_scale(p.vehicle)[:, None]
    exact, numeric = p.control_derivatives * s, fd * s
    atol = 1e-8 * np.abs(exact).max()
    np.testing.assert_allclose(numeric, exact, rtol=1e-6, atol=atol)


def test_mixer_maps_inputs_onto_per_wing_parameters():
    M = pl.mixer_matrix(INPUTS)
    P = be.PARAMETERS
    col = dict(zip(INPUTS, M.T))
    assert col["stroke_amplitude"][P.index("left_stroke_amplitude")] == 1
    assert col["stroke_amplitude"][P.index("right_stroke_amplitude")] == 1
    assert col["stroke_amplitude_differential"][P.index("left_stroke_amplitude")] == 1
    assert col["stroke_amplitude_differential"][P.index("right_stroke_amplitude")] == -1
    assert col["stroke_offset"][P.index("left_stroke_offset")] == 1
    assert col["stroke_offset"][P.index("right_stroke_offset")] == 1
    assert col["split_cycle_differential"][P.index("left_split_cycle")] == 1
    assert col["split_cycle_differential"][P.index("right_split_cycle")] == -1
    assert np.count_nonzero(M) == 8


# -- 3. controllability -----------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_full_inputs_controllable_and_stabilizable(plants, species, method):
    p = plants(species, method)
    assert p.controllable and p.stabilizable
    assert p.uncontrollable_modes == []
    p.require_stabilizable()
    # the paper's six modes and the four integrators (x, y, z, psi_b) are all tested
    numbers = sorted(int(m.name.split(":")[0].split()[1]) for m in p.controllability if m.name.startswith("mode "))
    assert numbers == [1, 2, 3, 4, 5, 6]
    assert sum(m.multiplicity for m in p.controllability if abs(m.eigenvalue) < 1e-9) == 4


def test_mode_names_are_the_papers(plants):
    """The PBH test names each of the paper's modes as the paper does (mavctl.signals.MODE_NAMES)."""
    names = {m.name for m in plants("fruit_fly").controllability if m.name.startswith("mode ")}
    assert names == {f"mode {n}: {MODE_NAMES[n]}" for n in range(1, 7)}


def _names(modes) -> list[str]:
    return [m.name for m in modes]


def _has(names, number: int) -> bool:
    return any(n.startswith(f"mode {number}") for n in names)


def _assert_stay_under_feedback(p: pl.Plant, modes) -> None:
    """An uncontrollable eigenvalue stays an eigenvalue of A − BK for every K (PBH invariant)."""
    As, Bs = scaled(p, p.A, p.B)
    rng = np.random.default_rng(7)
    for _ in range(3):
        K = rng.normal(size=(Bs.shape[1], Bs.shape[0])) * p.flap_frequency
        ev = np.linalg.eigvals(As - Bs @ K)
        for m in modes:
            assert np.min(np.abs(ev - m.eigenvalue)) <= 1e-8 * max(1.0, abs(m.eigenvalue)), m.name


@pytest.mark.parametrize("method", METHODS)
def test_stroke_amplitude_alone_cannot_stabilise(plants, species, method):
    p = plants(species, method, inputs=("stroke_amplitude",))
    names = _names(p.uncontrollable_modes)
    assert not p.controllable and not p.stabilizable
    assert _has(names, 2) and _has(names, 5)       # the two unstable oscillations
    assert not _has(names, 3)                      # heave: stroke amplitude drives w directly
    with pytest.raises(NotStabilizableError) as err:
        p.require_stabilizable()
    assert "mode 2" in str(err.value) and "mode 5" in str(err.value)
    _assert_stay_under_feedback(p, [m for m in p.uncontrollable_modes if m.name.startswith("mode")])


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("inputs, lost, kept", [
    (LATERAL_INPUTS, (1, 2, 3), (4, 5, 6)),
    (LONGITUDINAL_INPUTS, (4, 5, 6), (1, 2, 3)),
], ids=["lateral_inputs", "longitudinal_inputs"])
def test_inputs_of_one_subsystem_leave_the_other_uncontrollable(plants, species, method, inputs, lost, kept):
    p = plants(species, method, inputs=inputs)
    names = _names(p.uncontrollable_modes)
    assert all(_has(names, k) for k in lost), names
    assert not any(_has(names, k) for k in kept), names
    assert not p.stabilizable
    unstable = 2 if lost[0] == 1 else 5
    with pytest.raises(NotStabilizableError, match=f"mode {unstable}"):
        p.require_stabilizable()
    _assert_stay_under_feedback(p, [m for m in p.uncontrollable_modes if m.name.startswith("mode")])


# -- 4. discrete plant --------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_discrete_plant_is_the_zero_order_hold_over_one_wingbeat(plants, species, method):
    p = plants(species, method)
    sysd = p.discrete()
    dt = 1.0 / p.trim.kinematics.flap_frequency
    assert p.dt == dt and sysd.dt == p.dt
    Ad, Bd = zoh(p.A, p.B, dt)
    np.testing.assert_allclose(sysd.A, Ad, rtol=1e-9, atol=1e-12 * np.abs(Ad).max())
    np.testing.assert_allclose(sysd.B, Bd, rtol=1e-9, atol=1e-12 * np.abs(Bd).max())
    np.testing.assert_array_equal(sysd.C, np.eye(12))
    np.testing.assert_array_equal(sysd.D, 0.0)
    assert list(sysd.state_labels) == list(STATES) and list(sysd.input_labels) == list(p.inputs)


def test_input_delay_shifts_the_response_by_one_wingbeat(plants, species):
    p = plants(species)
    plain, delayed = p.discrete(), p.discrete(input_delay=True)
    assert delayed.dt == p.dt
    assert list(delayed.state_labels) == list(STATES) + [f"{u}_delayed" for u in p.inputs]
    assert list(delayed.output_labels) == list(STATES) and list(delayed.input_labels) == list(p.inputs)
    N = 25
    T = np.arange(N) * p.dt
    U = np.random.default_rng(3).uniform(-1, 1, size=(len(p.inputs), N)) * p.limits.upper[:, None]
    y = control.forced_response(plain, T, U).outputs
    yd = control.forced_response(delayed, T, U).outputs
    scale = np.abs(y).max()
    np.testing.assert_array_equal(yd[:, 0], 0.0)
    np.testing.assert_allclose(yd[:, 1:], y[:, :-1], rtol=1e-9, atol=1e-12 * scale)
    # and by iterating the matrices: x[k+1] = Ad x[k] + Bd u[k-1]
    Ad, Bd = zoh(p.A, p.B, p.dt)
    x = np.zeros(12)
    for k in range(N - 1):
        np.testing.assert_allclose(yd[:, k], x, rtol=1e-9, atol=1e-12 * scale)
        x = Ad @ x + (Bd @ U[:, k - 1] if k >= 1 else 0)


# -- 5. python-control operations keep the signal names -------------------------------------

def _weights(p: pl.Plant) -> tuple[np.ndarray, np.ndarray]:
    """Bryson-scaled LQR weights: typical state magnitudes, input ranges."""
    return np.diag(1.0 / p.state_scales() ** 2), np.diag(1.0 / (p.limits.upper - p.limits.lower) ** 2)


def _gain(p: pl.Plant) -> np.ndarray:
    """A stabilising LQR gain."""
    K, _S, _E = control.lqr(p.continuous(), *_weights(p))
    return np.asarray(K)


def test_continuous_plant_names_and_lqr(plants, species):
    p = plants(species)
    sys_ = p.continuous()
    assert list(sys_.state_labels) == list(STATES) and list(sys_.output_labels) == list(STATES)
    assert list(sys_.input_labels) == list(p.inputs)
    Q, R = _weights(p)
    K, S, E = control.lqr(sys_, Q, R)
    A, B = p.A, p.B
    assert K.shape == (len(p.inputs), 12)
    np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ S), rtol=1e-9, atol=1e-12 * np.abs(K).max())
    # Riccati residual in the plant's scales (SI entries span ~10 decades); python-control solves
    # in SI, which costs the fruit fly ~6 digits (scaled residual ~1e-6 of the largest term)
    D = np.diag(p.state_scales())
    terms = [D @ X @ D for X in (A.T @ S, S @ B @ np.linalg.solve(R, B.T @ S), Q)]
    residual = terms[0] + terms[0].T - terms[1] + terms[2]
    assert np.abs(residual).max() <= 1e-5 * max(np.abs(X).max() for X in terms)
    closed = np.linalg.eigvals(A - B @ K)
    assert np.all(closed.real < 0)
    # E only to single precision: slycot 0.7.1's sb02md returns the eigenvalues as complex64
    np.testing.assert_allclose(np.sort_complex(closed), np.sort_complex(np.asarray(E)), rtol=1e-6)


def _static_gain(p: pl.Plant, K: np.ndarray, **names) -> control.StateSpace:
    return control.ss(np.zeros((0, 0)), np.zeros((0, 12)), np.zeros((len(p.inputs), 0)), K, **names)


def test_feedback_closes_the_loop(plants, species):
    """control.feedback(sys, K) is ẋ = (A − BK)x + Bu with y = x."""
    p = plants(species)
    K = _gain(p)
    cl = control.feedback(p.continuous(), _static_gain(p, K, inputs=list(STATES), outputs=list(p.inputs)))
    np.testing.assert_allclose(cl.A, p.A - p.B @ K, rtol=1e-12, atol=1e-12 * np.abs(p.B @ K).max())
    np.testing.assert_array_equal(cl.B, p.B)
    assert np.all(np.linalg.eigvals(np.asarray(cl.A)).real < 0)


def test_interconnect_by_signal_names(plants, species):
    """Plant and static controller u = −Kx joined by name: the plant's inputs are the external
    inputs (added to the controller's), its states the outputs; the loop is A − BK."""
    p = plants(species)
    K = _gain(p)
    sys_ = p.continuous()
    ctrl = _static_gain(p, -K, inputs=list(STATES), outputs=list(p.inputs), name="state_feedback")
    cl = control.interconnect([sys_, ctrl], inputs=list(p.inputs), outputs=list(STATES))
    assert list(cl.input_labels) == list(p.inputs)
    assert list(cl.output_labels) == list(STATES)
    # python-control qualifies subsystem states by the subsystem's name: the plant's names survive in it
    assert list(cl.state_labels) == [f"{sys_.name}_{s}" for s in STATES]
    np.testing.assert_allclose(cl.A, p.A - p.B @ K, rtol=1e-12, atol=1e-12 * np.abs(p.B @ K).max())
    np.testing.assert_allclose(cl.B, p.B, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(cl.C, np.eye(12))


@pytest.mark.parametrize("name, states", [("longitudinal", LONGITUDINAL), ("lateral", LATERAL)])
def test_subsystems_are_exact_blocks_and_step_response_runs(plants, species, name, states):
    p = plants(species)
    lon, lat = idx(LONGITUDINAL), idx(LATERAL)
    for method in METHODS:  # the two blocks do not couple at the symmetric trim
        A = plants(species, method).A
        assert np.abs(A[np.ix_(lon, lat)]).max() <= 1e-12 * np.abs(A).max()
        assert np.abs(A[np.ix_(lat, lon)]).max() <= 1e-12 * np.abs(A).max()
    sub = p.subsystem(name)
    assert list(sub.state_labels) == list(states) and list(sub.output_labels) == list(states)
    assert list(sub.input_labels) == list(p.inputs)
    i = idx(states)
    np.testing.assert_array_equal(sub.A, p.A[np.ix_(i, i)])
    np.testing.assert_array_equal(sub.B, p.B[i])
    # a unit step held for a fraction of a wingbeat: y(t) = ∫0^t expm(A s) ds B
    T = np.linspace(0.0, 0.2 * p.dt, 5)
    resp = control.step_response(sub, T=T)
    assert list(resp.output_labels) == list(states) and list(resp.input_labels) == list(p.inputs)
    y = np.asarray(resp.outputs)  # (outputs, inputs, time)
    assert y.shape == (len(states), len(p.inputs), len(T))
    A_sub, B_sub = np.asarray(sub.A), np.asarray(sub.B)
    for k, t in enumerate(T[1:], start=1):
        expected = zoh(A_sub, B_sub, t)[1]
        np.testing.assert_allclose(y[:, :, k], expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())


# -- 6. A from both sources ---------------------------------------------------------------------

def test_A_from_both_sources(plants, species):
    a, b = plants(species, "analytical"), plants(species, "blade-element")
    v, k = a.vehicle, a.trim.kinematics
    A_an = linear.hover_matrix(v, cf.flapping_damping(v, k).jacobian())
    A_be = linear.hover_matrix(v, a.model.stability_jacobian(k))
    np.testing.assert_allclose(a.A, A_an, rtol=1e-12, atol=0)
    np.testing.assert_allclose(b.A, A_be, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(a.A_analytical, b.A_analytical)
    np.testing.assert_array_equal(a.A_blade_element, b.A_blade_element)
    np.testing.assert_array_equal(a.B, b.B)
    np.testing.assert_array_equal(a.control_derivatives, b.control_derivatives)


def test_base_translation_makes_blade_element_pitch_damping_larger(plants, species):
    """The strip model adds the wing-base velocity ω × (0, 0, l1) = (l1·q, −l1·p, 0) that the closed
    forms neglect; pitching then moves the bases like a forward speed u = l1·q, so
    M_q(strip) = M_q(closed form) + l1·M_u, and M_u < 0 (the base drag acts above the CoM)."""
    p = plants(species)
    v, q = p.vehicle, STATES.index("q")
    entries = p.a_matrix_differences().entries
    qq = [e for e in entries if e.row == "q" and e.col == "q"]
    assert len(qq) == 1
    assert qq[0].analytical == pytest.approx(p.A_analytical[q, q], rel=1e-12)
    assert qq[0].blade_element == pytest.approx(p.A_blade_element[q, q], rel=1e-12)
    assert p.A_blade_element[q, q] < p.A_analytical[q, q] < 0
    M_u = p.model.stability_jacobian(p.trim.kinematics)[4, 0]
    assert M_u < 0
    extra = p.A_blade_element[q, q] - p.A_analytical[q, q]
    assert extra == pytest.approx(v.wing_base_height * M_u / v.Iyy, rel=1e-8)


def test_without_base_translation_the_strip_model_is_the_closed_forms(plants):
    """A strip model that neglects the base translation, like the closed forms: the eight
    derivatives agree (Z_w, L_p, M_q, which come from C_N'(α)·cos α in both, exactly; the
    in-plane drag derivatives within the ~2% of conventions §3), every other entry vanishes,
    and adding the base velocity (l1·q, −l1·p, 0) changes exactly the p and q columns."""
    p = plants("fruit_fly")
    v, k = p.vehicle, p.trim.kinematics
    J0 = be.BladeElementModel(v, neglect_base_translation=True).stability_jacobian(k)
    J = p.model.stability_jacobian(k)
    Jcf = cf.flapping_damping(v, k).jacobian()
    eight = set()
    for name in cf.DERIVATIVE_NAMES:
        i, j = WRENCH.index(name[0]), be.VELOCITIES.index(name[2])
        eight.add((i, j))
        rel = 1e-9 if name in ("Z_w", "L_p", "M_q") else 2.5e-2
        assert J0[i, j] == pytest.approx(Jcf[i, j], rel=rel), name
    for i in range(6):
        for j in range(6):
            if (i, j) not in eight:
                assert abs(J0[i, j]) <= 1e-12 * np.abs(J0[i]).max(), (WRENCH[i], be.VELOCITIES[j])
    l1 = v.wing_base_height
    np.testing.assert_allclose(J[:, :3], J0[:, :3], rtol=1e-12, atol=0)
    expected = J0.copy()
    expected[:, 3] -= l1 * J[:, 1]
    expected[:, 4] += l1 * J[:, 0]
    row = np.abs(J).max(axis=1, keepdims=True)  # forces and moments on their own scales
    np.testing.assert_allclose(J / row, expected / row, rtol=1e-9, atol=1e-12)


# -- 7. the CLI -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cli_runs():
    """The three CLI runs, started together: key -> (returncode, stdout, stderr)."""
    runs = {"continuous": ("plant", "fruit_fly", "--json"),
            "discrete": ("plant", "fruit_fly", "--json", "--discrete"),
            "bad_input": ("plant", "fruit_fly", "--json", "--inputs", "stroke_amplitude,wing_twist")}
    with ThreadPoolExecutor(len(runs)) as pool:
        done = {key: pool.submit(run_cli, *args, timeout=120) for key, args in runs.items()}
    return {key: (f.result().returncode, f.result().stdout, f.result().stderr) for key, f in done.items()}


def test_cli_plant_json(cli_runs, plants):
    rc, stdout, stderr = cli_runs["continuous"]
    assert rc == 0, stderr
    data = json.loads(stdout)
    p = plants("fruit_fly")
    assert data["states"] == list(STATES)
    assert data["inputs"] == list(INPUTS)
    A, B = np.array(data["A"]), np.array(data["B"])
    assert A.shape == (12, 12) and B.shape == (12, 4)
    np.testing.assert_allclose(A, p.A, rtol=1e-12, atol=0)
    np.testing.assert_allclose(B, p.B, rtol=1e-12, atol=1e-12 * np.abs(p.B).max())
    assert data["trim"]["kinematics"]["stroke_amplitude"] == pytest.approx(p.trim.kinematics.left.stroke_amplitude,
                                                                          rel=1e-12)
    assert data["controllable"] is True
    assert data["uncontrollable_modes"] == []


def test_cli_plant_discrete_json(cli_runs):
    rc, stdout, stderr = cli_runs["discrete"]
    assert rc == 0, stderr
    data = json.loads(stdout)
    n = data["trim"]["kinematics"]["flap_frequency"]
    assert data["dt"] == pytest.approx(1.0 / n, rel=1e-15)
    Ac, Bc = np.array(data["A_continuous"]), np.array(data["B_continuous"])
    Ad, Bd = zoh(Ac, Bc, data["dt"])
    np.testing.assert_allclose(np.array(data["A"]), Ad, rtol=1e-9, atol=1e-12 * np.abs(Ad).max())
    np.testing.assert_allclose(np.array(data["B"]), Bd, rtol=1e-9, atol=1e-12 * np.abs(Bd).max())
    assert data["states"] == list(STATES)


def test_cli_unknown_input_is_one_line_and_exit_2(cli_runs):
    rc, stdout, stderr = cli_runs["bad_input"]
    assert rc == 2
    assert stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    assert "wing_twist" in lines[0]
