import os
import pathlib

import pytest
from hypothesis import HealthCheck, settings

# Deadlines are off: the first call of a compiled kernel includes its load time.
settings.register_profile("default", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile(
    "thorough", deadline=None, max_examples=1000, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

DATA = pathlib.Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def shared_data():
    """Public test data kept in the repository (tests/data; see its README)."""
    return DATA


@pytest.fixture
def own_registry(monkeypatch):
    """A copy of the solver registry that the test may add to."""
    from solvers import registry

    monkeypatch.setattr(registry, "_REGISTRY", {f: dict(v) for f, v in registry._REGISTRY.items()})
