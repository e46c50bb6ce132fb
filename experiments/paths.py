"""Every path the experiments read or write, in one place."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
#: Where results go: ``$BEAMTRACER_RESULTS`` or ``results/`` in the repository.
RESULTS = Path(os.environ.get("BEAMTRACER_RESULTS", ROOT / "results"))
REFERENCES = RESULTS / "references"


def scene_file(name: str) -> Path:
    return SCENES / f"{name}.json"


def result_dir(experiment: str, quick: bool = False) -> Path:
    """``results/<experiment>/``; quick runs go to ``results/quick/<experiment>/`` (not committed)."""
    d = RESULTS / "quick" / experiment if quick else RESULTS / experiment
    d.mkdir(parents=True, exist_ok=True)
    return d
