"""Leaves under a uniform vision beam shade its known face (``KnownHit``; DESIGN §5.5).

A region whose vision beam is uniform but whose shadow beam is not (class
ambiguous-shadow) proves every ray through it hits its face first, and proves
the state of every light whose own shadow beam was uniform. Its leaves are then
shaded by ray–plane intersections with shadow rays to the unknown lights only.
The image must be the one the traced leaves give.
"""

import dataclasses

import numpy as np
import pytest

from beamtracer import accel, bt


def _pair(s, **kw):
    settings = bt.BTSettings(grid=16, subdiv=4, tile=16, **kw)
    on = bt.render(s, settings, progress=False)
    off = bt.render(s, dataclasses.replace(settings, inherit_hits=False), progress=False)
    return on, off


@pytest.mark.parametrize("accel_kind", accel.ACCELS)
def test_known_leaves_render_what_traced_leaves_render(accel_kind, load_scene):
    s = load_scene("cubes").with_resolution(96, 96)
    on, off = _pair(s, accel=accel_kind, beam_payoff=False)
    known = on.stats["rays"]["leaf_known_object"]
    assert known > 0 and off.stats["rays"]["leaf_known_object"] == 0
    # The same leaves, some no longer traversed: each known leaf is one camera traversal less.
    assert on.stats["rays"]["leaf_traversals"] + known == off.stats["rays"]["leaf_traversals"]
    assert on.stats["rays"]["camera"] == off.stats["rays"]["camera"]
    np.testing.assert_allclose(on.image, off.image, atol=1e-6, rtol=0)
    assert (on.layers["object"] == off.layers["object"]).all()


def test_known_leaves_with_a_sphere_light_mirrors_and_glass(load_scene):
    """A point light, a sphere light (its fraction at the known hit) and a ray tree in one scene."""
    s = load_scene("tiny_effects").with_resolution(64, 64)
    on, off = _pair(s)
    assert on.stats["rays"]["leaf_known_object"] > 0
    np.testing.assert_allclose(on.image, off.image, atol=1e-6, rtol=0)
