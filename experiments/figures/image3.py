"""Image 3: the town by the beam tracer at most 8×8 with point lights (and rt 8×8 beside it).

The paper (§4.2, Image 3): "the virtual town test scene produced by our beam
tracing with a maximum of 8x8 sub-beams per pixel and with punctual light
sources" (1519 polyhedra; the scene of Figs. 13 a and 14 a). Here bt 8×8 and
rt 8×8, grid 70, each against the Mitsuba ground truth and the analytic
reference (DESIGN §7.1: exact on the town), with times, rays,
metrics and the detection of the thin posts and their shadows. Writes
``results/image3/`` (CSV, JSON, PNGs, ``image3_panel.png``, ``meta.json``).
"""

from __future__ import annotations

from pathlib import Path

from .. import harness

NAME = "image3"
TITLE = "Image 3: the town, bt at most 8×8"
CLAIM = ("the town rendered by the beam tracer with at most 8×8 sub-beams and point lights (§4.2); its times "
         "are those of Figs. 13 a, 14 a.")
SCENE = "town"
#: Row labels: the specs are built from them and the report's paragraph reads them.
BT_8X8, RT_8X8 = "bt 8x8", "rt 8x8"
SPECS = [harness.spec(BT_8X8, "bt", grid=70, subdiv=8),
         harness.spec(RT_8X8, "rt", grid=70, subdiv=8)]


def main(quick: bool = False, force: bool = False) -> dict:
    return harness.run_images(NAME, SCENE, SPECS, quick, force,
                              title="Image 3: town — bt at most 8x8, point lights")


def paragraph(rows: list[dict], s: dict) -> str:
    """The beam tracer's time, rays and error beside the ray tracer's at 8×8."""
    bt8, rt8 = harness.row(rows, BT_8X8), harness.row(rows, RT_8X8)
    return harness.sentences(
        f"bt at most 8×8 took {bt8['render_s']:.2f} s with {bt8['rays_per_pixel']:.2f} camera rays "
        f"per pixel, rt 8×8 {rt8['render_s']:.2f} s (bt/rt {bt8['render_s'] / rt8['render_s']:.2f}).",
        harness.psnr_sentence(rows, BT_8X8, RT_8X8),
        harness.below_paper_size(s["settings"]))


def report(results: Path) -> list[str]:
    return harness.image_report(NAME, TITLE, results, paragraph)


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report)
