"""Sphere lights: closed form where nothing can occlude them, bounded error elsewhere (DESIGN §7.1, §2).

A sphere light (centre ``C``, radius ``ρ``, intensity ``I``, so radiance ``L = I / (π ρ²)``) wholly
above a face's plane (height ``h_C ≥ ρ``) gives the irradiance ``∫ L cos θ dω = I cos θ / r²``
toward its centre, exactly (DESIGN §2): on the plane, ``I h_C / r³``, the integrand of a point
light at ``C`` (:mod:`.quadrature`). Wholly below (``h_C ≤ −ρ``) it gives nothing. A piece is
*free* of a sphere light when no polyhedron but its own can meet a segment from the piece to the
sphere: each polyhedron's bounding sphere ``(c, r)`` is tested against the tapered capsule around
the piece's bounding sphere ``(p₀, r_p)`` and the light (every such segment lies within
``max(r_p, ρ)`` of the axis ``p₀–C``), a conservative test (:func:`exact_pieces`).

Elsewhere (:func:`received`): from a point ``X`` at distance ``r`` the sphere fills the cone of
directions through its *tangent disk*, centre ``C + u ρ²/r`` (``u`` the unit vector from ``C`` to
``X``), radius ``a = ρ √(r² − ρ²) / r``, normal ``u``; every direction in it meets the sphere's
near cap first, and the scene refuses a sphere light that meets an object, so nothing lies
between the disk and the cap. The visible irradiance of the sphere is the disk's: a polygon light
of radiance ``L`` with infinitely many sides. The regular :data:`SIDES`-gons inscribed in the
disk and circumscribed about it bound it: their visible parts (from the same point, through the
same occluders) are nested, and irradiance over directions above the horizon is monotone in the
set, so ``E_in ≤ E ≤ E_out``; the unoccluded ``U`` is exact (the cone's projected solid angle,
horizon clipped, in closed form: :func:`cap_projected_solid_angle`), and the blocked part
``B = U − E`` lies between the polygons' blocked parts too, so ``E ∈ [max(E_in, U − B_out),
min(E_out, U − B_in)]``, an interval only as wide as the part of the thin ring between the two
polygons that some silhouette half covers (zero where no silhouette meets the light: ``E = U``).
The estimate is ``U`` less the blocked parts interpolated by area (where the disk's area falls
between the polygons'), clamped to the interval; its distance to the interval's farther end is
the point's error bound. Each polygon's visible irradiance is exact
(:func:`beamtracer.polyshadow.visible_irradiance`): the point, its normal and the occluders are
moved by the similarity that takes the disk to the unit disk at the origin (solid angles and
cosines do not change), so one canonical polygon serves every point. The piece's integral is the
quadrature of the estimate; its error, ``|Q4 − Q3|`` plus the quadrature of the bounds. A piece
with more than :data:`MAX_CANDIDATES` candidate occluders, or past the subtraction's limits, is
sampled instead (:mod:`.sampled`).
"""

from __future__ import annotations

import numpy as np

from beamtracer import polyshadow
from beamtracer.scene import Scene

from . import polylights, quadrature
from .faces import Faces
from .polygons import Polygons
from .screen import Projection

#: (piece, polyhedron) pairs tested at once.
PAIR_CHUNK = 1 << 20


def _segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to segments ``a–b`` (all ``(m, 3)``)."""
    ab = b - a
    t = np.clip(np.einsum("mk,mk->m", c - a, ab) / np.maximum(np.einsum("mk,mk->m", ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(c - (a + t[:, None] * ab), axis=1)


def exact_pieces(scene: Scene, proj: Projection, faces: Faces, face: np.ndarray, poly: Polygons) -> np.ndarray:
    """Per piece (on the front faces ``face``), whether every sphere light is, over all of it, wholly
    above its plane and free, or wholly below it."""
    return free_of(scene, proj, faces, face, poly).all(axis=1)


def free_of(scene: Scene, proj: Projection, faces: Faces, face: np.ndarray, poly: Polygons) -> np.ndarray:
    """``(m, S)``: per piece and sphere light (in the order of ``scene.lights``), whether the light is,
    over all of the piece, wholly above its plane and free, or wholly below it."""
    ps = scene.polyhedra
    lo, hi = ps.bounds
    centre, radius = (lo + hi) / 2, np.linalg.norm(hi - lo, axis=1) / 2
    X = proj.points(faces.n[face], faces.d[face], poly.xy)              # (m, M, 3)
    p0 = X.mean(axis=1)
    rp = np.linalg.norm(X - p0[:, None], axis=-1).max(axis=1)
    own = faces.obj[face]
    out = []
    for light in scene.lights:
        if light.type != "sphere":
            continue
        C, rho = np.asarray(light.position, np.float64), float(light.radius)
        h = faces.n[face] @ C - faces.d[face]
        below, above = h <= -rho, h >= rho
        free = np.zeros(len(face), bool)
        idx = np.flatnonzero(above)
        # Face-level cull: polyhedra whose boxes meet the box of the face and the light.
        ufaces, inv = np.unique(face[idx], return_inverse=True)
        flo = np.minimum(faces.corners[ufaces].min(axis=1), C - rho)
        fhi = np.maximum(faces.corners[ufaces].max(axis=1), C + rho)
        near = np.all((lo[None] <= fhi[:, None]) & (hi[None] >= flo[:, None]), axis=2)   # (faces, objects)
        near &= faces.obj[ufaces][:, None] != np.arange(len(ps))[None]
        count = near.sum(axis=1)[inv]
        blocked = np.zeros(len(idx), bool)
        fo_start = np.r_[0, np.cumsum(near.sum(axis=1))]
        f_obj = np.nonzero(near)[1]
        step = max(1, PAIR_CHUNK // max(int(count.max(initial=1)), 1))
        for s in range(0, len(idx), step):
            sel = np.arange(s, min(s + step, len(idx)))
            cnt = count[sel]
            piece = np.repeat(sel, cnt)
            k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            o = f_obj[fo_start[inv[piece]] + k]
            g = idx[piece]
            reach = np.maximum(rp[g], rho) + radius[o]
            meets = _segment_distance(centre[o], p0[g], np.broadcast_to(C, (len(g), 3))) < reach
            meets &= np.einsum("mk,mk->m", faces.n[face[g]], centre[o]) - faces.d[face[g]] > -radius[o]
            meets &= o != own[g]
            blocked[sel] = np.bincount(piece - s, meets.astype(np.float64), len(sel)) > 0
        free[idx] = ~blocked
        out.append(below | free)
    return np.stack(out, axis=1) if out else np.ones((len(face), 0), bool)


#: Sides of the regular polygons inscribed in and circumscribed about a point's tangent disk.
SIDES = 32
#: Occluders a piece may have (as for polygon lights); a piece with more is sampled.
MAX_CANDIDATES = 12
#: Pieces handed to the silhouette subtraction at once.
PIECE_CHUNK = 64


def _canonical(sides: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The regular ``sides``-gons inscribed in and circumscribed about the unit circle of the plane
    ``z = 0`` (counter-clockwise about ``+z``), and the unit disk's area as a fraction of the way
    from the inner polygon's area to the outer's."""
    t = 2 * np.pi * np.arange(sides) / sides
    inner = np.stack([np.cos(t), np.sin(t), np.zeros(sides)], 1)
    outer = inner / np.cos(np.pi / sides)
    a_in, a_out = 0.5 * sides * np.sin(2 * np.pi / sides), sides * np.tan(np.pi / sides)
    return inner, outer, (np.pi - a_in) / (a_out - a_in)


def disk_frames(C: np.ndarray, rho: float, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point ``X`` ``(R, 3)``: its tangent disk's centre ``(R, 3)``, radius ``(R,)`` and the
    rows of the rotation ``(R, 3, 3)`` whose third axis is the disk's normal (toward ``X``)."""
    v = X - C
    r = np.linalg.norm(v, axis=1)
    u = v / r[:, None]
    centre = C + u * (rho * rho / r)[:, None]
    a = rho * np.sqrt(np.maximum(r * r - rho * rho, 0.0)) / r
    # A first axis orthogonal to u: the cross product with the coordinate axis least along it.
    k = np.argmin(np.abs(u), axis=1)
    e1 = np.cross(u, np.eye(3)[k])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(u, e1)
    return centre, a, np.stack([e1, e2, u], axis=1)


def _bounded(C, rho, pts, nrm, occ, nv, flat):
    """Per point, the estimate of the sphere's visible irradiance (``/ L``), its bound and whether
    the subtraction held (module docstring): ``occ`` ``(R, K, V, 3)`` the candidates' vertices,
    ``nv`` ``(R, K)`` their counts (0: an empty slot, or a candidate culled for the point)."""
    r = np.linalg.norm(pts - C, axis=1)
    U = cap_projected_solid_angle(np.einsum("rk,rk->r", C - pts, nrm) / r, rho / r)
    est, bound, ok = U.copy(), np.zeros(len(pts)), r > rho
    # Only points with an occluder slot left need the polygons.
    todo = np.flatnonzero((nv > 0).any(axis=1) & (U > 0))
    if len(todo):
        e, b, g = _polygons(C, rho, pts[todo], nrm[todo], occ[todo], nv[todo], flat[todo], U[todo])
        est[todo], bound[todo], ok[todo] = e, b, g & ok[todo]
    return est, bound, ok


def cap_projected_solid_angle(cos_t: np.ndarray, sin_a: np.ndarray) -> np.ndarray:
    """``∫ max(0, cos θ) dω`` over the cone of half-angle α (``sin α = ρ/r``) whose axis makes angle
    ``θ`` with the normal, in float64: the unoccluded sphere's irradiance ``/ L``, the part below
    the horizon clipped. Wholly above (``cos θ ≥ sin α``) ``π sin²α cos θ`` (``I h / r³``); wholly
    below 0; between, Snyder's closed form (MSR-TR-96-11, 1996) with ``x = cot α`` and
    ``y = −x cot θ``: ``(cos θ · acos y − x sin θ √(1 − y²)) sin²α + atan(sin θ √(1 − y²) / x)``
    (DESIGN §2; the shading model's ``exact`` sphere lights use the same form in float32)."""
    cos_t = np.clip(cos_t, -1.0, 1.0)
    sin2 = sin_a * sin_a
    sin_t = np.sqrt(1.0 - cos_t * cos_t)
    x = np.sqrt(np.maximum(1.0 / sin2 - 1.0, 0.0))
    y = np.clip(-x * cos_t / np.maximum(sin_t, 1e-300), -1.0, 1.0)
    s = sin_t * np.sqrt(1.0 - y * y)
    part = np.maximum((cos_t * np.arccos(y) - x * s) * sin2 + np.arctan2(s, x), 0.0)
    return np.where(cos_t >= sin_a, np.pi * sin2 * cos_t, np.where(cos_t <= -sin_a, 0.0, part))


def _polygons(C, rho, pts, nrm, occ, nv, flat, U):
    """:func:`_bounded` where the polygons are needed."""
    centre, a, rot = disk_frames(C, rho, pts)
    def move(y):                      # the similarity taking the disk to the unit disk
        return np.einsum("rij,r...j->r...i", rot, y - centre.reshape((-1,) + (1,) * (y.ndim - 2) + (3,))) \
            / a.reshape((-1,) + (1,) * (y.ndim - 1))
    p, n, o = move(pts), np.einsum("rij,rj->ri", rot, nrm), move(occ)
    inner, outer, w = _canonical(SIDES)
    vi, vo = polyshadow.visible_irradiances([inner, outer], p, n, o, nv, flat)
    E_in, E_out = vi.visible, vo.visible
    B_in, B_out = vi.unoccluded - E_in, vo.unoccluded - E_out
    lo = np.maximum(E_in, U - B_out)
    hi = np.maximum(np.minimum(E_out, U - B_in), lo)
    est = np.clip(U - (B_in + w * (B_out - B_in)), lo, hi)
    return est, np.maximum(est - lo, hi - est), vi.ok & vo.ok


def _in_capsule(X, rows, C, rho, ids, ball) -> tuple[np.ndarray, np.ndarray]:
    """The candidates ``ids`` ``(m, K)`` (−1: none) of each piece (corners ``X``, used ``rows``) kept
    where their bounding ball meets the tapered capsule of :func:`free_of` (every segment from the
    piece to the sphere lies within ``max(r_p, ρ)`` of the axis ``p₀–C``); compacted, with counts."""
    w = rows[..., None].astype(np.float64)
    p0 = (X * w).sum(axis=1) / np.maximum(w.sum(axis=1), 1.0)
    rp = np.where(rows, np.linalg.norm(X - p0[:, None], axis=-1), 0.0).max(axis=1)
    m, K = ids.shape
    c, radius = ball[0][np.maximum(ids, 0)], ball[1][np.maximum(ids, 0)]
    a = np.broadcast_to(p0[:, None], c.shape).reshape(-1, 3)
    b = np.broadcast_to(C, (m * K, 3))
    dist = _segment_distance(c.reshape(-1, 3), a, b).reshape(m, K)
    keep = (ids >= 0) & (dist < np.maximum(rp, rho)[:, None] + radius)
    order = np.argsort(~keep, axis=1, kind="stable")
    ids = np.where(np.take_along_axis(keep, order, axis=1), np.take_along_axis(ids, order, axis=1), -1)
    return ids, keep.sum(axis=1)


def _may_block(C, rho, pts, rid, ball) -> np.ndarray:
    """``(R, K)``: whether candidate ``rid`` (−1: none) may block some of the sphere from point ``R``:
    its bounding ball meets the cone of the light's directions (the angle between the two
    directions at most the sum of their angular radii), conservative."""
    c, radius = ball[0][np.maximum(rid, 0)], ball[1][np.maximum(rid, 0)]
    vo = c - pts[:, None, :]
    do = np.linalg.norm(vo, axis=2)
    vl = C - pts
    dl = np.linalg.norm(vl, axis=1)
    cos = np.einsum("rkj,rj->rk", vo, vl) / np.maximum(do * dl[:, None], 1e-300)
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    reach = np.arcsin(np.clip(rho / dl, 0.0, 1.0))[:, None] + np.arcsin(np.clip(radius / np.maximum(do, 1e-300), 0.0, 1.0))
    return (rid >= 0) & ((do <= radius) | (angle <= reach + 1e-9))


def received(scene: Scene, proj: Projection, faces: Faces, face: np.ndarray, poly: Polygons, albedo: np.ndarray,
             C: np.ndarray, I: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece (diffuse, on the front faces ``face``, not wholly below the light) ``∫ albedo/π ·
    L · E`` over it with ``E`` the bounded estimate (module docstring), its error (the quadrature's
    estimate plus the bounds), and whether it was computed (``False``: to be sampled)."""
    m = len(face)
    val, err, ok = np.zeros((m, 3)), np.zeros((m, 3)), np.ones(m, bool)
    if m == 0:
        return val, err, ok
    n, d, X, rows = polylights.piece_corners(proj, faces, face, poly)
    # The sphere's box, and no light plane to reach before (``n · P − d = 1 > 0`` for every P).
    box = (np.stack([C - rho, C + rho]), None, np.zeros(3), -1.0)
    ids, _ = polylights.candidates(scene, X, rows, faces.obj[face], n, d, box)
    lo, hi = scene.polyhedra.bounds
    ball = ((lo + hi) / 2, np.linalg.norm(hi - lo, axis=1) / 2)
    ids, count = _in_capsule(X, rows, C, rho, ids, ball)
    ok = count <= MAX_CANDIDATES
    table = polylights.occluder_table(scene)
    L = I / (np.pi * rho * rho)
    todo = np.flatnonzero(ok)
    for s in range(0, len(todo), PIECE_CHUNK):
        sel = todo[s:s + PIECE_CHUNK]
        K = int(max(count[sel].max(initial=0), 1))
        sid = ids[sel, :K]
        est, bound, good = [], [], np.ones(len(sel), bool)
        for order in (quadrature.ORDER, quadrature.ORDER - 1):
            xy, w = quadrature.points(poly.take(sel), order)
            P = xy.shape[1]
            pts = proj.points(n[sel], d[sel], xy).reshape(-1, 3)
            rid = np.repeat(sid, P, axis=0)
            occ, nv, flat = polylights.occluder_rows(table, rid, _may_block(C, rho, pts, rid, ball))
            e, b, g = _bounded(C, rho, pts, np.repeat(n[sel], P, axis=0), occ, nv, flat)
            good &= g.reshape(len(sel), P).all(axis=1)
            est.append(np.einsum("np,np->n", e.reshape(len(sel), P), w))
            bound.append(np.einsum("np,np->n", b.reshape(len(sel), P), w))
        coef = albedo[sel] * (L / np.pi)
        val[sel] = est[0][:, None] * coef
        err[sel] = (np.abs(est[0] - est[1]) + bound[0])[:, None] * coef
        ok[sel] = good
    return val, err, ok
