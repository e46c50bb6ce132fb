"""Shared fixtures, and the one hypothesis profile of the property tests.

The property tests (``tests/test_beamtracer.py``, ``tests/test_soft.py``,
``tests/test_specular.py``) draw random scenes with ``@given`` and no settings of
their own: the profile below gives them their example count
(``BEAMTRACER_PROPERTY_EXAMPLES``, default ``oracle.PROPERTY_EXAMPLES_DEFAULT``;
``make test-full`` sets 200), no deadline, and derandomised examples, so a run
is reproducible. Each example keeps its full strength (scene size, 16×16 rays
per uniform region); only their number changes.

numpy's BLAS runs on one thread (``OPENBLAS_NUM_THREADS=1`` unless set): the
tests' matrix products are small (points × a few planes), and on a loaded
machine its threads wait on each other (measured here: a 200 000 × 3 by 3 × 6
product 4–20 ms on one thread, 200–460 ms on two).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # before numpy is first imported (by oracle)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

import oracle  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


def pytest_configure(config):
    """The property tests' hypothesis profile, before any test module is imported."""
    try:
        n = oracle.property_examples()
    except ValueError as e:
        raise pytest.UsageError(str(e)) from None
    config.property_examples = n
    settings.register_profile("beamtracer-property", max_examples=n, deadline=None, derandomize=True,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile("beamtracer-property")


def pytest_report_header(config):
    return f"property tests: {config.property_examples} random scenes each (BEAMTRACER_PROPERTY_EXAMPLES)"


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
