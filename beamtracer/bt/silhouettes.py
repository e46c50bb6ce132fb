"""Silhouettes of candidate blockers on a sphere light's plane ``P′`` (paper §3.3; DESIGN §5.6).

A convex candidate entirely in front of a penumbra point ``p`` and before
``Q`` (the plane parallel to ``P`` tangent to the sphere's near side) blocks
exactly the directions of the cone over the convex hull of its vertices'
central projections onto ``P``. The received fraction (:mod:`.fraction`)
then tests its cells and leaf rays against that hull in 2D, exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from ..backend import Array3f, Array4f, Bool, Float, UInt32
from ..common import INF as INF_F
from ..common import NONE, expand
from .softbeam import M, LightCone

#: Silhouettes (:func:`silhouettes`): objects of at most ``MAX_SIL_VERTS`` vertices, hulls of at most
#: ``MAX_HULL`` edges; a candidate beyond either is tested in 3D.
MAX_SIL_VERTS, MAX_HULL = 32, 16
#: Margin of the silhouette tests, in units of ``P′``'s half side.
SIL_MARGIN = 1e-4


@dataclass
class Silhouettes:
    """Per (point, candidate) pair, the candidate's silhouette seen from the point, on ``P′``'s plane.

    A convex object entirely in front of ``p`` (depths along ``p → C`` positive)
    and before ``Q`` (the plane tangent to the sphere's near side) blocks
    exactly the directions of the cone over the convex hull of its vertices'
    central projections onto ``P``: there, a cell is lit for that object iff
    the square does not meet the hull, dark iff the hull contains it, and a
    ray is blocked iff its point of ``P`` is inside. ``edges``: ``MAX_HULL``
    rows ``(n_a, n_b, off, 0)`` per pair (inside: ``n · x ≤ off``, ``P′`` is
    ``[−1, 1]²``), ``hull``: the number of edges, 0 where the pair is tested in
    3D (object partly behind ``p`` or beyond ``Q``, too many vertices or
    edges, a hull that does not check out); ``box``: the hull's bounds.
    """

    base: UInt32      # per point: its first pair (the points' candidates, in slot order)
    hull: UInt32      # per pair: edges of the hull (0: test in 3D)
    edges: Float      # per pair: MAX_HULL rows (n_a, n_b, off, 0)
    box: Array4f      # per pair: (a_lo, a_hi, b_lo, b_hi), grown by the margin
    mu: Float         # per pair: the margin


def silhouettes(grid, geo: LightCone, slots: UInt32, count: UInt32) -> Silhouettes:
    """The silhouettes of every point's candidates (see :class:`Silhouettes`): three wavefronts, over
    (pair, vertex) for the projections, over pairs for the hull (gift wrapping) and its check.

    Args:
        grid: the grid whose polyhedra the candidates are.
        geo: per point, the light's cone (:class:`.softbeam.LightCone`).
        slots, count: per point, :data:`M` candidate slots and how many are used (NONE: none).
    """
    m = dr.width(geo.p)
    cnt = dr.select(count == NONE, 0, count)
    base = dr.prefix_sum(cnt)
    lanes = expand(m, M)
    pair_src = dr.compress(lanes.q < dr.gather(UInt32, cnt, lanes.r))  # (point, slot) of each pair, in order
    n_pairs = dr.width(pair_src)
    if n_pairs == 0:
        return Silhouettes(base, dr.zeros(UInt32, 1), dr.zeros(Float, 4 * MAX_HULL), dr.zeros(Array4f, 1),
                           dr.zeros(Float, 1))
    pt = pair_src // M
    obj = dr.gather(UInt32, slots, pair_src)
    k0 = dr.gather(UInt32, grid.first_vertex, obj)
    nv = dr.gather(UInt32, grid.first_vertex, obj + 1) - k0
    # ---- projections of the vertices onto P: (pair, vertex) lanes ----
    V = MAX_SIL_VERTS
    lanes = expand(n_pairs, V)                 # (pair, vertex) lanes
    pr, i = lanes.r, lanes.q
    live = i < dr.gather(UInt32, nv, pr)
    ptv = dr.gather(UInt32, pt, pr)
    g = geo.gather(ptv)
    pp, uu, ss, tt, dd, ta, rho = g.p, g.u, g.s, g.t, g.dist, g.tan_a, g.rho
    v = dr.gather(Array3f, grid.vertices, dr.gather(UInt32, k0, pr) + i, live) - pp
    depth = dr.dot(uu, v)
    scale = dr.rcp(depth * ta)
    proj_a = dr.select(live, dr.dot(ss, v) * scale, 0.0)
    proj_b = dr.select(live, dr.dot(tt, v) * scale, 0.0)
    bad = live & ~((depth > 1e-3 * dd) & (depth < dd - rho))
    flat = dr.full(UInt32, 1, n_pairs)
    dr.scatter_reduce(dr.ReduceOp.Min, flat, dr.select(bad, UInt32(0), UInt32(1)), pr, mode=dr.ReduceMode.Local)
    flat = dr.select(nv <= V, flat, UInt32(0))
    va = Float(proj_a)
    vb = Float(proj_b)
    dr.eval(va, vb, flat)
    hull, edges, box, mu = _gift_wrap(va, vb, nv, flat, n_pairs)
    dr.eval(hull, edges, box, mu)
    hull = _check_hull(va, vb, nv, hull, edges, mu, n_pairs)
    dr.eval(hull)
    return Silhouettes(base, hull, edges, box, mu)


@dr.syntax
def _check_hull(va: Float, vb: Float, nv: UInt32, hull: UInt32, edges: Float, mu: Float, n_pairs: int) -> UInt32:
    """``hull``, or 0 where a vertex lies outside an edge by more than the margin (round-off)."""
    V = MAX_SIL_VERTS
    pair = dr.arange(UInt32, n_pairs)
    ok = hull > 0
    e = UInt32(0)
    while ok & (e < hull):
        ln = dr.gather(Array4f, edges, pair * MAX_HULL + e)
        j = UInt32(0)
        while ok & (j < nv):
            x = ln.x * dr.gather(Float, va, pair * V + j) + ln.y * dr.gather(Float, vb, pair * V + j)
            ok &= x <= ln.z + mu
            j += 1
        e += 1
    return dr.select(ok, hull, 0)


@dr.syntax
def _gift_wrap(va: Float, vb: Float, nv: UInt32, flat: UInt32, n_pairs: int):
    """Convex hull (counter-clockwise) of each pair's projected vertices ``va, vb`` (``MAX_SIL_VERTS``
    a pair), as edge lines, then checked: every vertex inside every edge (within the margin)."""
    V = MAX_SIL_VERTS
    pair = dr.arange(UInt32, n_pairs)
    row = pair * V
    ok = flat != 0
    # ---- start: the leftmost vertex; the bounds ----
    start = UInt32(0)
    a_lo, a_hi, b_lo, b_hi = Float(INF_F), Float(-INF_F), Float(INF_F), Float(-INF_F)
    j = UInt32(0)
    while ok & (j < nv):
        qa = dr.gather(Float, va, row + j)
        qb = dr.gather(Float, vb, row + j)
        if qa < a_lo:
            start = UInt32(j)
        a_lo = dr.minimum(a_lo, qa)
        a_hi = dr.maximum(a_hi, qa)
        b_lo = dr.minimum(b_lo, qb)
        b_hi = dr.maximum(b_hi, qb)
        j += 1
    mu = SIL_MARGIN * (1.0 + dr.maximum(dr.maximum(dr.abs(a_lo), dr.abs(a_hi)), dr.maximum(dr.abs(b_lo), dr.abs(b_hi))))
    edges = dr.zeros(Float, n_pairs * MAX_HULL * 4)
    # ---- gift wrapping: from the current vertex, the next one with every vertex on its left ----
    cur = UInt32(start)
    ca = dr.gather(Float, va, row + start)
    cb = dr.gather(Float, vb, row + start)
    h = UInt32(0)
    closed = Bool(False)
    while ok & ~closed & (h < MAX_HULL):
        nxt = dr.select(cur + 1 < nv, cur + 1, 0)
        na = dr.gather(Float, va, row + nxt)
        nb = dr.gather(Float, vb, row + nxt)
        j = UInt32(0)
        while j < nv:
            qa = dr.gather(Float, va, row + j)
            qb = dr.gather(Float, vb, row + j)
            cr = (na - ca) * (qb - cb) - (nb - cb) * (qa - ca)
            far = (qa - ca) * (qa - ca) + (qb - cb) * (qb - cb) > (na - ca) * (na - ca) + (nb - cb) * (nb - cb)
            if (cr < 0) | ((cr == 0) & far):
                nxt = UInt32(j)
                na = Float(qa)
                nb = Float(qb)
            j += 1
        ea = na - ca
        eb = nb - cb
        ln = dr.sqrt(ea * ea + eb * eb)
        ok &= ln > 0
        n_a = eb / ln                          # outward normal (the hull is on the left of cur → nxt)
        n_b = -ea / ln
        dr.scatter(edges, Array4f(n_a, n_b, n_a * ca + n_b * cb, 0.0), pair * MAX_HULL + h, ok)
        h += 1
        cur = UInt32(nxt)
        ca = Float(na)
        cb = Float(nb)
        closed = cur == start
    ok &= closed & (h >= 3)
    return dr.select(ok, h, 0), edges, Array4f(a_lo - mu, a_hi + mu, b_lo - mu, b_hi + mu), mu
