"""Reflection and refraction beams (paper §2.1.2, Figs. 7–8; DESIGN §5.4; ``beamtracer/bt/raytree.py``, ``beamtracer/bt/reflection.py``)."""

import dataclasses

import drjit as dr
import numpy as np
import pytest
from hypothesis import given, strategies as st

from beamtracer import bt
from beamtracer import raytracer
from beamtracer import grid as grid_mod
from beamtracer.bt import raytree
from beamtracer.backend import Array2f, Array3f, Float, UInt32
from beamtracer.camera import Frame, generate_rays
from beamtracer.shading import ShadingContext
from beamtracer.common import NONE
from beamtracer.trace import hit
from oracle import check_regions, corner_mean, random_scene, ray_tree


def _specular_scene(seed: int, **kw):
    """Random mirrors, glass blocks and diffuse boxes (``oracle.random_scene``)."""
    return random_scene(np.random.default_rng(seed), specular=True, **kw)


SETTINGS = bt.BTSettings(grid=12, subdiv=1, tile=8, chunk=24, classify_limit=True, min_beam_cells=1,
                         record_regions=True)
#: Sub-pixel regions too (slower: checked on fewer scenes).
SETTINGS_SUB = dataclasses.replace(SETTINGS, subdiv=2)


@pytest.mark.slow
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_regions_have_uniform_ray_trees(seed):
    """For every region called uniform, 16×16 traced rays agree with it on the whole ray tree."""
    c = check_regions(_specular_scene(seed), SETTINGS)
    assert c.checked > 0
    assert c.bad == 0, f"seed {seed}: {c.bad} of {c.checked} rays disagree with their uniform region"


@pytest.mark.slow
def test_specular_regions_are_uniform_and_checked():
    """At --subdiv 2 too, no violation; uniform regions on mirrors and glass exist and their trees are checked."""
    spec = refl = refr = 0
    for seed in range(8):
        c = check_regions(_specular_scene(seed), SETTINGS_SUB)
        assert c.bad == 0, f"seed {seed}: {c.bad} of {c.checked} rays disagree with their uniform region"
        spec += c.specular
        refl += c.render.stats["beams"]["reflection"]
        refr += c.render.stats["beams"]["refraction"]
    assert spec > 1000 and refl > 0 and refr > 0


def test_weakened_separation_is_caught():
    """Calling objects 'outside' when they are 5 cm inside the beam breaks the property: the test can fail."""
    weak = dataclasses.replace(SETTINGS, weaken_for_testing=0.05)
    total_bad = 0
    for seed in range(12):
        total_bad += check_regions(_specular_scene(seed), weak).bad
        if total_bad:
            break
    assert total_bad > 0


def _glass_scene(load_scene):
    """``tiny_effects`` (mirror, glass block, checkerboard floor) under its point light only."""
    s = load_scene("tiny_effects")
    return dataclasses.replace(s, lights=tuple(l for l in s.lights if l.type == "point"))


@pytest.mark.slow
def test_refraction_is_exact(load_scene):
    """bt --subdiv 1 through the glass block equals the mean of the ray tracer's four pixel-corner rays (1e-5)."""
    s = _glass_scene(load_scene).with_resolution(128, 128)
    r = bt.render(s, bt.BTSettings(grid=16, subdiv=1, tile=8, chunk=64, min_beam_cells=2, texture_filter="corners",
                                   beam_payoff=False),   # every level classified: the uniform regions tested
                  progress=False)   # the corner mean everywhere (the floor is textured): matched positions
    np.testing.assert_allclose(r.image, corner_mean(s, 16), atol=1e-5, rtol=0)
    # Pixels seen through the glass lie in uniform regions (measured: 96 of 770), so the test covers them.
    glass = [k for k, o in enumerate(s.objects) if s.materials[o.material].type == "dielectric"]
    on_glass = np.isin(r.layers["object"], glass)
    assert (on_glass & (r.layers["class"] == bt.UNIFORM)).sum() > 50
    assert r.stats["beams"]["refraction"] > 0


@pytest.mark.slow
def test_specular_beams_make_mirror_and_glass_uniform(load_scene):
    """With the beams, fewer regions are ambiguous; the image does not change."""
    s = _glass_scene(load_scene)
    on = bt.render(s, bt.BTSettings(grid=16, subdiv=4, tile=8, chunk=32), progress=False)
    off = bt.render(s, bt.BTSettings(grid=16, subdiv=4, tile=8, chunk=32, specular_beams=False), progress=False)
    spec_off = sum(l["ambiguous-specular"] for l in off.stats["regions_per_level"])
    assert spec_off > 0 and sum(l["ambiguous-specular"] for l in on.stats["regions_per_level"]) == 0
    assert on.stats["rays"]["traced"] < off.stats["rays"]["traced"]
    # Uniform mirror and glass regions are now the mean of their pixel corners instead of 16 sub-pixel
    # samples: the same approximation as diffuse uniform regions (measured: mean 1.0e-4, max 0.037, at
    # checker edges seen in the mirror), so not equal, but close on average.
    assert np.abs(on.image - off.image).mean() < 1e-3


def test_ray_tree_records_match_brute_force(load_scene):
    """``raytree.trace_tree`` (grid, float32) against the brute-force float64 tree ``oracle.ray_tree``
    on tiny_effects' mirror and glass."""
    s = _glass_scene(load_scene)
    g = grid_mod.build(s, 16)
    ctx = ShadingContext.build(s, g)
    fr = Frame.of(s.camera)
    j, i = np.mgrid[0:64, 0:64] + 0.5
    o, d = generate_rays(fr, Array2f(Float(i.ravel()), Float(j.ravel())))
    _, obj, face = hit(g, o, d, tmin=ctx.tmin)
    kinds = np.array([s.materials[ob.material].type != "diffuse" for ob in s.objects] + [False])
    ob = np.array(obj).astype(np.int64)
    sel = np.flatnonzero(kinds[np.where(ob == NONE, -1, ob)])
    assert len(sel) > 200
    idx = UInt32(sel.astype(np.uint32))
    code, _, _ = raytree.trace_tree(ctx, dr.gather(Array3f, o, idx), dr.gather(Array3f, d, idx),
                                     dr.gather(UInt32, obj, idx), dr.gather(UInt32, face, idx), ())
    K = raytree.tree_nodes(s.max_depth)
    got = np.array(code).reshape(-1, K).astype(np.int64)
    o64 = np.stack([np.array(o[k]) for k in range(3)], -1).astype(np.float64)[sel]
    d64 = np.stack([np.array(d[k]) for k in range(3)], -1).astype(np.float64)[sel]
    want = ray_tree(s, o64, d64 / np.linalg.norm(d64, axis=1, keepdims=True), raytree.tree_depth(s.max_depth))
    agree = np.all(got == want, axis=1).mean()
    assert agree > 0.99, f"only {agree:.4f} of the ray trees agree"  # float32 vs float64 at face edges
    assert (want[:, 2] != raytree.NO_NODE).sum() > 50  # refracted branches are there


#: Sub-pixel regions and penumbrae at the pixel (subdiv 2).
SETTINGS_SPHERE = dataclasses.replace(SETTINGS, subdiv=2)


@pytest.mark.slow
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_ray_trees_under_a_sphere_light(seed):
    """Mirrors and glass under a sphere light: for every region called uniform, 16×16 rays agree on
    the whole ray tree, on the point light's state, and on the sphere light's lit / umbra at the
    first hit and at every diffuse node of the tree (65 segments to the sphere per point)."""
    c = check_regions(_specular_scene(seed, lights="point+sphere", size=16), SETTINGS_SPHERE)
    assert c.checked > 0
    assert c.bad == 0, f"seed {seed}: {c.bad} of {c.checked} rays disagree with their uniform region"


@pytest.mark.slow
def test_sphere_light_trees_are_checked_and_weakening_is_caught():
    """The sphere-light tree states are exercised (uniform mirror and glass regions, lit and dark
    diffuse nodes), and 5 cm of wrong separation makes violations: the test can fail."""
    spec = sphere_nodes = soft_beams = 0
    for seed in range(4):
        c = check_regions(_specular_scene(seed, lights="point+sphere", size=16), SETTINGS_SPHERE)
        assert c.bad == 0
        spec += c.specular
        sphere_nodes += c.sphere_nodes
        soft_beams += c.render.stats["beams"]["soft_shadow"]
    assert spec > 200 and sphere_nodes > 200 and soft_beams > 0
    weak = dataclasses.replace(SETTINGS_SPHERE, weaken_for_testing=0.05)
    bad = 0
    for seed in range(8):
        bad += check_regions(_specular_scene(seed, lights="point+sphere", size=16), weak).bad
        if bad:
            break
    assert bad > 0


@pytest.mark.slow
def test_textures_seen_in_a_mirror_are_filtered_over_the_pixel(load_scene):
    """``room`` at 160², bt --subdiv 4: on uniform mirror pixels the checkerboard seen in the mirror is
    filtered over the quad of the pixel's four corner rays at that node of the ray tree, not the mean
    of the corners' own lookups. Against a 16×16 supersampled ray-traced reference (measured RMSE on
    those pixels: 0.00027, the corner mean 0.0091, rt 8×8 0.00048)."""
    s = load_scene("room").with_resolution(160, 160)
    ref = raytracer.render(s, raytracer.RTSettings(grid=32, subdiv=16), progress=False).image
    kinds = np.array([s.materials[o.material].type for o in s.objects] + ["none"])
    err = {}
    for lab in bt.TEXTURE_FILTERS:
        r = bt.render(s, bt.BTSettings(grid=32, subdiv=4, texture_filter=lab), progress=False)
        ids = r.layers["object"].astype(np.int64)
        ids = np.where((ids < 0) | (ids >= len(s.objects)), len(s.objects), ids)
        on = (kinds[ids] == "mirror") & (r.layers["class"] == bt.UNIFORM)
        err[lab] = float(np.sqrt(((r.image - ref) ** 2)[on].mean()))
    rt8 = raytracer.render(s, raytracer.RTSettings(grid=32, subdiv=8), progress=False).image
    assert on.sum() > 1000
    assert err["pixel"] < float(np.sqrt(((rt8 - ref) ** 2)[on].mean())) and 5 * err["pixel"] < err["corners"]
