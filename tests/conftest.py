"""Shared fixtures, and the one hypothesis profile of the property tests.

The property tests (``tests/test_beamtracer.py``, ``tests/test_soft.py``,
``tests/test_specular.py``) draw random scenes with ``@given`` and no settings of
their own: the profile below gives them their example count
(``BEAMTRACER_PROPERTY_EXAMPLES``, default ``oracle.PROPERTY_EXAMPLES_DEFAULT``;
``make test-full`` sets 200), no deadline, and derandomised examples, so a run
is reproducible. Each example keeps its full strength (scene size, 16×16 rays
per uniform region); only their number changes.
"""

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

import oracle

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"

try:
    PROPERTY_EXAMPLES = oracle.property_examples()
except ValueError as e:
    raise pytest.UsageError(str(e)) from None
settings.register_profile("beamtracer-property", max_examples=PROPERTY_EXAMPLES, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("beamtracer-property")


def pytest_report_header(config):
    return f"property tests: {PROPERTY_EXAMPLES} random scenes each (BEAMTRACER_PROPERTY_EXAMPLES)"


@pytest.fixture(scope="session")
def scenes_dir() -> Path:
    return SCENES


@pytest.fixture(scope="session")
def load_scene():
    """Load a committed scene by name (cached for the session)."""
    from beamtracer import scene
    cache = {}

    def load(name: str):
        if name not in cache:
            cache[name] = scene.load(SCENES / f"{name}.json")
        return cache[name]
    return load
