"""Benchmark: beam tracing against ray tracing at equal subdivision (paper §4.2, Fig. 14).

On ``cubes`` and ``town`` at 1024², grid 70: bt ``--subdiv 1`` and ``8``
against rt ``--subdiv 1`` and ``8``, all in one process on the same grid,
after a warm-up render of each (kernels compiled and cached); the median of
``--repeats`` renders (render phase only; the grid is built once, apart).
Prints a table of times, the ratios bt/rt, rays traced per pixel by each, and
the beam tracer's regions per level, and writes
``results/bench_beams/bench_beams.{csv,json}`` and ``meta.json``.

Targets: bt 8 / rt 8 ≤ 0.30 (paper: 0.41–0.57) and bt 1 / rt 1 ≤ 1.25 (paper:
1.5–2).

Run: ``python -m experiments.bench.beams [--width 1024] [--repeats 3] [--quick]``
(:func:`experiments.harness.bench_command`).
"""

from __future__ import annotations

import time

from beamtracer import grid as grid_mod
from beamtracer import scene
from beamtracer.paths import result_dir, scene_file

from .. import harness
from ..tables import write_rows
from ..timing import interleaved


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
        specs = {m: harness.spec(f"{m} {N}x{N}", m, grid=grid_res, subdiv=N) for m in ("rt", "bt")}
        med, last = _interleaved({m: (lambda sp=sp: harness.render(s, sp, grid=g)) for m, sp in specs.items()},
                                 repeats)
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


TITLE = "Benchmark: beam tracing against ray tracing at equal subdivision (paper §4.2, Fig. 14)"
EXPERIMENT = harness.Experiment("bench_beams", main, TITLE, by_default=False)


if __name__ == "__main__":
    harness.bench_command(main, __doc__)
