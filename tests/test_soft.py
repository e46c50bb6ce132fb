"""Soft shadows from sphere lights: soft-shadow beams and the light fraction (paper §3, DESIGN §5.6)."""

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import drjit as dr
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from beamtracer import bt
from beamtracer import grid as grid_mod
from beamtracer import polyhedra as ph
from beamtracer.bt import fraction, softbeam
from beamtracer.backend import Array2f, Array3f, Float, UInt32
from beamtracer.camera import Frame, generate_rays
from beamtracer.errors import SettingsError
from beamtracer.scene import Light, Scene
from beamtracer.shading import ShadingContext, orthonormal_frame
from beamtracer.common import NONE
from beamtracer.trace import hit, occluded, plane_of

from test_beamtracer import _random_scene

ROOT = Path(__file__).resolve().parent.parent


def _f3(a):
    a = np.asarray(a, np.float64)
    return Array3f(*[Float(a[:, k].astype(np.float32)) for k in range(3)])


def _sphere_points(M: int = 64) -> np.ndarray:
    """``M`` points spread over the unit sphere (Fibonacci)."""
    k = np.arange(M) + 0.5
    z = 1.0 - 2.0 * k / M
    r = np.sqrt(1.0 - z * z)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def _segments_free(g, p: np.ndarray, obj: np.ndarray, light, tmin: float, M: int = 48, rim: int = 16):
    """Per point: ``(all free, all blocked)`` over segments to ``M`` sphere points, ``rim`` points
    of the silhouette seen from the point (just inside it) and the centre."""
    c = np.asarray(light.position, np.float64)
    rho = float(light.radius)
    to_c = c - p
    d = np.linalg.norm(to_c, axis=1, keepdims=True)
    u = to_c / d
    sin_a = rho / d
    # Silhouette: the circle of tangency, centre C − ρ sin α u, radius ρ cos α (shrunk by 1e-3).
    a = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    s = np.cross(u, a)
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    t = np.cross(u, s)
    phi = np.arange(rim) * (2 * math.pi / rim)
    rc = c - rho * sin_a * u
    rr = rho * np.sqrt(1.0 - sin_a ** 2) * (1.0 - 1e-3)
    ring = rc[:, None] + rr[:, :, None] * (np.cos(phi)[None, :, None] * s[:, None] + np.sin(phi)[None, :, None] * t[:, None])
    sph = c + rho * (1.0 - 1e-3) * _sphere_points(M)
    targets = np.concatenate([np.broadcast_to(sph, (len(p), M, 3)), ring, np.broadcast_to(c, (len(p), 1, 3))], 1)
    n_t = targets.shape[1]
    q = np.repeat(p, n_t, 0)
    v = targets.reshape(-1, 3) - q
    L = np.linalg.norm(v, axis=1)
    b = occluded(g, _f3(q), _f3(v / L[:, None]), Float(L.astype(np.float32)), tmin=tmin,
                 exclude=UInt32(np.repeat(obj, n_t).astype(np.uint32)))
    free = (np.array(b) == NONE).reshape(len(p), n_t)
    return free.all(1), (~free).all(1)


def _sphere_scene(rng) -> Scene:
    """The random boxes of the core property test under one sphere light of random size and place."""
    base = _random_scene(rng)
    pos = (rng.uniform(-1.5, 2.0), rng.uniform(3.8, 4.8), rng.uniform(-1.5, 1.0))
    light = Light("sphere", pos, (30.0, 30.0, 30.0), radius=float(rng.uniform(0.1, 0.8)))
    return dataclasses.replace(base, lights=(light,)).with_resolution(12, 12)


def _soft_violations(scene, settings, rays_per_side=16):
    """Points traced inside every region called uniform that disagree with it: object, face, and
    for the sphere light lit (no blocker to any sampled light point) or dark (all blocked, or the
    sphere wholly behind the face)."""
    r = bt.render(scene, settings, progress=False)
    g = grid_mod.build(scene, settings.grid)
    ctx = ShadingContext.build(scene, g)
    fr = Frame.of(scene.camera)
    N = settings.subdiv
    light = scene.lights[0]
    bad = checked = lit_pts = dark_pts = bad_light = 0
    for reg in r.regions:
        q = (np.arange(rays_per_side) + 0.5) / rays_per_side * reg["S"]
        oy, ox = np.meshgrid(q, q, indexing="ij")
        X = (reg["X0"][:, None] + ox.ravel()[None]) / N
        Y = (reg["Y0"][:, None] + oy.ravel()[None]) / N
        o, d = generate_rays(fr, Array2f(Float(X.ravel()), Float(Y.ravel())))
        t, obj, face = hit(g, o, d, tmin=ctx.tmin)
        want_obj = np.repeat(reg["obj"], rays_per_side ** 2)
        want_face = np.repeat(reg["face"], rays_per_side ** 2)
        o_np, f_np = np.array(obj), np.array(face)
        ok = o_np == want_obj
        ok &= (want_obj == NONE) | (f_np == want_face)
        found = o_np != NONE
        state = np.repeat(reg["states"][0], rays_per_side ** 2)
        if found.any():
            p = o + d * t
            n_f, d_f = plane_of(g, obj, face, obj != NONE)
            p_np = np.array(p).T[found].astype(np.float64)
            n_np = np.array(n_f).T[found].astype(np.float64)
            h = n_np @ np.asarray(light.position) - np.einsum("ij,ij->i", n_np, p_np)
            free, blocked = _segments_free(g, p_np, o_np[found], light, ctx.tmin)
            behind = h <= -light.radius
            in_front = h > light.radius
            st_f = state[found]
            # bt.UNKNOWN (a penumbra at the pixel): no claim, the samples compute their fraction.
            good = np.where(st_f == bt.LIT, free & in_front,
                            np.where(st_f == bt.SHADOW, blocked | behind, st_f == bt.UNKNOWN))
            bad_light += int((~good & ok[found]).sum())   # on the right face, the wrong light state
            ok[found] &= good
            lit_pts += int((st_f == bt.LIT).sum())
            dark_pts += int((st_f == bt.SHADOW).sum())
        bad += int((~ok).sum())
        checked += ok.size
    _soft_violations.light = bad_light
    return bad, checked, lit_pts, dark_pts, r


SETTINGS = bt.BTSettings(grid=12, subdiv=2, tile=8, chunk=24, classify_limit=True, min_beam_cells=1,
                         record_regions=True, light_subdiv=2)


#: Scenes of the property test below (``BEAMTRACER_PROPERTY_EXAMPLES``, default 200).
PROPERTY_EXAMPLES = int(os.environ.get("BEAMTRACER_PROPERTY_EXAMPLES", "200"))


@settings(max_examples=PROPERTY_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_regions_under_a_sphere_light_are_uniform(seed):
    """For every region called uniform, 16×16 traced points hit its object and face, and agree on
    lit (no blocker to 65 points: 48 over the sphere, 16 on its silhouette, its centre) or dark
    (all blocked, or the sphere wholly behind the face)."""
    scene = _sphere_scene(np.random.default_rng(seed))
    bad, checked, _, _, r = _soft_violations(scene, SETTINGS)
    assert checked > 0
    assert bad == 0, f"seed {seed}: {bad} of {checked} points disagree with their uniform region"


def test_sphere_light_regions_are_classified_and_counted():
    """Over a few random scenes the soft-shadow beams find lit, dark and penumbra regions (the
    property test above is not vacuous) and each kind is counted."""
    lit = dark = pen = beams = 0
    for seed in range(6):
        _, _, l, d, r = _soft_violations(_sphere_scene(np.random.default_rng(seed)), SETTINGS, rays_per_side=2)
        lit, dark = lit + l, dark + d
        pen += sum(lv["ambiguous-penumbra"] for lv in r.stats["regions_per_level"])
        beams += r.stats["beams"]["soft_shadow"]
    assert lit > 0 and dark > 0 and pen > 0
    assert beams > 0


def test_weakened_soft_beam_is_caught():
    """Calling objects 'outside' when they are 5 cm inside the beams breaks the property, on the
    light states themselves (not only the vision beams'): the test can fail."""
    weak = dataclasses.replace(SETTINGS, weaken_for_testing=0.05)
    light_bad = 0
    for seed in range(12):
        _soft_violations(_sphere_scene(np.random.default_rng(seed)), weak)
        light_bad += _soft_violations.light
        if light_bad:
            break
    assert light_bad > 0


# ------------------------------------------------------------- geometry
def test_soft_shadow_beam_holds_every_segment_from_the_quad_to_the_sphere():
    """Random quads and spheres: the side planes are tangent, and every point on a segment from the
    quad to the sphere lies inside the six planes and the hull of the eight vertices."""
    rng = np.random.default_rng(3)
    n = 200
    centre = rng.uniform(-0.5, 0.5, (n, 2))
    half = rng.uniform(0.01, 0.5, (n, 2))
    A = np.stack([centre[:, 0] - half[:, 0], np.zeros(n), centre[:, 1] - half[:, 1]], 1)
    B = np.stack([centre[:, 0] + half[:, 0], np.zeros(n), centre[:, 1] - half[:, 1]], 1)
    C = np.stack([centre[:, 0] + half[:, 0], np.zeros(n), centre[:, 1] + half[:, 1]], 1)
    D = np.stack([centre[:, 0] - half[:, 0], np.zeros(n), centre[:, 1] + half[:, 1]], 1)
    checked = 0
    for k in range(4):
        c = np.array([rng.uniform(-2, 2), rng.uniform(1.5, 4), rng.uniform(-2, 2)])
        rho = rng.uniform(0.05, 1.2)
        beam = softbeam.soft_shadow_beam([_f3(X) for X in (A, B, C, D)], Array3f(*map(float, c)), float(rho))
        valid = np.array(beam.valid)
        for nrm, d in beam.sides:
            nn, dd = np.array(nrm).T, np.array(d)
            np.testing.assert_allclose(nn @ c - dd, -rho, atol=1e-4)     # tangent, sphere inside
        far = [np.array(v).T for v in beam.far]
        for i in np.flatnonzero(valid)[:25]:
            quad = np.stack([A[i], B[i], C[i], D[i]])
            verts = np.vstack([quad, [f[i] for f in far]])
            hull = ph.convex_hull(verts)
            w = rng.dirichlet(np.ones(4), 300) @ quad
            s = c + rho * _sphere_points(300) * rng.uniform(0, 1, (300, 1))
            x = w + rng.uniform(0, 1, (300, 1)) * (s - w)
            inside = hull.contains(x, margin=-1e-4)    # the hull of ABCD and P′ (the slab walk's body), 0.1 mm slack
            for nrm, d in beam.sides:
                inside &= x @ np.array(nrm).T[i] - np.array(d)[i] <= 1e-4
            m, dP = beam.top
            inside &= x @ np.array(m).T[i] - np.array(dP)[i] <= 1e-4
            assert inside.all()
            checked += 1
    assert checked > 20


def test_cell_weights_are_solid_angle_fractions():
    """Weights sum to 1; against Monte Carlo in the cone (uniform in solid angle), per level."""
    K = 8
    tables = fraction.cell_weights(K)
    rng = np.random.default_rng(0)
    for row in (0, 64, 120):
        sin_a = row / (fraction.WEIGHT_ROWS - 1) * fraction.SIN_MAX
        cos_a = math.sqrt(1 - sin_a ** 2)
        ct = 1 - rng.random(400000) * (1 - cos_a)
        phi = rng.random(400000) * 2 * math.pi
        tan_t = np.sqrt(1 - ct ** 2) / ct
        tan_a = sin_a / cos_a if sin_a > 0 else 1.0
        r = tan_t / tan_a if sin_a > 0 else np.sqrt(rng.random(400000))
        a, b = r * np.cos(phi), r * np.sin(phi)
        for lvl, tab in enumerate(tables):
            m = 2 ** lvl
            i = np.clip(((a + 1) / 2 * m).astype(int), 0, m - 1)
            j = np.clip(((b + 1) / 2 * m).astype(int), 0, m - 1)
            mc = np.bincount(i + m * j, minlength=m * m) / len(a)
            assert abs(tab[row].sum() - 1) < 1e-5
            np.testing.assert_allclose(tab[row], mc, atol=3e-3)


def test_light_subdiv_is_validated():
    for bad in (0, 3, 12, 128, -2):
        with pytest.raises(SettingsError, match="light-subdiv"):
            bt.BTSettings(light_subdiv=bad).validate()
    p = subprocess.run([sys.executable, "-m", "beamtracer", "render", str(ROOT / "scenes" / "tiny_plane.json"), "--method", "bt",
                        "--light-subdiv", "6", "-o", "/tmp/never.exr"], capture_output=True, text=True)
    assert p.returncode == 2 and "light-subdiv" in p.stderr and "Traceback" not in p.stderr


# ---------------------------------------------------- shading and fraction
def test_lit_regions_shade_as_a_point_light_at_the_centre(load_scene):
    """No blocker: the sphere light's image equals the point light's of the same intensity at its
    centre, and the whole floor is uniform (no penumbra sample, no light-fraction work)."""
    s = load_scene("tiny_plane").with_resolution(32, 32)
    pt = s.lights[0]
    sph = dataclasses.replace(s, lights=(Light("sphere", pt.position, pt.intensity, radius=0.3),))
    cfg = bt.BTSettings(grid=8, subdiv=1, tile=8, chunk=16)
    a = bt.render(s, cfg, progress=False)
    b = bt.render(sph, cfg, progress=False)
    np.testing.assert_allclose(b.image, a.image, atol=1e-6, rtol=0)
    assert b.stats["soft"]["sample_points"] == 0 and b.stats["beams"]["soft_shadow"] > 0


def _mc_fraction(g, p, obj, light, tmin, M=64, seed=5):
    """Visible solid-angle fraction by ``M×M`` jittered stratified samples uniform in the cone."""
    n = len(p)
    lane = dr.arange(UInt32, n * M * M)
    pt = lane // (M * M)
    stt = lane % (M * M)
    pp = dr.gather(Array3f, _f3(p), pt)
    c = Array3f(*light.position)
    to_c = c - pp
    dist = dr.norm(to_c)
    w = to_c / dist
    cos_max = dr.safe_sqrt(1 - (light.radius / dist) ** 2)
    fs, ft = orthonormal_frame(w)
    rnd = np.random.default_rng(seed)
    u1 = (Float(stt // M) + Float(rnd.random(n * M * M).astype(np.float32))) / M
    u2 = (Float(stt % M) + Float(rnd.random(n * M * M).astype(np.float32))) / M
    ct = 1 - u1 * (1 - cos_max)
    sn = dr.safe_sqrt(1 - ct * ct)
    d = w * ct + (fs * dr.cos(2 * math.pi * u2) + ft * dr.sin(2 * math.pi * u2)) * sn
    bq = dr.dot(d, to_c)
    ts = bq - dr.safe_sqrt(bq * bq - (dist * dist - light.radius ** 2))
    blk = occluded(g, pp, d, ts, tmin=tmin, exclude=dr.gather(UInt32, UInt32(obj.astype(np.uint32)), pt))
    vis = dr.zeros(Float, n)
    dr.scatter_reduce(dr.ReduceOp.Add, vis, dr.select(blk == NONE, 1.0, 0.0), pt)
    return np.array(vis) / (M * M)


def _floor_points(s, n=400, seed=1):
    """``n`` random points of the `pillars` floor (object 0, its top face y = 0)."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-6, 6, n), np.zeros(n), rng.uniform(-1, 8, n)], 1), np.zeros(n, np.uint32)


def test_light_fraction_matches_monte_carlo(load_scene):
    """On the `pillars` floor: the fraction of the recursive split of P′ (solid-angle weights; the
    leaf cells by 4×4 rays) against 4096 stratified samples uniform in the cone's solid angle, at
    points in penumbra: within 0.02 from the default --light-subdiv 8 on."""
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    p, obj = _floor_points(s)
    tmin = 1e-6 * 16
    mc = _mc_fraction(g, p, obj, s.lights[0], tmin)
    pen = (mc > 0.02) & (mc < 0.98)
    assert pen.sum() > 100
    gaps = {}
    for K in (8, 16, 32):
        pb = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin)
        f = np.array(pb.fraction(s.lights[0], _f3(p), UInt32(obj), True))
        gaps[K] = float(np.abs(f - mc)[pen].max())
        print(f"light_subdiv {K}: largest gap {gaps[K]:.4f}, mean {np.abs(f - mc)[pen].mean():.4f} "
              f"over {pen.sum()} penumbra points; {pb.stats}")
        assert pb.stats["points_own_list"] == len(p)      # every point on the candidate path
    assert gaps[8] <= 0.02 and gaps[16] <= 0.02 and gaps[32] <= 0.02
    # One centre ray per leaf cell (the estimator before the leaf rays) misses at 8: the bound has teeth.
    pb1 = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin, leaf_rays=1)
    f1 = np.array(pb1.fraction(s.lights[0], _f3(p), UInt32(obj), True))
    assert np.abs(f1 - mc)[pen].max() > 0.02


def _mc_irradiance(g, p, nrm, obj, light, tmin, M=160, seed=9):
    """The visible share of the irradiance, ``∫ V cos θ dω`` over its unoccluded, horizon-clipped value
    (:func:`.shading.cap_projected_solid_angle`), by ``M×M`` jittered stratified samples uniform in
    the cone's solid angle, each weighted by its cosine (none below the horizon)."""
    from beamtracer.shading import cap_projected_solid_angle
    n = len(p)
    lane = dr.arange(UInt32, n * M * M)
    pt = lane // (M * M)
    stt = lane % (M * M)
    pp, nn = dr.gather(Array3f, _f3(p), pt), dr.gather(Array3f, _f3(nrm), pt)
    c = Array3f(*light.position)
    to_c = c - pp
    dist = dr.norm(to_c)
    w = to_c / dist
    cos_max = dr.safe_sqrt(1 - (light.radius / dist) ** 2)
    fs, ft = orthonormal_frame(w)
    rnd = np.random.default_rng(seed)
    u1 = (Float(stt // M) + Float(rnd.random(n * M * M).astype(np.float32))) / M
    u2 = (Float(stt % M) + Float(rnd.random(n * M * M).astype(np.float32))) / M
    ct = 1 - u1 * (1 - cos_max)
    sn = dr.safe_sqrt(1 - ct * ct)
    d = w * ct + (fs * dr.cos(2 * math.pi * u2) + ft * dr.sin(2 * math.pi * u2)) * sn
    bq = dr.dot(d, to_c)
    ts = bq - dr.safe_sqrt(bq * bq - (dist * dist - light.radius ** 2))
    cos_n = dr.dot(nn, d)
    up = cos_n > 0
    blk = occluded(g, pp, d, ts, tmin=tmin, exclude=dr.gather(UInt32, UInt32(obj.astype(np.uint32)), pt), active=up)
    E = dr.zeros(Float, n)
    dr.scatter_reduce(dr.ReduceOp.Add, E, dr.select(blk == NONE, cos_n, 0.0), pt, up)
    to_c = np.asarray(light.position) - p
    r = np.linalg.norm(to_c, axis=1)
    sin_a = light.radius / r
    omega = 2 * math.pi * (1 - np.sqrt(1 - sin_a ** 2))
    full = np.array(cap_projected_solid_angle(Float(((to_c * nrm).sum(1) / r).astype(np.float32)),
                                              Float(sin_a.astype(np.float32))))
    return np.array(E) / (M * M) * omega / full


def _face_points(s, faces, per_face=60, seed=3):
    """Random points on faces ``(object, face)`` of ``s``, their outward normals and objects."""
    rng = np.random.default_rng(seed)
    P, N, O = [], [], []
    for i, f in faces:
        poly = s.objects[i].polyhedron
        V = np.asarray(poly.vertices)[list(poly.faces[f])]
        P.append(rng.dirichlet(np.ones(len(V)), per_face) @ V)
        N.append(np.tile(poly.planes[f, :3], (per_face, 1)))
        O.append(np.full(per_face, i))
    return np.concatenate(P), np.concatenate(N), np.concatenate(O).astype(np.uint32)


#: Faces of `pillars` whose plane cuts the light sphere (the sphere crosses their horizon).
HORIZON_FACES = ((1, 2), (2, 6), (3, 1), (4, 1), (4, 5), (5, 5), (6, 8), (7, 4), (2, 2), (6, 4))


def test_exact_irradiance_matches_monte_carlo(load_scene):
    """The exact model (DESIGN §2): the cosine-weighted split of P′ (cell moments, cells across the
    horizon split, leaf rays by their own cosines) against 25 600 cosine-weighted stratified samples,
    as a share of the unoccluded irradiance. On `pillars` floor points in penumbra the largest gap is
    at most 1 % from the default --light-subdiv 8 on; on pillar faces whose horizon cuts the sphere,
    0.5 %. The paper model (the centre's cosine times the solid-angle fraction) is 2 % off at the same
    points, and 2×2 leaf rays are 3 % off: the bound has teeth."""
    s = load_scene("pillars")
    light = s.lights[0]
    g = grid_mod.build(s, 40)
    tmin = 1e-6 * 16
    p, obj = _floor_points(s)
    nrm = np.tile([0.0, 1.0, 0.0], (len(p), 1))
    mc = _mc_irradiance(g, p, nrm, obj, light, tmin)
    pen = (mc > 0.02) & (mc < 0.98)
    assert pen.sum() > 100
    hp, hn, ho = _face_points(s, HORIZON_FACES)
    h = (hn * (np.asarray(light.position) - hp)).sum(1)
    assert (np.abs(h) < light.radius).all()
    hp = hp + hn * 1e-6
    mc_h = _mc_irradiance(g, hp, hn, ho, light, tmin)
    gaps = {}
    for K in (8, 16, 32):
        pb = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin, exact=True)
        f = np.array(pb.fraction(light, _f3(p), UInt32(obj), True, nrm=_f3(nrm)))
        f_h = np.array(pb.fraction(light, _f3(hp), UInt32(ho), True, nrm=_f3(hn)))
        gaps[K] = float(np.abs(f - mc)[pen].max()), float(np.abs(f_h - mc_h).max())
        print(f"light_subdiv {K} (J = {pb.J}): largest gap {gaps[K][0]:.4f} (mean {np.abs(f - mc)[pen].mean():.5f}) "
              f"over {pen.sum()} floor points in penumbra, {gaps[K][1]:.4f} over {len(hp)} horizon points")
    assert all(a <= 0.01 and b <= 0.005 for a, b in gaps.values()), gaps
    paper = np.array(fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin).fraction(light, _f3(p), UInt32(obj), True))
    assert np.abs(paper - mc)[pen].max() > 0.015
    coarse = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin, exact=True, leaf_rays=2)
    assert np.abs(np.array(coarse.fraction(light, _f3(p), UInt32(obj), True, nrm=_f3(nrm))) - mc)[pen].max() > 0.01


def test_candidate_path_matches_grid_path(load_scene):
    """The fraction against candidate blockers (silhouettes on P′, 3D tests, J×J leaf rays) equals
    the grid-walk path's (a beam walk per cell, traced segments and rays) on `pillars` floor points,
    to 1e-3 (the two weight tables' quadratures: a cell decided whole weighs its table's weight,
    one decided by rays the sum of its sub-cells'); and a wrong list of candidates is caught."""
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    p, obj = _floor_points(s, seed=2)
    tmin = 1e-6 * 16
    light = s.lights[0]
    for K in (8, 16):
        cand = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin)
        grid = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin, candidates=False)
        fc = np.array(cand.fraction(light, _f3(p), UInt32(obj), True))
        fg = np.array(grid.fraction(light, _f3(p), UInt32(obj), True))
        pen = (fg > 0.01) & (fg < 0.99)
        assert pen.sum() > 100 and cand.stats["points_own_list"] == len(p) and grid.stats["cell_beams"] > 0
        assert cand.stats["cell_beams"] == 0 and grid.stats["points_grid"] == len(p)
        np.testing.assert_allclose(fc, fg, atol=1e-3, rtol=0)
        assert (np.abs(fc - fg) < 1e-4).mean() > 0.95   # most differ by float32 round-off of the sums
        if K == 8:
            fc8 = fc
    # Region lists: every point given one list that holds every object (count 7) matches; a list
    # that misses the pillars (count 0: "nothing can block") does not.
    n = len(p)
    full = np.tile(np.r_[np.arange(1, 8), NONE].astype(np.uint32), n)
    for count, ok in ((7, True), (0, False)):
        lists = softbeam.CandidateLists(UInt32(full), UInt32(np.full(n, count, np.uint32)), UInt32(obj))
        pb = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin)
        f = np.array(pb.fraction(light, _f3(p), UInt32(obj), True, (lists, dr.arange(UInt32, n))))
        assert pb.stats["points_region_list"] == n and pb.stats["point_walks"] == 0
        assert (np.abs(f - fc8).max() <= 1e-3) == ok, np.abs(f - fc8).max()


def test_exact_candidate_path_matches_grid_path(load_scene):
    """Under the exact model too, the fraction against candidate blockers equals the grid-walk
    path's to 1e-3, on `pillars` floor points and on pillar faces whose horizon cuts the sphere."""
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    tmin = 1e-6 * 16
    p, obj = _floor_points(s, seed=2)
    hp, hn, ho = _face_points(s, HORIZON_FACES, per_face=20)
    p = np.concatenate([p, hp + hn * 1e-6])
    nrm = np.concatenate([np.tile([0.0, 1.0, 0.0], (len(obj), 1)), hn])
    obj = np.concatenate([obj, ho])
    f = {}
    for cand in (True, False):
        pb = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin, candidates=cand, exact=True)
        f[cand] = np.array(pb.fraction(s.lights[0], _f3(p), UInt32(obj), True, nrm=_f3(nrm)))
    assert ((f[False] > 0.01) & (f[False] < 0.99)).sum() > 100
    np.testing.assert_allclose(f[True], f[False], atol=1e-3, rtol=0)


def test_render_with_candidates_matches_grid_walks(load_scene):
    """`pillars` at 64²: the beam tracer with candidate blockers (region lists carried to the corner
    records) renders the image of the grid-walk path, and penumbra samples do use region lists."""
    s = load_scene("pillars").with_resolution(64, 64)
    cfg = bt.BTSettings(grid=20, subdiv=1, tile=8, chunk=32)
    a = bt.render(s, cfg, progress=False)
    b = bt.render(s, dataclasses.replace(cfg, soft_candidates=False), progress=False)
    st = a.stats["soft"]
    # (27% here; 61% at 1024², where regions are larger: the rest walk their own pyramid)
    assert st["sample_points"] > 500 and st["points_region_list"] > 0.2 * st["sample_points"]
    assert st["points_grid"] == 0 and b.stats["soft"]["points_grid"] == b.stats["soft"]["sample_points"]
    np.testing.assert_allclose(a.image, b.image, atol=2e-3 * float(b.image.max()), rtol=0)
