"""Every path the project reads or writes, in one place (DESIGN §10).

The core owns them so that every layer above it (the references, the
experiments, the command line) finds scenes, results and caches the same way:

- :data:`SCENES`: the catalog's scene files (``scenes/``), read by name with
  :func:`scene_path`;
- :data:`RESULTS`: where results go, ``$BEAMTRACER_RESULTS`` or ``results/``
  in the repository; :data:`REFERENCES` below it holds the Mitsuba references'
  cache, :func:`result_dir` an experiment's folder;
- :func:`cache_dir`: what is kept between processes that is not a result
  (the sphere-light weight tables), ``$BEAMTRACER_CACHE`` or
  ``$XDG_CACHE_HOME/beamtracer``.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The repository (the folder above the package).
ROOT = Path(__file__).resolve().parent.parent
#: The catalog's scene files.
SCENES = ROOT / "scenes"
#: Where results go: ``$BEAMTRACER_RESULTS`` or ``results/`` in the repository.
RESULTS = Path(os.environ.get("BEAMTRACER_RESULTS", ROOT / "results"))
#: The Mitsuba references' cache (DESIGN §7).
REFERENCES = RESULTS / "references"


def scene_file(name: str) -> Path:
    """The catalog's file of scene ``name`` (``scenes/<name>.json``)."""
    return SCENES / f"{name}.json"


def scene_path(arg: str | os.PathLike) -> Path:
    """A scene argument as a path: ``arg`` itself when it exists or names a file (it has a suffix),
    else the catalog's scene of that name when there is one (``cubes`` → ``scenes/cubes.json``)."""
    path = Path(arg)
    if not path.exists() and path.suffix == "" and scene_file(str(arg)).exists():
        return scene_file(str(arg))
    return path


def result_dir(experiment: str, quick: bool = False) -> Path:
    """``results/<experiment>/``; quick runs go to ``results/quick/<experiment>/`` (not committed)."""
    d = RESULTS / "quick" / experiment if quick else RESULTS / experiment
    d.mkdir(parents=True, exist_ok=True)
    return d


def cache_dir() -> Path:
    """Where tables computed once are kept between processes: ``$BEAMTRACER_CACHE``, else
    ``$XDG_CACHE_HOME/beamtracer`` (``~/.cache/beamtracer``)."""
    if os.environ.get("BEAMTRACER_CACHE"):
        return Path(os.environ["BEAMTRACER_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "beamtracer"
