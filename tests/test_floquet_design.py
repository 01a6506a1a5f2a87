"""design_model = "floquet": a once-per-wingbeat design on the monodromy plant of the periodic hover.

The gain must be stable on the Floquet plant itself (Φ − ΓK, with the position integrators),
``Controller.design_model()`` must return that plant, the spec must ask for a discrete
once-per-beat design, and the gain passes the default scenarios at the resolved fidelity.
"""

import re

import numpy as np
import pytest

from conftest import SPECIES
from mavctl import floquet as fq
from mavctl.controllers import design_for, load_spec
from mavctl.controllers.base import augment_with_integrators
from mavctl.controllers.spec import parse_spec
from mavctl.errors import SpecFileError

TYPES = ("lqr", "pole_placement", "mpc")


def floquet_spec(kind: str, **changes) -> object:
    """The bundled spec ``kind`` with design_model = "floquet" (and ``changes``)."""
    spec = load_spec(kind)
    text = open(spec.path).read()
    text = re.sub(r'(?m)^design_model = .*$', 'design_model = "floquet"', text)
    for key, value in changes.items():
        text = re.sub(rf'(?m)^{key} = .*$', f'{key} = {value}', text)
    import tomllib

    return parse_spec(tomllib.loads(text), f"<floquet {kind}>")


@pytest.fixture(scope="module")
def controllers():
    cache = {}

    def get(species, kind):
        if (species, kind) not in cache:
            cache[(species, kind)] = design_for(species, floquet_spec(kind))
        return cache[(species, kind)]

    return get


@pytest.mark.parametrize("kind", TYPES)
def test_floquet_gain_is_stable_on_the_monodromy_plant(kind, controllers):
    c = controllers("hawkmoth", kind)
    Phi, Gamma, beat = fq.floquet_plant(c.plant, c.inputs)
    dt = c.plant.dt
    assert beat == pytest.approx(dt, rel=1e-12)  # a stroke-amplitude trim keeps n
    A, B = augment_with_integrators(Phi, Gamma, dt) if c.integral else (Phi, Gamma)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ c.K))) < 1
    # design_model() is that plant (robustness uses it), and the design is reported as "floquet"
    A2, B2, dt2 = c.design_model()
    assert np.allclose(A2, A, rtol=1e-12, atol=0) and np.allclose(B2, B, rtol=1e-12, atol=0) and dt2 == dt
    assert c.dt == dt
    assert c.to_dict()["design_model"] == "floquet"
    # ... and it is not the averaged ZOH plant's gain
    averaged = design_for("hawkmoth", kind, plant=c.plant)
    assert averaged.to_dict()["design_model"] != "floquet"
    assert not np.allclose(averaged.K, c.K, rtol=1e-3)


@pytest.mark.parametrize("changes, key", [({"time": '"continuous"'}, "time"),
                                          ({"sample_wingbeats": "2"}, "sample_wingbeats")])
def test_floquet_needs_a_discrete_once_per_beat_spec(changes, key):
    with pytest.raises(SpecFileError, match=rf'design_model = "floquet".*{key}'):
        floquet_spec("lqr", **changes)


def test_nmpc_refuses_the_floquet_model():
    with pytest.raises(SpecFileError, match="design_model: nmpc"):
        floquet_spec("nmpc")


def test_unknown_design_model_names_the_choices():
    with pytest.raises(SpecFileError, match="floquet"):
        parse_spec({"name": "x", "type": "lqr", "design_model": "monodromy"})


@pytest.mark.slow
@pytest.mark.parametrize("species", SPECIES)
def test_floquet_lqr_passes_the_default_scenarios_at_the_resolved_fidelity(species, controllers):
    from mavctl.verify import verify

    c = controllers(species, "lqr")
    result = verify(c, fidelities=("resolved",), margins=False)
    failed = [(r.scenario, r.failures) for r in result.runs if not r.passed]
    assert not failed
