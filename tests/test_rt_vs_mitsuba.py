"""Our ray tracer at 8×8 against Mitsuba's ss8x8 on the same sample positions.

The fast version of ``experiments/figures/rt_vs_mitsuba.py``: 32×32 renders of the
tiny scenes, nothing cached.

Textures: our ray tracer filters each lookup over the footprint of its
sub-pixel ray (a mip level from the ray cone), Mitsuba's ``checkerboard`` is
point-sampled. At 32×32 a sub-pixel ray covers several texels of the floor of
``tiny_effects`` (mip level up to ~3.7), and that alone puts the mean
difference outside the glass at 1.1e-3 (measured; 6e-4 at 64², 1.1e-5 for
``room`` at 512²). The comparison with the tolerance therefore runs our
lookups at level 0 (the diagnostic setting ``texture_footprint=False``),
the same function Mitsuba samples; the filtered render is checked apart.
"""

import numpy as np
import pytest

from beamtracer.raytracer import RTSettings, render
from experiments.figures import rt_vs_mitsuba as exp
from reference import render as ref_render

RES = 32


def _rt(scene, unfiltered=False):
    return render(scene, RTSettings(grid=exp.GRID, subdiv=exp.SUBDIV, texture_footprint=not unfiltered),
                  progress=False)


def _ref(scene):
    return ref_render.render(scene, ref_render.Request("ss8x8"), cache=False, progress=False)


def test_same_sample_positions(load_scene):
    """Mitsuba's jitter-free 8×8 samples are the ray tracer's sub-pixel centres."""
    pos = exp.check_sample_positions(load_scene("tiny_boxes"), n=4)
    assert pos["same"], pos


@pytest.mark.parametrize("name", ["tiny_boxes", "tiny_effects"])
def test_rt_8x8_matches_ss8x8_outside_glass(load_scene, name):
    s = load_scene(name).with_resolution(RES, RES)
    rt, ref = _rt(s, unfiltered=True), _ref(s)
    glass = exp.glass_fraction(s) > 0
    if name == "tiny_effects":
        assert 0 < glass.sum() < glass.size / 2      # the slab is in view, and the mask is not everything
    else:
        assert not glass.any()
    d = np.abs(rt.image.astype(np.float64) - ref.image)[~glass]
    assert d.mean() < exp.TOLERANCE, (d.mean(), d.max())
    # Inside the glass (tiny_effects), the reference's Fresnel choices are random: within its noise.
    if glass.any():
        f = exp.compare(rt.image, ref.image, ref.se, glass)
        assert f["inside_within_3se"] > 0.9, f


def test_glass_mask_covers_the_first_hits(load_scene):
    """Every pixel whose centre-most sample hits the slab is a glass pixel; the mirror adds more."""
    s = load_scene("tiny_effects").with_resolution(RES, RES)
    rt = _rt(s)
    glass = exp.glass_fraction(s) > 0
    first = np.isin(np.rint(rt.layers["object"]).astype(np.int64), exp.dielectric_objects(s))
    assert first.any() and not (first & ~glass).any()
    assert (glass & ~first).any()


def test_untextured_scene_needs_no_unfiltering(load_scene):
    """tiny_boxes has no texture: the ray tracer as it renders (filtered lookups) agrees."""
    s = load_scene("tiny_boxes").with_resolution(RES, RES)
    d = np.abs(_rt(s).image.astype(np.float64) - _ref(s).image)
    assert d.mean() < exp.TOLERANCE, (d.mean(), d.max())


def test_texture_filter_only_touches_the_floor(load_scene):
    """With filtered lookups, tiny_effects differs from its level-0 render only where the
    checkerboard is seen (directly or in the mirror): the unfiltering is a texture matter."""
    s = load_scene("tiny_effects").with_resolution(RES, RES)
    a, b = _rt(s), _rt(s, unfiltered=True)
    changed = np.abs(a.image - b.image).max(-1) > 1e-6
    assert changed.any()
    floor = [i for i, o in enumerate(s.objects) if s.materials[o.material].texture is not None]
    untextured = ~np.isin(np.rint(a.layers["object"]).astype(np.int64), floor + list(exp.dielectric_objects(s)))
    mirror = [i for i, o in enumerate(s.objects) if s.materials[o.material].type == "mirror"]
    untextured &= ~np.isin(np.rint(a.layers["object"]).astype(np.int64), mirror)
    # Away from object boundaries (pixels whose 3×3 neighbourhood shows one object), nothing changed.
    obj = np.rint(a.layers["object"]).astype(np.int64)
    pad = np.pad(obj, 1, mode="edge")
    interior = np.all([pad[1 + dy:1 + dy + RES, 1 + dx:1 + dx + RES] == obj
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    assert not (changed & untextured & interior).any()
