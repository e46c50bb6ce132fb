"""Image 2: reflection, refraction and soft shadows by the beam tracer, beside the ground truth.

The paper (§4.1, Image 2): "different possible effects as reflection,
refraction and soft shadows with our beam tracing". ``room_soft`` (the room
under one sphere light: a mirror, a glass block, small objects) by bt at most
8×8 (``BTSettings(grid=70, subdiv=8, light_subdiv=8)``: a soft-shadow beam per
sphere light for a region's diffuse face, and for each diffuse node of the ray
tree of a mirror or glass region; a penumbra is subdivided to the pixel and
resolved by the light fraction at its samples, §3) and, for its cost, rt 8×8
(one jittered shadow sample per sample), each under the exact model of
sphere lights (the irradiance of the visible part of the sphere, what the
ground truth estimates; DESIGN §2) and under the paper's (the centre's
``I cos θ / r²`` times the visible solid-angle fraction, §3.2), each against
the Mitsuba ground truth and the analytic reference (DESIGN §7.1: its glass and
the sphere light's penumbrae sampled, the share of exact pixels recorded). Crops around the glass and the mirror.
Writes ``results/image2/`` (CSV, JSON, PNGs, ``image2_panel.png``, ``meta.json``).
"""

from __future__ import annotations

from pathlib import Path

from .. import harness

NAME = "image2"
TITLE = "Image 2: reflection, refraction, soft shadows"
CLAIM = ("effects produced by the beam tracer, refraction \"as precise as the ray tracing algorithm\" (§4.1); "
         "no numbers.")
SCENE = "room_soft"
#: Row labels: the specs are built from them and the report's paragraph reads them.
BT_8X8, RT_8X8 = "bt 8x8", "rt 8x8"
BT_8X8_PAPER, RT_8X8_PAPER = "bt 8x8, paper model", "rt 8x8, paper model"
SPECS = [harness.spec(BT_8X8, "bt", grid=70, subdiv=8, light_subdiv=8, sphere_light="exact"),
         harness.spec(RT_8X8, "rt", grid=70, subdiv=8, sphere_light="exact"),
         harness.spec(BT_8X8_PAPER, "bt", grid=70, subdiv=8, light_subdiv=8, sphere_light="paper"),
         harness.spec(RT_8X8_PAPER, "rt", grid=70, subdiv=8, sphere_light="paper")]


def _specular(scene) -> list[int]:
    return [i for i, o in enumerate(scene.objects) if scene.materials[o.material].type in ("dielectric", "mirror")]


def main(quick: bool = False, force: bool = False) -> dict:
    specular = harness.object_crops(_specular, lambda scene, i: scene.materials[scene.objects[i].material].type)
    small = harness.object_crops(harness.small_objects, "small object")

    def crops(scene, seen, gt, size):
        return specular(scene, seen, gt, size) + small(scene, seen, gt, size)[:1]
    return harness.run_images(NAME, SCENE, SPECS, quick, force, crops=crops,
                              title="Image 2: room_soft — reflection, refraction, soft shadows (bt at most 8x8)")


def paragraph(rows: list[dict], s: dict) -> str:
    """The beam tracer's error and cost beside the ray tracer's at 8×8."""
    bt8, rt8 = harness.row(rows, BT_8X8), harness.row(rows, RT_8X8)
    return harness.sentences(
        f"Under the exact irradiance of sphere lights (DESIGN §2) the beam tracer renders reflection, "
        f"refraction and the soft shadow at "
        f"{bt8['psnr']:.2f} dB PSNR against the ground truth (rt 8×8: {rt8['psnr']:.2f} dB) in "
        f"{bt8['render_s']:.2f} s (rt 8×8: {rt8['render_s']:.2f} s, bt/rt "
        f"{bt8['render_s'] / rt8['render_s']:.2f}).",
        harness.model_sentence(rows, [(BT_8X8, BT_8X8_PAPER), (RT_8X8, RT_8X8_PAPER)]),
        ("rt 8×8 takes one light sample per camera sample, whose exact-model estimate weights a penumbra "
         "by solid angle as the paper's model does (DESIGN §6)."
         if (rt8.get("settings") or {}).get("light_samples", 1) == 1 else ""),
        harness.below_paper_size(s["settings"]))


def report(results: Path) -> list[str]:
    return harness.image_report(NAME, TITLE, results, paragraph)


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report)
