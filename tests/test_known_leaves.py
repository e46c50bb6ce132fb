"""What a region's beams proved is handed down (``KnownHit``; DESIGN §5.5).

A region whose vision beam is uniform but whose shadow beam is not (class
ambiguous-shadow) proves every ray through it hits its face first, and proves
the state of every light whose own shadow beam was uniform. Its sub-regions walk
neither beam again, and its leaves are shaded by ray–plane intersections with
shadow rays to the unknown lights only. The image, and every region's class,
must be the ones the walked beams and the traced leaves give.
"""

import dataclasses

import numpy as np
import pytest

from beamtracer import accel, bt


def _pair(s, subdiv=4, **kw):
    settings = bt.BTSettings(grid=16, subdiv=subdiv, tile=16, **kw)
    on = bt.render(s, settings, progress=False)
    off = bt.render(s, dataclasses.replace(settings, inherit_hits=False), progress=False)
    return on, off


@pytest.mark.parametrize("accel_kind", accel.ACCELS)
def test_known_leaves_render_what_traced_leaves_render(accel_kind, load_scene):
    s = load_scene("cubes").with_resolution(96, 96)
    on, off = _pair(s, subdiv=8, accel=accel_kind, beam_payoff=False)   # every level classified
    known = on.stats["rays"]["leaf_known_object"]
    assert known > 0 and off.stats["rays"]["leaf_known_object"] == 0
    # The same leaves, some no longer traversed: each known leaf is one camera traversal less.
    assert on.stats["rays"]["leaf_traversals"] + known == off.stats["rays"]["leaf_traversals"]
    assert on.stats["rays"]["camera"] == off.stats["rays"]["camera"]
    np.testing.assert_allclose(on.image, off.image, atol=1e-6, rtol=0)
    assert (on.layers["object"] == off.layers["object"]).all()
    # Sub-regions inherit their parents' vision and shadow verdicts: fewer beams walked, same classes.
    inh = on.stats["beams_inherited"]
    assert inh["vision"] > 0 and inh["shadow"] > 0 and off.stats["beams_inherited"] == {"vision": 0, "shadow": 0}
    assert on.stats["beams"]["vision"] + inh["vision"] == off.stats["beams"]["vision"]
    assert on.stats["beams"]["shadow"] <= off.stats["beams"]["shadow"] and on.stats["object_tests"] < off.stats["object_tests"]
    assert on.stats["regions_per_level"] == off.stats["regions_per_level"]
    assert (on.layers["class"] == off.layers["class"]).all()


def test_known_leaves_with_a_sphere_light_mirrors_and_glass(load_scene):
    """A point light, a sphere light (its fraction at the known hit) and a ray tree in one scene."""
    s = load_scene("tiny_effects").with_resolution(64, 64)
    on, off = _pair(s)
    assert on.stats["rays"]["leaf_known_object"] > 0
    np.testing.assert_allclose(on.image, off.image, atol=1e-6, rtol=0)
