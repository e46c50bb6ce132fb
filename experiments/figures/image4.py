"""Image 4: seven pillars under a large sphere light: stochastic ray tracing against beam tracing.

The paper (§4.3, Image 4): "with large volumic light sources, the stochastic
ray tracing uses a lot of rays to produce good quality soft shadows. So, it
becomes too expensive ... but our beam tracing can produce good quality soft
shadows (image 4) with a more reasonable cost." ``pillars`` by

- rt 8×8 with ``light_samples=8`` (8×8 stratified, jittered shadow rays per
  shading point: 4096 shadow rays per pixel, the stochastic ray tracer),
- rt 8×8 with ``light_samples=1`` (one jittered shadow ray per sample),
- bt at most 8×8 (``BTSettings(grid=70, subdiv=8, light_subdiv=8)``: soft-shadow
  beams, penumbrae subdivided to the pixel, the light fraction of P′ split to
  8×8 cells at their samples, §3),
- Mitsuba ``stochastic`` (jittered 8×8, one light sample per camera sample),

our renderers under the exact model of sphere lights (``sphere_light="exact"``,
the irradiance ``∫ V L cos θ dω`` of the visible part of the sphere, what the
ground truth estimates; DESIGN §2) and, beside the first and the third, under
the paper's (``"paper"``: the centre's ``I cos θ / r²`` times the visible
solid-angle fraction, §3.2), each against the ground truth and the analytic reference (DESIGN
§7.1: exact where the light is free, its penumbrae sampled): times, rays,
metrics, zooms on the strongest penumbra gradients on the floor. Writes
``results/image4/`` (CSV, JSON, PNGs, ``image4_panel.png``, ``meta.json``).
"""

from __future__ import annotations

from pathlib import Path

from .. import harness

NAME = "image4"
TITLE = "Image 4: soft shadows of a large light"
CLAIM = ("\"with large volumic light sources, the stochastic ray tracing uses a lot of rays ... too expensive "
         "... our beam tracing can produce good quality soft shadows with a more reasonable cost\"; with small "
         "lights the beam tracer is \"more time consuming\" (§4.3); no numbers.")
SCENE = "pillars"
#: Row labels: the specs are built from them and the report's paragraph reads them.
RT_8X8_LIGHT_8X8 = "rt 8x8, 8x8 light samples"
RT_8X8_LIGHT_8X8_PAPER = "rt 8x8, 8x8 light samples, paper model"
RT_8X8_LIGHT_1 = "rt 8x8, 1 light sample"
BT_8X8 = "bt 8x8"
BT_8X8_PAPER = "bt 8x8, paper model"
MITSUBA_STOCHASTIC = "Mitsuba stochastic 8x8"
SPECS = [harness.spec(RT_8X8_LIGHT_8X8, "rt", grid=70, subdiv=8, light_samples=8, sphere_light="exact"),
         harness.spec(RT_8X8_LIGHT_8X8_PAPER, "rt", grid=70, subdiv=8, light_samples=8, sphere_light="paper"),
         harness.spec(RT_8X8_LIGHT_1, "rt", grid=70, subdiv=8, light_samples=1, sphere_light="exact"),
         harness.spec(BT_8X8, "bt", grid=70, subdiv=8, light_subdiv=8, sphere_light="exact"),
         harness.spec(BT_8X8_PAPER, "bt", grid=70, subdiv=8, light_subdiv=8, sphere_light="paper"),
         harness.spec(MITSUBA_STOCHASTIC, "mitsuba", mode="stochastic", spp=64, seed=harness.MITSUBA_SEED)]


def main(quick: bool = False, force: bool = False) -> dict:
    return harness.run_images(NAME, SCENE, SPECS, quick, force, detection=False,
                              crops=harness.gradient_crops(3, objects=[0]),
                              title="Image 4: pillars — soft shadows of a large sphere light")


def paragraph(rows: list[dict], s: dict) -> str:
    """Is the beam tracer cheaper than stochastic ray tracing with 8×8 light samples, and how good?"""
    st8, bt8, one = (harness.row(rows, RT_8X8_LIGHT_8X8), harness.row(rows, BT_8X8),
                     harness.row(rows, RT_8X8_LIGHT_1))
    cheaper = harness.verdict(bt8["render_s"], st8["render_s"]) == "better"
    sent = [f"Rows without \"paper model\" use the exact irradiance of sphere lights (DESIGN §2). "
            f"Soft-shadow cost: stochastic ray tracing with 8×8 light samples took {st8['render_s']:.2f} s, "
            f"the beam tracer {bt8['render_s']:.2f} s (bt/rt {bt8['render_s'] / st8['render_s']:.2f}); "
            + ("as in the paper, the beam tracer is cheaper" if cheaper
               else "unlike the paper, the beam tracer is not cheaper") + ".",
            harness.psnr_sentence(rows, BT_8X8, RT_8X8_LIGHT_8X8),
            f"At the same one shadow sample per sample, rt 8×8 took {one['render_s']:.2f} s "
            f"(bt/rt {bt8['render_s'] / one['render_s']:.2f}).",
            harness.psnr_sentence(rows, BT_8X8, RT_8X8_LIGHT_1),
            harness.model_sentence(rows, [(BT_8X8, BT_8X8_PAPER), (RT_8X8_LIGHT_8X8, RT_8X8_LIGHT_8X8_PAPER)])]
    if "light_subdiv" not in (bt8.get("settings") or {}):
        sent.append("This beam tracer ran without sphere-light beams (no `light_subdiv`): it samples "
                    "soft shadows as the ray tracer with one light sample does, not as the paper's §3.")
    return harness.sentences(*sent)


def report(results: Path) -> list[str]:
    return harness.image_report(NAME, TITLE, results, paragraph)


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report)
