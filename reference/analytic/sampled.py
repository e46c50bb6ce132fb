"""What the analytic reference cannot compute exactly, sampled inside its pieces only (DESIGN §7.1).

Glass, image textures, and sphere lights past the bounded path's limits (:mod:`.spheres`): on such a piece, points
uniform in the piece (a triangle of its fan chosen by area, then uniform in
it) are shaded by the Mitsuba reference integrator (:mod:`reference.integrator`,
the same shading model), and the piece's integral is its area times their mean,
with the standard error of that mean. Random numbers are seeded: the same
inputs give the same bytes.
"""

from __future__ import annotations

import numpy as np

from beamtracer.scene import Scene

from .polygons import Polygons

#: Samples per pixel² of sampled pieces (at least :data:`MIN_SAMPLES` a piece).
SAMPLES_PER_PIXEL = 1024
MIN_SAMPLES = 16
#: Samples traced in one Mitsuba launch.
LAUNCH = 1 << 22


def uniform_points(poly: Polygons, count: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count[i]`` points uniform in polygon ``i``: ``(Σ count, 2)`` and the polygon of each."""
    tri = poly.triangles()
    a, b, c = tri[:, :, 0], tri[:, :, 1], tri[:, :, 2]
    e1, e2 = b - a, c - a
    area = 0.5 * np.abs(e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0])
    cdf = np.cumsum(area, axis=1)
    owner = np.repeat(np.arange(len(poly)), count)
    r = rng.random((len(owner), 3))
    pick = np.sum(cdf[owner] < (r[:, :1] * cdf[owner, -1:]), axis=1)
    pick = np.minimum(pick, tri.shape[1] - 1)
    s, t = np.sqrt(r[:, 1]), r[:, 2]
    A, E1, E2 = a[owner, pick], e1[owner, pick], e2[owner, pick]
    return A + (s * (1 - t))[:, None] * E1 + (s * t)[:, None] * E2, owner


class Sampler:
    """The Mitsuba scene and reference integrator, loaded once, shading raster points."""

    def __init__(self, scene: Scene, seed: int):
        from reference import export
        from reference.integrator import ShadingModelIntegrator
        self.mi = export.mitsuba()
        self.integrator = ShadingModelIntegrator.for_scene(scene)
        self.mscene = self.mi.load_dict(export.to_mitsuba_dict(scene, spp=1, integrator=self.integrator))
        self.W, self.H = scene.camera.width, scene.camera.height
        self.seed = seed
        self.launches = 0

    def radiance(self, xy: np.ndarray) -> np.ndarray:
        """The radiance ``(n, 3)`` of the camera rays through raster points ``xy``, one sample each."""
        import drjit as dr
        mi = self.mi
        out = []
        for s in range(0, len(xy), LAUNCH):
            part = xy[s:s + LAUNCH]
            sampler = mi.load_dict({"type": "independent"})
            sampler.seed(self.seed * 7919 + self.launches, len(part))
            self.launches += 1
            raster = mi.Point2f(mi.Float(part[:, 0] / self.W), mi.Float(part[:, 1] / self.H))
            ray, weight = self.mscene.sensors()[0].sample_ray(time=0.0, sample1=0.0, sample2=raster,
                                                              sample3=mi.Point2f(0.5))
            L, _ = self.integrator.shade(self.mscene, sampler, ray, mi.Bool(False))
            L = L * weight
            dr.eval(L)
            out.append(np.asarray(L, dtype=np.float64).T.reshape(-1, 3))
        return np.concatenate(out) if out else np.zeros((0, 3))


def integrate(sampler: Sampler, poly: Polygons, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int]:
    """Each piece's integral of radiance ``(n, 3)``, its standard error ``(n, 3)`` and the samples used."""
    area = poly.area()
    count = np.maximum(np.ceil(area * SAMPLES_PER_PIXEL).astype(np.int64), MIN_SAMPLES)
    xy, owner = uniform_points(poly, count, rng)
    L = sampler.radiance(xy)
    s1 = np.stack([np.bincount(owner, L[:, c], len(poly)) for c in range(3)], -1)
    s2 = np.stack([np.bincount(owner, L[:, c] ** 2, len(poly)) for c in range(3)], -1)
    mean = s1 / count[:, None]
    var = np.maximum(s2 / count[:, None] - mean ** 2, 0.0) * count[:, None] / np.maximum(count[:, None] - 1, 1)
    return area[:, None] * mean, area[:, None] * np.sqrt(var / count[:, None]), int(count.sum())
