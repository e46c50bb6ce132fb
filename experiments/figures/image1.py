"""Image 1: the room, ray and beam tracing without antialiasing and at (at most) 8×8.

The paper (§4.1, Image 1): "the problem of small objects and small shadows is
entirely solved by our beam tracing. In fact, ray tracing algorithm cannot
solve the problem even with an adaptive over-sampling (8x8 rays/pixel): some
small objects and small shadows are missed." Four renders of ``room``
(40 cubes of 2–4 mm and 9 thin rods, under a pixel at 1024²; two point
lights): rt 1×1, bt 1×1, rt adaptive up to 8×8, bt at most 8×8, grid 70.

Each against the Mitsuba ground truth and against the analytic reference (DESIGN §7.1; its
glass sampled; :func:`experiments.harness.run_images`): PSNR, SSIM, CIEDE2000, FLIP, relMSE,
RMSE, the same over edge pixels, and the
detection rates of the small objects and of their shadows (what a 64-spp
Mitsuba render shows, and what each renderer's samples saw). Writes
``results/image1/`` (CSV, JSON, PNGs, ``image1_panel.png`` with crops around
small objects and small shadows, ``meta.json``).
"""

from __future__ import annotations

from pathlib import Path

from .. import harness

NAME = "image1"
TITLE = "Image 1: the room, small objects and small shadows"
CLAIM = ("\"the problem of small objects and small shadows is entirely solved by our beam tracing\"; ray "
         "tracing with adaptive over-sampling up to 8×8 \"cannot solve the problem ... some small objects and "
         "small shadows are missed\" (§4.1).")
SCENE = "room"
#: Row labels: the specs are built from them and the report's paragraph reads them.
RT_1X1, BT_1X1, RT_ADAPTIVE_8X8, BT_8X8 = "rt 1x1", "bt 1x1", "rt adaptive 8x8", "bt 8x8"
SPECS = [harness.spec(RT_1X1, "rt", grid=70, subdiv=1),
         harness.spec(BT_1X1, "bt", grid=70, subdiv=1),
         harness.spec(RT_ADAPTIVE_8X8, "rt", grid=70, subdiv=8, adaptive=True),
         harness.spec(BT_8X8, "bt", grid=70, subdiv=8)]
PAPER = {"bt_8x8_detection": 1.0, "rt_adaptive_8x8_detection": "below 1 (some small objects and shadows missed)"}


def main(quick: bool = False, force: bool = False) -> dict:
    return harness.run_images(NAME, SCENE, SPECS, quick, force,
                              title="Image 1: room — small objects and small shadows")


def paragraph(rows: list[dict], s: dict) -> str:
    """Does the beam tracer find every small object and small shadow, and adaptive ray tracing not?"""
    bt8, rt8 = harness.row(rows, BT_8X8), harness.row(rows, RT_ADAPTIVE_8X8)
    sent = []
    if bt8.get("objects_rate") is not None:
        full = bt8["objects_rate"] == 1.0 and (bt8["shadows_rate"] in (None, 1.0))
        sent.append(f"The beam tracer at most 8×8 shows {bt8['objects_seen_by_both']} of the "
                    f"{bt8['objects_seen_by_ref']} small objects and {bt8['shadows_seen_by_both']} of the "
                    f"{bt8['shadows_seen_by_ref']} small shadows that the reference shows; adaptive ray tracing "
                    f"up to 8×8 shows {rt8['objects_seen_by_both']} and {rt8['shadows_seen_by_both']}.")
        sent.append("As in the paper, the beam tracer finds all of them." if full else
                    "Unlike the paper's claim, the beam tracer does not find all of them here.")
        sent.append("As in the paper, adaptive ray tracing misses some." if rt8["objects_rate"] < 1.0
                    or (rt8["shadows_rate"] or 1.0) < 1.0 else "Unlike the paper, adaptive ray tracing misses none.")
        sent.append(f"bt 8×8 took {bt8['render_s']:.2f} s, adaptive rt {rt8['render_s']:.2f} s.")
    return harness.sentences(*sent, harness.psnr_sentence(rows, BT_8X8, RT_ADAPTIVE_8X8),
                             harness.below_paper_size(s["settings"]))


def report(results: Path) -> list[str]:
    return harness.image_report(NAME, TITLE, results, paragraph)


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report)
