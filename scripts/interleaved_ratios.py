"""Warm render times of rt and bt at 1×1 and 8×8 beside Mitsuba's stock ``direct``, interleaved.

    python scripts/interleaved_ratios.py SCENE [--width 1024] [--repeats 3] [--accel embree|grid] [--grid 70]

One process, a warm-up render of each, then the five renderers in turn
(``experiments.timing.interleaved``), the median render phase of each: our ray
tracer and beam tracer at ``--subdiv 1`` and ``8`` on one prebuilt grid, and
Mitsuba's stock ``direct`` at regular 8×8 (``reference.stock.StockDirect``).
Prints the times and the ratios that the benchmark against Mitsuba targets
(bt 1×1 / rt 1×1, bt 8×8 / rt 8×8, bt 8×8 / Mitsuba 8×8): a quick check of
speed alone, without the errors and ground truths of
``experiments/bench_vs_mitsuba.py``.
"""

from __future__ import annotations

import argparse

from beamtracer import bt, raytracer
from beamtracer import grid as grid_mod
from beamtracer import scene as scene_mod
from experiments.timing import interleaved
from reference.stock import StockDirect


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--width", type=int, default=1024, help="image side in pixels (default: %(default)s)")
    ap.add_argument("--repeats", type=int, default=3, help="timed renders of each (default: %(default)s)")
    ap.add_argument("--accel", default="embree", help="what our rays are traced through (default: %(default)s)")
    ap.add_argument("--grid", type=int, default=70, help="grid resolution (default: %(default)s)")
    a = ap.parse_args()
    s = scene_mod.load(a.scene).with_resolution(a.width, a.width)
    g = grid_mod.build(s, a.grid)
    stock = StockDirect(s, 64, "regular")

    def ours(module, settings):
        return lambda: module.render(s, settings, progress=False, grid=g)
    fns = {f"{m} {n}x{n}": ours(mod, cls(grid=a.grid, subdiv=n, accel=a.accel))
           for n in (1, 8) for m, mod, cls in (("rt", raytracer, raytracer.RTSettings), ("bt", bt, bt.BTSettings))}
    fns["mitsuba direct 8x8"] = stock.render
    med, last, _ = interleaved(fns, a.repeats)
    print(f"{a.scene} {a.width}², grid {a.grid}, {a.accel}; median of {a.repeats} interleaved warm render phases:")
    for k, v in med.items():
        print(f"  {k:20s} {v:8.3f} s")
    print(f"  bt 1x1 / rt 1x1 {med['bt 1x1'] / med['rt 1x1']:.2f}   bt 8x8 / rt 8x8 {med['bt 8x8'] / med['rt 8x8']:.2f}   "
          f"bt 8x8 / Mitsuba 8x8 {med['bt 8x8'] / med['mitsuba direct 8x8']:.2f}")


if __name__ == "__main__":
    main()
