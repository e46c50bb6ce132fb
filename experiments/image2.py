"""Image 2: reflection, refraction and soft shadows by the beam tracer, beside the ground truth.

The paper (§4.1, Image 2): "different possible effects as reflection,
refraction and soft shadows with our beam tracing". ``room_soft`` (the room
under one sphere light: a mirror, a glass block, small objects) by bt at most
8×8 (``BTSettings(grid=70, subdiv=8, light_subdiv=8)``: soft-shadow beams for
the sphere light; mirror and glass regions get no beams under a sphere light
and subdivide to the limit, their samples fully traced) and, for its cost, rt
8×8 (one jittered shadow sample per sample), each against the Mitsuba ground
truth. Crops around the glass and the mirror.
Writes ``results/image2/`` (CSV, JSON, PNGs, ``image2_panel.png``, ``meta.json``).
"""

from __future__ import annotations

from . import figures

NAME = "image2"
SCENE = "room_soft"
SPECS = [figures.spec("bt 8x8", "bt", grid=70, subdiv=8, light_subdiv=8),
         figures.spec("rt 8x8", "rt", grid=70, subdiv=8)]


def _specular(scene) -> list[int]:
    return [i for i, o in enumerate(scene.objects) if scene.materials[o.material].type in ("dielectric", "mirror")]


def main(quick: bool = False, force: bool = False) -> dict:
    specular = figures.object_crops(_specular, lambda scene, i: scene.materials[scene.objects[i].material].type)
    small = figures.object_crops(figures.small_objects, "small object")

    def crops(scene, seen, gt, size):
        return specular(scene, seen, gt, size) + small(scene, seen, gt, size)[:1]
    return figures.run_images(NAME, SCENE, SPECS, quick, force, crops=crops,
                              title="Image 2: room_soft — reflection, refraction, soft shadows (bt at most 8x8)")
