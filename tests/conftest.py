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
