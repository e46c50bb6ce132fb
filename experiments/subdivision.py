"""Subdivision: where the beam tracer spends its rays (issue 5; paper Fig. 1).

Renders ``room`` and ``cubes`` by the beam tracer at most 8×8 sub-beams per
pixel and writes, per scene, the image, the subdivision depth per pixel
(``<scene>.depth.png``: dark = uniform at tile level, bright = subdivided to
1/8 pixel) and the region class (``<scene>.class.png``: uniform, ambiguous by
the vision beam, by a shadow beam, or on a mirror/glass face), with the
statistics in ``subdivision.json`` and ``meta.json``. Subdivision should follow
edges, small objects and shadow boundaries, and nothing else (not the
checkerboard: textures are filtered, not over-sampled).
"""

from __future__ import annotations

import json

from beamtracer import bt
from beamtracer import film, provenance, scene
from beamtracer.common import atomic_write_text

from .paths import result_dir, scene_file


def main(quick: bool = False, force: bool = False) -> dict:
    out = result_dir("subdivision", quick)
    width = 64 if quick else 512
    done = out / "subdivision.json"
    if done.exists() and not force:
        print(f"  {done} exists (use --force to redo)")
        return json.loads(done.read_text())
    summary = {}
    for name in ("room", "cubes"):
        s = scene.load(scene_file(name)).with_resolution(width, width)
        r = bt.render(s, bt.BTSettings(grid=70, subdiv=8), progress=not quick)
        film.write_png(out / f"{name}.png", r.image)
        film.write_aov_pngs(out / f"{name}.exr", r.layers)
        summary[name] = {k: r.stats[k] for k in ("render_s", "rays", "regions_per_level", "beams", "seen")}
        print(f"  {name}: {r.stats['render_s']:.1f} s, {r.stats['rays_per_pixel']:.2f} rays/pixel")
    atomic_write_text(out / "meta.json", json.dumps(provenance.meta({"width": width, "subdiv": 8, "grid": 70}),
                                                    indent=2) + "\n")
    atomic_write_text(done, json.dumps(summary, indent=2, default=str) + "\n")
    return summary
