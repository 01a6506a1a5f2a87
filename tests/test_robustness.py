"""Robustness: margins are boundaries of closed-loop stability, the disk margin is
conservative; Monte Carlo results are the nominal loop without spread and do not depend
on the workers (local or a Dask cluster)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from mavctl.margins import loop_margins
from mavctl.robustness import monte_carlo

from closed_loop_support import POSITION, controllers  # noqa: F401



def design_plant(plant, discrete, integral):
    """(A, B) of the design model built here (ZOH by one expm; integrators by hand)."""
    A, B = plant.A, plant.B
    n, m = B.shape
    dt = plant.dt
    if discrete:
        M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
        A, B = M[:n, :n], M[:n, n:]
    if integral:
        C = np.zeros((3, n))
        C[[0, 1, 2], POSITION] = 1.0
        lower = [dt * C, np.eye(3)] if discrete else [C, np.zeros((3, 3))]
        A = np.block([[A, np.zeros((n, 3))], lower])
        B = np.vstack([B, np.zeros((3, m))])
    return A, B

# -- margins --------------------------------------------------------------------------------------

def _spectral_radius(A, B, K, factors):
    return float(np.abs(np.linalg.eigvals(A - (B * np.asarray(factors)) @ K)).max())


@pytest.fixture(scope="module")
def margins(controllers):
    cache = {}

    def get(species, spec):
        if (species, spec) not in cache:
            cache[(species, spec)] = loop_margins(controllers(species, spec))
        return cache[(species, spec)]

    return get


MARGIN_CASES = [("hawkmoth", "lqr"), ("hawkmoth", "pole_placement"), ("fruit_fly", "lqr"),
                ("bumblebee", "pole_placement")]


@pytest.mark.parametrize("species, spec", MARGIN_CASES)
def test_loop_at_a_time_margins_are_stability_boundaries(controllers, margins, species, spec):
    c = controllers(species, spec)
    m = margins(species, spec)
    A, B = design_plant(c.plant, True, c.integral)
    K = c.K
    m_in = len(c.inputs)
    assert set(m.loops) == set(c.inputs)
    assert _spectral_radius(A, B, K, np.ones(m_in)) < 1

    def rho(j, f):
        d = np.ones(m_in, dtype=complex)
        d[j] = f
        return _spectral_radius(A, B, K, d)

    for j, name in enumerate(c.inputs):
        loop = m.loops[name]
        gm, gr, pm = loop.gain_margin, loop.gain_reduction_margin, loop.phase_margin_deg
        assert gm > 1 and 0 <= gr < 1 and pm > 0
        if math.isfinite(gm):
            assert rho(j, 0.99 * gm) < 1 < rho(j, 1.01 * gm), name
        if gr > 0:
            assert rho(j, 1.01 * gr) < 1 < rho(j, 0.99 * gr), name
        else:
            assert rho(j, 1e-6) < 1                  # the loop may be opened altogether
        if math.isfinite(pm):
            for sign in (1, -1):
                assert rho(j, np.exp(1j * sign * math.radians(0.99 * pm))) < 1, name
            assert max(rho(j, np.exp(1j * sign * math.radians(1.01 * pm))) for sign in (1, -1)) > 1, name


def _disk_interval(alpha):
    return (1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)


@pytest.mark.parametrize("species, spec", MARGIN_CASES)
def test_disk_margin_is_conservative(controllers, margins, species, spec):
    """The (balanced) disk margin α guarantees every loop — one at a time or all at once —
    any gain in [(1 − α/2)/(1 + α/2), (1 + α/2)/(1 − α/2)] and any phase within ±2·atan(α/2)."""
    c = controllers(species, spec)
    m = margins(species, spec)
    alpha = m.disk_margin
    assert 0 < alpha < 2
    lo, hi = _disk_interval(alpha)
    phase = math.degrees(2 * math.atan(alpha / 2))
    assert m.disk_phase_margin == pytest.approx(phase, rel=1e-9)
    # the margin is the minimum over a (refined) frequency grid: allow its resolution
    slack = 1e-4
    for name, loop in m.loops.items():
        assert loop.gain_margin >= hi * (1 - slack), name
        assert loop.gain_reduction_margin <= lo * (1 + slack), name
        assert loop.phase_margin_deg >= phase * (1 - slack), name
    A, B = design_plant(c.plant, True, c.integral)
    m_in = len(c.inputs)
    for f in (0.98 * hi, 1.02 * lo, np.exp(0.98j * math.radians(phase)), np.exp(-0.98j * math.radians(phase))):
        assert _spectral_radius(A, B, c.K, np.full(m_in, f)) < 1, f


def test_disk_gain_margin_is_the_factor(margins):
    m = margins("hawkmoth", "lqr")
    assert m.disk_gain_margin == pytest.approx(_disk_interval(m.disk_margin)[1], rel=1e-9)


# -- Monte Carlo ------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", ["lqr", "pole_placement"])
def test_monte_carlo_without_spread_is_the_nominal_loop(controllers, plants, spec):
    c = controllers("hawkmoth", spec)
    nominal = float(np.abs(c.closed_loop_eigenvalues).max())
    r = monte_carlo(c, samples=10, spread=0.0, workers=1)
    assert r.fraction_stable == 1.0 and r.measure == "spectral radius"
    assert r.worst == pytest.approx(nominal, rel=1e-9)
    assert np.allclose(r.values, nominal, rtol=1e-9, atol=0)
    # on the blade-element plant (what `verify` perturbs): the nominal gain on that plant
    pb = plants("hawkmoth", "blade-element")
    A, B = design_plant(pb, True, c.integral)
    truth = monte_carlo(c, pb, samples=5, spread=0.0, workers=1)
    assert truth.worst == pytest.approx(_spectral_radius(A, B, c.K, np.ones(len(c.inputs))), rel=1e-9)


def test_monte_carlo_does_not_depend_on_the_workers(controllers):
    c = controllers("fruit_fly")
    kwargs = dict(samples=120, spread=0.4, seed=7, batch_size=20)
    serial = monte_carlo(c, workers=1, **kwargs)
    pooled = monte_carlo(c, workers=2, **kwargs)
    assert np.array_equal(serial.values, pooled.values)
    assert serial.fraction_stable == pooled.fraction_stable and serial.worst == pooled.worst
    assert serial.worst_factors == pooled.worst_factors
    other = monte_carlo(c, workers=1, **{**kwargs, "seed": 8})
    assert not np.array_equal(other.values, serial.values)


def test_monte_carlo_large_spread(controllers):
    c = controllers("hawkmoth")
    s = 0.9
    r = monte_carlo(c, samples=200, spread=s, seed=3, workers=1)
    assert 0.0 <= r.fraction_stable <= 1.0
    assert r.fraction_stable == pytest.approx(np.mean(r.values < 1.0), abs=1e-12)
    assert r.fraction_stable < 1.0                    # ±90 % on every parameter breaks some samples
    assert r.worst == r.values.max() and r.worst > 1.0
    f = r.worst_factors.to_dict()          # as in the JSON output
    assert set(f) >= {"mass", "inertia", "stability_derivatives", "control_derivatives_max_deviation"}
    assert 1 - s <= f["mass"] <= 1 + s
    assert len(f["inertia"]) == 4 and all(1 - s <= x <= 1 + s for x in f["inertia"])
    assert len(f["stability_derivatives"]) == 8       # the closed forms' eight nonzero derivatives
    assert all(1 - s <= x <= 1 + s for x in f["stability_derivatives"])
    assert 0 <= f["control_derivatives_max_deviation"] <= s


@pytest.mark.slow
def test_monte_carlo_on_a_dask_cluster_equals_the_local_run(controllers):
    """The campaign leaves the machine through a Dask scheduler and comes back identical."""
    distributed = pytest.importorskip("distributed")
    c = controllers("bumblebee", "lqr")
    local = monte_carlo(c, samples=40, spread=0.2, seed=3, workers=1, batch_size=10)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = monte_carlo(c, samples=40, spread=0.2, seed=3, scheduler=cluster.scheduler_address, batch_size=10)
    np.testing.assert_array_equal(remote.values, local.values)
    assert remote.fraction_stable == local.fraction_stable and remote.worst == local.worst
