"""Benchmark: beam tracing against ray tracing at equal subdivision (issue 5; paper Fig. 14).

On ``cubes`` and ``town`` at 1024², grid 70: bt ``--subdiv 1`` and ``8``
against rt ``--subdiv 1`` and ``8``, all in one process on the same grid,
after a warm-up render of each (kernels compiled and cached); the median of
``--repeats`` renders (render phase only; the grid is built once, apart).
Prints a table of times, the ratios bt/rt, rays traced per pixel by each, and
the beam tracer's regions per level, and writes
``results/bench_beams/bench_beams.{csv,json}`` and ``meta.json``.

Targets (issue 5): bt 8 / rt 8 ≤ 0.30 (paper: 0.41–0.57) and bt 1 / rt 1 ≤
1.25 (paper: 1.5–2).

Run: ``python -m experiments.bench_beams [--width 1024] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import time

from beamtracer import bt
from beamtracer import grid as grid_mod
from beamtracer import raytracer, scene

from .tables import write_rows
from .timing import interleaved
from .paths import result_dir, scene_file


def _interleaved(fns: dict, repeats: int):
    """Median render time of each renderer, interleaved after a warm-up (:func:`.timing.interleaved`)."""
    med, last, _ = interleaved(fns, repeats)
    return med, last


def bench_scene(name: str, width: int, repeats: int, grid_res: int = 70, subdivs=(1, 8)) -> list[dict]:
    s = scene.load(scene_file(name), validate_geometry=False).with_resolution(width, width)
    t0 = time.perf_counter()
    g = grid_mod.build(s, grid_res)
    build_s = time.perf_counter() - t0
    rows = []
    for N in subdivs:
        med, last = _interleaved({
            "rt": lambda: raytracer.render(s, raytracer.RTSettings(grid=grid_res, subdiv=N), progress=False, grid=g),
            "bt": lambda: bt.render(s, bt.BTSettings(grid=grid_res, subdiv=N), progress=False, grid=g)}, repeats)
        (t_rt, r_rt), (t_bt, r_bt) = (med["rt"], last["rt"]), (med["bt"], last["bt"])
        row = {
            "scene": name, "width": width, "grid": grid_res, "subdiv": N, "build_s": round(build_s, 3),
            "rt_s": round(t_rt, 3), "bt_s": round(t_bt, 3), "bt_over_rt": round(t_bt / t_rt, 3),
            "rt_rays_per_pixel": round(r_rt.stats["rays_per_pixel"], 3),
            "bt_camera_rays_per_pixel": round(r_bt.stats["rays_per_pixel"], 3),
            "bt_traversals_per_pixel": round(r_bt.stats["traversals_per_pixel"], 3),
            "bt_known_object_rays": r_bt.stats["rays"]["known_object"],
            "bt_object_tests": r_bt.stats["object_tests"],
            "bt_beams": r_bt.stats["beams"],
            "bt_time": {k: round(v, 3) for k, v in r_bt.stats["time"].items()},
            "bt_regions_per_level": r_bt.stats["regions_per_level"],
        }
        rows.append(row)
        print(f"{name:6s} {N}x{N}: rt {t_rt:7.2f} s  bt {t_bt:7.2f} s  bt/rt {t_bt / t_rt:5.2f}   "
              f"rays/px rt {row['rt_rays_per_pixel']:6.2f} bt {row['bt_camera_rays_per_pixel']:5.2f} "
              f"(traversals {row['bt_traversals_per_pixel']:.2f})   bt phases {row['bt_time']}", flush=True)
        for lv in r_bt.stats["regions_per_level"]:
            print(f"         level {lv['size_px']:>7g} px: {lv['regions']:8d} regions, {lv['uniform']:8d} uniform, "
                  f"{lv['ambiguous-vision']:8d} amb. vision, {lv['ambiguous-shadow']:7d} amb. shadow, "
                  f"{lv['unclassified']:8d} at the limit")
    return rows


def main(quick: bool = False, force: bool = False, width: int | None = None, repeats: int | None = None):
    width = width or (128 if quick else 1024)
    repeats = repeats or (1 if quick else 3)
    scenes = ("tiny_boxes",) if quick else ("cubes", "town")
    rows = []
    for name in scenes:
        rows += bench_scene(name, width, repeats, grid_res=16 if quick else 70)
    out = result_dir("bench_beams", quick)
    write_rows(out, "bench_beams", rows, {"width": width, "repeats": repeats, "scenes": scenes,
                                          "bt": "defaults of BTSettings",
                                          "timing": "median render_s after one warm-up, interleaved, same grid"})
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    main(quick=a.quick, width=a.width, repeats=a.repeats)
