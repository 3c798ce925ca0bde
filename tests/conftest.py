import os

import pytest

from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario

# Headless rendering goes through EGL; keep Drake's parser warnings quiet.
os.environ.setdefault("DRAKE_ALLOW_NETWORK", "none")


@pytest.fixture
def scenario():
    return load_scenario(DEFAULT_SCENARIO)
