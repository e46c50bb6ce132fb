from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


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
