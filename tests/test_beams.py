"""The beam test (paper §2.1.1, Figs. 3–4): pyramids and general beams against an exact separating-axis test."""

import drjit as dr
import numpy as np

from beamtracer import beams
from beamtracer import grid as grid_mod
from beamtracer import polyhedra as ph
from beamtracer.backend import Array3f, Bool, Float, UInt32
from beamtracer.common import NONE
from oracle import hulls_meet, random_scene


def _lanes(points) -> Array3f:
    p = np.asarray(points, np.float32)
    return Array3f(Float(p[:, 0]), Float(p[:, 1]), Float(p[:, 2]))


def _random_frusta(rng, n):
    """Truncated pyramids with random apexes, directions and tilted caps, apex outside the beam.

    Near corners lie on a random plane across the four edge rays, far corners
    on another one further out: every side is planar (it holds the apex), as
    for a reflection beam (virtual eye) or a soft-shadow beam.
    """
    apex = rng.uniform([-2.5, 0.2, -2.5], [2.5, 3.0, 2.5], (n, 3))
    target = rng.uniform([-2.0, 0.0, -2.0], [2.0, 1.5, 2.0], (n, 3))
    axis = target - apex
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    u = np.cross(axis, rng.normal(size=(n, 3)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    half = rng.uniform(0.02, 0.25, (n, 2))
    dirs = [axis + s * half[:, :1] * u + t * half[:, 1:] * v for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    planes = []
    for lo, hi in ((0.3, 1.2), (1.6, 4.0)):
        nrm = axis + 0.3 * rng.normal(size=(n, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        p0 = apex + axis * rng.uniform(lo, hi, (n, 1))
        planes.append((nrm, np.sum(nrm * p0, axis=1)))
    quads = []
    for nrm, d in planes:
        quads.append([apex + dd * ((d - np.sum(nrm * apex, 1)) / np.sum(nrm * dd, 1))[:, None] for dd in dirs])
    return apex, quads[0], quads[1], planes


def test_frustum_is_conservative_and_not_trivial(load_scene):
    """Whenever the exact test says a beam meets an object, the beam test calls it blocked; and it often says not."""
    rng = np.random.default_rng(3)
    scene = random_scene(rng)
    g = grid_mod.build(scene, 10)
    n = 4000
    apex, near, far, planes = _random_frusta(rng, n)
    near_l = [_lanes(c) for c in near]
    far_l = [_lanes(c) for c in far]
    pl = [(_lanes(nrm), Float(d.astype(np.float32))) for nrm, d in planes]
    blocked, tests, blocker = beams.frustum_blocked(g, near_l, far_l, pl[0], pl[1], UInt32(NONE), 1e-5, True,
                                                    dr.full(Bool, True, n))
    blocked = np.array(blocked)
    assert 0.1 < blocked.mean() < 0.9, blocked.mean()
    meets = hulls_meet(np.stack(near + far, 1), [o.polyhedron for o in scene.objects])
    misses = int((meets & ~blocked).sum())
    false_pos = int((blocked & ~meets).sum())
    assert misses == 0
    assert false_pos < 0.05 * n, false_pos


def test_pyramid_as_frustum_agrees(load_scene):
    """The pyramid path (apex) and the general path (four near corners at the apex) give the same verdicts."""
    rng = np.random.default_rng(5)
    scene = random_scene(rng)
    g = grid_mod.build(scene, 10)
    n = 2000
    apex, _, far, planes = _random_frusta(rng, n)
    a = _lanes(apex)
    far_l = [_lanes(c) for c in far]
    cap = (_lanes(planes[1][0]), Float(planes[1][1].astype(np.float32)))
    act = dr.full(Bool, True, n)
    b1, _, _ = beams.blocked(g, a, far_l, cap[0], cap[1], UInt32(NONE), 1e-5, True, act)
    axis = dr.normalize((far_l[0] + far_l[1] + far_l[2] + far_l[3]) * 0.25 - a)
    b2, _, _ = beams.frustum_blocked(g, [a] * 4, far_l, (-axis, -dr.dot(axis, a)), cap, UInt32(NONE), 1e-5, True,
                                     act)
    assert np.array_equal(np.array(b1), np.array(b2))


def test_excluded_objects_are_not_tested(load_scene):
    """A beam that starts on an object's face is blocked by it unless it is excluded (the mirror/glass it leaves)."""
    rng = np.random.default_rng(7)
    scene = random_scene(rng)
    g = grid_mod.build(scene, 10)
    # A thin beam straight up from the top face of the floor (object 0), well away from the other boxes' tops.
    x, z = 2.5, -2.7
    near = [Array3f(x, 0.0, z), Array3f(x + 0.01, 0.0, z), Array3f(x + 0.01, 0.0, z + 0.01), Array3f(x, 0.0, z + 0.01)]
    far = [c + Array3f(0, 0.05, 0) for c in near]
    planes = ((Array3f(0, 1, 0), Float(0.0)), (Array3f(0, 1, 0), Float(0.05)))
    act = Bool(True)
    b, _, blocker = beams.frustum_blocked(g, near, far, *planes, UInt32(NONE), 1e-6, True, act)
    assert bool(b[0]) and int(blocker[0]) == 0
    b, _, _ = beams.frustum_blocked(g, near, far, *planes, UInt32(NONE), 1e-6, True, act, exclude2=UInt32(0))
    assert not bool(b[0])


def test_candidates_list_every_object_in_the_beam(load_scene):
    """beam_candidates walks the whole beam: every object the exact test finds in a beam is listed
    (or the list overflows), each object at most once; the count agrees with frustum_blocked; and a
    coarser walk grid gives the same lists or longer ones."""
    rng = np.random.default_rng(3)
    scene = random_scene(rng)
    n = 2000
    apex, near, far, planes = _random_frusta(rng, n)
    near_l = [_lanes(c) for c in near]
    far_l = [_lanes(c) for c in far]
    pl = [(_lanes(nrm), Float(d.astype(np.float32))) for nrm, d in planes]
    act = dr.full(Bool, True, n)
    lists = []
    for res in (10, 3):
        g = grid_mod.build(scene, res)
        count, lo4, hi4, _ = beams.frustum_candidates(g, near_l, far_l, pl[0], pl[1], UInt32(NONE), 1e-5, True, act)
        slots = np.concatenate([np.array(lo4).T, np.array(hi4).T], 1)   # (n, 8)
        lists.append((np.array(count), slots))
        if res == 10:
            blocked = np.array(beams.frustum_blocked(g, near_l, far_l, pl[0], pl[1], UInt32(NONE), 1e-5, True,
                                                     act)[0])
            assert np.array_equal(blocked, np.array(count) > 0)
    count, slots = lists[0]
    assert (count > 1).sum() > 50 and (count <= beams.MAX_CANDIDATES).all()
    polys = [o.polyhedron for o in scene.objects]
    # A few frusta of the generator have a near corner behind the apex or beyond the far one (0.25%
    # here): not beams the tracer builds (their six planes do not bound the hull); left out.
    valid = np.ones(n, bool)
    for c in range(4):
        a, b = near[c] - apex, far[c] - apex
        valid &= (np.sum(a * b, 1) > 0) & (np.linalg.norm(a, axis=1) < np.linalg.norm(b, axis=1))
    assert valid.mean() > 0.99
    missed = checked = 0
    for k in range(n):
        listed = set(slots[k][:count[k]].tolist())
        assert len(listed) == count[k] and (slots[k][count[k]:] == NONE).all()
        if not valid[k]:
            continue
        try:   # a flat beam (degenerate hull) is left out too: hull_intersects calls it "meets everything"
            hull = ph.convex_hull(np.array([c[k] for c in near] + [c[k] for c in far], np.float64))
        except ph.PolyhedronError:
            continue
        checked += 1
        missed += sum(1 for i, p in enumerate(polys) if i not in listed and ph.penetration(hull, p) > 0)
    assert missed == 0 and checked > 0.98 * n
    # A coarser grid's voxels hold more objects: the same list, plus maybe objects that intersect no
    # voxel of the fine walk but that no plane separates (false positives of the plane test).
    c3, s3 = lists[1]
    same = sum(set(s3[k][:c3[k]]) == set(slots[k][:count[k]]) for k in range(n))
    assert all(set(s3[k][:c3[k]]) >= set(slots[k][:count[k]]) for k in range(n) if c3[k] <= beams.MAX_CANDIDATES)
    assert same > 0.9 * n, same
