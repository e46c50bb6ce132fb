"""The analytic reference (reference/analytic/, DESIGN §7.1): its clipper against a scalar
Sutherland–Hodgman, its pieces against rays, its images against brute-force supersampling (which
must converge to it), its shadows (every dropped shadow polygon that matters is seen), its error estimate."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from beamtracer import catalog
from beamtracer.camera import Frame
from beamtracer.scene import Material, Object, Texture
from oracle import clip_polygon, first_hit, polygon_area, supersampled
from reference.analytic import driver, polygons, quadrature, shadows
from reference.analytic.faces import front_faces
from reference.analytic.polygons import Polygons
from reference.analytic.screen import Projection
from reference.analytic.visibility import visible_pieces


def _random_halfplanes(rng, n):
    """Lines through points near the unit square, random directions: ``(n, 3)``."""
    theta = rng.uniform(0, 2 * np.pi, n)
    a, b = np.cos(theta), np.sin(theta)
    px, py = rng.uniform(-0.2, 1.2, n), rng.uniform(-0.2, 1.2, n)
    return np.stack([a, b, -(a * px + b * py)], -1)


# ----------------------------------------------------------------- clipper
def test_clip_matches_the_scalar_clipper():
    rng = np.random.default_rng(3)
    n, steps = 300, 5
    poly = Polygons.squares(np.zeros(n), np.zeros(n))
    scalar = [[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] for _ in range(n)]
    for _ in range(steps):
        h = _random_halfplanes(rng, n)
        poly = polygons.clip(poly, h)
        scalar = [clip_polygon(p, tuple(hh)) if p else [] for p, hh in zip(scalar, h)]
    want = np.array([polygon_area(p) if p else 0.0 for p in scalar])
    assert np.allclose(poly.area(), want, atol=1e-12)
    assert np.array_equal(poly.k, [len(p) for p in scalar])
    for i in rng.choice(n, 40):
        assert np.allclose(poly.xy[i, :poly.k[i]], np.array(scalar[i]).reshape(-1, 2), atol=1e-12)
        # The padding repeats vertex 0 (the batch's invariant).
        assert np.all(poly.xy[i, poly.k[i]:] == poly.xy[i, 0])
    assert 0 < np.count_nonzero(poly.k) < n        # some emptied, some not


def test_difference_is_a_partition_of_the_outside():
    """``P \\ Q`` pieces are disjoint, inside ``P``, outside ``Q``, and with ``P ∩ Q`` make up ``P``."""
    rng = np.random.default_rng(5)
    n, H = 200, 4
    P = polygons.clip_all(Polygons.squares(np.zeros(n), np.zeros(n)), _random_halfplanes(rng, n * 2).reshape(n, 2, 3))
    hs = _random_halfplanes(rng, n * H).reshape(n, H, 3)
    valid = rng.random((n, H)) < 0.9
    pieces, parent = polygons.difference(P, hs, valid)
    inter = polygons.clip_all(P, hs, valid)
    total = np.bincount(parent, pieces.area(), n) + inter.area()
    assert np.allclose(total, P.area(), atol=1e-12)
    # Points: in P and not in Q  ⇔  in exactly one piece.
    pts = rng.uniform(-0.1, 1.1, (n, 64, 2))
    inP = polygons.inside_all(pts, *_edges(P)) & (P.k > 0)[:, None]
    inQ = polygons.inside_all(pts, hs, valid)
    e_hs, e_valid = _edges(pieces)
    inside_piece = polygons.inside_all(pts[parent], e_hs, e_valid)
    count = np.zeros((n, 64), int)
    np.add.at(count, parent, inside_piece.astype(int))
    assert np.array_equal(count, (inP & ~inQ).astype(int))


def _edges(poly: Polygons):
    """The half-planes of each polygon's edges (interior on the non-negative side)."""
    a = poly.xy
    b = np.roll(a, -1, axis=1)
    e = b - a
    sign = np.sign(np.sum(a[..., 0] * b[..., 1] - b[..., 0] * a[..., 1], axis=1))[:, None]
    h = np.stack([-e[..., 1] * sign, e[..., 0] * sign, (e[..., 1] * a[..., 0] - e[..., 0] * a[..., 1]) * sign], -1)
    valid = (np.arange(a.shape[1])[None] < poly.k[:, None]) & (np.hypot(e[..., 0], e[..., 1]) > 0)
    return h, valid


# ----------------------------------------------------------------- screen
def test_half_planes_are_the_half_spaces_seen_on_the_plane():
    """For random planes and half-spaces, the raster half-plane holds exactly where the camera ray
    meets the plane in front of the eye at a point of the half-space (brute force per point)."""
    rng = np.random.default_rng(11)
    scene = catalog.tiny_boxes(width=40, height=30)
    proj = Projection.of(Frame.of(scene.camera))
    m, H, P = 50, 3, 400
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = n @ proj.eye + rng.uniform(-3, 3, m)
    a = rng.normal(size=(m, H, 3))
    b = rng.normal(size=(m, H))
    hs = proj.half_planes(n, d, a, b)
    hor = proj.horizon(n, d)
    xy = rng.uniform(-10, 50, (m, P, 2))
    D = proj.directions(xy)
    t = (d - n @ proj.eye)[:, None] / np.einsum("mpk,mk->mp", D, n)
    X = proj.eye + t[..., None] * D
    seen = t > 0
    assert np.array_equal(seen, xy[..., 0] * hor[:, None, 0] + xy[..., 1] * hor[:, None, 1] + hor[:, None, 2] > 0)
    g = np.einsum("mhk,mpk->mph", a, X) - b[:, None, :]
    s = xy[..., None, 0] * hs[:, None, :, 0] + xy[..., None, 1] * hs[:, None, :, 1] + hs[:, None, :, 2]
    clear = np.abs(g) > 1e-9 * (1 + np.abs(X).max(-1, keepdims=True))
    both = seen[..., None] & clear
    assert np.array_equal((s > 0)[both], (g > 0)[both])


# ------------------------------------------------------------- visibility
def test_pieces_cover_each_pixel_as_rays_see_it():
    """Per pixel and polyhedron, the area of its pieces against the share of 32×32 regular rays
    that hit it first (brute force): within the rays' own resolution."""
    scene = catalog.tiny_boxes(width=16, height=16)
    proj = Projection.of(Frame.of(scene.camera))
    faces = front_faces(scene, proj)
    pieces = visible_pieces(faces, proj)
    W, H = 16, 16
    n_obj = len(scene.objects) + 1
    area = np.zeros((H * W, n_obj))
    np.add.at(area, (pieces.pixel, faces.obj[pieces.face]), pieces.poly.area())
    assert np.all(area.sum(1) <= 1 + 1e-9)
    N = 32
    s = (np.arange(N) + 0.5) / N
    i, j, u, v = np.meshgrid(np.arange(W), np.arange(H), s, s, indexing="ij")
    o, d = Frame.of(scene.camera).rays_np((i + u).ravel(), (j + v).ravel())
    _, obj, _ = first_hit(scene, o, d)
    px = (j * W + i).ravel()
    share = np.zeros((H * W, n_obj))
    np.add.at(share, (px, np.where(obj >= 0, obj, n_obj - 1)), 1.0 / N ** 2)
    area[:, -1] = 1 - area[:, :-1].sum(1)
    diff = np.abs(area - share)
    assert diff.max() < 4.0 / N, diff.max()
    assert diff.mean() < 0.1 / N


def _coverage_error(scene, N: int) -> float:
    """The largest gap, over pixels and objects, between the area of an object's pieces and the
    share of ``N × N`` regular rays that hit it first (brute force)."""
    W, H = scene.camera.width, scene.camera.height
    proj = Projection.of(Frame.of(scene.camera))
    faces = front_faces(scene, proj)
    pieces = visible_pieces(faces, proj)
    n_obj = len(scene.objects) + 1
    area = np.zeros((H * W, n_obj))
    np.add.at(area, (pieces.pixel, faces.obj[pieces.face]), pieces.poly.area())
    assert np.all(area.sum(1) <= 1 + 1e-9)
    s = (np.arange(N) + 0.5) / N
    i, j, u, v = np.meshgrid(np.arange(W), np.arange(H), s, s, indexing="ij")
    o, d = Frame.of(scene.camera).rays_np((i + u).ravel(), (j + v).ravel())
    _, obj, _ = first_hit(scene, o, d)
    share = np.zeros((H * W, n_obj))
    np.add.at(share, ((j * W + i).ravel(), np.where(obj >= 0, obj, n_obj - 1)), 1.0 / N ** 2)
    area[:, -1] = 1 - area[:, :-1].sum(1)
    return float(np.abs(area - share).max())


def test_interpenetrating_faces_are_split_where_they_cross():
    """The Cornell box's meshes interpenetrate (a box's face reaches 1 cm below the floor): per
    pixel, each object's pieces cover what 64×64 rays see of it, to the rays' resolution; the
    image is 32×32 supersampling's (a face nearer at the overlap's centroid was once taken as
    nearer throughout: 0.12 px² off, 17 % on a row of pixels)."""
    from beamtracer.scene import Light
    scene = catalog.cornell_box().with_width(24)
    scene = dataclasses.replace(scene, lights=(Light("point", (0.0, 0.8, 0.0), (1.0, 1.0, 1.0)),),
                                ambient=(0.02, 0.02, 0.02))
    assert _coverage_error(scene, 64) < 1.5 / 64
    a = driver.render(scene, progress=False)
    e = np.abs(supersampled(scene, 32) - a.image)
    assert e.max() < 6e-3 and e.mean() < 3e-4, (e.max(), e.mean())


def test_cyclic_overlaps_need_no_order():
    """Three bars each over the next (1 over 2 over 3 over 1, seen from above): no depth order of
    the three exists, the pairwise cut is exact (pieces against 64×64 rays)."""
    from beamtracer import polyhedra as ph
    from beamtracer.catalog import _Builder, _diffuse
    from beamtracer.scene import Camera, Light
    b = _Builder("cyclic")
    floor = b.material(_diffuse("floor", (0.6, 0.6, 0.6)))
    b.add(ph.box([-4, -0.2, -4], [4, 0.0, 4]), floor)
    ends = [np.array([np.cos(a), 0.0, np.sin(a)]) * 1.2 for a in np.deg2rad([90, 210, 330])]
    for k in range(3):
        p, q = ends[k], ends[(k + 1) % 3]
        length, yaw = np.linalg.norm(q - p), -np.arctan2((q - p)[2], (q - p)[0])
        c, s = np.cos(yaw), np.sin(yaw)
        tilt = np.arctan2(0.6, length)       # low at p, high at q: each bar over the next one's low end
        ct, st = np.cos(tilt), np.sin(tilt)
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.array([[ct, -st, 0], [st, ct, 0], [0, 0, 1]])
        b.add(ph.oriented_box((p + q) / 2 + [0, 0.8, 0], [length / 2 + 0.6, 0.06, 0.12], R),
              b.material(_diffuse(f"bar{k}", (0.8, 0.3, 0.2))))
    b.lights += [Light("point", (1.5, 5.0, 0.5), (30.0, 30.0, 30.0))]
    scene = b.build(Camera((0.0, 6.0, 0.01), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 40.0, 24, 24),
                    ambient=(0.05, 0.05, 0.05), background=(0.1, 0.1, 0.2))
    assert _coverage_error(scene, 64) < 1.5 / 64


# --------------------------------------------------------------- images
@pytest.fixture(scope="module")
def boxes():
    scene = catalog.tiny_boxes(width=12, height=12)
    return scene, driver.render(scene, progress=False)


def test_supersampling_converges_to_it(boxes):
    """Regular N×N supersampling (brute force) converges to the analytic image, error ∝ 1/N (the
    edges' aliasing): a log-log slope near −1."""
    scene, a = boxes
    Ns = [2, 4, 8, 16, 32]
    err = [float(np.sqrt(np.mean((supersampled(scene, N) - a.image) ** 2))) for N in Ns]
    slope = np.polyfit(np.log(Ns), np.log(err), 1)[0]
    assert all(e1 < e0 for e0, e1 in zip(err, err[1:])), err
    assert -1.6 < slope < -0.8, (slope, err)


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_random_scenes_against_supersampling(seed):
    """Random diffuse boxes under two point lights (the property tests' scenes): supersampling's
    error against the analytic image falls with N and is small at 32×32."""
    from oracle import random_scene
    scene = random_scene(np.random.default_rng(seed)).with_resolution(16, 16)
    a = driver.render(scene, progress=False)
    e8, e32 = (np.abs(supersampled(scene, N) - a.image).mean() for N in (8, 32))
    assert e32 < e8 / 3 and e32 < 2e-4, (e8, e32)


def test_every_dropped_shadow_polygon_is_seen(boxes, monkeypatch):
    """The image against 32×32 supersampling within :data:`SS32_TOL` at every pixel; and each
    shadow polygon dropped in turn (of every light) is caught by that check wherever dropping it
    changes the image by more than supersampling resolves (once, only the largest was tried, and
    a mean error caught 2 of the 14 that change the image)."""
    scene, a = boxes
    ss = supersampled(scene, 32)
    assert np.abs(a.image - ss).max() < SS32_TOL
    real = shadows.shadow_polygons
    counts = []
    monkeypatch.setattr(shadows, "shadow_polygons", lambda *x, **k: counts.append(len(real(*x, **k).face)) or real(*x, **k))
    driver.render(scene, progress=False)
    mattered = 0
    for light, count in enumerate(counts):
        for k in range(count):
            calls = iter(range(len(counts)))

            def drop(*x, _light=light, _k=k, **kw):
                sh = real(*x, **kw)
                if next(calls) != _light:
                    return sh
                keep = np.arange(len(sh.face)) != _k
                return shadows.Shadows(sh.face[keep], sh.occluder[keep], sh.hs[keep], sh.valid[keep], sh.bbox[keep])
            monkeypatch.setattr(shadows, "shadow_polygons", drop)
            d = driver.render(scene, progress=False).image
            if np.abs(d - a.image).max() > SS32_RESOLVES:
                mattered += 1
                assert np.abs(d - ss).max() >= SS32_TOL, (light, k)
    assert mattered >= 10, mattered


#: What 32×32 supersampling resolves of ``tiny_boxes`` at 12² (its own error is about 1.3e-3 at
#: the worst pixel), and the tolerance of the analytic image against it.
SS32_RESOLVES, SS32_TOL = 1.5e-3, 2.5e-3


def test_checkerboard_by_cells():
    """A checkerboard floor: the analytic image against 32×32 supersampling (point-sampled cells)."""
    scene = catalog.tiny_plane(width=12, height=12)
    tex = Texture("checkerboard", (0.9, 0.2, 0.2), (0.1, 0.3, 0.9), 0.7)
    mats = tuple(dataclasses.replace(m, texture=tex) for m in scene.materials)
    F = len(scene.objects[0].polyhedron.faces)
    uv = np.tile(np.array([0.1, 0, 0.2, 1, 0, 0, 0, 0, 1.0]), (F, 1))
    objs = tuple(Object(o.polyhedron, o.material, uv) for o in scene.objects)
    scene = dataclasses.replace(scene, materials=mats, objects=objs)
    a = driver.render(scene, progress=False)
    assert a.stats["checker_parts"] > a.stats["pieces"]
    err = [np.abs(supersampled(scene, N) - a.image).mean() for N in (8, 32)]
    assert err[1] < err[0] / 2 and err[1] < 2e-3, err


def test_error_estimate_bounds_the_quadrature_error():
    """The estimate ``|Q4 − Q3|`` exceeds the main rule's true error (against order 12), and is
    below 1e-6 relative on pixel-sized pieces under a point light."""
    rng = np.random.default_rng(2)
    n = 200
    poly = polygons.clip_all(Polygons.squares(rng.uniform(0, 50, n), rng.uniform(0, 50, n)),
                             _random_halfplanes(rng, n).reshape(n, 1, 3) + [0, 0, 0])
    poly = poly.take(np.flatnonzero(poly.nonempty()))
    S = np.array([25.0, 25.0, 3.0])

    def f(xy):
        r2 = np.sum((xy - S[:2]) ** 2, axis=-1) + S[2] ** 2
        return (S[2] / (r2 * np.sqrt(r2)))[..., None]

    val, est = quadrature.integrate(poly, f)
    exact, _ = quadrature.integrate(poly, f, order=12)
    assert np.all(np.abs(val - exact) <= est + 1e-15)
    assert np.max(est / np.abs(exact)) < 1e-6


def test_mirrors_by_the_virtual_eye():
    """Two of ``tiny_boxes``' boxes as mirrors: exact (no sampled piece), and Mitsuba's regular
    N×N (the reference integrator, its own reflected rays) converges to it."""
    from reference import render
    scene = catalog.tiny_boxes(width=16, height=16)
    mats = scene.materials + (Material("mirror", "mirror", reflectance=(0.9, 0.8, 0.7)),)
    objs = tuple(dataclasses.replace(o, material=len(mats) - 1) if i in (1, 3) else o
                 for i, o in enumerate(scene.objects))
    scene = dataclasses.replace(scene, materials=mats, objects=objs)
    a = driver.render(scene, progress=False)
    assert a.stats["mirror_pieces"] > 0 and a.stats["sampled_pieces"] == 0 and a.exact.all()
    err = [np.abs(render.render(scene, render.Request("ss8x8", spp=N * N), cache=False, progress=False).image
                  - a.image).mean() for N in (8, 32)]
    assert err[1] < err[0] / 4 and err[1] < 1e-4, err


def test_free_pieces_see_all_of_the_sphere_light():
    """Pieces that ``spheres.exact_pieces`` calls free of ``pillars``' sphere light: no segment from
    points of the piece to points of the sphere is blocked (brute force); and some are free."""
    from oracle import occluded
    from reference.analytic import spheres
    from reference.analytic.sampled import uniform_points
    scene = catalog.pillars().with_resolution(24, 24)
    proj = Projection.of(Frame.of(scene.camera))
    faces = front_faces(scene, proj)
    pieces = visible_pieces(faces, proj)
    ok = spheres.exact_pieces(scene, proj, faces, pieces.face, pieces.poly)
    light = next(l for l in scene.lights if l.type == "sphere")
    C = np.asarray(light.position)
    above = faces.n[pieces.face] @ C - faces.d[pieces.face] >= light.radius
    free = np.flatnonzero(ok & above)
    assert 0.2 * len(pieces) < len(free) < len(pieces)
    rng = np.random.default_rng(4)
    pick = rng.choice(free, min(60, len(free)), replace=False)
    xy, owner = uniform_points(pieces.poly.take(pick), np.full(len(pick), 8), rng)
    f = pieces.face[pick][owner]
    X = proj.points(faces.n[f], faces.d[f], xy[:, None])[:, 0]
    u = rng.normal(size=(len(X), 3))
    Y = C + light.radius * u / np.linalg.norm(u, axis=1, keepdims=True)
    d = Y - X
    dist = np.linalg.norm(d, axis=1)
    o = X + 1e-7 * faces.n[f]
    for obj in np.unique(faces.obj[f]):
        sel = faces.obj[f] == obj
        assert not occluded(scene, o[sel], d[sel] / dist[sel, None], dist[sel], exclude=int(obj)).any()


def _penumbra_points(scene, n_points, rng):
    """Points on the pieces of ``scene`` (24²) that are not free of its sphere light: ``(X, normal,
    own object)``."""
    from reference.analytic import spheres
    from reference.analytic.sampled import uniform_points
    proj = Projection.of(Frame.of(scene.camera))
    faces = front_faces(scene, proj)
    pieces = visible_pieces(faces, proj)
    ok = spheres.exact_pieces(scene, proj, faces, pieces.face, pieces.poly)
    pick = rng.choice(np.flatnonzero(~ok), n_points, replace=False)
    xy, _ = uniform_points(pieces.poly.take(pick), np.ones(len(pick), np.int64), rng)
    f = pieces.face[pick]
    return proj.points(faces.n[f], faces.d[f], xy[:, None])[:, 0], faces.n[f], faces.obj[f]


def _cone_truth(scene, X, nrm, own, C, rho, M, rng):
    """The sphere's visible irradiance ``/ L`` at ``X`` by ``M²`` stratified directions uniform in its
    cone, traced in float64 (``first_hit``), and its standard error."""
    from oracle import first_hit
    out, se = np.zeros(len(X)), np.zeros(len(X))
    for i in range(len(X)):
        v = C - X[i]
        r = np.linalg.norm(v)
        w = v / r
        cos_max = np.sqrt(1 - (rho / r) ** 2)
        a = np.cross(w, np.eye(3)[np.argmin(np.abs(w))])
        a /= np.linalg.norm(a)
        b = np.cross(w, a)
        j = np.arange(M * M)
        u1 = (j // M + rng.random(M * M)) / M
        u2 = (j % M + rng.random(M * M)) / M
        ct = 1 - u1 * (1 - cos_max)
        st = np.sqrt(1 - ct * ct)
        d = w * ct[:, None] + (a * np.cos(2 * np.pi * u2)[:, None] + b * np.sin(2 * np.pi * u2)[:, None]) * st[:, None]
        bq = d @ v
        ts = bq - np.sqrt(np.maximum(bq * bq - (r * r - rho * rho), 0))
        cos_n = d @ nrm[i]
        t, _, _ = first_hit(scene, np.broadcast_to(X[i] + 1e-9 * nrm[i], d.shape).copy(), d, skip=int(own[i]))
        f = np.where((t >= ts) & (cos_n > 0), cos_n, 0.0) * 2 * np.pi * (1 - cos_max)
        out[i], se[i] = f.mean(), f.std(ddof=1) / M
    return out, se


@pytest.mark.parametrize("name", ["pillars", "room_soft"])
def test_sphere_light_bounds_hold_in_penumbrae(name, load_scene):
    """At points of the pieces not free of the sphere light: the bounded estimate (the tangent
    disk's inscribed and circumscribed polygons through exact silhouettes) against the cone traced
    in float64 (``M²`` directions), within its bound and 4 standard errors; the bound a small share
    of the light; and the estimate with one occluder left out is caught at some point."""
    from reference.analytic import spheres
    rng = np.random.default_rng(11)
    scene = load_scene(name).with_resolution(24, 24)
    light = next(l for l in scene.lights if l.type == "sphere")
    C, rho = np.asarray(light.position, np.float64), float(light.radius)
    X, nrm, own = _penumbra_points(scene, 40, rng)
    ps = scene.polyhedra
    lo, hi = ps.bounds
    ball = ((lo + hi) / 2, np.linalg.norm(hi - lo, axis=1) / 2)
    others = np.array([[o for o in range(len(ps)) if o != k] for k in own])
    live = spheres._may_block(C, rho, X, others, ball)
    K = int(live.sum(1).max())
    order = np.argsort(~live, axis=1, kind="stable")[:, :K]
    ids = np.where(np.take_along_axis(live, order, 1), np.take_along_axis(others, order, 1), -1)
    first = np.asarray(ps.first_vertex)
    nv_all = np.diff(first)
    nv = np.where(ids >= 0, nv_all[np.maximum(ids, 0)], 0)
    V = int(nv.max())
    occ = np.asarray(ps.vertices)[np.minimum(first[np.maximum(ids, 0)][:, :, None] + np.arange(V), len(ps.vertices) - 1)]
    flat = np.zeros(ids.shape, bool)
    est, bound, ok = spheres._bounded(C, rho, X, nrm, occ, nv, flat)
    truth, se = _cone_truth(scene, X, nrm, own, C, rho, 96, rng)
    assert ok.all()
    assert np.all(np.abs(est - truth) <= bound + 4 * se + 1e-12), np.max((np.abs(est - truth) - bound) / se)
    full = np.pi * rho ** 2 / np.sum((C - X) ** 2, 1)
    assert bound.max() < 0.01 * full.max() and 0 < np.count_nonzero(truth < 0.99 * truth.max())
    # One occluder slot dropped (the one that blocks most at some point) must be seen.
    caught = False
    for k in range(K):
        keep = nv.copy()
        keep[:, k] = 0
        e2, b2, _ = spheres._bounded(C, rho, X, nrm, occ, keep, flat)
        caught |= bool(np.any(np.abs(e2 - truth) > b2 + 4 * se))
    assert caught


def test_unoccluded_sphere_between_its_polygons_and_the_shading_model():
    """The closed form of the unoccluded, horizon-clipped sphere (float64) lies between its tangent
    disk's inscribed and circumscribed polygons (no occluder; the disk across the horizon too)
    and matches the shading model's float32 form."""
    import drjit as dr
    from beamtracer.backend import Float
    from beamtracer.shading import cap_projected_solid_angle as model
    from reference.analytic import spheres
    rng = np.random.default_rng(2)
    n = 400
    C, rho = np.array([0.3, 2.0, -0.4]), 0.6
    X = rng.uniform(-1.5, 1.5, (n, 3)) * [1, 0.6, 1]
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    r = np.linalg.norm(C - X, axis=1)
    cos_t, sin_a = np.einsum("rk,rk->r", C - X, nrm) / r, rho / r
    U = spheres.cap_projected_solid_angle(cos_t, sin_a)
    inner, outer, _ = spheres._canonical(spheres.SIDES)
    centre, a, rot = spheres.disk_frames(C, rho, X)
    p = np.einsum("rij,rj->ri", rot, X - centre) / a[:, None]
    m = np.einsum("rij,rj->ri", rot, nrm)
    none = np.zeros((n, 1, 1, 3)), np.zeros((n, 1), int)
    from beamtracer import polyshadow
    vi, vo = polyshadow.visible_irradiances([inner, outer], p, m, *none)
    across = np.abs(cos_t) < sin_a
    assert 50 < across.sum() < n and np.all(vi.visible <= U + 1e-12) and np.all(U <= vo.visible + 1e-12)
    f32 = np.array(model(Float(cos_t.astype(np.float32)), Float(sin_a.astype(np.float32))), np.float64)
    dr.eval()
    assert np.allclose(U, f32, rtol=1e-4, atol=1e-6)


def test_sphere_lights_match_the_ground_truth(load_scene):
    """``pillars`` at 24² under its sphere light, every pixel computed (closed form or bounded):
    against the reference integrator's ground truth (4,096 spp in 64 passes), per pixel channel at
    3σ, and on the mean."""
    from math import sqrt
    from reference import render as ref_render
    s = load_scene("pillars").with_resolution(24, 24)
    a = driver.render(s, progress=False)
    assert a.stats["sphere_light_bounded_parts"] > 0 and a.stats["sampled_pieces"] == 0 and a.exact.all()
    gt = ref_render.render(s, ref_render.Request(mode="ground-truth", spp=4096), cache=False, progress=False)
    se = np.sqrt(gt.se.astype(np.float64) ** 2 + a.error ** 2)
    d = gt.image.astype(np.float64) - a.image
    assert np.mean(np.abs(d) <= 3 * se) >= 0.99
    assert abs(d.mean()) < 3 * sqrt((se ** 2).sum()) / se.size


# ------------------------------------------------------------ the command
def test_cached_like_the_other_references(tmp_path):
    from reference import render
    scene = catalog.tiny_boxes(width=8, height=8)
    first = render.render(scene, render.Request("analytic"), cache_root=tmp_path, progress=False)
    again = render.render(scene, render.Request("analytic"), cache_root=tmp_path, progress=False)
    assert not first.cached and again.cached and first.path == again.path and "_analytic_" in first.path.name
    assert np.array_equal(first.image, again.image) and np.array_equal(first.se, again.se)
    assert set(again.aovs) == {"object_id", "face", "blocker_0", "blocker_1", "pieces", "small_pieces", "exact",
                               "coverage"}
    for k in again.aovs:
        assert np.array_equal(again.aovs[k], first.aovs[k]) and again.aovs[k].dtype == first.aovs[k].dtype, k
    cov = again.aovs["coverage"]
    assert cov.dtype == np.float32 and ((cov > 0) & (cov < 1)).any()            # fractions survive the file
    assert again.stats["analytic"]["exact_pixels"] == 64 and again.stats["renderer"] == "analytic-reference"



def test_command_line(tmp_path):
    out = tmp_path / "a.exr"
    run = subprocess.run([sys.executable, "-m", "beamtracer", "reference", "tiny_boxes", "--mode", "analytic",
                          "--width", "8", "--force", "-o", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "analytic 8x8" in run.stdout and out.exists()
    bad = subprocess.run([sys.executable, "-m", "beamtracer", "reference", "tiny_boxes", "--mode", "analytic",
                          "--spp", "4"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "--spp" in bad.stderr


def test_tiles_do_not_change_the_image(boxes, monkeypatch):
    scene, a = boxes
    monkeypatch.setattr(driver, "TILE", 5)
    tiled = driver.render(scene, progress=False)
    assert tiled.stats["tiles"] == 9
    # Other tiles may cut a piece in another order: other triangles, the same integral to within
    # the quadrature's error estimate.
    assert np.all(np.abs(tiled.image - a.image) <= tiled.error + a.error + 1e-15)
    assert np.array_equal(tiled.pieces, a.pieces)


def test_object_layer_is_the_pixels_dominant_object(boxes):
    """The ``object`` layer: per pixel the object of the largest share of the pixel (brute force: the
    share of 32×32 regular rays; −1 where the background has it). Pixels where two shares are
    within the rays' resolution are left out."""
    scene, a = boxes
    W = H = 12
    N = 32
    s = (np.arange(N) + 0.5) / N
    i, j, u, v = np.meshgrid(np.arange(W), np.arange(H), s, s, indexing="ij")
    o, d = Frame.of(scene.camera).rays_np((i + u).ravel(), (j + v).ravel())
    _, obj, _ = first_hit(scene, o, d)
    n_obj = len(scene.objects) + 1
    share = np.zeros((H * W, n_obj))
    np.add.at(share, ((j * W + i).ravel(), np.where(obj >= 0, obj, n_obj - 1)), 1.0)
    top2 = np.sort(share, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 0.1 * N * N
    want = np.argmax(share, axis=1)
    want = np.where(want == n_obj - 1, -1, want)
    got = a.object.reshape(-1)
    assert clear.mean() > 0.8 and (got >= 0).any() and (got == -1).any()
    assert np.array_equal(got[clear], want[clear]), np.flatnonzero(got[clear] != want[clear])


def _hit_share(scene, N: int, light=None) -> np.ndarray:
    """Per pixel the share of ``N × N`` regular rays that meet an object or, where they miss every
    object, cross ``light``'s front (a polygon light's corners, brute force): ``(H, W)``."""
    W, H = scene.camera.width, scene.camera.height
    s = (np.arange(N) + 0.5) / N
    i, j, u, v = np.meshgrid(np.arange(W), np.arange(H), s, s, indexing="ij")
    o, d = Frame.of(scene.camera).rays_np((i + u).ravel(), (j + v).ravel())
    _, obj, _ = first_hit(scene, o, d)
    met = obj >= 0
    if light is not None:
        from beamtracer.arealight import polygon_frame
        c, n, _ = polygon_frame(light)
        t = ((c - o) @ n) / (d @ n)
        X = o + t[:, None] * d
        edges = np.roll(light, -1, axis=0) - light
        inside = np.all(np.einsum("k,mk->m", n, np.cross(edges, X[:, None] - light).reshape(-1, 3))
                        .reshape(len(X), -1) > 0, axis=1)
        met |= ~met & (t > 0) & ((d @ n) < 0) & inside
    share = np.zeros(H * W)
    np.add.at(share, (j * W + i).ravel(), met / N ** 2)
    return share.reshape(H, W)


def test_coverage_layer_is_the_pixels_covered_area(boxes):
    """The ``coverage`` layer: per pixel the sum of its visible pieces' areas, and within the rays'
    resolution the share of 64×64 regular rays that meet an object; with a polygon light seen over
    the background (not hidden), also the rays that cross its front there."""
    scene, a = boxes
    proj = Projection.of(Frame.of(scene.camera))
    pieces = visible_pieces(front_faces(scene, proj), proj)
    area = np.bincount(pieces.pixel, pieces.poly.area(), 12 * 12).reshape(12, 12)
    assert a.coverage.shape == (12, 12) and ((a.coverage > 0) & (a.coverage < 1)).sum() > 10
    np.testing.assert_allclose(a.coverage, np.clip(area, 0, 1), rtol=0, atol=1e-12)
    N = 64
    diff = np.abs(a.coverage - _hit_share(scene, N))
    assert diff.max() < 4.0 / N and diff.mean() < 0.1 / N, (diff.max(), diff.mean())
    # A square light above the floor's far edge, turned toward the eye, seen over the background.
    from beamtracer.scene import Light
    square = np.array([(1.0, 0.5, 3.5), (-1.0, 0.5, 3.5), (-1.0, 2.5, 3.5), (1.0, 2.5, 3.5)])
    lit = dataclasses.replace(scene, lights=scene.lights + (Light.polygon(square, (2.0, 2.0, 2.0)),))
    b = driver.render(lit, progress=False)
    share = _hit_share(lit, N, square)
    assert (share - _hit_share(scene, N)).sum() > 1.0                  # the light is seen over the background
    diff = np.abs(b.coverage - share)
    assert diff.max() < 4.0 / N and diff.mean() < 0.1 / N, (diff.max(), diff.mean())
    hidden = driver.render(dataclasses.replace(lit, hide_lights=True), progress=False)
    np.testing.assert_allclose(hidden.coverage, a.coverage, rtol=0, atol=1e-12)


def test_z_decision_tests_all_background_pixels_exactly():
    """The z-test's decision per pixel channel (``experiments.bench.analytic.z_decision``): where the
    ground truth has no spread and is the background, the analytic reference's least probability of
    2,048 samples (32 passes of 8×8 strata) all missing the pixel's coverage decides at the 3σ
    level (0.0027): 1e-4 of a pixel (p 0.81) is accepted, 1e-2 (p 6e-15; 1.2e-9 for uniform
    samples) is not; elsewhere |z| ≤ 3, and a zero spread off the background keeps |d| ≤ 1e-6."""
    from experiments.bench.analytic import LEVEL_3SIGMA, p_all_missed, z_decision
    assert LEVEL_3SIGMA == pytest.approx(0.0027, abs=1e-5)
    assert p_all_missed(1e-4, 2048, 1) == pytest.approx((1 - 1e-4) ** 2048)
    assert p_all_missed(1e-2, 2048, 1) == pytest.approx(1.2e-9, rel=0.05)
    assert p_all_missed(1e-2, 2048, 64) == pytest.approx(0.36 ** 32)
    assert p_all_missed(1 / 64, 2048, 64) == 0.0 and p_all_missed(0.0, 2048, 64) == 1.0
    # Packed into one stratum the area is likelier met than spread over all: the stratified bound
    # is the stricter, and decides between (2.64e-3 and 2.88e-3 of a pixel at 2,048 spp).
    A = np.array([1e-5, 1e-4, 1e-3, 2.75e-3])
    assert np.all(p_all_missed(A, 2048, 64) <= p_all_missed(A, 2048, 1))
    assert p_all_missed(2.75e-3, 2048, 1) > LEVEL_3SIGMA > p_all_missed(2.75e-3, 2048, 64)

    bg = (0.05, 0.05, 0.08)
    face = np.array([0.5, 0.4, 0.3])
    coverage = np.array([[1e-4, 1e-2, 2.75e-3, 1e-4, 1e-4, 1.0, 1.0, 1.0]])
    gt = np.tile(np.float32(bg) * np.float32(1 + 2 ** -23), (1, 8, 1))     # an ulp off: a float32 sum
    gt[0, 3, 2] = 0.2                                         # one channel off the background
    gt[0, 5:] = np.float32(0.0075)                            # a face in full shadow, no spread
    analytic = gt + coverage[..., None] * (face - np.float64(bg))
    analytic[0, 6] = gt[0, 6] + 5e-7                          # within today's 1e-6
    se = np.zeros((1, 8, 3))
    se[0, 4, 0] = 1e-3                                        # one channel with a spread
    se[0, 7] = 1e-5                                           # |z| rules where there is a spread
    analytic[0, 7] = gt[0, 7] - [2.9e-5, 3.1e-5, 0.0]
    z, ok, exact = z_decision(gt - analytic, se, gt, bg, coverage, 2048, 64)
    assert exact.tolist() == [[[True] * 3, [True] * 3, [True] * 3] + [[False] * 3] * 5]
    assert ok.tolist() == [[[True] * 3, [False] * 3, [False] * 3, [False] * 3,
                            [True, False, False], [False] * 3, [True] * 3, [True, False, True]]]
    assert np.isinf(z[0, 1]).all() and (z[0, 6] == 0).all()   # z itself as before
    # Uniform independent samples (one a pass, summed exactly): the borderline pixel passes.
    gt[0, 2] = np.float32(bg)
    assert z_decision(gt - analytic, se, gt, bg, coverage, 2048, 1)[1][0, 2].all()
    # A spread of float32 round-off: a difference below the ground truth's resolution (64 · 2⁻²⁴ of
    # 0.1 is 3.8e-7) is accepted, one above it still rejected by |z|.
    g = np.full((1, 2, 3), 0.1)
    z, ok, _ = z_decision(np.array([[[1e-8] * 3, [1e-6] * 3]]), np.full((1, 2, 3), 1e-10), g, bg,
                          np.ones((1, 2)), 2048, 64)
    assert (np.abs(z) > 3).all() and ok.tolist() == [[[True] * 3, [False] * 3]]


def test_error_against_time_reads_the_analytic_reference(tmp_path, monkeypatch):
    """``beamtracer reproduce analytic``'s error-against-time part on a tiny ``cubes``: every
    renderer's error is against the analytic image, and at matched sample positions rt N×N and
    Mitsuba's regular N×N (the reference integrator at the sub-pixel centres) agree on it."""
    from beamtracer import paths
    from experiments.bench import analytic
    monkeypatch.setattr(paths, "RESULTS", tmp_path)
    monkeypatch.setattr(analytic, "ERROR_TIME_SCENES", ("cubes",))
    monkeypatch.setattr(analytic, "ERROR_TIME_SIZE", 16)
    monkeypatch.setattr(analytic, "ERROR_TIME_REPEATS", 1)
    out = analytic.error_time()
    by = {r["label"]: r for r in out["rows"]}
    assert len(by) == 2 * 2 * 4 + 5 and (tmp_path / "analytic" / "error_time.png").stat().st_size > 0
    assert abs(by["rt 8x8, embree"]["psnr"] - by["Mitsuba direct regular 8x8"]["psnr"]) < 0.05
    assert by["bt 8x8, embree"]["psnr"] > by["bt 1x1, embree"]["psnr"] + 10
    assert "equal_error" in out["summary"]["cubes"]["accels"]["embree"]
    from experiments import harness, metrics
    from experiments.bench import vs_mitsuba
    scene = vs_mitsuba.load_scene("cubes", 16)
    truth = analytic._render(scene, "analytic").image
    m8 = harness.render(scene, vs_mitsuba.reference_spec(vs_mitsuba.mitsuba_specs()[0]), cache=True)
    assert by["Mitsuba direct regular 8x8"]["psnr"] == pytest.approx(metrics.psnr(m8.image, truth), abs=1e-3)


@pytest.mark.parametrize("variant", ["cornell_box", "small light, hidden"])
def test_polygon_lights_match_stock_mitsuba(variant, load_scene):
    """Under a polygon light (the Cornell box's rectangle, seen; a quarter-size light, hidden):
    the analytic image against Mitsuba's stock ``direct`` on the light's mesh ``area`` emitter,
    per pixel channel at 3σ of its standard error (64 passes), and on the mean: the received light
    (exact at the quadrature points), the light seen in front of the walls and the background."""
    from math import sqrt
    from scipy.special import erfc
    from beamtracer.scene import Light
    from reference import export, stock
    s = load_scene("cornell_box").with_resolution(16, 16)
    if variant != "cornell_box":
        light = s.lights[0]
        v, c = np.asarray(light.vertices), np.asarray(light.position)
        s = dataclasses.replace(s, lights=(Light.polygon(c + (v - c) * 0.25, tuple(16.0 * x for x in light.intensity)),),
                                hide_lights=True)
    s = dataclasses.replace(s, ambient=(0.0, 0.0, 0.0), background=(0.0, 0.0, 0.0))
    a = driver.render(s, progress=False)
    assert a.stats["polygon_light_parts"] > 0 and a.stats["sampled_pieces"] == 0 and a.exact.all()
    mi = export.mitsuba()
    ms = mi.load_dict(export.to_mitsuba_dict(s, spp=16, sampler="independent", integrator=stock.integrator_for(s)))
    passes = np.stack([np.array(mi.render(ms, seed=1000 + p, spp=16), dtype=np.float64) for p in range(64)])
    ref, se = passes.mean(0), passes.std(0, ddof=1) / sqrt(64)
    live = se > 0
    z = np.abs(a.image - ref)[live] / se[live]
    alpha = 1 - (1 - 0.01) ** (1 / z.size)
    accepted = (erfc(z / sqrt(2)) > alpha).mean()
    bias, bias_se = float((a.image - ref).mean()), sqrt((se ** 2).sum()) / se.size
    assert accepted >= 0.995 and abs(bias) < 3 * bias_se, (accepted, bias, bias_se)
    # Where no sample saw a change: the same but for slivers no sample met (a contact shadow's
    # lit edge: 8e-6 here).
    assert np.abs(a.image - ref)[~live].max(initial=0) < 1e-3 * ref.mean()
