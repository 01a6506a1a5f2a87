"""The NMPC's direct real-time iteration (mavctl.controllers.nmpc.rti) against sqpmethod's.

The direct law runs in closed loop (``simulate``, with the preview the closed loop passes);
the sqpmethod law of the same design (``direct=False``) is stepped beside it on the same
measured states, references and previews.  Per sample they must agree, input by input, to
1e-9 of the input's half range with qrqp (the same active-set QP on the same data: only
round-off may differ) and 1e-6 with hpipm (its interior point stops at 1e-8 residuals), the
same bounds as tests/test_export_nmpc.py; the multipliers (the next warm start) to the same
fraction of their largest; and the statuses, iteration counts and fallbacks exactly.  The
scenarios include gusts strong enough to saturate the inputs and to make the soft attitude
bound active (checked), runs that fall back and the converged hover (Solve_Succeeded).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavctl.closed_loop import simulate
from mavctl.controllers import design
from mavctl.controllers.nmpc import NMPCController
from mavctl.controllers.nmpc import direct_rti
from mavctl.controllers.spec import load_spec
from mavctl.scales import state_scales
from mavctl.scenarios import load_scenarios

QRQP_BOUND, HPIPM_BOUND = 1e-9, 1e-6
BOUNDS = {"qrqp": QRQP_BOUND, "hpipm": HPIPM_BOUND}
SCENARIOS = {s.name: s for s in load_scenarios()}


def nmpc_spec(**nmpc):
    spec = load_spec("nmpc")
    return dataclasses.replace(spec, nmpc=dataclasses.replace(spec.nmpc, **nmpc))


def stronger(name: str, factor: float, beats: int = 80):
    """A default gust scenario ``factor`` × stronger, shortened to ``beats``."""
    s = SCENARIOS[name]
    return dataclasses.replace(s, speed=dataclasses.replace(s.speed, value=s.speed.value * factor), beats=beats)


@pytest.fixture(scope="module")
def laws(plants):
    """``laws(species, qpsol)`` -> (direct RTI law, sqpmethod law) of one design."""
    cache = {}

    def get(species, qpsol):
        if (species, qpsol) not in cache:
            c = design(plants(species, "blade-element"), nmpc_spec(qpsol=qpsol))
            assert c.design.ocp.rti is not None and c.design.preview_ocp.rti is not None
            cache[species, qpsol] = c, NMPCController(c.design, direct=False)
        return cache[species, qpsol]

    return get


class Beside:
    """The direct law in the closed loop, the sqpmethod law stepped beside it.  Per sample:
    |Δu| / half range, |Δλ| / max |λ| (the multipliers the next sample starts from), both laws'
    statuses, iterations and whether they fell back; ``bound_active``: samples where a path
    constraint (the soft attitude bound) has a nonzero multiplier."""

    def __init__(self, direct: NMPCController, sqp: NMPCController):
        self.direct, self.sqp = direct, sqp
        self.inputs, self.dt, self.plant, self.name = direct.inputs, direct.dt, direct.plant, direct.name
        lim = direct.plant.limits
        self.half = 0.5 * (lim.upper - lim.lower)
        ocp = direct.design.preview_ocp
        self.path = np.array(ocp.lbg).ravel() != np.array(ocp.ubg).ravel()
        self.reset()

    @property
    def preview_samples(self):
        return self.direct.preview_samples

    @property
    def fallback_counts(self):
        return self.direct.fallback_counts

    def reset(self):
        self.direct.reset()
        self.sqp.reset()
        self.du, self.dlam, self.records, self.bound_active = [], [], [], 0

    def step(self, x, reference=None, preview=None):
        laws = (self.direct, self.sqp)
        before = [law.fallbacks for law in laws]
        u, v = (law.step(x, reference, preview=preview) for law in laws)
        self.du.append(float(np.max(np.abs(u - v) / self.half)))
        self.records.append(tuple((law.last_status, law.last_iterations, law.fallbacks - b)
                                  for law, b in zip(laws, before)))
        if self.sqp._lam_g is not None and self.direct._lam_g is not None:
            lam = [np.concatenate([np.asarray(law._lam_x, float).ravel(), np.asarray(law._lam_g, float).ravel()])
                   for law in laws]
            self.dlam.append(float(np.max(np.abs(lam[0] - lam[1])) / max(1.0, np.max(np.abs(lam[1])))))
            self.bound_active += bool(np.any(np.asarray(self.sqp._lam_g, float).ravel()[self.path] != 0))
        return u


def beside(laws, species, qpsol, scenario, fidelity) -> tuple[Beside, object]:
    b = Beside(*laws(species, qpsol))
    return b, simulate(b, scenario, fidelity)


def assert_same(b: Beside, bound: float, what) -> None:
    """The criterion: inputs and multipliers within ``bound``, statuses, iterations, fallbacks equal."""
    assert max(b.du) <= bound, (what, "inputs", max(b.du))
    assert max(b.dlam, default=0.0) <= bound, (what, "multipliers", max(b.dlam))
    for k, (direct, sqp) in enumerate(b.records):
        assert direct == sqp, (what, "sample", k, "status, iterations, fallback", direct, sqp)


CASES = [  # species, scenario, fidelity
    ("fruit_fly", "mode2_pitch_oscillation", "linear"),
    ("fruit_fly", stronger("gust_side", 4), "linear"),
    ("fruit_fly", stronger("gust_side", 8), "averaged"),        # saturates, falls back, diverges
    ("hawkmoth", stronger("gust_side", 8), "linear"),
    ("hawkmoth", stronger("gust_head_on", 8), "linear"),         # falls back
    ("hawkmoth", stronger("gust_vertical", 8), "averaged"),
]


@pytest.mark.slow
@pytest.mark.parametrize("qpsol", ["qrqp", "hpipm"])
def test_direct_rti_equals_sqpmethod_in_closed_loop(laws, qpsol):
    seen = {"saturated": 0, "bound active": 0, "fallbacks": 0, "Solve_Succeeded": 0, "Maximum_Iterations_Exceeded": 0}
    for species, scenario, fidelity in CASES:
        scenario = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
        b, run = beside(laws, species, qpsol, scenario, fidelity)
        assert_same(b, BOUNDS[qpsol], (species, scenario.name, fidelity))
        lim = b.plant.limits
        seen["saturated"] += int(np.sum(np.isclose(run.u_command, lim.upper) | np.isclose(run.u_command, lim.lower)))
        seen["bound active"] += b.bound_active
        seen["fallbacks"] += sum(r[0][2] for r in b.records)
        for r in b.records:
            seen[r[0][0]] = seen.get(r[0][0], 0) + 1
    if qpsol == "hpipm":      # its trajectories recover here; its failed solves: the next test
        seen.pop("fallbacks")
    assert all(n > 0 for n in seen.values()), str(seen)     # every path was taken


@pytest.mark.parametrize("qpsol", ["qrqp", "hpipm"])
def test_failed_solves_and_nan_match_sqpmethod(laws, qpsol):
    """Random states up to 10× the state scales: the first input leaves the limits or the model
    stops being finite (Non_Regular_Sensitivities); both laws fall back alike, cold-starting after."""
    direct, sqp = laws("fruit_fly", qpsol)
    scales = state_scales(direct.plant.vehicle, direct.plant.flap_frequency)
    rng = np.random.default_rng(0)
    statuses = set()
    for magnitude in (0.3, 1.0, 10.0):
        direct.reset()
        sqp.reset()
        for x in rng.uniform(-1, 1, (12, 12)) * scales * magnitude:
            u, v = direct.step(x), sqp.step(x)
            assert (direct.last_status, direct.last_iterations, direct.fallbacks) == \
                   (sqp.last_status, sqp.last_iterations, sqp.fallbacks), magnitude
            np.testing.assert_allclose(u, v, rtol=0, atol=BOUNDS[qpsol] * np.max(np.abs(v)))
            statuses.add(direct.last_status)
    assert "Non_Regular_Sensitivities" in statuses and direct.fallbacks > 0


# -- the criterion fails for a law that is not sqpmethod's ------------------------------------

def test_the_criterion_fails_for_a_perturbed_hessian(laws, monkeypatch):
    """The direct iteration rebuilt with H × (1 + 1e-6) (sqpmethod's QP unchanged)."""
    import casadi

    direct, sqp = laws("fruit_fly", "qrqp")
    hessian = casadi.hessian
    for ocp in (direct.design.ocp, direct.design.preview_ocp):
        monkeypatch.setattr(ocp.rti, "_built", None)
        with monkeypatch.context() as m:
            m.setattr(casadi, "hessian", lambda f, w: (hessian(f, w)[0] * (1 + 1e-6), None))
            ocp.rti.build()
    b, _run = beside(laws, "fruit_fly", "qrqp", stronger("gust_side", 4, beats=30), "linear")
    assert max(b.du) > QRQP_BOUND
    with pytest.raises(AssertionError, match="inputs"):
        assert_same(b, QRQP_BOUND, "perturbed Hessian")


def test_the_criterion_fails_for_a_wrong_multiplier_sign(laws, monkeypatch):
    """λ_g with the wrong sign: the next sample's QP (convex, one solution) gives the same input,
    the multipliers tell it."""
    def flipped(solve):
        def call(*args):
            step = solve(*args)
            return dataclasses.replace(step, lam_g=-step.lam_g)
        return call

    direct, sqp = laws("fruit_fly", "qrqp")
    for ocp in (direct.design.ocp, direct.design.preview_ocp):
        monkeypatch.setattr(ocp.rti, "solve", flipped(ocp.rti.solve))
    b, _run = beside(laws, "fruit_fly", "qrqp", SCENARIOS["mode2_pitch_oscillation"], "linear")
    assert max(b.dlam) > QRQP_BOUND
    with pytest.raises(AssertionError, match="multipliers"):
        assert_same(b, QRQP_BOUND, "wrong multiplier sign")


# -- which problems get the direct iteration -------------------------------------------------

def test_only_the_real_time_iteration_with_gauss_newton_is_direct():
    base = load_spec("nmpc").nmpc
    assert direct_rti(base) and direct_rti(dataclasses.replace(base, qpsol="qrqp"))
    assert direct_rti(dataclasses.replace(base, qpsol="osqp"))
    for change in ({"max_iterations": 2}, {"hessian": "exact"}, {"jit": True}, {"solver": "ipopt"},
                   {"solver": "fatrop"}):
        assert not direct_rti(dataclasses.replace(base, **change)), change


def test_the_sqpmethod_path_stays_selectable(laws, monkeypatch):
    """``direct=False`` solves with the OCP's nlpsol, the default never calls it."""
    import mavctl.controllers.nmpc.controller as nmpc_controller

    calls = []
    original = nmpc_controller._sqpmethod_solve
    monkeypatch.setattr(nmpc_controller, "_sqpmethod_solve", lambda *a: calls.append(1) or original(*a))
    direct, sqp = laws("fruit_fly", "hpipm")
    x = np.zeros(12)
    x[6] = 0.1
    for law in (sqp, direct):
        law.reset()
        law.step(x)
        law.step(0.9 * x)
    assert len(calls) == 2 and direct.last_iterations == 1
    np.testing.assert_allclose(direct.previous_input, sqp.previous_input, rtol=0,
                               atol=HPIPM_BOUND * np.max(np.abs(sqp.previous_input)))
