import drjit as dr
import numpy as np
import pytest

from beamtracer import grid as grid_mod
from beamtracer import trace
from beamtracer.backend import Array3f, Float, UInt32
from beamtracer.camera import Frame, generate_rays, raster_grid
from oracle import first_hit
from oracle import occluded as oracle_occluded
from reference import export


def _rays(scene, w):
    s = scene.with_resolution(w, w)
    return generate_rays(Frame.of(s.camera), raster_grid(w, w))


@pytest.mark.parametrize("name,res", [("tiny_boxes", 7), ("tiny_effects", 5), ("room", 20), ("pillars", 9),
                                      ("cubes", 13)])
def test_hit_equals_brute_force(name, res, load_scene):
    s = load_scene(name)
    g = grid_mod.build(s, res)
    o, d = _rays(s, 96)
    t, obj, face = trace.hit(g, o, d)
    tb, ob, fb = trace.brute_force_hit(g, o, d)
    assert np.array_equal(np.array(obj), np.array(ob))
    assert np.array_equal(np.array(face), np.array(fb))
    hit = np.array(ob) != trace.NONE
    np.testing.assert_array_equal(np.array(t)[hit], np.array(tb)[hit])
    # And against the float64 numpy oracle (independent code).
    on, dn = np.array(o).T.astype(np.float64), np.array(d).T.astype(np.float64)
    _, o64, f64 = first_hit(s, on, dn)
    o64 = np.where(o64 < 0, trace.NONE, o64)
    assert (np.array(obj) == o64).mean() > 0.999


def test_occluded_equals_brute_force(load_scene):
    s = load_scene("tiny_boxes")
    g = grid_mod.build(s, 6)
    rng = np.random.default_rng(0)
    a = rng.uniform(-2.5, 2.5, (4000, 3)) * [1, 0, 1] + [0, 0.01, 0]  # on the floor
    b = rng.uniform([-3, 0.5, -3], [3, 3, 3], (4000, 3))
    outside = ~np.any([o.polyhedron.contains(a) for o in s.objects[1:]], axis=0)
    a, b = a[outside], b[outside]
    d = b - a
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    blk = np.array(trace.occluded(g, Array3f(*a.T), Array3f(*d.T), Float(dist), exclude=UInt32(0)))
    # Brute force ignoring the floor (object 0, excluded): is anything closer than the end?
    blocked = oracle_occluded(s, a, d, dist, exclude=0)
    assert np.array_equal(blk != trace.NONE, blocked)
    assert blocked.mean() > 0.05


def test_exit_point_of_box(load_scene):
    s = load_scene("tiny_effects")
    g = grid_mod.build(s, 4)
    glass = next(k for k, o in enumerate(s.objects) if s.materials[o.material].type == "dielectric")
    lo, hi = s.objects[glass].polyhedron.bounds
    c = (lo + hi) / 2
    o = Array3f(*[Float(float(x)) for x in c])
    d = Array3f(0.0, 0.0, 1.0)
    t, face = trace.exit_point(g, UInt32(glass), o, d)
    assert float(t[0]) == pytest.approx((hi[2] - lo[2]) / 2, rel=1e-5)
    n, _ = trace.plane_of(g, UInt32(glass), face)
    assert float(n.z[0]) == pytest.approx(1.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cubes", "town"])
def test_first_hit_agrees_with_mitsuba_at_1024(name, load_scene):
    """≥ 99.99% of 1024² pixel-centre rays hit the same polyhedron as Mitsuba's ray_intersect."""
    s = load_scene(name)
    g = grid_mod.build(s, 70)
    o, d = _rays(s, 1024)
    _, obj, _ = trace.hit(g, o, d)
    mi = export.mitsuba()
    ms = mi.load_dict(export.to_mitsuba_dict(s))
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.array(o[k])) for k in range(3)]),
                   mi.Vector3f(*[mi.Float(np.array(d[k])) for k in range(3)]))
    si = ms.ray_intersect(ray)
    mobj = np.array(si.shape.eval_attribute_1("face_object", si)).astype(np.int64)
    mobj = np.where(np.array(si.is_valid()), mobj, trace.NONE)
    agree = (np.array(obj) == mobj).mean()
    print(f"{name}: first-hit agreement with Mitsuba {agree:.6f}")
    assert agree >= 0.9999
