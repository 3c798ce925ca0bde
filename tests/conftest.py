import pytest

from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario



@pytest.fixture
def scenario():
    return load_scenario(DEFAULT_SCENARIO)
