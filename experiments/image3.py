"""Image 3: the town by the beam tracer at most 8×8 with point lights (and rt 8×8 beside it).

The paper (§4.2, Image 3): "the virtual town test scene produced by our beam
tracing with a maximum of 8x8 sub-beams per pixel and with punctual light
sources" (1519 polyhedra; the scene of Figs. 13 a and 14 a). Here bt 8×8 and
rt 8×8, grid 70, each against the Mitsuba ground truth, with times, rays,
metrics and the detection of the thin posts and their shadows. Writes
``results/image3/`` (CSV, JSON, PNGs, ``image3_panel.png``, ``meta.json``).
"""

from __future__ import annotations

from . import figures

NAME = "image3"
SCENE = "town"
SPECS = [figures.spec("bt 8x8", "bt", grid=70, subdiv=8),
         figures.spec("rt 8x8", "rt", grid=70, subdiv=8)]


def main(quick: bool = False, force: bool = False) -> dict:
    return figures.run_images(NAME, SCENE, SPECS, quick, force,
                              title="Image 3: town — bt at most 8x8, point lights")
