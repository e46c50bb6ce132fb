"""Soft shadows from sphere lights: soft-shadow beams and the light fraction (paper §3, DESIGN §5.6)."""

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import drjit as dr
import numpy as np
import pytest
from hypothesis import given, strategies as st

from beamtracer import bt
from beamtracer import grid as grid_mod
from beamtracer import polyhedra as ph
from beamtracer.bt import fraction, softbeam
from beamtracer.backend import Array3f, UInt32
from beamtracer.errors import SettingsError
from beamtracer.scene import Light
from beamtracer.common import NONE
from oracle import check_regions, f3, floor_points, irradiance_share, light_fraction, random_scene, sphere_points

ROOT = Path(__file__).resolve().parent.parent


def _sphere_scene(seed: int):
    """The random boxes of the core property test under one sphere light of random size and place, at 12²."""
    return random_scene(np.random.default_rng(seed), lights="sphere", size=12)


SETTINGS = bt.BTSettings(grid=12, subdiv=2, tile=8, chunk=24, classify_limit=True, min_beam_cells=1,
                         record_regions=True, light_subdiv=2)


@pytest.mark.slow
@given(seed=st.integers(0, 2 ** 31 - 1))
def test_uniform_regions_under_a_sphere_light_are_uniform(seed):
    """For every region called uniform, 16×16 traced points hit its object and face, and agree on
    lit (no blocker to 65 points: 48 over the sphere, 16 on its silhouette, its centre) or dark
    (all blocked, or the sphere wholly behind the face)."""
    c = check_regions(_sphere_scene(seed), SETTINGS)
    assert c.checked > 0
    assert c.bad == 0, f"seed {seed}: {c.bad} of {c.checked} points disagree with their uniform region"


def test_sphere_light_regions_are_classified_and_counted():
    """Over a few random scenes the soft-shadow beams find lit, dark and penumbra regions (the
    property test above is not vacuous) and each kind is counted."""
    lit = dark = pen = beams = 0
    for seed in range(6):
        c = check_regions(_sphere_scene(seed), SETTINGS, rays_per_side=2)
        lit, dark = lit + c.lit, dark + c.dark
        pen += sum(lv["ambiguous-penumbra"] for lv in c.render.stats["regions_per_level"])
        beams += c.render.stats["beams"]["soft_shadow"]
    assert lit > 0 and dark > 0 and pen > 0
    assert beams > 0


def test_weakened_soft_beam_is_caught():
    """Calling objects 'outside' when they are 5 cm inside the beams breaks the property, on the
    light states themselves (not only the vision beams'): the test can fail."""
    weak = dataclasses.replace(SETTINGS, weaken_for_testing=0.05)
    light_bad = 0
    for seed in range(12):
        light_bad += check_regions(_sphere_scene(seed), weak).bad_light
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
        beam = softbeam.soft_shadow_beam([f3(X) for X in (A, B, C, D)], Array3f(*map(float, c)), float(rho))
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
            s = c + rho * sphere_points(300) * rng.uniform(0, 1, (300, 1))
            x = w + rng.uniform(0, 1, (300, 1)) * (s - w)
            inside = hull.contains(x, margin=-1e-4)    # the hull of ABCD and P′ (the slab walk's body), 0.1 mm slack
            for nrm, d in beam.sides:
                inside &= x @ np.array(nrm).T[i] - np.array(d)[i] <= 1e-4
            m, dP = beam.top
            inside &= x @ np.array(m).T[i] - np.array(dP)[i] <= 1e-4
            assert inside.all()
            checked += 1
    assert checked > 20


def test_weight_tables_are_kept_on_disk(tmp_path, monkeypatch):
    """DESIGN §9: a table computed once is loaded by a later process, bit for bit; a file that
    cannot be read is computed again."""
    from beamtracer.bt import weights
    monkeypatch.setenv("BEAMTRACER_CACHE", str(tmp_path))
    calls = []

    def compute(K, fine):
        calls.append((K, fine))
        return weights._cell_moments(K, fine)

    first = weights._kept("moments", 4, 32, compute)
    (path,) = tmp_path.glob("moments-K4-fine32-*.npz")
    again = weights._kept("moments", 4, 32, compute)
    assert calls == [(4, 32)] and len(again) == len(first) == 3
    assert all(a.dtype == b.dtype and a.tobytes() == b.tobytes() for a, b in zip(first, again))
    path.write_bytes(b"not a table")
    assert weights._kept("moments", 4, 32, compute)[2].tobytes() == first[2].tobytes()
    assert calls == [(4, 32), (4, 32)]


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


def test_light_fraction_matches_monte_carlo(load_scene):
    """On the `pillars` floor: the fraction of the recursive split of P′ (solid-angle weights; the
    leaf cells by 4×4 rays) against 4096 stratified samples uniform in the cone's solid angle, at
    points in penumbra: within 0.02 from the default --light-subdiv 8 on (DESIGN §5.6)."""
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    p, obj = floor_points()
    tmin = 1e-6 * 16
    mc = light_fraction(g, p, obj, s.lights[0], tmin)
    pen = (mc > 0.02) & (mc < 0.98)
    assert pen.sum() > 100
    gaps = {}
    for K in (8, 16, 32):
        pb = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin)
        f = np.array(pb.fraction(s.lights[0], f3(p), UInt32(obj), True))
        gaps[K] = float(np.abs(f - mc)[pen].max())
        print(f"light_subdiv {K}: largest gap {gaps[K]:.4f}, mean {np.abs(f - mc)[pen].mean():.4f} "
              f"over {pen.sum()} penumbra points; {pb.stats}")
        assert pb.stats["points_own_list"] == len(p)      # every point on the candidate path
    assert gaps[8] <= 0.02 and gaps[16] <= 0.02 and gaps[32] <= 0.02
    # One centre ray per leaf cell (the estimator before the J×J leaf rays) misses at 8: the bound has teeth.
    pb1 = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin, leaf_rays=1)
    f1 = np.array(pb1.fraction(s.lights[0], f3(p), UInt32(obj), True))
    assert np.abs(f1 - mc)[pen].max() > 0.02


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
    p, obj = floor_points()
    nrm = np.tile([0.0, 1.0, 0.0], (len(p), 1))
    mc = irradiance_share(g, p, nrm, obj, light, tmin)
    pen = (mc > 0.02) & (mc < 0.98)
    assert pen.sum() > 100
    hp, hn, ho = _face_points(s, HORIZON_FACES)
    h = (hn * (np.asarray(light.position) - hp)).sum(1)
    assert (np.abs(h) < light.radius).all()
    hp = hp + hn * 1e-6
    mc_h = irradiance_share(g, hp, hn, ho, light, tmin)
    gaps = {}
    for K in (8, 16, 32):
        pb = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin, exact=True)
        f = np.array(pb.fraction(light, f3(p), UInt32(obj), True, nrm=f3(nrm)))
        f_h = np.array(pb.fraction(light, f3(hp), UInt32(ho), True, nrm=f3(hn)))
        gaps[K] = float(np.abs(f - mc)[pen].max()), float(np.abs(f_h - mc_h).max())
        print(f"light_subdiv {K} (J = {pb.J}): largest gap {gaps[K][0]:.4f} (mean {np.abs(f - mc)[pen].mean():.5f}) "
              f"over {pen.sum()} floor points in penumbra, {gaps[K][1]:.4f} over {len(hp)} horizon points")
    assert all(a <= 0.01 and b <= 0.005 for a, b in gaps.values()), gaps
    paper = np.array(fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin).fraction(light, f3(p), UInt32(obj), True))
    assert np.abs(paper - mc)[pen].max() > 0.015
    coarse = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin, exact=True, leaf_rays=2)
    assert np.abs(np.array(coarse.fraction(light, f3(p), UInt32(obj), True, nrm=f3(nrm))) - mc)[pen].max() > 0.01


def test_candidate_path_matches_grid_path(load_scene):
    """The fraction against candidate blockers (silhouettes on P′, 3D tests, J×J leaf rays) equals
    the grid-walk path's (a beam walk per cell, traced segments and rays) on `pillars` floor points,
    to 1e-3 (the two weight tables' quadratures: a cell decided whole weighs its table's weight,
    one decided by rays the sum of its sub-cells'); and a wrong list of candidates is caught."""
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    p, obj = floor_points(seed=2)
    tmin = 1e-6 * 16
    light = s.lights[0]
    for K in (8, 16):
        cand = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin)
        grid = fraction.PointBeams(g, K, 2e-6 * 16, True, tmin, candidates=False)
        fc = np.array(cand.fraction(light, f3(p), UInt32(obj), True))
        fg = np.array(grid.fraction(light, f3(p), UInt32(obj), True))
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
        f = np.array(pb.fraction(light, f3(p), UInt32(obj), True, (lists, dr.arange(UInt32, n))))
        assert pb.stats["points_region_list"] == n and pb.stats["point_walks"] == 0
        assert (np.abs(f - fc8).max() <= 1e-3) == ok, np.abs(f - fc8).max()


def test_exact_candidate_path_matches_grid_path(load_scene):
    """Under the exact model too, the fraction against candidate blockers equals the grid-walk
    path's to 1e-3, on `pillars` floor points and on pillar faces whose horizon cuts the sphere."""
    s = load_scene("pillars")
    g = grid_mod.build(s, 40)
    tmin = 1e-6 * 16
    p, obj = floor_points(seed=2)
    hp, hn, ho = _face_points(s, HORIZON_FACES, per_face=20)
    p = np.concatenate([p, hp + hn * 1e-6])
    nrm = np.concatenate([np.tile([0.0, 1.0, 0.0], (len(obj), 1)), hn])
    obj = np.concatenate([obj, ho])
    f = {}
    for cand in (True, False):
        pb = fraction.PointBeams(g, 8, 2e-6 * 16, True, tmin, candidates=cand, exact=True)
        f[cand] = np.array(pb.fraction(s.lights[0], f3(p), UInt32(obj), True, nrm=f3(nrm)))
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
