"""The exact visible irradiance of a polygon light through convex occluders (DESIGN §5.6).

The paper's soft shadows (§3.3) split the light into cells and decide each cell; a polygon light
can be done exactly instead. From a point ``p`` of unit normal ``n`` the light polygon ``L`` is
clipped at ``p``'s horizon (``L′``, convex). Every occluder is a convex polyhedron (a mesh face is
a flat one, DESIGN §3.1); the part of it between ``p`` and the light's plane, projected centrally
from ``p`` onto that plane, is a convex polygon ``S_j``: the convex hull of the projections of its
vertices inside the slab and of the points where the segments between its vertices leave the
slab (every vertex of the clipped solid is among those points and the rest lie inside it). The
light seen from ``p`` is ``L′ \\ ∪ S_j``, and by inclusion–exclusion over the sets ``T`` of
occluders

``E_vis = E(L′) − Σ_{T ≠ ∅} (−1)^{|T|+1} E(L′ ∩ ⋂_{j∈T} S_j)``,

every term the irradiance of a convex polygon: ``L′`` clipped by the hulls' edges, then Lambert's
formula (:mod:`.arealight`). Exact to float64 round-off, and robust where silhouettes share edges
(adjacent faces of one mesh), where a walk along the boundary of the union would count a shared
edge twice. A term whose parent set's polygon is empty is never computed, so the cost follows the
overlaps, not ``2^C``.

Occluders are cut at ``FAR`` of the point's distance to the light's plane (nothing at or beyond
the plane occludes, as a shadow ray stops short of the light) and at ``NEAR`` before the point
(what lies closer to ``p``'s level than that blocks only directions that miss the light).

Vectorised in numpy over points (float64): Python loops run over clip steps, hull passes,
occluder slots and subsets only. tests/test_polyshadow.py checks it against a twin built on
GEOS (shapely's union and difference) and against Monte Carlo integration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arealight import polygon_frame

#: The slab of each point that may occlude: ``d ∈ (FAR·d_p, (1 − NEAR)·d_p)``, ``d`` the distance
#: in front of the light's plane and ``d_p`` the point's.
FAR, NEAR = 1e-6, 1e-7
#: Most vertices of a clipped polygon; most points of an occluder's slab set (vertices and crossings).
MAX_POLY, MAX_POINTS = 48, 96
#: Relative tolerance of the hull (points repeated to round-off, and corners turning by less than
#: this angle, are dropped).
HULL_TOL = 1e-12


@dataclass(frozen=True)
class LightPlane:
    """A convex polygon light in its own plane: origin ``c``, axes ``e1, e2``, front normal ``n``."""

    c: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    n: np.ndarray
    corners: np.ndarray      # (m, 2), counter-clockwise about n

    @staticmethod
    def of(vertices) -> "LightPlane":
        v = np.asarray(vertices, np.float64)
        c, n, _ = polygon_frame(v)
        e1 = v[1] - v[0]
        e1 = e1 - n * (e1 @ n)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        rel = v - c
        return LightPlane(c, e1, e2, n, np.stack([rel @ e1, rel @ e2], axis=1))


@dataclass
class Polygons:
    """Convex polygons in the light's plane, one a row: ``xy`` ``(R, MAX_POLY, 2)``, ``count`` ``(R,)``."""

    xy: np.ndarray
    count: np.ndarray

    def take(self, rows: np.ndarray) -> "Polygons":
        return Polygons(self.xy[rows], self.count[rows])


@dataclass
class Visible:
    """Per point: the irradiance (``/ L``) of the visible part of the light and of all of it
    (horizon clipped), whether the exact computation held (``False``: a limit was exceeded), and
    per occluder slot whether its silhouette covers some of the light (it casts the shadow)."""

    visible: np.ndarray
    unoccluded: np.ndarray
    ok: np.ndarray
    blocks: np.ndarray


def _compact(vals: np.ndarray, valid: np.ndarray, width: int) -> np.ndarray:
    """Each row's valid entries moved to its first columns, in order (``width`` columns; zeros after)."""
    pos = np.cumsum(valid, axis=1) - 1
    r, c = np.nonzero(valid)
    at = pos[r, c]
    keep = at < width
    out = np.zeros((valid.shape[0], width) + vals.shape[2:], vals.dtype)
    out[r[keep], at[keep]] = vals[r[keep], c[keep]]
    return out


def _sutherland(pts: np.ndarray, cnt: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Sutherland–Hodgman step on each row's polygon ``pts`` (``(R, P, k)``, ``cnt`` used):
    the part where the vertex values ``h`` (linear along edges) are ``≥ 0``. Returns the clipped
    points (as many columns as the widest row needs, at most :data:`MAX_POLY`) and their counts
    (``> MAX_POLY``: overflow)."""
    R, P = h.shape
    i = np.arange(P)
    live = i[None, :] < cnt[:, None]
    j = np.where(i[None, :] + 1 < cnt[:, None], i[None, :] + 1, 0)
    nxt = np.take_along_axis(pts, j[:, :, None], axis=1)
    hn = np.take_along_axis(h, j, axis=1)
    keep = live & (h >= 0)
    cross = live & ((h >= 0) != (hn >= 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(cross, h / (h - hn), 0.0)
    x = pts + (nxt - pts) * s[..., None]
    out = np.stack([pts, x], axis=2).reshape(R, 2 * P, pts.shape[2])
    valid = np.stack([keep, cross], axis=2).reshape(R, 2 * P)
    n_out = valid.sum(1)
    width = max(1, min(MAX_POLY, int(n_out.max(initial=0))))        # columns as the widest row needs
    return _compact(out, valid, width), n_out


def clip(poly: Polygons, A: np.ndarray, B: np.ndarray, D: np.ndarray) -> tuple[Polygons, np.ndarray]:
    """Each row's polygon clipped to ``A x + B y + D ≥ 0`` (Sutherland–Hodgman, vectorised over
    rows); returns the clipped polygons and where a row would overflow :data:`MAX_POLY`."""
    xy = poly.xy
    h = A[:, None] * xy[..., 0] + B[:, None] * xy[..., 1] + D[:, None]
    # Rows the line leaves whole (every vertex inside) or empties (every vertex outside) are not
    # stepped: the step would give the same polygon, or none.
    live = np.arange(xy.shape[1])[None, :] < poly.count[:, None]
    whole = np.all((h >= 0) | ~live, axis=1)
    cut = np.flatnonzero(~whole & np.any((h >= 0) & live, axis=1))
    if len(cut) == len(xy):
        out, n_out = _sutherland(xy, poly.count, h)
        return Polygons(out, np.minimum(n_out, out.shape[1])), n_out > MAX_POLY
    part, n_part = _sutherland(xy[cut], poly.count[cut], h[cut])
    n_out = np.where(whole, poly.count, 0)
    n_out[cut] = n_part
    # As many columns as the step of every row would give (the same sums, to the bit, after).
    width = max(1, min(MAX_POLY, int(n_out.max(initial=0))))
    out = np.zeros((len(xy), width, xy.shape[2]))
    k = min(width, xy.shape[1])
    out[whole, :k] = xy[whole, :k]
    out[cut, :part.shape[1]] = part
    return Polygons(out, np.minimum(n_out, width)), n_out > MAX_POLY


def irradiance(poly: Polygons, light: LightPlane, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``E / L`` at ``p`` (normals ``n``) of each row's convex polygon of the light's plane, above
    the horizon: ``½ |Σ θ_i (n · γ_i)|`` (Lambert's formula, :mod:`.arealight`)."""
    xy, cnt = poly.xy, poly.count
    P = xy.shape[1]
    q = light.c + xy[..., :1] * light.e1 + xy[..., 1:] * light.e2          # (R, P, 3)
    r = q - p[:, None, :]
    i = np.arange(P)
    j = np.where(i[None, :] + 1 < cnt[:, None], i[None, :] + 1, 0)
    w = np.take_along_axis(r, j[:, :, None], axis=1)
    c = np.cross(r, w)
    s = np.linalg.norm(c, axis=2)
    theta = np.arctan2(s, np.einsum("rpk,rpk->rp", r, w))
    with np.errstate(divide="ignore", invalid="ignore"):
        term = np.where(s > 0, theta * np.einsum("rpk,rk->rp", c, n) / s, 0.0)
    term = np.where(i[None, :] < cnt[:, None], term, 0.0)
    return np.where(cnt >= 3, 0.5 * np.abs(term.sum(1)), 0.0)


def horizon_clipped(light: LightPlane, p: np.ndarray, n: np.ndarray) -> tuple[Polygons, np.ndarray]:
    """``L′``: the light clipped at each point's horizon (empty where the point is behind the light);
    and each point's distance in front of the light's plane."""
    R, m = len(p), len(light.corners)
    xy = np.broadcast_to(light.corners, (R, m, 2)).copy()
    d_p = (p - light.c) @ light.n
    cnt = np.where(d_p > 0, m, 0)
    # (q − p) · n ≥ 0 with q = c + x e1 + y e2
    poly, _ = clip(Polygons(xy, cnt), n @ light.e1, n @ light.e2, np.einsum("rk,rk->r", light.c - p, n))
    return poly, d_p


def silhouettes(verts: np.ndarray, nv: np.ndarray, flat: np.ndarray, light: LightPlane, p: np.ndarray,
                d_p: np.ndarray) -> tuple[Polygons, np.ndarray]:
    """The silhouette of each (point, occluder) row on the light's plane (module docstring):
    ``verts`` ``(R, V, 3)`` with ``nv`` used, ``p`` and ``d_p`` per row; ``flat``: the occluder is
    a convex polygon with its corners in order (a mesh's face), clipped to the slab and projected
    as it is; the others by :func:`_solid_silhouettes`. Returns convex polygons (counter-clockwise;
    fewer than 3 corners: nothing in the slab) and where a limit was exceeded."""
    R = nv.shape[0]
    out_xy, out_n, over = [None] * 2, [None] * 2, np.zeros(R, bool)
    parts = (np.flatnonzero(flat), np.flatnonzero(~flat))
    for k, (rows, fn) in enumerate(zip(parts, (_flat_silhouettes, _solid_silhouettes))):
        if len(rows):
            poly, ovf = fn(verts[rows], nv[rows], light, p[rows], d_p[rows])
            out_xy[k], out_n[k] = poly, rows
            over[rows] = ovf
    width = max([1] + [q.xy.shape[1] for q in out_xy if q is not None])
    xy, cnt = np.zeros((R, width, 2)), np.zeros(R, np.int64)
    for poly, rows in zip(out_xy, out_n):
        if poly is not None:
            xy[rows, :poly.xy.shape[1]], cnt[rows] = poly.xy, poly.count
    return Polygons(xy, cnt), over


def _project(pts: np.ndarray, light: LightPlane, p: np.ndarray, d_p: np.ndarray) -> np.ndarray:
    """Central projection from ``p`` onto the light's plane, ``p + (x − p) d_p / (d_p − d_x)``, in
    the plane's coordinates: ``(R, P, 3) → (R, P, 2)``."""
    dx = (pts - light.c) @ light.n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d_p[:, None] / (d_p[:, None] - dx)
    t = np.where(np.isfinite(t), t, 0.0)
    q = p[:, None, :] + (pts - p[:, None, :]) * t[..., None] - light.c
    return np.stack([q @ light.e1, q @ light.e2], axis=2)


def _flat_silhouettes(verts, nv, light, p, d_p):
    """Convex polygons (corners in order) clipped to each row's slab in 3D, projected, turned
    counter-clockwise."""
    lo, hi = (FAR * d_p)[:, None], ((1.0 - NEAR) * d_p)[:, None]
    pts, cnt = verts, nv
    for sign, bound in ((1.0, lo), (-1.0, hi)):
        d = (pts - light.c) @ light.n
        pts, cnt = _sutherland(pts, cnt, sign * (d - bound))
    over = cnt > MAX_POLY
    cnt = np.minimum(cnt, pts.shape[1])
    xy = _project(pts, light, p, d_p)
    i = np.arange(xy.shape[1])[None, :]
    j = np.where(i + 1 < cnt[:, None], i + 1, 0)
    nxt = np.take_along_axis(xy, j[:, :, None], axis=1)
    area = np.where(i < cnt[:, None], xy[..., 0] * nxt[..., 1] - xy[..., 1] * nxt[..., 0], 0.0).sum(1)
    rev = np.where((area < 0)[:, None] & (i < cnt[:, None]), cnt[:, None] - 1 - i, i)
    xy = np.take_along_axis(xy, rev[:, :, None], axis=1)
    return Polygons(xy, np.where((cnt >= 3) & (area != 0), cnt, 0)), over


def _solid_silhouettes(verts, nv, light, p, d_p):
    """Convex polyhedra: the hull of the projections of their slab points (module docstring)."""
    R, V = nv.shape[0], verts.shape[1]
    live = np.arange(V)[None, :] < nv[:, None]
    d = (verts - light.c) @ light.n                                        # (R, V)
    lo, hi = (FAR * d_p)[:, None], ((1.0 - NEAR) * d_p)[:, None]
    inside = live & (d > lo) & (d < hi)
    # Rows partly outside the slab: the segments between their vertices (every pair) clipped to
    # it, whose new end points join the vertices inside.
    cut_rows = np.flatnonzero((live & ~inside).any(1) & inside.any(1) | _straddles(d, live, lo, hi))
    P = min(MAX_POINTS, V * V) if len(cut_rows) else V      # V vertices, 2 ends of V(V − 1)/2 pairs
    pts = np.zeros((R, P, 3))
    pts[:, :V] = verts
    valid = np.zeros((R, P), bool)
    valid[:, :V] = inside
    over = np.zeros(R, bool)
    if len(cut_rows) and V > 1:
        a, b = np.triu_indices(V, 1)
        dc, lc, ic, vc = d[cut_rows], live[cut_rows], inside[cut_rows], verts[cut_rows]
        loc, hic = lo[cut_rows], hi[cut_rows]
        da, db = dc[:, a], dc[:, b]
        pair = lc[:, a] & lc[:, b] & ~(ic[:, a] & ic[:, b])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo, t_hi = (loc - da) / (db - da), (hic - da) / (db - da)
        t0 = np.clip(np.minimum(t_lo, t_hi), 0.0, 1.0)
        t1 = np.clip(np.maximum(t_lo, t_hi), 0.0, 1.0)
        pair &= np.isfinite(t_lo) & (t1 > t0)
        va, vb = vc[:, a], vc[:, b]
        e0 = va + (vb - va) * np.where(pair, t0, 0.0)[..., None]
        e1 = va + (vb - va) * np.where(pair, t1, 0.0)[..., None]
        cp = np.concatenate([vc, e0, e1], axis=1)
        cv = np.concatenate([ic, pair & (t0 > 0), pair & (t1 < 1)], axis=1)   # ends on a slab plane
        over[cut_rows] = cv.sum(1) > P
        pts[cut_rows] = _compact(cp, cv, P)
        valid[cut_rows] = np.arange(P)[None, :] < np.minimum(cv.sum(1), P)[:, None]
    # The rows with their vertices only, and those with crossings too, hulled apart: the passes
    # over a row's points cost as the widest row of its call does, and the results do not depend
    # on the call.
    xy = _project(pts, light, p, d_p)
    narrow = np.setdiff1d(np.arange(R), cut_rows)
    parts = [(rows, convex_hull(xy[rows, :w], valid[rows, :w])) for rows, w in ((narrow, V), (cut_rows, P))
             if len(rows)]
    width = max(hull.xy.shape[1] for _, (hull, _) in parts)
    out_xy, count, big = np.zeros((R, width, 2)), np.zeros(R, np.int64), np.zeros(R, bool)
    for rows, (hull, b) in parts:
        out_xy[rows, :hull.xy.shape[1]], count[rows], big[rows] = hull.xy, hull.count, b
    return Polygons(out_xy, count), over | big


def _straddles(d, live, lo, hi) -> np.ndarray:
    """Rows with no vertex inside the slab but vertices on both sides of it (a segment crosses it)."""
    below = (live & (d <= lo)).any(1)
    above = (live & (d >= hi)).any(1)
    return below & above


def convex_hull(xy: np.ndarray, valid: np.ndarray) -> tuple[Polygons, np.ndarray]:
    """Counter-clockwise convex hull of each row's valid points, vectorised: the points sorted by
    angle about their mean (a star-shaped polygon), repeated points dropped, then every vertex
    that does not turn left removed, pass after pass, until none is (none of those is a corner
    of the hull; every corner turns left). Rows of fewer than 3 corners are empty; the second
    result marks rows whose hull has more than :data:`MAX_POLY` corners."""
    # The valid points first, as many columns as the fullest row needs.
    width = max(1, int(valid.sum(1).max(initial=0)))
    xy, valid = _compact(xy, valid, width), np.arange(width)[None, :] < valid.sum(1)[:, None]
    R, P = valid.shape
    cnt = valid.sum(1)
    mean = np.where(valid[..., None], xy, 0.0).sum(1) / np.maximum(cnt, 1)[:, None]
    rel = xy - mean[:, None, :]
    ang = np.where(valid, np.arctan2(rel[..., 1], rel[..., 0]), np.inf)
    order = np.argsort(ang, axis=1, kind="stable")
    xy = np.take_along_axis(xy, order[:, :, None], axis=1)
    valid = np.take_along_axis(valid, order, axis=1)
    # Repeated points (to round-off of their own magnitude): keep the first.
    prev = np.roll(xy, 1, axis=1)
    mag = np.abs(xy).max(2) + np.abs(prev).max(2)
    same = valid & np.roll(valid, 1, axis=1) & (np.abs(xy - prev).max(2) <= HULL_TOL * mag)
    same[:, 0] = False
    valid &= ~same
    i = np.arange(P)[None, :]
    rows = np.arange(R)                 # rows still changing
    for _ in range(P):
        v = valid[rows]
        k = v.sum(1)[:, None]
        x = _compact(xy[rows], v, P)
        v = i < k
        xy[rows], valid[rows] = x, v
        km = np.maximum(k, 1)
        a = np.take_along_axis(x, ((i - 1) % km)[:, :, None], axis=1)
        c = np.take_along_axis(x, ((i + 1) % km)[:, :, None], axis=1)
        u, w = x - a, c - x
        turn = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
        # Not a left turn: the sine of the turning angle at most HULL_TOL (scale-free: projected
        # silhouettes span many orders of magnitude near the point's level).
        drop = v & (k >= 3) & (turn <= HULL_TOL * np.linalg.norm(u, axis=2) * np.linalg.norm(w, axis=2))
        changed = drop.any(1)
        if not changed.any():
            break
        valid[rows] = v & ~drop
        rows = rows[changed]
    width = max(1, min(MAX_POLY, int(valid.sum(1).max(initial=0))))
    xy = _compact(xy, valid, width)
    k = valid.sum(1)
    return Polygons(np.where(np.arange(width)[None, :, None] < k[:, None, None], xy, 0.0),
                    np.where(k >= 3, np.minimum(k, width), 0)), k > MAX_POLY


def _edge_lines(hull: Polygons) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inner half-planes ``A x + B y + D ≥ 0`` of each hull's edges, ``(R, MAX_POLY)`` each
    (``A = B = 0, D = 1`` past the last edge: no cut)."""
    xy, cnt = hull.xy, hull.count
    P = xy.shape[1]
    i = np.arange(P)[None, :]
    j = np.where(i + 1 < cnt[:, None], i + 1, 0)
    nxt = np.take_along_axis(xy, j[:, :, None], axis=1)
    e = nxt - xy
    A, B = -e[..., 1], e[..., 0]
    D = -(A * xy[..., 0] + B * xy[..., 1])
    live = i < cnt[:, None]
    return np.where(live, A, 0.0), np.where(live, B, 0.0), np.where(live, D, 1.0)


def ordered_polygons(verts: np.ndarray, first: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Per object, whether it is a convex polygon with its corners in order (a mesh's face, DESIGN
    §3.1): its vertices on one plane (the Newell normal's) and every corner turning the same way
    about it, to ``tol`` of its size. Vectorised over objects by segment reductions."""
    nv = np.diff(first)
    seg = np.repeat(np.arange(len(nv)), nv)
    local = np.arange(len(verts)) - first[:-1][seg]
    nxt = first[:-1][seg] + np.where(local + 1 == nv[seg], 0, local + 1)
    prv = first[:-1][seg] + np.where(local == 0, nv[seg] - 1, local - 1)
    newell = np.add.reduceat(np.cross(verts, verts[nxt]), first[:-1], axis=0)
    normal = newell / np.maximum(np.linalg.norm(newell, axis=1, keepdims=True), 1e-300)
    size = np.maximum.reduceat(np.abs(verts - verts[first[:-1]][seg]).max(1), first[:-1])
    off = np.abs(np.einsum("ij,ij->i", verts - verts[first[:-1]][seg], normal[seg]))
    turn = np.einsum("ij,ij->i", np.cross(verts - verts[prv], verts[nxt] - verts), normal[seg])
    planar = np.maximum.reduceat(off, first[:-1]) <= tol * size
    convex = np.minimum.reduceat(turn, first[:-1]) >= -tol * size * size
    return planar & convex & (np.linalg.norm(newell, axis=1) > 0)


def visible_irradiance(light_vertices, p, n, verts, nv, flat=None, chunk: int = 1 << 14) -> Visible:
    """The irradiance (``/ L``) of the visible part of a convex polygon light at points ``p``
    (normals ``n``), occluded by convex polyhedra (module docstring).

    Args:
        light_vertices: ``(m, 3)``, counter-clockwise seen from the front.
        p, n: ``(R, 3)``.
        verts: ``(R, C, V, 3)``: per point up to ``C`` occluders of up to ``V`` vertices each;
            ``nv`` ``(R, C)`` the vertices used (0: no occluder in that slot).
        flat: ``(R, C)``: the occluder is a convex polygon with its corners in order (a mesh's
            face: no hull); default none is.
    """
    return visible_irradiances([light_vertices], p, n, verts, nv, flat, chunk)[0]


def visible_irradiances(lights: list, p, n, verts, nv, flat=None, chunk: int = 1 << 14) -> list[Visible]:
    """:func:`visible_irradiance` of several convex polygon lights of one plane (the first's; the
    same front) through the same occluders: their silhouettes are computed once."""
    planes = [LightPlane.of(lights[0])]
    for v in lights[1:]:
        rel = np.asarray(v, np.float64) - planes[0].c
        planes.append(LightPlane(planes[0].c, planes[0].e1, planes[0].e2, planes[0].n,
                                 np.stack([rel @ planes[0].e1, rel @ planes[0].e2], axis=1)))
    p, n = np.asarray(p, np.float64).reshape(-1, 3), np.asarray(n, np.float64).reshape(-1, 3)
    verts, nv = np.asarray(verts, np.float64), np.asarray(nv)
    flat = np.zeros(nv.shape, bool) if flat is None else np.asarray(flat, bool)
    R = len(p)
    out = [(np.zeros(R), np.zeros(R), np.ones(R, bool), np.zeros(nv.shape, bool)) for _ in planes]
    for s in range(0, R, chunk):
        sl = slice(s, min(R, s + chunk))
        for o, res in zip(out, _visible_chunk(planes, p[sl], n[sl], verts[sl], nv[sl], flat[sl])):
            for target, value in zip(o, res):
                target[sl] = value
    return [Visible(*o) for o in out]


def _visible_chunk(planes: list, p, n, verts, nv, flat):
    """Each light of ``planes`` (one plane: :func:`visible_irradiances`) over one chunk of points."""
    R, C = nv.shape
    light = planes[0]
    d_p = (p - light.c) @ light.n
    ok = np.ones(R, bool)
    # Every used (point, slot) pair's silhouette at once.
    pairs = np.flatnonzero(nv.reshape(-1) > 0)
    rp = pairs // C
    h, over = silhouettes(verts.reshape(R * C, *verts.shape[2:])[pairs], nv.reshape(-1)[pairs],
                          flat.reshape(-1)[pairs], light, p[rp], d_p[rp])
    hull = Polygons(np.zeros((R * C, h.xy.shape[1], 2)), np.zeros(R * C, h.count.dtype))
    hull.xy[pairs], hull.count[pairs] = h.xy, h.count
    ok[rp[over]] = False
    lines = tuple(x.reshape(R, C, -1) for x in _edge_lines(hull))
    return [_subtract(plane, p, n, hull.count.reshape(R, C), lines, ok.copy()) for plane in planes]


def _subtract(light: LightPlane, p, n, hull_count, lines, ok):
    """``E_vis`` of ``light`` at the points, given the occluders' silhouettes (their counts and
    edge lines): inclusion–exclusion over the occluder sets (module docstring)."""
    R, C = hull_count.shape
    A, B, D = lines
    base, _ = horizon_clipped(light, p, n)
    E0 = irradiance(base, light, p, n)
    has = (hull_count >= 3) & (base.count >= 3)[:, None]
    # Inclusion–exclusion: a set's polygon is its parent's (the set less its highest member)
    # clipped by that member's hull; only rows whose parent is not empty are clipped.
    occluded = np.zeros(R)
    blocks = np.zeros((R, C), bool)
    polys = {0: (np.arange(R), base)}
    for mask in range(1, 1 << C):
        j = mask.bit_length() - 1
        parent = mask & ~(1 << j)
        if parent not in polys:
            continue
        rows, poly = polys[parent]
        sel = has[rows, j]
        rows, poly = rows[sel], poly.take(np.flatnonzero(sel))
        for e in range(A.shape[2]):
            if len(rows) == 0:
                break
            a, b, d = A[rows, j, e], B[rows, j, e], D[rows, j, e]
            cut = (a != 0) | (b != 0)
            if not cut.any():
                break
            poly, ovf = clip(poly, a, b, d)
            ok[rows[ovf]] = False
            keep = poly.count >= 3
            rows, poly = rows[keep], poly.take(np.flatnonzero(keep))
        if len(rows) == 0:
            continue
        polys[mask] = (rows, poly)
        sign = 1.0 if bin(mask).count("1") % 2 else -1.0
        e = irradiance(poly, light, p[rows], n[rows])
        np.add.at(occluded, rows, sign * e)
        if parent == 0:
            blocks[rows, j] = e > 0
    return np.maximum(E0 - occluded, 0.0), E0, ok, blocks
