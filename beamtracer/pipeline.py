"""What the two renderers share above the substrate: settings and set-up (DESIGN §10).

Both drivers (:mod:`.raytracer` and :mod:`.bt`) read top-down in the same
stages, as Mitsuba's Python integrators do (``prepare``, trace, develop):

1. :func:`validate_common`: the settings both share (grid, accelerator,
   subdivision limit, ray-tree depth, sphere-light model), checked before anything is allocated;
2. :func:`prepare`: the grid, the ray accelerator (:mod:`.accel`), the shading
   context and the camera frame (:class:`Prepared`), timed as the build phase;
3. the driver's own sampling (rays, or beams and rays);
4. develop: :func:`.common.image_to_numpy`, :func:`.common.ids_to_numpy`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import drjit as dr

from . import accel as accel_mod
from . import grid as grid_mod
from . import limits, memory
from .camera import Frame
from .errors import SettingsError
from .scene import Scene
from .shading import ShadingContext, validate_sphere_light


def validate_common(settings) -> None:
    """The settings both renderers share: grid, accelerator, subdivision (:data:`.limits.SUBDIVS`),
    ray-tree depth (at most :data:`.limits.MAX_DEPTH`), sphere-light model."""
    grid_mod.parse_resolution(settings.grid)
    accel_mod.validate(settings.accel)
    validate_sphere_light(settings.sphere_light)
    limits.check_subdiv(settings.subdiv)
    if settings.max_depth is not None and settings.max_depth < 1:
        raise SettingsError(f"--max-depth must be >= 1, got {settings.max_depth}")
    if settings.max_depth is not None:
        limits.check_at_most("--max-depth", settings.max_depth, limits.MAX_DEPTH)


@dataclass(eq=False)
class Prepared:
    """The device-side set-up of a render (the build phase)."""

    grid: grid_mod.Grid      # The ray grid (and the polyhedra's planes)
    accel: accel_mod.Accel   # What rays are traced through: the grid itself, or Embree (settings.accel)
    ctx: ShadingContext      # Materials, lights, textures on the device
    frame: Frame             # The camera
    build_s: float           # Seconds to build all of it (synchronised)
    estimate: memory.Estimate  # What the render was expected to allocate (checked before the build)
    meter: memory.PeakMeter    # The peak resident memory from the build on

    def memory_stats(self) -> dict:
        """The render JSON's memory figures: the peak measured and the estimate."""
        return {**self.meter.stats(), "memory_estimate_mb": self.estimate.as_mb()}


def prepare(scene: Scene, settings, method: str, grid: grid_mod.Grid | None = None) -> Prepared:
    """Build (or take) the grid, the accelerator, the shading context and the frame for ``settings``
    of ``method`` (``"rt"``, ``"bt"``), once the memory estimate fits (:func:`.memory.check`)."""
    est = memory.estimate(scene, settings, method)
    memory.check(est)
    meter = memory.PeakMeter()
    t0 = time.perf_counter()
    g = grid if grid is not None else grid_mod.build(scene, settings.grid)
    acc = accel_mod.build(scene, g, settings.accel)
    ctx = ShadingContext.build(scene, g, settings.max_depth, settings.sphere_light, acc, settings.record_blockers)
    if not settings.texture_footprint and ctx.textures is not None:
        ctx.textures.point_sampled = True
    frame = Frame.of(scene.camera)
    dr.sync_thread()
    return Prepared(g, acc, ctx, frame, time.perf_counter() - t0, est, meter)
