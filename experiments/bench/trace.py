"""Benchmark: ray casting speed of our grid tracer beside Mitsuba 3.

Primary rays (one per pixel centre, in 4×4-pixel packets: 16 rays, one AVX-512 vector) and shadow rays
(from the primary hits to the first point light) at 1024² on ``cubes`` and
``town`` for grid resolutions 10, 30, 50, 70 and 90, against Mitsuba's
``ray_intersect_preliminary`` and ``ray_test`` (Embree on the LLVM variant) on
the very same rays, in the same process, Mitsuba and ours alternating run by run. Each figure
is the median of
``--repeats`` warm runs (kernels compiled and cached by a first run), with
``dr.sync_thread()`` before every clock read.

Run: ``python -m experiments.bench.trace [--width 1024] [--repeats 5] [--quick]``
(:func:`experiments.harness.bench_command`).
Writes ``results/bench_trace/bench_trace.csv``, ``.json`` and ``meta.json``.
"""

from __future__ import annotations

import statistics
import time

import drjit as dr
import numpy as np

from beamtracer import grid as grid_mod
from beamtracer import scene, trace
from beamtracer.backend import Array3f
from beamtracer.camera import Frame, generate_rays, raster_tiles
from beamtracer.paths import result_dir, scene_file

from .. import harness
from ..tables import write_rows

GRIDS = (10, 30, 50, 70, 90)
PACKET = 4  # pixels per packet side (4×4 measured 1.07× faster than 8×8 for both tracers)


def _time_pair(fa, fb, repeats: int) -> tuple[float, float]:
    """Median times of two functions, runs alternating (a, b, a, b, ...) after a
    warm-up of each, so that a change in the machine's speed hits both alike."""
    fa()
    fb()
    ta, tb = [], []
    for _ in range(repeats):
        for f, out in ((fa, ta), (fb, tb)):
            dr.sync_thread()
            t0 = time.perf_counter()
            f()
            dr.sync_thread()
            out.append(time.perf_counter() - t0)
    return statistics.median(ta), statistics.median(tb)


def _time(fn, repeats: int) -> float:
    fn()  # warm-up: compile and cache the kernels
    times = []
    for _ in range(repeats):
        dr.sync_thread()
        t0 = time.perf_counter()
        fn()
        dr.sync_thread()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_scene(name: str, width: int, repeats: int, grids=GRIDS) -> list[dict]:
    from reference import export
    mi = export.mitsuba()
    s = scene.load(scene_file(name), validate_geometry=False).with_resolution(width, width)
    light = next(l for l in s.lights if l.type == "point")
    o, d = generate_rays(Frame.of(s.camera), raster_tiles(width, width, PACKET)[0])
    dr.eval(o, d)
    n = dr.width(o)

    # Mitsuba on the same rays.
    ms = mi.load_dict(export.to_mitsuba_dict(s))
    mray = mi.Ray3f(mi.Point3f(*[mi.Float(np.array(o[k])) for k in range(3)]),
                    mi.Vector3f(*[mi.Float(np.array(d[k])) for k in range(3)]))
    dr.eval(mray)

    def mi_primary():
        pi = ms.ray_intersect_preliminary(mray)
        dr.eval(pi.t, pi.prim_index, pi.shape)

    rows = []
    for N in grids:
        g = grid_mod.build(s, N)
        t, obj, face = trace.hit(g, o, d)
        dr.eval(t, obj, face)
        hit = obj != trace.NONE
        # Shadow segments from the hit points to the light (self excluded).
        p = o + d * dr.select(hit, t, 0.0)
        to_l = Array3f(*light.position) - p
        dist = dr.norm(to_l)
        wl = to_l / dist
        dr.eval(p, wl, dist)
        sel = dr.compress(hit)
        ps, ws, ds, ex = (dr.gather(type(v), v, sel) for v in (p, wl, dist, obj))
        dr.eval(ps, ws, ds, ex)
        n_shadow = dr.width(ps)

        def ours_primary():
            r = trace.hit(g, o, d)
            dr.eval(*r)

        def ours_shadow():
            b = trace.occluded(g, ps, ws, ds, exclude=ex)
            dr.eval(b)
        # Mitsuba is timed again beside every row: a ratio is only as good as
        # the two timings are close in time on a shared machine.
        t_mi_primary, tp = _time_pair(mi_primary, ours_primary, repeats)

        if N == grids[0]:
            # Mitsuba's shadow rays: same segments, started just off the surface
            # (Embree has no "exclude this object").
            eps = 1e-4 * float(np.max(s.bounds[1] - s.bounds[0]))
            sray = mi.Ray3f(mi.Point3f(*[mi.Float(np.array(ps[k] + ws[k] * eps)) for k in range(3)]),
                            mi.Vector3f(*[mi.Float(np.array(ws[k])) for k in range(3)]))
            sray.maxt = mi.Float(np.array(ds)) - 2 * eps
            dr.eval(sray)

            def mi_shadow():
                dr.eval(ms.ray_test(sray))
        t_mi_shadow, ts = _time_pair(mi_shadow, ours_shadow, repeats)
        rows.append({
            "scene": name, "grid": N, "width": width, "primary_rays": n, "shadow_rays": n_shadow,
            "build_s": round(g.build_s, 4), "grid_bytes": g.nbytes,
            "primary_mrays_s": round(n / tp / 1e6, 2), "shadow_mrays_s": round(n_shadow / ts / 1e6, 2),
            "mitsuba_primary_mrays_s": round(n / t_mi_primary / 1e6, 2),
            "mitsuba_shadow_mrays_s": round(n_shadow / t_mi_shadow / 1e6, 2),
            "primary_ratio": round(t_mi_primary / tp, 3),
            "shadow_ratio": round((t_mi_shadow / n_shadow) / (ts / n_shadow), 3),
        })
        r = rows[-1]
        print(f"{name:6s} grid {N:3d}: primary {r['primary_mrays_s']:6.2f} Mrays/s "
              f"(Mitsuba {r['mitsuba_primary_mrays_s']:6.2f}, ratio {r['primary_ratio']:.2f})  "
              f"shadow {r['shadow_mrays_s']:6.2f} (Mitsuba {r['mitsuba_shadow_mrays_s']:6.2f}, "
              f"ratio {r['shadow_ratio']:.2f})  build {g.build_s:.2f} s", flush=True)
    return rows


def main(quick: bool = False, force: bool = False, width: int | None = None, repeats: int | None = None) -> list[dict]:
    width = width or (256 if quick else 1024)
    repeats = repeats or (2 if quick else 5)
    scenes = ("tiny_boxes",) if quick else ("cubes", "town")
    grids = (10, 30) if quick else GRIDS
    rows = []
    for name in scenes:
        rows += bench_scene(name, width, repeats, grids)
    out = result_dir("bench_trace", quick)
    write_rows(out, "bench_trace", rows, {"width": width, "repeats": repeats, "scenes": scenes, "grids": grids,
                                          "packets": f"{PACKET}x{PACKET} pixels"})
    return rows


TITLE = "Benchmark: ray casting speed of our grid tracer beside Mitsuba 3"
EXPERIMENT = harness.Experiment("bench_trace", main, TITLE, by_default=False)


if __name__ == "__main__":
    harness.bench_command(main, __doc__)
