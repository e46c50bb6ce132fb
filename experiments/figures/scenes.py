"""Scenes: the paper's four scenes, regenerated and checked, with their counts.

Writes ``results/scenes/scenes.csv`` and ``scenes.json`` (polyhedra, faces,
lights, bounds, content hash, load time) and ``meta.json``. Fails when a
committed scene file differs from what the generator writes (a stale file).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from beamtracer import catalog, scene
from beamtracer.paths import SCENES, result_dir

from .. import harness
from ..tables import write_rows

NAME = "scenes"


def main(quick: bool = False, force: bool = False) -> list[dict]:
    out = result_dir(NAME, quick)
    names = ["tiny_boxes", "tiny_effects"] if quick else list(catalog.PAPER_SCENES) + ["room_soft"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            fresh = catalog.generate_all(tmp, [name])[0]
            committed = SCENES / f"{name}.json"
            if not committed.exists() or committed.read_bytes() != Path(fresh).read_bytes():
                raise SystemExit(f"scenes/{name}.json differs from the generator: run `beamtracer scenes generate`")
            t0 = time.perf_counter()
            s = scene.load(committed)
            load_s = time.perf_counter() - t0
            c = s.counts()
            rows.append({"scene": name, "polyhedra": c["polyhedra"], "faces": c["faces"],
                         "point_lights": c["lights"]["point"], "sphere_lights": c["lights"]["sphere"],
                         "materials": len(c["materials"]), "hash": s.content_hash(),
                         "load_s": round(load_s, 3)})
            print(f"  {name:10s} {c['polyhedra']:5d} polyhedra {c['faces']:6d} faces  load {load_s:.2f} s")
    write_rows(out, NAME, rows, {"quick": quick, "scenes": names})
    return rows


EXPERIMENT = harness.Experiment(NAME, main, "Scenes")
