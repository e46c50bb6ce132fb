"""``beamtracer reproduce``: run the experiments, each into ``results/<name>/``.

Each experiment is a module of this package with a ``main(quick=False,
force=False)``; this registry lists them in the order ``reproduce`` runs them.
The figure scripts (Fig. 13, Fig. 14, Images 1–4, textures, sweep) follow the
earlier experiments; ``report`` (``results/REPORT.md``) runs last.
"""

from __future__ import annotations

import importlib
import time

#: name → module (in run order).
EXPERIMENTS = {
    "scenes": "experiments.scenes",
    "rt_vs_mitsuba": "experiments.rt_vs_mitsuba",
    "subdivision": "experiments.subdivision",
    "fig13": "experiments.fig13",
    "fig14": "experiments.fig14",
    "image1": "experiments.image1",
    "image2": "experiments.image2",
    "image3": "experiments.image3",
    "image4": "experiments.image4",
    "textures": "experiments.textures",
    "sweep": "experiments.sweep",
    "report": "experiments.report",
}


def run(names=None, quick: bool = False, force: bool = False) -> dict[str, float]:
    """Run experiments by name (all by default); return seconds per experiment."""
    from beamtracer.errors import SettingsError
    names = list(EXPERIMENTS) if not names else list(names)
    for n in names:
        if n not in EXPERIMENTS:
            raise SettingsError(f"unknown experiment {n!r} (known: {', '.join(EXPERIMENTS)})")
    took = {}
    for n in names:
        t0 = time.perf_counter()
        print(f"== {n}")
        importlib.import_module(EXPERIMENTS[n]).main(quick=quick, force=force)
        took[n] = time.perf_counter() - t0
        print(f"== {n}: {took[n]:.1f} s")
    return took
