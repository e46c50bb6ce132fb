"""Reflection and refraction beams (paper §2.1.2, Figs. 7–8; DESIGN §5.4; ``beamtracer/bt/raytree.py``, ``beamtracer/bt/reflection.py``)."""

import dataclasses
import os

import drjit as dr
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from beamtracer import bt
from beamtracer import raytracer
from beamtracer import grid as grid_mod
from beamtracer import polyhedra as ph
from beamtracer.bt import fraction, raytree, softbeam
from beamtracer.backend import Array2f, Array3f, Float, UInt32
from beamtracer.camera import Frame, generate_rays
from beamtracer.scene import Light, Material, Object, Scene
from beamtracer.shading import ShadingContext
from beamtracer.common import NONE
from beamtracer.trace import hit, occluded, plane_of
from test_beamtracer import CAM, FLOOR, LIGHTS, RED, _corner_mean
from test_soft import _segments_free

MIRROR = Material("mirror", "mirror", reflectance=(0.9, 0.9, 0.9))
GLASS = Material("glass", "dielectric", ior=1.5)


def _random_scene(rng, max_depth: int = 5) -> Scene:
    """A floor, a corner post (fixing the bounds), one or two mirrors, one or two glass blocks, diffuse boxes."""
    objs = [Object(ph.box([-3, -0.2, -3], [3, 0, 3]), 0), Object(ph.box([2.9, 0, 2.9], [3, 3, 3]), 0)]
    placed = []
    wanted = [2] * int(rng.integers(1, 3)) + [3] * int(rng.integers(1, 3)) + [1] * int(rng.integers(1, 5))
    for mat in wanted:
        for _try in range(30):
            if mat == 2:    # a mirror: a thin slab, upright or tilted
                half = np.array([rng.uniform(0.3, 1.0), rng.uniform(0.3, 0.8), 0.02])
            else:
                half = rng.uniform([0.05, 0.05, 0.05], [0.6, 0.5, 0.6])
            c = np.array([rng.uniform(-2.2, 2.2), 0.0, rng.uniform(-2.2, 2.2)])
            c[1] = half[1] + rng.uniform(0.0, 1.2) * (rng.random() < 0.5)
            rot = ph.rotation([0, 1, 0], rng.uniform(0, np.pi)) if rng.random() < 0.6 else \
                ph.rotation(rng.normal(size=3), rng.uniform(0, np.pi))
            box = ph.oriented_box(c, half, rot)
            lo, hi = box.bounds
            if lo[1] < 0.001 or hi[1] > 2.9 or np.any(np.abs(lo[[0, 2]]) > 2.85) or np.any(np.abs(hi[[0, 2]]) > 2.85):
                continue
            if any(ph.penetration(box, p) > -1e-6 for p in placed):
                continue
            placed.append(box)
            objs.append(Object(box, mat))
            break
    return Scene("random-specular", CAM, (FLOOR, RED, MIRROR, GLASS), LIGHTS, tuple(objs), (0.05, 0.05, 0.05),
                 (0.1, 0.1, 0.2), max_depth=max_depth)


def _violations(scene, settings, rays_per_side=16):
    """Rays inside regions called uniform whose whole ray tree disagrees with the region's.

    Diffuse first hits: object, face and per-light shadow state (as in
    ``test_beamtracer``). Mirror and glass first hits: at every node of the
    ray tree (heap order) the object and face hit, or the miss, or the
    absence of the branch; at diffuse nodes the shadow state per point light.
    """
    r = bt.render(scene, settings, progress=False)
    g = grid_mod.build(scene, settings.grid)
    ctx = ShadingContext.build(scene, g, settings.max_depth)
    fr = Frame.of(scene.camera)
    N = settings.subdiv
    kinds = np.array([ctx.scene.materials[o.material].type != "diffuse" for o in scene.objects])
    points = [l for l in scene.lights if l.type == "point"]      # their states come first
    lights = tuple(tuple(float(x) for x in l.position) for l in points)
    # All the regions' rays at once: 16×16 per region.
    m = rays_per_side ** 2
    q = (np.arange(rays_per_side) + 0.5) / rays_per_side
    oy, ox = np.meshgrid(q, q, indexing="ij")
    cat = {key: np.concatenate([np.broadcast_to(np.asarray(reg[key]), np.shape(reg["X0"])) for reg in r.regions])
           for key in ("X0", "Y0", "S", "obj", "face")}
    if len(cat["X0"]) == 0:
        return 0, 0, 0, r
    states = [np.concatenate([reg["states"][k] for reg in r.regions]) for k in range(len(scene.lights))]
    tree = np.concatenate([reg["tree"] for reg in r.regions])
    tree_states = [np.concatenate([reg["tree_states"][k] for reg in r.regions]) for k in range(len(scene.lights))]
    X = (cat["X0"][:, None] + ox.ravel()[None] * cat["S"][:, None]) / N
    Y = (cat["Y0"][:, None] + oy.ravel()[None] * cat["S"][:, None]) / N
    o, d = generate_rays(fr, Array2f(Float(X.ravel()), Float(Y.ravel())))
    t, obj, face = hit(g, o, d, tmin=ctx.tmin)
    want_obj = np.repeat(cat["obj"], m)
    want_face = np.repeat(cat["face"], m)
    o_np, f_np = np.array(obj), np.array(face)
    ok = o_np == want_obj
    ok &= (want_obj == NONE) | (f_np == want_face)
    spec = (want_obj != NONE) & kinds[np.minimum(want_obj, len(kinds) - 1)]
    # ---- diffuse first hits: the shadow state at the hit ----
    found = obj != NONE
    p = o + d * t
    n_f, _ = plane_of(g, obj, face, found)
    for k, light in enumerate(points):
        to_l = Array3f(*light.position) - p
        dist = dr.norm(to_l)
        front = found & (dr.dot(n_f, to_l) > 0)
        b = occluded(g, p, to_l / dist, dist, tmin=ctx.tmin, exclude=obj, active=front)
        lit = np.array(front & (b == NONE))
        want_lit = np.repeat(states[k] == bt.LIT, m)
        ok &= (want_obj == NONE) | spec | (lit == want_lit)
    # ---- mirror and glass first hits: the whole ray tree ----
    idx = np.flatnonzero(spec & ok)
    if len(idx):
        K = tree.shape[1]
        sel = UInt32(idx.astype(np.uint32))
        pts = {}
        code, blk, beyond = raytree.trace_tree(ctx, dr.gather(Array3f, o, sel), dr.gather(Array3f, d, sel),
                                                dr.gather(UInt32, obj, sel), dr.gather(UInt32, face, sel), lights,
                                                points=pts)
        code = np.array(code).reshape(-1, K)
        region = idx // m
        tree_ok = np.all(code == tree[region], axis=1) & (np.array(beyond) == 0)
        # Shadow state at diffuse nodes: lit = front-facing and unblocked.
        hitn = (code != raytree.NO_NODE) & (code != raytree.MISS)
        n_obj = np.where(hitn, code // raytree.FACE_CODES, 0)
        n_face = np.where(hitn, code % raytree.FACE_CODES, 0)
        diffuse = hitn & ~kinds[n_obj]
        nrm, off = _face_planes(scene, n_obj, n_face)
        for k, pos in enumerate(lights):
            attached = np.einsum("...i,i->...", nrm, np.array(pos)) - off <= 0
            lit = (np.array(blk[k]).reshape(-1, K) == NONE) & ~attached
            want_lit = tree_states[k][region] == bt.LIT
            tree_ok &= np.all(~diffuse | (lit == want_lit), axis=1)
        # Sphere lights at diffuse nodes: lit = every segment to the sphere free, dark = all
        # blocked or the sphere behind the face; a penumbra only in regions at most a pixel.
        S_reg = cat["S"][region]
        for k, light in enumerate(scene.lights):
            if light.type != "sphere":
                continue
            k_s = len(points) + [l for l in scene.lights if l.type == "sphere"].index(light)
            rows, nodes = np.nonzero(diffuse & tree_ok[:, None])
            if not len(rows):
                continue
            p_n = np.array(pts["p"]).T.reshape(-1, K, 3)[rows, nodes].astype(np.float64)
            free, blocked = _segments_free(g, p_n, n_obj[rows, nodes], light, ctx.tmin)
            h = np.einsum("ij,ij->i", nrm[rows, nodes], np.asarray(light.position)[None]) - off[rows, nodes]
            want = tree_states[k_s][region[rows], nodes]
            good = np.where(want == bt.LIT, free & (h > light.radius),
                            np.where(want == bt.SHADOW, blocked | (h <= -light.radius),
                                     (want == bt.UNKNOWN) & (S_reg[rows] <= N)))
            np.logical_and.at(tree_ok, rows, good)
            _violations.sphere_nodes = getattr(_violations, "sphere_nodes", 0) + len(rows)
        ok[idx] &= tree_ok
    # Sphere lights at diffuse first hits (as in test_soft).
    for k, light in enumerate(scene.lights):
        if light.type != "sphere":
            continue
        k_s = len(points) + [l for l in scene.lights if l.type == "sphere"].index(light)
        dif = np.flatnonzero((want_obj != NONE) & ~spec & ok)
        if not len(dif):
            continue
        p_np = np.array(p).T[dif].astype(np.float64)
        n_np = np.array(n_f).T[dif].astype(np.float64)
        free, blocked = _segments_free(g, p_np, o_np[dif], light, ctx.tmin)
        h = n_np @ np.asarray(light.position) - np.einsum("ij,ij->i", n_np, p_np)
        want = np.repeat(states[k_s], m)[dif]
        good = np.where(want == bt.LIT, free & (h > light.radius),
                        np.where(want == bt.SHADOW, blocked | (h <= -light.radius), want == bt.UNKNOWN))
        ok[dif] &= good
    return int((~ok).sum()), ok.size, len(idx), r


def _face_planes(scene, obj, face):
    """Outward plane ``(n, d)`` of face ``face`` of object ``obj`` (numpy, elementwise)."""
    planes = [o.polyhedron.planes for o in scene.objects]
    flat = np.vstack(planes)
    first = np.cumsum([0] + [len(p) for p in planes])[:-1]
    pl = flat[first[obj] + face]
    return pl[..., :3], pl[..., 3]


SETTINGS = bt.BTSettings(grid=12, subdiv=1, tile=8, chunk=24, classify_limit=True, min_beam_cells=1,
                         record_regions=True)
#: Sub-pixel regions too (slower: checked on fewer scenes).
SETTINGS_SUB = dataclasses.replace(SETTINGS, subdiv=2)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_regions_have_uniform_ray_trees(seed):
    """For every region called uniform, 16×16 traced rays agree with it on the whole ray tree."""
    scene = _random_scene(np.random.default_rng(seed))
    bad, checked, _, r = _violations(scene, SETTINGS)
    assert checked > 0
    assert bad == 0, f"seed {seed}: {bad} of {checked} rays disagree with their uniform region"


def test_specular_regions_are_uniform_and_checked():
    """At --subdiv 2 too, no violation; uniform regions on mirrors and glass exist and their trees are checked."""
    spec = refl = refr = 0
    for seed in range(8):
        bad, checked, n, r = _violations(_random_scene(np.random.default_rng(seed)), SETTINGS_SUB)
        assert bad == 0, f"seed {seed}: {bad} of {checked} rays disagree with their uniform region"
        spec += n
        refl += r.stats["beams"]["reflection"]
        refr += r.stats["beams"]["refraction"]
    assert spec > 1000 and refl > 0 and refr > 0


def test_weakened_separation_is_caught():
    """Calling objects 'outside' when they are 5 cm inside the beam breaks the property: the test can fail."""
    weak = dataclasses.replace(SETTINGS, weaken_for_testing=0.05)
    total_bad = 0
    for seed in range(12):
        bad, _, _, _ = _violations(_random_scene(np.random.default_rng(seed)), weak)
        total_bad += bad
    assert total_bad > 0


def _glass_scene(load_scene):
    """``tiny_effects`` (mirror, glass block, checkerboard floor) under its point light only."""
    s = load_scene("tiny_effects")
    return dataclasses.replace(s, lights=tuple(l for l in s.lights if l.type == "point"))


def test_refraction_is_exact(load_scene):
    """bt --subdiv 1 through the glass block equals the mean of the ray tracer's four pixel-corner rays (1e-5)."""
    s = _glass_scene(load_scene).with_resolution(128, 128)
    r = bt.render(s, bt.BTSettings(grid=16, subdiv=1, tile=8, chunk=64, min_beam_cells=2, texture_filter="corners"),
                  progress=False)   # the corner mean everywhere (the floor is textured): matched positions
    np.testing.assert_allclose(r.image, _corner_mean(s, 16), atol=1e-5, rtol=0)
    # Pixels seen through the glass lie in uniform regions (measured: 96 of 770), so the test covers them.
    glass = [k for k, o in enumerate(s.objects) if s.materials[o.material].type == "dielectric"]
    on_glass = np.isin(r.layers["object"], glass)
    assert (on_glass & (r.layers["class"] == bt.UNIFORM)).sum() > 50
    assert r.stats["beams"]["refraction"] > 0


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


def _numpy_tree(scene, o, d, max_depth):
    """Ray trees by brute force in float64 (``oracle.first_hit``, exits by the glass's planes), heap order."""
    from oracle import first_hit
    K = 2 ** max_depth - 1
    code = np.full((len(o), K), raytree.NO_NODE, np.int64)
    planes = [ob.polyhedron.planes for ob in scene.objects]
    mats = [scene.materials[ob.material] for ob in scene.objects]
    size = float(np.max(scene.bounds[1] - scene.bounds[0]))
    rays = [(np.arange(len(o)), np.zeros(len(o), int), o, d, np.full(len(o), -1))]  # rows, node, o, d, inside
    for depth in range(1, max_depth + 1):
        nxt = []
        for rows, node, ro, rd, inside in rays:
            t, obj, face = first_hit(scene, ro, rd, tmin=1e-6 * size)
            for i in np.flatnonzero(inside >= 0):  # inside a glass block: its exit face
                pl = planes[inside[i]]
                dn = pl[:, :3] @ rd[i]
                tt = np.where(dn > 0, (pl[:, 3] - pl[:, :3] @ ro[i]) / np.where(dn > 0, dn, 1), np.inf)
                t[i], obj[i], face[i] = tt.min(), inside[i], tt.argmin()
            code[rows, node] = np.where(obj < 0, raytree.MISS, obj * raytree.FACE_CODES + face)
            if depth == max_depth:
                continue
            for j in np.flatnonzero(obj >= 0):
                m = mats[obj[j]]
                if m.type == "diffuse":
                    continue
                p = ro[j] + rd[j] * t[j]
                n = planes[obj[j]][face[j], :3]
                n_in = -n if inside[j] >= 0 else n
                r_d = rd[j] - 2 * (rd[j] @ n_in) * n_in
                nxt.append(([rows[j]], [2 * node[j] + 1], p[None], r_d[None], [inside[j]]))
                if m.type == "dielectric":
                    eta = 1 / m.ior if inside[j] >= 0 else m.ior
                    ci = abs(rd[j] @ n)
                    s2 = (1 - ci * ci) / eta ** 2
                    if s2 < 1:
                        t_d = rd[j] / eta + (ci / eta - np.sqrt(1 - s2)) * n_in
                        nxt.append(([rows[j]], [2 * node[j] + 2], p[None], (t_d / np.linalg.norm(t_d))[None],
                                    [-1 if inside[j] >= 0 else obj[j]]))
        if not nxt:
            break
        rays = [tuple(np.concatenate([np.asarray(x[k]) for x in nxt]) for k in range(5))]
    return code


def test_ray_tree_records_match_brute_force(load_scene):
    """``raytree.trace_tree`` (grid, float32) against a brute-force float64 tree on tiny_effects' mirror and glass."""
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
    want = _numpy_tree(s, o64, d64 / np.linalg.norm(d64, axis=1, keepdims=True), raytree.tree_depth(s.max_depth))
    agree = np.all(got == want, axis=1).mean()
    assert agree > 0.99, f"only {agree:.4f} of the ray trees agree"  # float32 vs float64 at face edges
    assert (want[:, 2] != raytree.NO_NODE).sum() > 50  # refracted branches are there


def _sphere_specular_scene(rng) -> Scene:
    """The random mirrors, glass and boxes under a point light and a sphere light of random size."""
    base = _random_scene(rng)
    pos = (rng.uniform(-1.5, 2.0), rng.uniform(3.8, 4.8), rng.uniform(-1.5, 1.0))
    sphere = Light("sphere", pos, (30.0, 30.0, 30.0), radius=float(rng.uniform(0.1, 0.8)))
    return dataclasses.replace(base, lights=(LIGHTS[0], sphere)).with_resolution(16, 16)


#: Sub-pixel regions and penumbrae at the pixel (subdiv 2).
SETTINGS_SPHERE = dataclasses.replace(SETTINGS, subdiv=2)
#: Scenes of the sphere-light property test (``BEAMTRACER_PROPERTY_EXAMPLES``; the closing note ran 200).
SPHERE_EXAMPLES = int(os.environ.get("BEAMTRACER_PROPERTY_EXAMPLES", "12"))


@settings(max_examples=SPHERE_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_ray_trees_under_a_sphere_light(seed):
    """Mirrors and glass under a sphere light: for every region called uniform, 16×16 rays agree on
    the whole ray tree, on the point light's state, and on the sphere light's lit / umbra at the
    first hit and at every diffuse node of the tree (65 segments to the sphere per point)."""
    scene = _sphere_specular_scene(np.random.default_rng(seed))
    bad, checked, _, r = _violations(scene, SETTINGS_SPHERE)
    assert checked > 0
    assert bad == 0, f"seed {seed}: {bad} of {checked} rays disagree with their uniform region"


def test_sphere_light_trees_are_checked_and_weakening_is_caught():
    """The sphere-light tree states are exercised (uniform mirror and glass regions, lit and dark
    diffuse nodes), and 5 cm of wrong separation makes violations: the test can fail."""
    _violations.sphere_nodes = 0
    spec = soft_beams = 0
    for seed in range(4):
        bad, _, n, r = _violations(_sphere_specular_scene(np.random.default_rng(seed)), SETTINGS_SPHERE)
        assert bad == 0
        spec += n
        soft_beams += r.stats["beams"]["soft_shadow"]
    assert spec > 200 and _violations.sphere_nodes > 200 and soft_beams > 0
    weak = dataclasses.replace(SETTINGS_SPHERE, weaken_for_testing=0.05)
    assert sum(_violations(_sphere_specular_scene(np.random.default_rng(seed)), weak)[0] for seed in range(8)) > 0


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
