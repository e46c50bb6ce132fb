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

each against the ground truth: times, rays, metrics, zooms on the strongest
penumbra gradients on the floor. Writes ``results/image4/`` (CSV, JSON,
PNGs, ``image4_panel.png``, ``meta.json``).
"""

from __future__ import annotations

from . import figures

NAME = "image4"
SCENE = "pillars"
SPECS = [figures.spec("rt 8x8, 8x8 light samples", "rt", grid=70, subdiv=8, light_samples=8),
         figures.spec("rt 8x8, 1 light sample", "rt", grid=70, subdiv=8, light_samples=1),
         figures.spec("bt 8x8", "bt", grid=70, subdiv=8, light_subdiv=8),
         figures.spec("Mitsuba stochastic 8x8", "mitsuba", mode="stochastic", spp=64,
                       seed=figures.MITSUBA_SEED)]


def main(quick: bool = False, force: bool = False) -> dict:
    return figures.run_images(NAME, SCENE, SPECS, quick, force, detection=False,
                              crops=figures.gradient_crops(3, objects=[0]),
                              title="Image 4: pillars — soft shadows of a large sphere light")
