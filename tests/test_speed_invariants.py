"""What the speed work must not change, and the structure that makes it fast.

- the resolved model's RK4 step keeps each wing's half-stroke of its midpoint, so a
  round-off change of the split cycle cannot flip a stroke reversal on a step boundary
  (the per-node choice it replaced does flip it: the failing case);
- the averaged model's default resolution (RK4 steps chosen from the fastest mode, few
  averaging nodes per half-stroke, defect-corrected at the trim) stays within the convergence
  tolerance of a fine reference (one step fails it for the hawkmoth, 6 nodes for the fruit fly
  and the hawkmoth), and the trim is its equilibrium on every bundled vehicle (without the
  defect correction it drifts: the failing case);
- the steppers' buffered and mapped CasADi calls give the plain call's values bit for bit;
- plants of one vehicle share the compiled one-beat maps;
- the batched Monte Carlo gives the sample-by-sample values bit for bit, in this process and
  on a pool;
- the command line imports neither python-control, CasADi nor matplotlib before a command
  needs them, also when it refuses a bad file (timing is measured in benchmarks/report.py);
- one cached, read-only Gauss–Legendre rule.
No timing is asserted here.
"""

import functools
import subprocess
import sys

import numpy as np
import pytest

from mavctl import blade_element as be
from mavctl import dynamics as dyn
from mavctl import floquet as fq
from mavctl import robustness as rb
from mavctl import simulators as sim
from mavctl.controllers import Controller, design_for
from mavctl.plant import build_plant
from mavctl.scales import state_scales
from mavctl.signals import STATE_INDEX as I
from mavctl.vehicle import load_vehicle, unit_gauss_legendre

NO_WIND = np.zeros(3)
HEAVY = ("control", "casadi", "matplotlib")
SIGMA = be.PARAMETERS.index("left_split_cycle"), be.PARAMETERS.index("right_split_cycle")


@pytest.fixture(scope="module")
def fly():
    return build_plant("fruit_fly")


def _split(params, delta):
    p = np.array(params, float)
    p[SIGMA[0]], p[SIGMA[1]] = 0.5 + delta, 0.5 - delta
    return p


def _state(plant):
    """A beat-start state with the body rates of the hover orbit (several rad/s of pitch rate)."""
    x = np.zeros(12)
    x[:6] = np.array([0.02, 0.01, -0.01, 0.05, 0.8, -0.05]) * state_scales(plant.vehicle, plant.flap_frequency)[:6]
    return x


# -- the split-cycle jump of the resolved model ---------------------------------------------------

def test_resolved_step_does_not_depend_on_round_off_in_the_split_cycle(fly):
    """The steps on either side of the mid-beat reversal (t̂ = 0.5 on a step boundary) with the
    split cycle 0.5 ± 1e-15 agree to round-off (scaled 1e-11), as they must: a 1e-15 change of
    σ moves the reversal by 1e-15 of a beat."""
    d = dyn.ResolvedDynamics(fly.model)
    M, x, scale = d.steps_per_beat, _state(fly), state_scales(fly.vehicle, fly.flap_frequency)
    for t0 in ((M // 2 - 1) / M, (M // 2) / M):
        a, b = (np.array(d.step(x, t0, _split(fly.trim_params, s * 1e-15), NO_WIND)).ravel() for s in (1, -1))
        assert np.max(np.abs(a - b) / scale) < 1e-11, t0


def test_a_per_node_half_stroke_flips_with_round_off(fly):
    """The failing case of the criterion above: the instantaneous wrench taken per node (each
    RK4 stage on the half-stroke its own phase is in) jumps at t̂ = 0.5 when σ moves by 1e-15,
    and so does an RK4 step built on it (the old step; its jump kicked the hawkmoth's hover)."""
    x = _state(fly)
    nu = x[:6]
    w = [np.array(fly.model.instantaneous(0.5, nu, _split(fly.trim_params, s * 1e-15))).ravel() for s in (1, -1)]
    weight = fly.vehicle.mass * fly.vehicle.gravity
    assert np.max(np.abs(w[0] - w[1])[:3]) > 1e-3 * weight
    d = dyn.ResolvedDynamics(fly.model)
    M, scale = d.steps_per_beat, state_scales(fly.vehicle, fly.flap_frequency)
    per_node = [fq.PeriodicSystem(rhs=lambda xx, t, p=_split(fly.trim_params, s * 1e-15): d.rhs(xx, t, p, NO_WIND),
                                  n_states=12, frequency=fly.flap_frequency, steps_per_beat=M).step
                for s in (1, -1)]
    t0 = (M // 2 - 1) / M
    a, b = (np.array(f(x, t0)).ravel() for f in per_node)
    assert np.max(np.abs(a - b) / scale) > 1e-9


# -- the averaged model's resolution ------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _averaged_run(species, points, steps, beats=20):
    """``beats`` open-loop beats of the averaged model from 0.1 U / 0.1 rad (every state)."""
    v = load_vehicle(species)
    plant = _plant(species)
    x0 = np.zeros(12)
    x0[:6] = np.array([0.1, -0.1, 0.1, 0.1, -0.1, 0.1]) * state_scales(v)[:6]
    x0[I["phi_b"]], x0[I["theta_b"]] = 0.1, -0.1
    if points == REFERENCE_POINTS:
        f = dyn.AveragedDynamics(be.BladeElementModel(v, points_per_halfstroke=points), steps_per_beat=steps).beat
    else:  # the fidelity's own beat (defect-corrected at the plant's trim) on ``points`` nodes
        f = sim.averaged_beat(plant.model, steps, tuple(plant.trim_params), points)
    xs = [x0]
    for _ in range(beats):
        xs.append(np.array(f(xs[-1], plant.trim_params, NO_WIND)).ravel())
    return np.array(xs)


@functools.lru_cache(maxsize=None)
def _plant(species):
    return build_plant(species)


#: the fine reference of the averaged fidelity's convergence: nodes per half-stroke, RK4 steps per beat
REFERENCE_POINTS, REFERENCE_STEPS = 48, 8


def _averaged_error(species, points, steps, beats=20):
    """Largest difference over ``beats`` open-loop beats from 0.1 U / 0.1 rad (every state),
    relative to that state's largest response, of the averaged fidelity's beat on ``points``
    nodes and ``steps`` RK4 steps against 48 nodes and 8 RK4 steps per beat."""
    coarse = _averaged_run(species, points, steps, beats)
    fine = _averaged_run(species, REFERENCE_POINTS, REFERENCE_STEPS, beats)
    states = [i for i in range(12) if i != I["psi_b"]]
    return max(np.max(np.abs(coarse[:, i] - fine[:, i])) / np.max(np.abs(fine[:, i])) for i in states)


@pytest.mark.parametrize("species, steps", [("fruit_fly", 1), ("hawkmoth", 2)])
def test_averaged_steps_per_beat_follow_the_fastest_mode(species, steps):
    """The averaged fidelity's RK4 steps per beat (:func:`mavctl.dynamics.steps_for`) keep the
    response within the 1% convergence tolerance of a fine reference (48 nodes, 8 steps)."""
    plant = _plant(species)
    stepper = sim.stepper(plant, "averaged")
    assert stepper.steps_per_beat == dyn.steps_for(plant.A, plant.flap_frequency) == steps
    assert _averaged_error(species, sim.AVERAGED_POINTS_PER_HALFSTROKE, steps) < 0.01


def test_one_averaged_step_per_beat_is_too_coarse_for_the_hawkmoth():
    """The failing case of the 1% convergence criterion: the hawkmoth (|λ|max/n = 1.28) with one
    RK4 step per beat."""
    assert _averaged_error("hawkmoth", sim.AVERAGED_POINTS_PER_HALFSTROKE, 1) > 0.01


@pytest.mark.slow
@pytest.mark.parametrize("species, steps", [("fruit_fly", 1), ("hawkmoth", 2)])
def test_six_averaging_nodes_are_too_few(species, steps):
    """The failing case of the 1% convergence criterion for the averaging nodes: 6 per half-stroke
    (the fidelity's :data:`mavctl.simulators.AVERAGED_POINTS_PER_HALFSTROKE` pass it)."""
    assert sim.AVERAGED_POINTS_PER_HALFSTROKE > 6
    assert _averaged_error(species, 6, steps) > 0.01


def _hover_drift(plant, beat) -> float:
    """One beat of ``beat`` from the hover at the plant's trim: the largest |x_next| in state scales."""
    x_next = np.array(beat(np.zeros(12), plant.trim_params, NO_WIND)).ravel()
    return float(np.max(np.abs(x_next) / state_scales(plant.vehicle, plant.flap_frequency)))


@pytest.mark.parametrize("species", ["fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee"])
def test_the_hover_is_the_averaged_fidelitys_equilibrium(species):
    """The criterion: from the hover, one beat of the averaged fidelity at zero input and wind
    moves no state by more than 1e-9 of its scale (the defect correction puts the plant's trim,
    solved on the 24-node average, back on the coarse average's equilibrium; measured ~3e-16)."""
    plant = _plant(species)
    x_next, mean = sim.stepper(plant, "averaged")(np.zeros(12), np.zeros(len(plant.inputs)), NO_WIND)
    scale = state_scales(plant.vehicle, plant.flap_frequency)
    assert np.max(np.abs(x_next) / scale) < 1e-9 and np.max(np.abs(mean) / scale) < 1e-9


@pytest.mark.parametrize("species", ["fruit_fly", "hawkmoth"])
def test_without_the_defect_correction_the_hover_drifts(species):
    """The failing case of the equilibrium criterion: the same nodes without the defect correction
    drift by more than 1e-7 of a state scale a beat (fruit fly ~3e-6 in w at 8 nodes), while the
    corrected beat stays within 1e-9."""
    plant = _plant(species)
    steps, trim = dyn.steps_for(plant.A, plant.flap_frequency), tuple(plant.trim_params)
    raw = sim.averaged_beat(plant.model, steps, trim, sim.AVERAGED_POINTS_PER_HALFSTROKE, corrected=False)
    assert _hover_drift(plant, raw) > 1e-7
    assert _hover_drift(plant, sim.averaged_beat(plant.model, steps, trim)) < 1e-9


@pytest.mark.parametrize("fidelity", ["averaged", "resolved"])
def test_the_steppers_numeric_calls_are_the_casadi_calls(fly, fidelity):
    """The steppers call their beat through numpy buffers (``Function.buffer``) and, for many
    vehicles at once, one mapped call: both give the plain CasADi call's values bit for bit."""
    step = sim.stepper(fly, fidelity)
    x, u = _state(fly), 0.1 * fly.limits.upper
    x0 = x + step.trim.orbit_state if fidelity == "resolved" else x
    params = step.params0 + step.mixer @ u
    plain = np.array(step.f(x0, params, NO_WIND)[0] if fidelity == "resolved" else step.f(x0, params, NO_WIND)).ravel()
    x_next, _mean = step(x, u, NO_WIND)
    offset = step.trim.orbit_state if fidelity == "resolved" else 0.0
    assert np.array_equal(x_next, plain - offset)
    X, U = np.array([x, 0.5 * x, 0 * x]), np.array([u, -u, 0 * u])
    many_next, many_mean = step.many(X, U, np.zeros((3, 3)))
    for i in range(3):
        one_next, one_mean = step(X[i], U[i], NO_WIND)
        assert np.array_equal(many_next[i], one_next) and np.array_equal(many_mean[i], one_mean)


def _rows_of_at_most_two_unit_terms(M: np.ndarray) -> bool:
    return bool(np.all((M != 0).sum(axis=1) <= 2) and np.all(np.abs(M[M != 0]) == 1.0))


def test_every_mixer_row_sums_at_most_two_unit_terms():
    """What lets the steppers form params0 + mixer·u with ``ndarray.dot`` and the batch with ``@``
    and still agree bit for bit (every order of such a sum rounds once, alike); the failing cases:
    a row of three terms, a coefficient of 0.5."""
    from mavctl.plant import MIXER, mixer_matrix

    assert _rows_of_at_most_two_unit_terms(mixer_matrix(tuple(MIXER)))
    assert not _rows_of_at_most_two_unit_terms(np.array([[1.0, -1.0, 1.0]]))
    assert not _rows_of_at_most_two_unit_terms(np.array([[0.5, 0.0]]))


def test_without_function_buffer_the_plain_call_gives_the_same_values(fly, monkeypatch):
    """The fallback of :func:`mavctl.simulators.numeric` (a CasADi without ``Function.buffer``),
    on a mapped beat whose arguments are matrices."""
    step = sim.stepper(fly, "averaged")
    f = step.f.map(2)
    X, P, W = np.ravel([_state(fly), 0.5 * _state(fly)]), np.ravel([step.params0] * 2), np.zeros(6)
    buffered = sim.numeric(f)
    assert isinstance(buffered, sim.NumericCall)

    def no_buffer(_f):
        raise AttributeError("'Function' object has no attribute 'buffer'")

    monkeypatch.setattr(sim, "NumericCall", no_buffer)
    plain = sim.numeric(f)
    assert np.array_equal(plain(X, P, W)[0], buffered(X, P, W)[0])


def test_plants_of_one_vehicle_share_the_one_beat_maps():
    """The designs of one vehicle (one plant each) get the same compiled averaged and resolved
    beats and the same periodic trim, built once."""
    a, b = design_for("bumblebee", "lqr"), design_for("bumblebee", "pole_placement")
    assert a.plant is not b.plant
    for fidelity in ("averaged", "resolved"):
        sa, sb = sim.stepper(a.plant, fidelity), sim.stepper(b.plant, fidelity)
        assert sa is not sb and sa.f is sb.f
    assert sim.stepper(a.plant, "resolved").trim is sim.stepper(b.plant, "resolved").trim


# -- the Monte Carlo ----------------------------------------------------------------------------

@pytest.mark.parametrize("continuous", [False, True])
def test_batched_monte_carlo_is_the_sample_loop(continuous):
    """Batched over samples, the closed-loop measure equals the sample-by-sample one bit for bit,
    including the samples whose inertia is not positive definite (inf), discrete and continuous."""
    c = design_for("fruit_fly", "lqr")
    if continuous:
        c = Controller.from_gain(c.plant, c.K, dt=None, name="continuous")
    nom = rb._nominal(c, c.plant)
    factors = rb.draw_factors(nom, 60, 0.9, seed=3)
    loop = np.array([rb._closed_loop_measure(nom, f) for f in factors])
    assert np.isinf(loop).any() and np.isfinite(loop).any()
    assert np.array_equal(rb.closed_loop_measures(nom, factors), loop)


def test_a_process_pool_gives_the_in_process_values(monkeypatch):
    """Campaigns up to IN_PROCESS_SAMPLES run here whatever ``workers`` says; forced onto a pool
    the same campaign gives the same values."""
    c = design_for("fruit_fly", "lqr")
    kwargs = dict(samples=60, spread=0.4, seed=7, batch_size=20)
    here = rb.monte_carlo(c, workers=2, **kwargs)
    monkeypatch.setattr(rb, "IN_PROCESS_SAMPLES", 0)
    pooled = rb.monte_carlo(c, workers=2, **kwargs)
    assert np.array_equal(here.values, pooled.values) and here.worst_factors == pooled.worst_factors


# -- the command line's imports ---------------------------------------------------------------

def _heavy_modules_after(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code + f"\nimport sys; print([m for m in {HEAVY!r} if m in sys.modules])"],
                         capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
    return eval(out)  # noqa: S307 - our own list literal


def test_the_command_line_imports_no_heavy_module():
    assert _heavy_modules_after("import mavctl.cli") == []


@pytest.mark.parametrize("argv", [["verify", "/no/such/file", "lqr"], ["design", "fruit_fly", "/no/spec.toml"],
                                  ["verify", "fruit_fly", "lqr", "--fidelity", "bogus"]])
def test_a_bad_file_is_refused_before_the_heavy_imports(argv):
    code = f"from mavctl.cli import main\nassert main({argv!r}) == 2"
    assert _heavy_modules_after(code) == []


def test_the_plant_module_imports_the_heavy_modules():
    """The failing case of the structural check above: the pipeline does import them."""
    assert set(_heavy_modules_after("import mavctl.plant")) >= {"control", "casadi"}


# -- Gauss–Legendre -----------------------------------------------------------------------------

def test_the_gauss_legendre_rule_is_cached_and_read_only():
    nodes, weights = unit_gauss_legendre(7)
    x, w = np.polynomial.legendre.leggauss(7)
    np.testing.assert_array_equal(nodes, 0.5 * (x + 1.0))
    np.testing.assert_array_equal(weights, 0.5 * w)
    assert weights.sum() == pytest.approx(1.0, abs=1e-15)
    assert unit_gauss_legendre(7)[0] is nodes
    with pytest.raises(ValueError):
        nodes[0] = 0.0
