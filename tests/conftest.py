import subprocess
import sys
from pathlib import Path

import pytest

from mavctl.vehicle import load_vehicle

SPECIES = ("fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(params=SPECIES)
def species(request):
    return request.param


@pytest.fixture
def vehicle(species):
    return load_vehicle(species)


@pytest.fixture
def fruit_fly_text():
    return (ROOT / "plants" / "fruit_fly.toml").read_text()


@pytest.fixture(scope="session")
def plants():
    """``plants(species, method="analytical", inputs=None)``: the hover plant, one strip model
    and trim per species shared by the whole session (plants are immutable)."""
    from mavctl.plant import build_plant

    cache: dict[tuple, object] = {}

    def get(species: str, method: str = "analytical", inputs: tuple[str, ...] | None = None):
        key = (species, method, None if inputs is None else tuple(inputs))
        if key not in cache:
            if (species, "analytical", None) not in cache:
                cache[(species, "analytical", None)] = build_plant(species)
            a = cache[(species, "analytical", None)]
            cache[key] = build_plant(a.vehicle, method=method, inputs=inputs, model=a.model, trim=a.trim)
        return cache[key]

    return get


def run_cli(*args: str, cwd: Path = ROOT, **kwargs):
    """Run ``python -m mavctl ARGS`` in a subprocess; returns the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "mavctl", *args], capture_output=True, text=True, cwd=cwd,
                          **kwargs)


@pytest.fixture
def cli():
    """The :func:`run_cli` helper as a fixture."""
    return run_cli
