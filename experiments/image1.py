"""Image 1: the room, ray and beam tracing without antialiasing and at (at most) 8×8.

The paper (§4.1, Image 1): "the problem of small objects and small shadows is
entirely solved by our beam tracing. In fact, ray tracing algorithm cannot
solve the problem even with an adaptive over-sampling (8x8 rays/pixel): some
small objects and small shadows are missed." Four renders of ``room``
(40 cubes of 2–4 mm and 9 thin rods, under a pixel at 1024²; two point
lights): rt 1×1, bt 1×1, rt adaptive up to 8×8, bt at most 8×8, grid 70.

Each against the Mitsuba ground truth (:func:`experiments.figures.run_images`):
PSNR, SSIM, CIEDE2000, FLIP, relMSE, the same over edge pixels, and the
detection rates of the small objects and of their shadows (what a 64-spp
Mitsuba render shows, and what each renderer's samples saw). Writes
``results/image1/`` (CSV, JSON, PNGs, ``image1_panel.png`` with crops around
small objects and small shadows, ``meta.json``).
"""

from __future__ import annotations

from . import figures

NAME = "image1"
SCENE = "room"
SPECS = [figures.spec("rt 1x1", "rt", grid=70, subdiv=1),
         figures.spec("bt 1x1", "bt", grid=70, subdiv=1),
         figures.spec("rt adaptive 8x8", "rt", grid=70, subdiv=8, adaptive=True),
         figures.spec("bt 8x8", "bt", grid=70, subdiv=8)]
PAPER = {"bt_8x8_detection": 1.0, "rt_adaptive_8x8_detection": "below 1 (some small objects and shadows missed)"}


def main(quick: bool = False, force: bool = False) -> dict:
    return figures.run_images(NAME, SCENE, SPECS, quick, force,
                              title="Image 1: room — small objects and small shadows")
