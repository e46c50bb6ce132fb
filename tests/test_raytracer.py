import dataclasses
import json
import os
import subprocess
import sys

import drjit as dr
import numpy as np
import pytest

from beamtracer import grid as grid_mod
from beamtracer import raytracer
from beamtracer.backend import Array2f, Float
from beamtracer.camera import Frame
from beamtracer.scene import Light
from beamtracer.shading import ShadingContext, shadow_ray_visibility
from oracle import f3, floor_points, irradiance_share


def _points(scene, xs, ys, light_samples=1):
    g = grid_mod.build(scene, 8)
    ctx = ShadingContext.build(scene, g)
    fr = Frame.of(scene.camera)
    L, _ = raytracer.trace_points(ctx, fr, Array2f(Float(xs), Float(ys)), 0.0, shadow_ray_visibility(light_samples))
    return np.stack([np.array(L[k]) for k in range(3)], axis=-1)


def test_subdiv_samples_subpixel_centres(load_scene):
    s = load_scene("tiny_boxes").with_resolution(24, 16)
    r = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=2), progress=False)
    j, i = np.mgrid[0:16, 0:24]
    acc = 0
    for a in range(2):
        for b in range(2):
            acc = acc + _points(s, (i + (b + 0.5) / 2).ravel(), (j + (a + 0.5) / 2).ravel())
    np.testing.assert_allclose(r.image.reshape(-1, 3), acc / 4, atol=1e-6)


@pytest.mark.slow
def test_chunking_does_not_change_the_image(load_scene):
    s = load_scene("tiny_effects").with_resolution(40, 40)
    a = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=4), progress=False)
    b = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=4, chunk_rays=700), progress=False)
    np.testing.assert_array_equal(a.image, b.image)


def test_adaptive_limits(load_scene):
    s = load_scene("tiny_boxes").with_resolution(20, 20)
    # Infinite threshold: every pixel is the mean of its four corners.
    r = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=8, adaptive=True, threshold=1e30), progress=False)
    j, i = np.mgrid[0:21, 0:21]
    c = _points(s, i.ravel().astype(float), j.ravel().astype(float)).reshape(21, 21, 3)
    mean = 0.25 * (c[:-1, :-1] + c[1:, :-1] + c[:-1, 1:] + c[1:, 1:])
    np.testing.assert_allclose(r.image, mean, atol=1e-6)
    assert r.stats["rays"]["regions_per_level"] == [400]
    # Zero threshold splits wherever corners differ: more rays, closer to 8×8.
    r0 = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=8, adaptive=True, threshold=0.0), progress=False)
    r8 = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=8), progress=False)
    assert r0.stats["rays"]["camera"] > r.stats["rays"]["camera"]
    assert np.abs(r0.image - r8.image).mean() < np.abs(r.image - r8.image).mean()


def test_unoccluded_sphere_light_equals_point_light(load_scene):
    s = load_scene("tiny_plane")
    sphere = dataclasses.replace(s, lights=(Light("sphere", s.lights[0].position, s.lights[0].intensity, 0.3),))
    a = raytracer.render(s, raytracer.RTSettings(grid=4), progress=False)
    b = raytracer.render(sphere, raytracer.RTSettings(grid=4, light_samples=4), progress=False)
    np.testing.assert_allclose(a.image, b.image, rtol=1e-6)


def test_partial_sphere_light_visibility_is_fractional(load_scene):
    s = load_scene("tiny_effects").with_resolution(48, 48)
    r = raytracer.render(s, raytracer.RTSettings(grid=8, light_samples=4), progress=False)
    assert np.all(np.isfinite(r.image))
    # Soft shadow: more distinct values than with 1 sample per light.
    r1 = raytracer.render(s, raytracer.RTSettings(grid=8, light_samples=1), progress=False)
    assert len(np.unique(r.image[..., 1])) > len(np.unique(r1.image[..., 1]))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "beamtracer", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args,match", [
    (["--grid", "0"], "--grid"),
    (["--subdiv", "3"], "--subdiv"),
    (["--width", "-4"], "--width"),
    (["--method", "zz"], "--method"),
    (["--light-samples", "0"], "--light-samples"),
    (["--sphere-light", "centre"], "--sphere-light"),
    (["--method", "bt", "--sphere-light", "Exact"], "--sphere-light"),
])
def test_bad_render_settings(args, match, tmp_path, scenes_dir):
    out = tmp_path / "o.exr"
    r = _cli("render", str(scenes_dir / "tiny_boxes.json"), *args, "-o", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and match in r.stderr
    assert not out.exists()


def test_render_cli_writes_exr_png_json(tmp_path, scenes_dir):
    out = tmp_path / "room.exr"
    r = _cli("render", str(scenes_dir / "room.json"), "--method", "rt", "--subdiv", "2", "--width", "64",
             "--grid", "16", "--no-progress", "-o", str(out))
    assert r.returncode == 0, r.stderr
    stats = json.loads(out.with_suffix(".json").read_text())
    assert stats["settings"]["subdiv"] == 2 and stats["rays"]["camera"] == 64 * 64 * 4
    assert stats["settings"]["sphere_light"] == "exact"
    assert stats["build_s"] > 0 and stats["render_s"] > 0 and "drjit" in stats["provenance"]["versions"]
    from beamtracer.film import read_exr
    rgb, layers = read_exr(out)
    assert rgb.shape == (64, 64, 3) and "object" in layers and np.all(np.isfinite(rgb))
    assert out.with_suffix(".png").stat().st_size > 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_exact_light_samples_estimate_the_visible_irradiance(load_scene):
    """`pillars` floor points in penumbra: the ray tracer's K×K light samples, each weighted by its
    cosine (exact model), against 25 600 cosine-weighted samples (``oracle.irradiance_share``):
    unbiased to 0.002 of the unoccluded irradiance over the points, and closer at K = 16 than at 4."""
    from beamtracer.backend import Bool, UInt32
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    ctx = ShadingContext.build(s, g)
    p, obj = floor_points()
    nrm = np.tile([0.0, 1.0, 0.0], (len(p), 1))
    mc = irradiance_share(g, p, nrm, obj, s.lights[0], ctx.tmin)
    pen = (mc > 0.02) & (mc < 0.98)
    assert pen.sum() > 100
    err = {}
    for K in (4, 16):
        vis = shadow_ray_visibility(K, seed=3)
        v = np.array(vis(ctx, 0, f3(p), f3(nrm), UInt32(obj), dr.arange(UInt32, len(p)),
                         dr.full(Bool, True, len(p))))
        err[K] = v - mc
        print(f"K={K}: mean gap {err[K][pen].mean():+.5f}, mean |gap| {np.abs(err[K][pen]).mean():.5f}, "
              f"largest {np.abs(err[K][pen]).max():.4f}")
    assert abs(err[16][pen].mean()) < 0.002 and np.abs(err[16][pen]).mean() < np.abs(err[4][pen]).mean()
    assert np.abs(err[16][pen]).max() < 0.05
