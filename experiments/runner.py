"""``beamtracer reproduce``: run the experiments, each into ``results/<name>/``.

The registry: each experiment is a module of this package that defines
``EXPERIMENT`` (:class:`experiments.harness.Experiment`: its name, how it
runs, and what the report says of it); :data:`EXPERIMENTS` lists them in the
order ``reproduce`` runs them, and ``report`` (``results/REPORT.md``), run last,
writes a section for each that has one, in the same order. Without names,
``reproduce`` runs every experiment but those marked ``by_default=False``
(long benchmarks: ``beamtracer reproduce bench_vs_mitsuba`` runs one). The
modules are imported when run, so naming an unknown experiment fails at once.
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
    "bench_vs_mitsuba": "experiments.bench_vs_mitsuba",
    "report": "experiments.report",
}


def experiment(name: str):
    """The :class:`experiments.harness.Experiment` registered as ``name``."""
    e = importlib.import_module(EXPERIMENTS[name]).EXPERIMENT
    if e.name != name:
        raise RuntimeError(f"{EXPERIMENTS[name]}.EXPERIMENT is named {e.name!r}, registered as {name!r}")
    return e


def run(names=None, quick: bool = False, force: bool = False, engine=None) -> dict[str, float]:
    """Run experiments by name (by default all those marked ``by_default``); return seconds per
    experiment.

    ``engine`` (:mod:`experiments.cluster`) runs the timing points of the experiments that have
    them (``Experiment.points``: the sweeps of Figs. 13, 14 and ``sweep``); everything else, ground
    truths included, runs in this process. None: everything here.
    """
    from beamtracer.errors import SettingsError
    names = [n for n in EXPERIMENTS if experiment(n).by_default] if not names else list(names)
    for n in names:
        if n not in EXPERIMENTS:
            raise SettingsError(f"unknown experiment {n!r} (known: {', '.join(EXPERIMENTS)})")
    took = {}
    for n in names:
        t0 = time.perf_counter()
        e = experiment(n)
        away = engine is not None and e.points
        print(f"== {n}" + (f" (points on the {engine.name})" if away else ""))
        e.run(quick=quick, force=force, **({"engine": engine} if away else {}))
        took[n] = time.perf_counter() - t0
        print(f"== {n}: {took[n]:.1f} s")
    return took
