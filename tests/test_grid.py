import numpy as np
import pytest

from beamtracer import grid as grid_mod
from beamtracer.errors import SettingsError
from oracle import voxel_lists


@pytest.mark.parametrize("name,res", [("tiny_boxes", 6), ("tiny_effects", (5, 3, 4)), ("pillars", 5)])
def test_voxel_lists_equal_brute_force_overlap(name, res, load_scene):
    s = load_scene(name)
    g = grid_mod.build(s, res)
    got = grid_mod.voxel_lists_numpy(g)
    want = voxel_lists(s, g)
    assert [sorted(a.tolist()) for a in got] == want


def test_overlap_is_tighter_than_bounding_boxes(load_scene):
    s = load_scene("cubes")
    g = grid_mod.build(s, 30)
    # Random rotated cubes: a bounding-box grid would list each in more voxels.
    bbox_refs = 0
    for o in s.objects:
        lo, hi = o.polyhedron.bounds
        i0 = np.clip(np.floor((lo - np.array(g.lo)) / np.array(g.cell)), 0, 29)
        i1 = np.clip(np.floor((hi - np.array(g.lo)) / np.array(g.cell)), 0, 29)
        bbox_refs += int(np.prod(i1 - i0 + 1))
    assert g.stats["references"] < 0.9 * bbox_refs
    assert g.stats["bytes"] == g.nbytes > 0 and g.build_s > 0


@pytest.mark.parametrize("bad", [0, -3, "a,b", (4, 4), "0,4,4"])
def test_bad_resolution(bad):
    with pytest.raises(SettingsError):
        grid_mod.parse_resolution(bad)


def test_per_axis_resolution():
    assert grid_mod.parse_resolution("40,20,30") == (40, 20, 30)
    assert grid_mod.parse_resolution(70) == (70, 70, 70)
