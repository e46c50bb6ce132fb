"""What is saved beside every result: commit, package versions, CPU, backend, settings."""

from __future__ import annotations

import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("beamtracer", "drjit", "mitsuba", "numpy", "scikit-image", "colour-science", "OpenEXR",
            "flip-evaluator")


@lru_cache(maxsize=1)
def commit() -> str:
    """The git commit of the working tree (``+dirty`` when its code has changes).

    Changes under ``results/`` do not count: a ``reproduce`` run rewrites them
    experiment after experiment, and they are its outputs, not its inputs.
    """
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!results"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev or "unknown") + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


@lru_cache(maxsize=1)
def cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def meta(settings: dict | None = None) -> dict:
    """The provenance record written as ``meta.json`` (and inside render statistics)."""
    import os

    from . import backend
    return {"commit": commit(), "versions": versions(), "cpu": cpu(), "cores": os.cpu_count(),
            "platform": platform.platform(), **backend.describe(), "settings": settings or {}}
