"""The beam tracer against the ray tracer (paper §2, DESIGN §5)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, strategies as st

from beamtracer import accel
from beamtracer import bt
from beamtracer import catalog
from beamtracer import raytracer
from oracle import check_regions, corner_mean, random_scene


@pytest.mark.parametrize("accel_kind", accel.ACCELS)
@pytest.mark.parametrize("name,res,tile", [("tiny_boxes", 48, 8), pytest.param("room", 96, 16, marks=pytest.mark.slow),
                                           ("cubes", 96, 32)])
def test_subdiv1_equals_mean_of_ray_traced_pixel_corners(name, res, tile, accel_kind, load_scene):
    """The paper's colour rule (§2.2.1): a pixel is the mean of its four corner rays (both traced
    through the same accelerator). With the pixel texture filter (the default) this still holds
    for every pixel but the uniform ones on textured faces or on mirrors and glass (whose trees may
    see a texture)."""
    s = load_scene(name).with_resolution(res, res)
    settings = bt.BTSettings(grid=16, subdiv=1, tile=tile, chunk=tile * 2, min_beam_cells=2, texture_filter="corners",
                             accel=accel_kind, beam_payoff=False)  # every level classified: uniform regions tested
    r = bt.render(s, settings, progress=False)
    want = corner_mean(s, 16, accel_kind)
    np.testing.assert_allclose(r.image, want, atol=1e-6, rtol=0)
    p = bt.render(s, dataclasses.replace(settings, texture_filter="pixel"), progress=False)
    textured = np.array([s.materials[o.material].texture is not None or s.materials[o.material].type != "diffuse"
                         for o in s.objects] + [False])
    ids = p.layers["object"].astype(np.int64)
    obj = np.where((ids < 0) | (ids >= len(s.objects)), len(s.objects), ids)
    same = ~(textured[obj] & (p.layers["class"] == bt.UNIFORM))
    np.testing.assert_allclose(p.image[same], want[same], atol=1e-6, rtol=0)
    if textured.any():
        assert (~same).sum() > 0 and np.abs(p.image[~same] - want[~same]).max() > 1e-3
    # Uniform regions exist and saved corner traversals.
    levels = r.stats["regions_per_level"]
    assert sum(l["uniform"] for l in levels) > 0
    assert r.stats["rays"]["corner_traversals"] < (res + 1) ** 2


# ------------------------------------------------------- conservativeness
SETTINGS = bt.BTSettings(grid=12, subdiv=2, tile=8, chunk=24, classify_limit=True, min_beam_cells=1,
                         record_regions=True)


@pytest.mark.slow
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_regions_are_uniform(seed):
    """For every region called uniform, 16×16 traced rays hit its object and face with its shadow state."""
    c = check_regions(random_scene(np.random.default_rng(seed)), SETTINGS)
    assert c.checked > 0
    assert c.bad == 0, f"seed {seed}: {c.bad} of {c.checked} rays disagree with their uniform region"


def test_weakened_separation_is_caught():
    """Calling objects 'outside' when they are 5 cm inside the beam breaks the property: the test can fail."""
    weak = dataclasses.replace(SETTINGS, weaken_for_testing=0.05)
    total_bad = 0
    for seed in range(12):
        total_bad += check_regions(random_scene(np.random.default_rng(seed)), weak).bad
        if total_bad:
            break
    assert total_bad > 0


def test_small_objects_and_small_shadows_are_detected(load_scene):
    """Cubes of 1/4 to 1/2 pixel: bt 8 hits all and samples all shadows; rt 1 and rt adaptive miss most."""
    s = load_scene("specks")
    cubes = set(range(1, len(s.objects)))

    def detected(r):
        return len(set(r.seen["objects"].tolist()) & cubes), len(set(r.seen["blockers"].tolist()) & cubes)
    bt8 = bt.render(s, bt.BTSettings(grid=16, subdiv=8, tile=16, record_blockers=True), progress=False)
    rt1 = raytracer.render(s, raytracer.RTSettings(grid=16, subdiv=1, record_blockers=True), progress=False)
    ad8 = raytracer.render(s, raytracer.RTSettings(grid=16, subdiv=8, adaptive=True, record_blockers=True),
                           progress=False)
    assert detected(bt8) == (len(cubes), len(cubes))
    assert detected(rt1)[0] < len(cubes) / 2 and detected(ad8)[0] < len(cubes) / 2
    assert bt8.stats["rays_per_pixel"] < 8  # against 64 for rt 8


@pytest.mark.slow
def test_min_beam_cells_does_not_change_the_image(load_scene):
    """Skipping beam tests on small regions changes the cost, not the picture (N = 1 and N = 4)."""
    s = load_scene("tiny_boxes").with_resolution(40, 40)
    for N in (1, 4):
        a = bt.render(s, bt.BTSettings(grid=8, subdiv=N, tile=8, chunk=16, min_beam_cells=1), progress=False)
        b = bt.render(s, bt.BTSettings(grid=8, subdiv=N, tile=8, chunk=16, min_beam_cells=16), progress=False)
        tol = 1e-6 if N == 1 else 1e-4  # N > 1: one centre ray per uniform sub-pixel region vs one per finest cell
        assert np.abs(a.image - b.image).mean() < tol


def test_single_root_tile_reproduces_the_paper(load_scene):
    """--tile equal to the image size (one root region, as in the paper) renders the same image."""
    s = load_scene("tiny_boxes").with_resolution(64, 64)
    one_root = bt.render(s, bt.BTSettings(grid=16, subdiv=1, tile=64, chunk=8), progress=False)
    assert one_root.stats["regions_per_level"][0]["regions"] == 1
    np.testing.assert_allclose(one_root.image, corner_mean(s, 16), atol=1e-6, rtol=0)


def test_texture_prefiltering_beats_8x8_oversampling():
    """The paper's texture claim (§2.2.2) on the grazing checkerboard at 96²: bt --subdiv 1 (one filtered
    lookup per uniform pixel over its ABCD) is closer to a 16×16 supersampled ray-traced reference than
    rt --subdiv 8 (64 rays per pixel). Measured RMSE: bt 0.0043, rt 8×8 0.0096; the paper's corner mean
    (``texture_filter="corners"``) 0.036, so the test tells the filters apart."""
    s = catalog.checker_grazing(96, 96)
    ref = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=16), progress=False).image

    def rmse(img):
        return float(np.sqrt(((img - ref) ** 2).mean()))

    bt1 = bt.render(s, bt.BTSettings(grid=8, subdiv=1), progress=False)
    corners = bt.render(s, bt.BTSettings(grid=8, subdiv=1, texture_filter="corners"), progress=False)
    rt8 = raytracer.render(s, raytracer.RTSettings(grid=8, subdiv=8), progress=False)
    assert rmse(bt1.image) < 0.75 * rmse(rt8.image) < rmse(corners.image)
    assert bt1.stats["rays"]["camera"] < 1.1 * 97 * 97   # no over-sampling: about one ray per pixel corner


def test_a_face_edge_on_a_lattice_line_is_shaded_from_each_side(load_scene):
    """At 256² ``town``'s camera looks straight down a box's vertical edge: the edge lies on a column
    of pixel corners, Embree puts those corners on one face, and the uniform pixels on the other
    side once took their shared corners' shading from that face (up to 0.088 off rt 8×8). Each
    uniform pixel now shades such corners with its own region's face (``Developer.own_corners``)."""
    s = load_scene("town").with_resolution(256, 256)
    b = bt.render(s, bt.BTSettings(subdiv=8), progress=False)
    r = raytracer.render(s, raytracer.RTSettings(subdiv=8), progress=False)
    assert np.abs(b.image - r.image).max() < 1e-3


def test_the_lattice_stores_only_the_corners_of_classified_regions():
    """DESIGN §5.1: corners are traced for classified regions only (a level cut into leaves
    traces none, except the pixel leaves of ``--subdiv 1``), so a chunk stores the lattice at
    the side of the smallest classified region; the same image as every finest-level point."""
    assert bt.BTSettings(subdiv=8).lattice_step() == 8          # 1 px: 0.5 px regions are under min_beam_cells
    assert bt.BTSettings(subdiv=8, min_beam_cells=2).lattice_step() == 2
    assert bt.BTSettings(subdiv=8, classify_limit=True).lattice_step() == 1
    assert bt.BTSettings(subdiv=1).lattice_step() == 1
    assert bt.BTSettings(subdiv=16, tile=1024).lattice_points(1024) == (1024 * 16 // 8 + 1) ** 2
