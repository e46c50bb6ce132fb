import drjit as dr
import numpy as np
import pytest

from beamtracer.backend import Array2f, Float
from beamtracer.camera import Frame, generate_rays
from reference import export


@pytest.mark.parametrize("name", ["cubes", "town", "room", "pillars"])
def test_camera_rays_equal_mitsuba(name, load_scene):
    """Raster (x, y) → ray equals Mitsuba's perspective sensor at film (x/W, y/H)."""
    s = load_scene(name).with_resolution(200, 120)  # non-square: checks the aspect and axes
    mi = export.mitsuba()
    sensor = mi.load_dict(export.sensor_dict(s))
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 200, 4096)
    y = rng.uniform(0, 120, 4096)
    ray, _ = sensor.sample_ray(mi.Float(0), mi.Float(0), mi.Point2f(mi.Float(x / 200), mi.Float(y / 120)),
                               mi.Point2f(0.5, 0.5))
    md, mo = np.array(ray.d).T, np.array(ray.o).T

    o, d = generate_rays(Frame.of(s.camera), Array2f(Float(x), Float(y)))
    o, d = np.array(o).T, np.array(d).T
    np.testing.assert_allclose(d, md, atol=1e-5)
    # Mitsuba starts its rays on the near plane: its origin lies on our ray.
    rel = mo - o
    off_axis = rel - (rel * d).sum(1, keepdims=True) * d
    assert np.abs(off_axis).max() < 1e-5
    # Top-left raster corner looks up and left: the y axis points down the image.
    fr = Frame.of(s.camera)
    _, d00 = fr.rays_np(np.array([0.0]), np.array([0.0]))
    assert d00[0] @ fr.up > 0 and d00[0] @ fr.right < 0
