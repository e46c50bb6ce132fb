"""Benchmark: soft shadows from a sphere light, beam tracer against ray tracer and Mitsuba (paper §3, §4.3, Image 4).

On ``pillars`` (light radius 1.2 m) and on ``pillars`` with the light radius
×0.1 (the paper: beam tracing is cheaper for large lights, dearer for small
ones), at 1024² (``--quick``: 128²), grid 70, all in one process:

- ``bt``: the beam tracer, ``--subdiv 1``, ``--light-subdiv 8`` (soft-shadow
  beams; the light fraction of the recursive split of P′ at penumbra samples);
- ``rt``: the ray tracer, ``--subdiv 1``, 8×8 stratified shadow rays per sample
  (``--light-samples 8``), and at ``--light-samples 4``;
- ``mitsuba``: Mitsuba ``stochastic`` (jittered 8×8 camera samples, one light
  sample each);

each against the Mitsuba ground truth (``reference.render`` mode
``ground-truth``, cached in ``results/references/``): PSNR and mean CIEDE2000
(``experiments.metrics``), and the render time. bt and rt: median ``render_s``
of ``--repeats`` renders after a warm-up, interleaved (bt, rt, bt, rt, ...) on
the same grid; Mitsuba: one timed render (scene load included) after a warm-up.
Writes ``results/bench_soft/bench_soft.{csv,json}`` and ``meta.json``.

Target: bt at least 2× faster than rt at 8×8 light samples, at equal or lower
error.

Run: ``python -m experiments.bench.soft [--width 1024] [--repeats 3] [--quick]``
(:func:`experiments.harness.bench_command`).
"""

from __future__ import annotations

import dataclasses
import time

from beamtracer import grid as grid_mod
from beamtracer import scene
from beamtracer.paths import result_dir, scene_file

from .. import harness, metrics
from ..tables import write_rows
from ..timing import interleaved


def scenes(width: int):
    """``pillars`` and its small-light variant (radius ×0.1) at ``width``²."""
    s = scene.load(scene_file("pillars"), validate_geometry=False).with_resolution(width, width)
    small = dataclasses.replace(s, name="pillars_small_light",
                                lights=tuple(dataclasses.replace(l, radius=l.radius * 0.1) for l in s.lights))
    return [s, small]


def bench_scene(s, repeats: int, grid_res: int, light_subdiv: int = 8) -> list[dict]:
    from reference import render as ref_mod
    W = s.camera.width
    gt = ref_mod.render(s, "ground-truth", progress=False)
    t0 = time.perf_counter()
    g = grid_mod.build(s, grid_res)
    build_s = time.perf_counter() - t0
    specs = [harness.spec(f"bt subdiv 1, light-subdiv {light_subdiv}", "bt", grid=grid_res, subdiv=1,
                          light_subdiv=light_subdiv),
             harness.spec("rt subdiv 1, light-samples 8", "rt", grid=grid_res, subdiv=1, light_samples=8),
             harness.spec("rt subdiv 1, light-samples 4", "rt", grid=grid_res, subdiv=1, light_samples=4)]
    fns = {sp["label"]: (lambda sp=sp: harness.render(s, sp, grid=g)) for sp in specs}
    med, last, all_times = interleaved(fns, repeats)
    ref_mod.render(s, "stochastic", cache=False, progress=False)   # warm-up (kernels)
    t0 = time.perf_counter()
    mts = ref_mod.render(s, "stochastic", cache=False, progress=False)
    mts_s = time.perf_counter() - t0
    rows = []
    images = {k: r.image for k, r in last.items()}
    images["mitsuba stochastic 8x8"] = mts.image
    times = {**med, "mitsuba stochastic 8x8": mts_s}
    rt_key = "rt subdiv 1, light-samples 8"
    for k, img in images.items():
        r = last.get(k)
        row = {"scene": s.name, "light_radius": s.lights[0].radius, "width": W, "grid": grid_res,
               "renderer": k, "time_s": round(times[k], 3),
               "time_over_rt8": round(times[k] / times[rt_key], 3),
               "psnr_db": round(metrics.psnr(img, gt.image), 3),
               "ciede2000_mean": round(metrics.ciede2000(img, gt.image), 4),
               "times_s": [round(t, 3) for t in all_times.get(k, [mts_s])],
               "build_s": round(build_s, 3), "details": {}}
        if r is not None and r.stats["method"] == "bt":
            row["details"] = {"rays": r.stats["rays"], "soft": r.stats["soft"], "beams": r.stats["beams"],
                              "time": r.stats["time"],
                              "penumbra_regions": sum(lv["ambiguous-penumbra"] for lv in r.stats["regions_per_level"]),
                              "uniform_regions": sum(lv["uniform"] for lv in r.stats["regions_per_level"])}
        elif r is not None:
            row["details"] = {"rays": r.stats["rays"]}
        rows.append(row)
        print(f"{s.name:20s} {W}²  {k:32s} {row['time_s']:8.2f} s ({row['time_over_rt8']:5.2f}× rt 8)  "
              f"PSNR {row['psnr_db']:6.2f} dB  ΔE00 {row['ciede2000_mean']:.4f}", flush=True)
    return rows


def main(quick: bool = False, force: bool = False, width: int | None = None, repeats: int | None = None):
    width = width or (128 if quick else 1024)
    repeats = repeats or (1 if quick else 3)
    grid_res = 70
    rows = []
    for s in scenes(width):
        rows += bench_scene(s, repeats, grid_res)
    out = result_dir("bench_soft", quick)
    write_rows(out, "bench_soft", rows, {"width": width, "repeats": repeats, "grid": grid_res,
                                         "scenes": ["pillars", "pillars_small_light (radius x0.1)"],
                                         "reference": "Mitsuba ground-truth (reference.render, cached)",
                                         "timing": "bt, rt: median render_s after one warm-up, interleaved, "
                                                   "same grid; Mitsuba: one render after a warm-up, wall "
                                                   "time incl. scene load"})
    return rows


TITLE = ("Benchmark: soft shadows from a sphere light, beam tracer against ray tracer and Mitsuba "
         "(paper §3, §4.3, Image 4)")
EXPERIMENT = harness.Experiment("bench_soft", main, TITLE, by_default=False)


if __name__ == "__main__":
    harness.bench_command(main, __doc__)
