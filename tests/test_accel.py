"""The ray accelerators (DESIGN §4): Embree answers what the grid answers, but at exact ties."""

import numpy as np
import pytest

from beamtracer import accel
from beamtracer import grid as grid_mod
from beamtracer.backend import Array3f, Float, UInt32
from beamtracer.bt import BTSettings
from beamtracer.camera import Frame, generate_rays, raster_grid
from beamtracer.common import NONE
from beamtracer.errors import SettingsError
from beamtracer.raytracer import RTSettings


def _np3(v) -> np.ndarray:
    return np.stack([np.array(v[k]) for k in range(3)], axis=1).astype(np.float64)


def _chord(scene, obj: int, o: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """Float64 entry ``t`` of the ray into polyhedron ``obj`` and the length of its chord (< 0: a miss)."""
    planes = scene.objects[obj].polyhedron.planes
    den = planes[:, :3] @ d
    t = (planes[:, 3] - planes[:, :3] @ o) / np.where(den == 0, np.nan, den)
    t_in = np.nanmax(np.where(den < 0, t, -np.inf))
    t_out = np.nanmin(np.where(den > 0, t, np.inf))
    return t_in, (t_out - t_in) * np.linalg.norm(d)


def _is_tie(scene, o, d, a: tuple, b: tuple, tol: float) -> bool:
    """Whether two answers ``(t, obj)`` to one ray differ only at a tie: both hits at one point (an
    edge between two faces or objects), or the nearer one (or the only one) grazing its object."""
    (ta, oa), (tb, ob) = a, b
    if oa != NONE and ob != NONE and abs(ta - tb) <= tol * max(1.0, abs(ta)):
        return True
    near = min((x for x in (a, b) if x[1] != NONE), key=lambda x: x[0])
    return _chord(scene, int(near[1]), o, d)[1] <= tol


def _accels(scene, res=16):
    g = grid_mod.build(scene, res)
    return accel.build(scene, g, "grid"), accel.build(scene, g, "embree")


def _tol(scene) -> float:
    return 1e-5 * float(np.max(scene.bounds[1] - scene.bounds[0]))


@pytest.mark.parametrize("name", ["room", "cubes", "town"])
def test_embree_hits_what_the_grid_hits(name, load_scene):
    """Camera rays: the same object and face but at ties, and then the same ``t``, bit for bit."""
    s = load_scene(name).with_resolution(160, 160)
    grid, emb = _accels(s)
    o, d = generate_rays(Frame.of(s.camera), raster_grid(160, 160))
    tg, og, fg = (np.array(x) for x in grid.hit(o, d, tmin=1e-6))
    te, oe, fe = (np.array(x) for x in emb.hit(o, d, tmin=1e-6))
    same = (og == oe) & (fg == fe)
    np.testing.assert_array_equal(tg[same], te[same])
    assert (og != NONE).mean() > 0.3
    on, dn = _np3(o), _np3(d)
    bad = [k for k in np.flatnonzero(~same)
           if not _is_tie(s, on[k], dn[k], (tg[k], og[k]), (te[k], oe[k]), _tol(s))]
    assert not bad, f"{len(bad)} of {(~same).sum()} differences are no ties, e.g. ray {bad[0]}"
    assert same.mean() > 0.999


def _leaving_rays(scene, n_dirs: int, seed: int = 0):
    """Rays from camera hits on faces, in random directions (some into the object they leave, which
    they then cross), and in directions lying in the face's plane (grazing)."""
    grid, emb = _accels(scene)
    W = 48
    o, d = generate_rays(Frame.of(scene.camera), raster_grid(W, W))
    t, obj, face = (np.array(x) for x in grid.hit(o, d, tmin=1e-6))
    hit = np.flatnonzero(obj != NONE)
    p = _np3(o)[hit] + _np3(d)[hit] * t[hit, None].astype(np.float64)
    planes = np.vstack([scene.objects[k].polyhedron.planes[f] for k, f in zip(obj[hit], face[hit])])
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(len(hit), n_dirs, 3))
    w[:, 0] = np.cross(planes[:, :3], rng.normal(size=(len(hit), 3)))   # in the face plane
    w /= np.linalg.norm(w, axis=2, keepdims=True)
    P = np.repeat(p, n_dirs, axis=0)
    Wd = w.reshape(-1, 3)
    ex = np.repeat(obj[hit], n_dirs)
    return grid, emb, P, Wd, ex


def test_rays_leaving_an_object_pass_it_and_agree_with_the_grid(load_scene):
    s = load_scene("cubes").with_resolution(48, 48)
    grid, emb, P, Wd, ex = _leaving_rays(s, 4)
    args = (Array3f(*P.astype(np.float32).T), Array3f(*Wd.astype(np.float32).T))
    tg, og, _ = (np.array(x) for x in grid.hit(*args, tmin=1e-6, exclude=UInt32(ex)))
    te, oe, _ = (np.array(x) for x in emb.hit(*args, tmin=1e-6, exclude=UInt32(ex)))
    assert not np.any(oe == ex), "Embree hit the object the ray leaves"
    assert np.any(Wd @ np.array([0.0, 1.0, 0.0]) < 0) and np.mean(oe != NONE) > 0.1
    diff = np.flatnonzero(og != oe)
    bad = [k for k in diff if not _is_tie(s, P[k], Wd[k], (tg[k], og[k]), (te[k], oe[k]), _tol(s))]
    assert not bad, f"{len(bad)} of {len(diff)} differences are no ties, e.g. ray {bad[0]}"
    assert len(diff) <= 1e-3 * len(og)


def test_blocked_and_occluded_agree(load_scene):
    """Segments from surfaces: ``blocked`` (Embree's ray_test, checked by the nearest-hit loop where a
    ray leaves an object) says what ``occluded`` says; both say what the grid says, but at ties."""
    s = load_scene("cubes").with_resolution(48, 48)
    grid, emb, P, Wd, ex = _leaving_rays(s, 3, seed=1)
    L = np.random.default_rng(2).uniform(0.5, 8.0, len(P))
    args = (Array3f(*P.astype(np.float32).T), Array3f(*Wd.astype(np.float32).T), Float(L.astype(np.float32)))
    kw = dict(tmin=1e-6, exclude=UInt32(ex))
    be = np.array(emb.occluded(*args, **kw)) != NONE
    assert np.array_equal(np.array(emb.blocked(*args, **kw)), be)
    bg = np.array(grid.occluded(*args, **kw)) != NONE
    assert np.array_equal(np.array(grid.blocked(*args, **kw)), bg)
    assert 0.05 < be.mean() < 0.95
    assert np.mean(be != bg) <= 1e-3


def test_accel_setting_is_validated():
    for cls in (BTSettings, RTSettings):
        with pytest.raises(SettingsError, match="--accel must be one of embree, grid"):
            cls(accel="kdtree").validate()
        assert cls().accel == "embree"


def _frozen() -> dict:
    """Every frozen function of the project."""
    from beamtracer import beams
    from beamtracer.bt import lattice, raytree, reflection
    return {"blocked": beams._blocked_frozen.recording,
            "frustum_blocked": beams._frustum_blocked_frozen.recording,
            "candidates": beams._candidates_frozen.recording,
            "pyramid_candidates": beams._pyramid_candidates_frozen.recording,
            "corner_records": lattice._corner_records.recording,
            "tree_step": raytree._tree_step.recording,
            "node_beam": reflection._node_beam.recording}


def _recordings() -> dict:
    """How many times each frozen function of the project has recorded."""
    return {k: f.n_recordings for k, f in _frozen().items()}


@pytest.mark.parametrize("kind", accel.ACCELS)
def test_a_second_render_replays_every_frozen_function(kind, load_scene):
    """DESIGN §9: a render of a scene already rendered in the process records nothing anew (its grid
    and accelerator are built again), so only the first render pays for tracing the kernels."""
    from beamtracer import bt
    s = load_scene("room").with_resolution(48, 48)
    st = BTSettings(grid=12, subdiv=2, tile=8, accel=kind)
    first = bt.render(s, st, progress=False)
    before = _recordings()
    second = bt.render(s, st, progress=False)
    assert _recordings() == before
    assert before["corner_records"] > 0 and before["tree_step"] > 0 and before["blocked"] > 0
    np.testing.assert_array_equal(first.image, second.image)


@pytest.mark.parametrize("kind", accel.ACCELS)
@pytest.mark.parametrize("name, trees", [("town", 0), ("room", 2)])
def test_a_first_render_records_each_frozen_function_once(name, trees, kind, load_scene):
    """DESIGN §9: the first render of a scene records each beam test and the corner records once
    (the vision beams' apex, the eye, has equal x and z in both scenes), and a ray-tree depth twice
    (the first depth's hits are known); ``room``'s wavefronts meet the widths of its tables."""
    from beamtracer import bt
    for f in _frozen().values():
        f.clear()   # as in a fresh process
    bt.render(load_scene(name).with_resolution(256, 256), BTSettings(subdiv=8, accel=kind), progress=False)
    assert _recordings() == {"blocked": 1, "frustum_blocked": 0, "candidates": 0, "pyramid_candidates": 0,
                    "corner_records": 1, "tree_step": trees, "node_beam": 1 if trees else 0}


def test_frozen_inputs_are_distinct_and_padded():
    """The helpers that keep ``dr.freeze``'s key the same from one call to the next (DESIGN §9)."""
    import drjit as dr
    from beamtracer.common import distinct, free_width, pad, unpad
    eye = dr.zeros(Array3f, 5) + Array3f(0.0, 2.0, 0.0)
    assert eye.x.index == eye.z.index                      # what made the beam test record twice
    x = UInt32([4, 5, 6, 7, 8])
    a, (b, c) = distinct((eye, (x, x)))
    assert len({a.x.index, a.y.index, a.z.index, b.index, c.index}) == 5
    assert np.array_equal(_np3(a), _np3(eye)) and np.array_equal(np.array(c), np.array(x))
    table = UInt32([1, 2, 3])
    # The others (the grid, passed twice) stay as they are; a lane array that is one of them is copied.
    kept, copied = distinct([x, table], others=(table, table))
    assert kept.index == x.index and copied.index != table.index
    assert np.array_equal(np.array(copied), np.array(table))
    assert free_width(5, {1, 5, 6}) == 7 and free_width(4, {1, 5}) == 4
    p, t = pad((x, table), 5, 7)
    assert np.array_equal(np.array(p), [4, 5, 6, 7, 8, 4, 4]) and t is table
    assert np.array_equal(np.array(unpad(p, 7, 5)), np.array(x))


@pytest.mark.parametrize("name", ["room", "town"])
def test_triangles_are_the_exports(name, load_scene):
    """The accelerator's mesh is the Mitsuba export's (DESIGN §3): the same triangles, ids and order."""
    from reference import export
    s = load_scene(name)
    a, e = accel.triangles(s), export.triangulate(s)
    np.testing.assert_array_equal(a["positions"][a["faces"]], e["positions"][e["faces"]])
    np.testing.assert_array_equal(a["object"], e["object"].astype(np.uint32))
    np.testing.assert_array_equal(a["face"], e["face"].astype(np.uint32))


def test_recording_blockers_changes_the_statistics_not_the_image(load_scene):
    """Sample shadow rays ask ``blocked`` unless ``record_blockers``: the same bytes, and the
    blockers are listed only when recorded (rt and bt, Embree)."""
    from beamtracer import bt, raytracer
    s = load_scene("cubes").with_resolution(48, 48)
    for render, cls in ((raytracer.render, RTSettings), (bt.render, BTSettings)):
        a = render(s, cls(grid=16, subdiv=2, record_blockers=True), progress=False)
        b = render(s, cls(grid=16, subdiv=2), progress=False)
        assert np.array_equal(a.image, b.image)
        assert len(a.seen["blockers"]) > 0 and a.stats["seen"]["blockers"] == len(a.seen["blockers"])
        assert len(b.seen["blockers"]) == 0 and b.stats["seen"]["blockers"] is None
        assert np.array_equal(a.seen["objects"], b.seen["objects"])
