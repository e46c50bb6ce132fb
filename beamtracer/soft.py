"""Soft shadows from sphere lights: soft-shadow beams and the received light fraction (paper §3, Figs. 10–13; DESIGN §5.6).

Two parts, both one Dr.Jit wavefront per step (Python loops over split levels,
never over samples or regions):

**Soft-shadow beam of a region** (§3.2, Figs. 10–11; :func:`soft_shadow_beam`).
For the quad ABCD of a uniform region on a diffuse face and a sphere light
(centre ``C``, radius ``ρ``): four side planes, each through an edge of ABCD and
tangent to the sphere with the sphere and the quad on its inner side; the top
plane ``P`` tangent to the sphere on its far side, normal toward the centre
``e`` of ABCD (Fig. 11: ``e`` is where the lines joining opposite edge midpoints
meet; the midpoints form a parallelogram whose diagonals bisect each other, so
``e`` is the mean of A, B, C, D); ``P′`` the quad the side planes cut from ``P``.
The beam is the convex body with the eight vertices ABCD, P′: not a pyramid.
It contains every segment from the region to the light (the convex hull of
ABCD and the sphere). Configurations where the six planes do not bound that
body (a corner line leaving through another side plane, a base corner beyond
the sphere's near tangent plane) are *invalid* and the region is called
ambiguous: conservative.

Classification (:func:`classify_regions`): sphere entirely behind the face
plane: attached shadow (dark); partly behind: penumbra; no object but the
receiver in the beam: lit (shaded as a point light of the same intensity at
``C``); all **32** segments from the corners of ABCD to the corners of ``P′``
*and* of ``Q′`` (the section of the beam by ``Q``, the plane parallel to ``P``
tangent to the sphere's near side) blocked by one object: umbra; otherwise
penumbra (ambiguous, subdivide). The paper names the 16 segments to ``P′``;
the 16 to ``Q′`` make the rule exact: for a fixed base point the blocked
points form a convex set (the shadow volume of a convex blocker), so the eight
corners of ``P′`` and ``Q′`` make it contain ``conv(P′ ∪ Q′)``, which holds
the sphere; and for a fixed light point the blocked base points are convex,
so the four corners of ABCD decide. ``P′`` alone does not hold the sphere's
rim (a light point near a side plane's tangent point projects outside
``P′`` from an interior base point).

**Received light fraction at a point** (§3.3, Figs. 12–13;
:func:`point_fraction`), for the samples that stay in penumbra at the
subdivision limit. The fraction is the **solid-angle** fraction of the sphere
visible from the point (as in the ray tracer's stratified samples and the
Mitsuba reference's cone sampling; the receiver itself never blocks). The
beam from a point ``p`` is the pyramid ``p``–``P′``, ``P′`` the square
circumscribing the circle the sphere's cone cuts from ``P`` (``P ⊥ p→C``).
``P′`` is split recursively into four quads of equal area through its centre
(Fig. 12) down to ``K×K`` cells (``K = --light-subdiv``): per level each cell
is dark (blocked whole), lit (no object in its pyramid) or split. The
fraction is the sum of the lit cells' weights, each cell's weight the solid
angle of the sphere's cone inside the cell's pyramid over the cone's (a table
over ``sin α = ρ/|C − p|``, :func:`cell_weights`): the lit *area* of ``P′``
measured in solid angle, which is what "the lit area of P′" must mean for the
fraction to be the light received. A ``K×K`` cell still ambiguous is decided
by ``J×J`` rays through the centres of its sub-cells (``J = 4`` at ``K ≤ 16``,
fewer so that ``K J ≤ 64``), each weighted by its own solid angle (the table
of ``K J``): the error of one centre ray per leaf cell was the largest gap to
Monte Carlo (0.050 at ``K = 8``; now 0.012, issue 6).

*Candidate blockers* (DESIGN §5.6, issue 6). Every segment from a point of a
region's base ABCD to the sphere lies in the region's soft-shadow beam, so
the objects that beam may hold (all of them, not only the first:
:func:`beams.frustum_candidates`, up to :data:`M`) are the only possible
blockers of all of its samples. :func:`classify_regions` returns them as one
row of :class:`CandidateLists` per region; the beam tracer carries the row to
the corner records of the region's samples (and of its sub-regions', whose
bases lie in it), and checks that a sample's first hit is the row's
receiver. A sample without a row (its region's beam invalid, or not on one
face) collects its own by one walk of its whole-light pyramid ``p``–``P′``
(:func:`beams.pyramid_candidates`, through a coarser grid); one with more than
:data:`M` candidates takes the grid path below. Each candidate is then tested
against every cell, in one wavefront per level with a symbolic loop per cell
over its candidate slots (no Python loop over objects or slots):

- *2D, exact*: a convex candidate entirely in front of ``p`` and before ``Q``
  (the plane parallel to ``P`` tangent to the sphere's near side) blocks
  exactly the directions of the cone over the convex hull of its vertices'
  central projections onto ``P`` (:class:`Silhouettes`: gift wrapping, then
  checked against every vertex). The cell is lit for it iff the square and
  the hull are disjoint, dark iff the hull contains the square (both with a
  margin of :data:`SIL_MARGIN`), and a leaf ray is blocked iff its point of
  ``P`` is inside.
- *3D, conservative* (other candidates): dark if it blocks the four edge
  segments of the cell (to the cell's corners on ``Q``: the blocked directions
  of a convex object are convex); lit unless the separating planes of
  :func:`beams._separated` fail (the beam's and the object's planes; the edge
  planes of Fig. 4.d only with ``edge_planes``); leaf rays clipped against it.

*Grid path* (``candidates=False``, the reference; the fallback of crowded
points): the four edge segments traced through the grid, all blocked by one
object → dark; else the cell's pyramid walks the grid (:func:`beams.blocked`):
no object → lit. At the limit every ``K×K`` cell gets the ``J×J`` rays
(traced). Both paths give the same fraction to 1e-3 (tests/test_soft.py).

The paper splits the region's base together with ``P′`` (Fig. 12). Here a
penumbra sample's base is the sample point itself (a pixel corner at
``--subdiv 1``, a sub-pixel centre otherwise), so the sub-beams are pyramids and
only ``P′`` is split; the base is covered by the image subdivision
(``--subdiv``). Within a cell the light is shaded as a point light at the
sphere's centre, the shading model's convention (``E = I cos θ / r²`` times the
visible fraction, DESIGN §2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import drjit as dr
import numpy as np

from . import beams, trace
from .backend import Array3f, Array4f, Bool, Float, UInt32
from .errors import SettingsError
from .shading import _frame
from .trace import NONE

INF_F = float("inf")

#: Light state of a region or record per sphere light: dark, lit, or still to
#: be computed (penumbra at the limit: the fraction of :func:`point_fraction`).
SHADOW, LIT, UNKNOWN = 0, 1, 2
#: Rows of the cell-weight table, uniform in ``sin α`` over [0, SIN_MAX].
WEIGHT_ROWS = 129
SIN_MAX = 0.995
#: Largest ``--light-subdiv``.
MAX_LIGHT_SUBDIV = 64


def validate_light_subdiv(n) -> int:
    """``--light-subdiv``: a power of two from 1 to :data:`MAX_LIGHT_SUBDIV`."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 or n & (n - 1) or \
            n > MAX_LIGHT_SUBDIV:
        raise SettingsError(f"--light-subdiv must be a power of two from 1 to {MAX_LIGHT_SUBDIV}, got {n}")
    return int(n)


# ------------------------------------------------------------ cell weights
@lru_cache(maxsize=8)
def cell_weights(K: int, fine: int = 0) -> list[np.ndarray]:
    """Solid-angle weights of the cells of ``P′`` split into ``2^ℓ × 2^ℓ``, for every level ℓ ≤ log2 K.

    ``P′`` is the square ``[−1, 1]²`` in units of the radius ``R`` of the circle
    the cone of half-angle α cuts from ``P``; a point ``(a, b)`` of ``P`` is the
    direction at angle ``atan(tan α · |(a, b)|)`` from the axis, and the solid
    angle per unit area of ``P`` is ``∝ (1 + tan²α |(a, b)|²)^(−3/2)``. Each
    weight is that density integrated over the cell ∩ the circle (midpoint rule
    on a ``fine × fine`` grid, 16 points per finest cell a side by default),
    normalised to sum 1.

    Returns:
        Per level ℓ, an array ``(WEIGHT_ROWS, 4^ℓ)`` float32; row ``i`` is for
        ``sin α = i / (WEIGHT_ROWS − 1) · SIN_MAX``; cell ``(i, j)`` (column ``i``
        along the frame's first axis) at index ``i + 2^ℓ j``.
    """
    L = int(round(math.log2(K)))
    fine = fine or max(16 * K, 256)
    q = (np.arange(fine) + 0.5) / fine * 2.0 - 1.0
    a, b = np.meshgrid(q, q, indexing="xy")       # a along columns (first axis), b along rows
    r2 = (a * a + b * b).ravel()
    inside = r2 <= 1.0
    s = np.linspace(0.0, SIN_MAX, WEIGHT_ROWS)
    tan2 = (s / np.sqrt(1.0 - s * s)) ** 2
    # Finest cells: index of each fine point.
    f = fine // K
    ci = (np.arange(fine) // f)
    cell = (ci[None, :] + K * ci[:, None]).ravel()
    finest = np.zeros((WEIGHT_ROWS, K * K))
    for row, t2 in enumerate(tan2):
        dens = np.where(inside, (1.0 + t2 * r2) ** -1.5, 0.0)
        finest[row] = np.bincount(cell, dens, K * K)
    finest /= finest.sum(axis=1, keepdims=True)
    out = []
    grid = finest.reshape(WEIGHT_ROWS, K, K)      # [row, j, i]
    for lvl in range(L + 1):
        m = 2 ** lvl
        g = grid.reshape(WEIGHT_ROWS, m, K // m, m, K // m).sum(axis=(2, 4))
        out.append(g.reshape(WEIGHT_ROWS, m * m).astype(np.float32))
    return out


def _weight(table: Float, cells: int, sin_a: Float, cell: UInt32, active: Bool) -> Float:
    """Cell weight at ``sin α``, linear between table rows."""
    x = dr.clip(sin_a, 0.0, SIN_MAX) * ((WEIGHT_ROWS - 1) / SIN_MAX)
    i0 = UInt32(dr.minimum(dr.floor(x), WEIGHT_ROWS - 2))
    f = x - Float(i0)
    w0 = dr.gather(Float, table, i0 * cells + cell, active)
    w1 = dr.gather(Float, table, (i0 + 1) * cells + cell, active)
    return dr.fma(f, w1 - w0, w0)


# ------------------------------------------------------ the point's beam
#: Candidate slots per list (:data:`beams.MAX_CANDIDATES`).
M = beams.MAX_CANDIDATES
#: Finest sub-cells of the leaf rays: ``K · J ≤ MAX_LEAF_SIDE`` (``J`` rays a side per leaf cell).
MAX_LEAF_SIDE = 64


@dataclass
class CandidateLists:
    """Candidate blockers of sphere-light samples: rows of up to :data:`M` object ids (DESIGN §5.6).

    Row ``r`` lists ``count[r]`` objects (``slots[r M : r M + count[r]]``),
    every object but ``receiver[r]`` that may block a segment from a point of
    some region's base to the light. ``count`` is :data:`NONE` for a row with no
    list (invalid beam, more than :data:`M` objects).
    """

    slots: UInt32
    count: UInt32
    receiver: UInt32

    @staticmethod
    def from_beams(count: UInt32, lo4, hi4, receiver: UInt32, valid: Bool) -> "CandidateLists":
        """Rows from :func:`beams.frustum_candidates` (``count > M``: too many, no list)."""
        n = dr.width(count)
        k = dr.arange(UInt32, n * M)
        r = k // M
        q = k - r * M
        slot = UInt32(NONE)
        for i in range(4):
            slot = dr.select(q == i, dr.gather(UInt32, lo4[i], r), slot)
            slot = dr.select(q == i + 4, dr.gather(UInt32, hi4[i], r), slot)
        ok = Bool(valid) & (count <= M)
        out = CandidateLists(slot, dr.select(ok, count, UInt32(NONE)), UInt32(receiver))
        dr.eval(out.slots, out.count, out.receiver)
        return out

    @staticmethod
    def concat(parts: list) -> "CandidateLists":
        """The rows of ``parts`` one after the other (row ids offset by the earlier parts' rows)."""
        if not parts:
            return CandidateLists(UInt32(NONE), UInt32(NONE), UInt32(NONE))
        return CandidateLists(*(UInt32(np.concatenate([np.array(getattr(x, f)) for x in parts]))
                                for f in ("slots", "count", "receiver")))

    @property
    def rows(self) -> int:
        return dr.width(self.count)


class PointBeams:
    """The fraction of :func:`point_fraction` with its constants (grid, tables, counters).

    Args:
        candidates: test a point's cells against its candidate blockers (a list
            from its region's soft-shadow beam, else one collected by walking its
            whole-light pyramid); ``False``: every cell's pyramid walks the grid
            (:func:`beams.blocked`) and every segment is traced through it (the
            reference path; also the fallback of points with more than :data:`M`
            candidates).
        leaf_rays: ``J``: a cell still ambiguous at ``K×K`` is decided by
            ``J×J`` rays through the centres of its sub-cells, each weighted by
            its own solid angle (``J`` is lowered so that ``K J ≤``
            :data:`MAX_LEAF_SIDE`).
    """

    def __init__(self, grid, light_subdiv: int, eps: float, face_normals: bool, tmin: float, ray_grid=None,
                 test_whole_light: bool = True, candidates: bool = True, leaf_rays: int = 4,
                 edge_planes: bool = False, walk_grid=None):
        self.grid, self.K, self.eps, self.face_normals, self.tmin = grid, validate_light_subdiv(light_subdiv), \
            eps, face_normals, tmin
        self.ray_grid = grid if ray_grid is None else ray_grid   # segments and rays (the beams walk ``grid``)
        self.test_whole_light = test_whole_light
        self.candidates = candidates
        self.edge_planes = edge_planes
        # Opaque: the candidate kernels' code does not depend on the scene (one compilation serves all).
        self.eps_o, self.tmin_o = dr.opaque(Float, float(eps)), dr.opaque(Float, float(tmin))
        self.walk_grid = grid if walk_grid is None else walk_grid   # the whole-light pyramids' candidate walks
        self.levels = int(round(math.log2(self.K)))
        self.tables = [Float(t.ravel()) for t in cell_weights(self.K)]
        self.J = max(1, min(int(leaf_rays), 4, MAX_LEAF_SIDE // self.K))   # J² ≤ 16: a bit per ray
        KJ = self.K * self.J
        self.leaf_table = Float(cell_weights(KJ, max(8 * KJ, 256))[-1].ravel())
        self.stats = {"cell_beams": 0, "umbra_segments": 0, "leaf_rays": 0, "points": 0, "leaf_cells": 0,
                      "candidate_cells": 0, "points_region_list": 0, "points_own_list": 0, "points_grid": 0,
                      "point_walks": 0}

    def fraction(self, light, p: Array3f, obj: UInt32, active, lists: tuple | None = None) -> Float:
        """``lists``: ``(CandidateLists, row)`` with a row per point (:data:`NONE`: none)."""
        return point_fraction(self, light, p, obj, active, lists)


def _sphere_length(p: Array3f, d: Array3f, c: Array3f, rho: float) -> Float:
    """Distance along unit ``d`` from ``p`` to the sphere (nearest hit), or to the point nearest ``C`` on a miss."""
    to_c = c - p
    bq = dr.dot(d, to_c)
    disc = bq * bq - (dr.squared_norm(to_c) - rho * rho)
    return dr.select(disc > 0, bq - dr.safe_sqrt(disc), bq)


@dr.syntax
def _cell_vs_candidates(grid, sil, beam, segments, square, slots: UInt32, base: UInt32, pbase: UInt32,
                        count: UInt32, eps: float, face_normals: bool, tmin: float, edge_planes: bool,
                        active: Bool):
    """Per cell ``(dark, blocked)`` against its candidates: one of them blocks all of it; one of them
    may block part of it. A candidate with a silhouette (``sil``, :class:`Silhouettes`) is tested
    in 2D against the cell's ``square`` ``(a0, a1, b0, b1)`` of ``P′`` (exact); one without, in 3D:
    it blocks the four edge ``segments`` ``(o, unit d, length)`` to ``Q`` (dark), it is not
    separated from the cell's pyramid ``beam`` (blocked)."""
    a0, a1, b0, b1 = square
    ac, bc, hw = (a0 + a1) * 0.5, (b0 + b1) * 0.5, (a1 - a0) * 0.5
    dark = Bool(False)                 # One candidate blocks every direction of the cell
    blocked = Bool(False)              # One candidate may block a direction of the cell
    j = UInt32(0)                      # Candidate slot
    while active & (j < count) & ~dark:
        pair = pbase + j
        h = dr.gather(UInt32, sil.hull, pair)
        if h > 0:
            # ---- 2D: the square against the silhouette's hull ----
            box = dr.gather(Array4f, sil.box, pair)
            mu = dr.gather(Float, sil.mu, pair)
            sep = (box.y < a0) | (box.x > a1) | (box.w < b0) | (box.z > b1)
            inside = ~sep
            e = UInt32(0)
            while ~sep & (e < h):
                ln = dr.gather(Array4f, sil.edges, pair * MAX_HULL + e)
                mid = ln.x * ac + ln.y * bc
                reach = (dr.abs(ln.x) + dr.abs(ln.y)) * hw
                sep |= mid - reach > ln.z + mu
                inside &= mid + reach < ln.z - mu
                e += 1
            dark |= inside & ~sep
            blocked |= ~sep
        else:
            # ---- 3D: the edge segments, the cell's pyramid ----
            obj = dr.gather(UInt32, slots, base + j)
            every = Bool(True)
            for o, d, L in segments:
                t_in, t_out, _ = trace.clip(grid, obj, o, d)
                every &= (t_in <= t_out) & (t_out > tmin) & (t_in < L)
            dark |= every
            if ~dark & ~blocked:
                blocked = ~beams._separated(grid, beam, obj, eps, face_normals, Bool(True), edge_planes)
        j += 1
    return dark, blocked


#: Silhouettes (:func:`_silhouettes`): objects of at most ``MAX_SIL_VERTS`` vertices, hulls of at most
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


def _silhouettes(pb: PointBeams, geo, slots: UInt32, count: UInt32) -> Silhouettes:
    """The silhouettes of every point's candidates (see :class:`Silhouettes`): three wavefronts, over
    (pair, vertex) for the projections, over pairs for the hull (gift wrapping) and its check."""
    P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, c, rho = geo
    m = dr.width(P0)
    cnt = dr.select(count == NONE, 0, count)
    base = dr.prefix_sum(cnt)
    k = dr.arange(UInt32, m * M)
    r = k // M
    pair_src = dr.compress(k - r * M < dr.gather(UInt32, cnt, r))     # (point, slot) of each pair, in order
    n_pairs = dr.width(pair_src)
    if n_pairs == 0:
        return Silhouettes(base, dr.zeros(UInt32, 1), dr.zeros(Float, 4 * MAX_HULL), dr.zeros(Array4f, 1),
                           dr.zeros(Float, 1))
    pt = pair_src // M
    obj = dr.gather(UInt32, slots, pair_src)
    k0 = dr.gather(UInt32, pb.grid.first_vertex, obj)
    nv = dr.gather(UInt32, pb.grid.first_vertex, obj + 1) - k0
    # ---- projections of the vertices onto P: (pair, vertex) lanes ----
    V = MAX_SIL_VERTS
    kv = dr.arange(UInt32, n_pairs * V)
    pr = kv // V
    i = kv - pr * V
    live = i < dr.gather(UInt32, nv, pr)
    ptv = dr.gather(UInt32, pt, pr)
    pp, uu, ss, tt, dd, ta, rho = (dr.gather(type(x), x, ptv) for x in (P0, u, s_ax, t_ax, dist, tan_a, rho))
    v = dr.gather(Array3f, pb.grid.vertices, dr.gather(UInt32, k0, pr) + i, live) - pp
    depth = dr.dot(uu, v)
    scale = dr.rcp(depth * ta)
    proj_a = dr.select(live, dr.dot(ss, v) * scale, 0.0)
    proj_b = dr.select(live, dr.dot(tt, v) * scale, 0.0)
    bad = live & ~((depth > 1e-3 * dd) & (depth < dd - rho))
    flat = dr.full(UInt32, 1, n_pairs)
    dr.scatter_reduce(dr.ReduceOp.Min, flat, dr.select(bad, UInt32(0), UInt32(1)), pr)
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


def point_fraction(pb: PointBeams, light, p: Array3f, obj: UInt32, active, lists: tuple | None = None) -> Float:
    """Visible solid-angle fraction of sphere ``light`` from points ``p`` (receiver ``obj`` excluded).

    The recursive four-way split of ``P′`` (Fig. 12), one wavefront per level,
    against each point's candidate blockers where it has at most :data:`M`
    (``lists``: rows of :class:`CandidateLists`, else collected here), through
    the grid otherwise; see the module docstring.
    """
    n = dr.width(p)
    out = dr.zeros(Float, n)
    act = Bool(active) | Bool(False)
    if dr.width(act) < n:
        act = dr.full(Bool, True, n) & act
    sel = dr.compress(act)
    m = dr.width(sel)
    if m == 0:
        return out
    pb.stats["points"] += m
    c, rho = _light_constants(light)
    P0 = dr.gather(Array3f, p, sel)
    O0 = dr.gather(UInt32, dr.zeros(UInt32, n) + obj, sel)
    to_c = c - P0
    dist = dr.maximum(dr.norm(to_c), rho * 1.0001)
    u = to_c / dist
    sin_a = rho / dist
    tan_a = sin_a / dr.safe_sqrt(1.0 - sin_a * sin_a)
    s_ax, t_ax = _frame(u)
    dr.eval(P0, O0, u, sin_a, tan_a, s_ax, t_ax, dist)
    frac = dr.zeros(Float, m)
    # The sphere per point too (gathered with the rest).
    C = dr.zeros(Array3f, m) + c
    R = dr.zeros(Float, m) + rho
    dr.eval(C, R)
    geo = (P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, C, R)
    if pb.candidates:
        slots, count = _point_candidates(pb, geo, sel, lists)
        has = count != NONE
        sil = _silhouettes(pb, geo, slots, count)
        _split(pb, geo, frac, dr.compress(has), (slots, count, sil))
        _split(pb, geo, frac, dr.compress(~has), None)
    else:
        pb.stats["points_grid"] += m
        _split(pb, geo, frac, dr.arange(UInt32, m), None)
    dr.scatter(out, frac, sel)
    return out


def _point_candidates(pb: PointBeams, geo, sel: UInt32, lists):
    """Per point ``(slots, count)``: ``M`` slots a point, from its region's list where it has one
    (same receiver), else collected from its whole-light pyramid ``p``–``P′``; ``count`` is
    :data:`NONE` where more than :data:`M` objects may block (those points walk the grid)."""
    P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, c, rho = geo
    m = dr.width(P0)
    count = dr.full(UInt32, NONE, m)
    slots = dr.full(UInt32, NONE, m * M)
    k = dr.arange(UInt32, m * M)
    r = k // M
    q = k - r * M
    if lists is not None and lists[0].rows:
        table, row = lists
        row = dr.gather(UInt32, row, sel)      # the points' rows (``row`` has one per input point)
        has = row != NONE
        has &= dr.gather(UInt32, table.receiver, row, has) == O0
        cnt = dr.gather(UInt32, table.count, row, has)
        has &= cnt != NONE
        count = dr.select(has, cnt, count)
        rr = dr.gather(UInt32, row, r)
        slots = dr.select(dr.gather(Bool, has, r), dr.gather(UInt32, table.slots, rr * M + q, dr.gather(Bool, has, r)),
                          slots)
        dr.eval(count, slots)
        pb.stats["points_region_list"] += _count(has)
    need = dr.compress(count == NONE)
    nn = dr.width(need)
    if nn:
        # ---- collected: the objects in the pyramid p–P′ (it holds every segment to the sphere) ----
        pp, uu, ss, tt, dd, ta, rr = (dr.gather(type(x), x, need) for x in (P0, u, s_ax, t_ax, dist, tan_a, rho))
        far = dd + rr
        R_P = far * ta
        corners = [pp + uu * far + (ss * a + tt * b) * R_P for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        cnt, lo4, hi4, _tests = beams.pyramid_candidates(pb.walk_grid, pp, corners, uu, dr.dot(uu, pp) + far,
                                                         dr.gather(UInt32, O0, need), pb.eps, pb.face_normals,
                                                         dr.full(Bool, True, nn))
        pb.stats["point_walks"] += nn
        own = CandidateLists.from_beams(cnt, lo4, hi4, dr.gather(UInt32, O0, need), Bool(True))
        dr.scatter(count, own.count, need)
        kk = dr.arange(UInt32, nn * M)
        dr.scatter(slots, own.slots, dr.gather(UInt32, need, kk // M) * M + kk % M)
        dr.eval(count, slots)
        pb.stats["points_own_list"] += _count(own.count != NONE)
    pb.stats["points_grid"] += _count(count == NONE)
    return slots, count


def _split(pb: PointBeams, geo, frac: Float, start: UInt32, cand):
    """The recursive split of ``P′`` for the points ``start``, adding the lit weights to ``frac``.

    ``cand``: ``(slots, count, silhouettes)`` per point (every test against the
    point's candidates, down to the ``K×K`` cells, whose ambiguous ones get the
    leaf rays), or ``None`` (the grid: :func:`beams.blocked`, traced segments;
    every ``K×K`` cell gets the leaf rays).
    """
    P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, c, rho = geo
    # Cells of the current level: (sample, i, j); level 0 is the whole P′.
    smp = UInt32(start)
    ci = dr.zeros(UInt32, dr.width(smp))
    cj = dr.zeros(UInt32, dr.width(smp))
    for lvl in range(pb.levels + 1):
        k = dr.width(smp)
        if k == 0:
            break
        side = 2 ** lvl
        if lvl == pb.levels and cand is None:
            _leaf_rays(pb, geo, frac, smp, ci, cj, side, None)
            break
        skip = lvl == 0 and not pb.test_whole_light
        if cand is not None:
            # ---- against the point's candidates: umbra (one blocks all of the cell), pyramid ----
            slots, count, sil = cand
            w, dark, blocked = _level_cells(pb.grid, sil, geo, pb.tables[lvl], smp, ci, cj, side, slots, count,
                                            pb.eps_o, bool(pb.face_normals), pb.tmin_o, bool(pb.edge_planes))
            live = w > 0
            if skip:
                blocked = Bool(True)
            pb.stats["candidate_cells"] += _count(live)
            test = live & ~dark
        else:
            w, pp, ob, uu, corners, near, cap_d = _cell(geo, pb.tables[lvl], smp, ci, cj, side)
            live = w > 0
            # ---- umbra first (four rays, cheaper than a beam): the edge segments to the
            # cell's corners on Q, all blocked by one object ----
            dark = one_blocker(pb.ray_grid, [(pp, pp + (q - pp) * near) for q in corners], ob, live, pb.tmin)
            pb.stats["umbra_segments"] += 4 * _count(live)
            test = live & ~dark
            if skip:   # split the whole light without testing it: a penumbra sample's is always blocked
                blocked = Bool(True)
            else:
                blocked, _tests, _blk = beams.blocked(pb.grid, pp, corners, uu, cap_d, ob, pb.eps, pb.face_normals,
                                                      test)
                pb.stats["cell_beams"] += _count(test)
        lit = test & ~blocked
        dr.scatter_reduce(dr.ReduceOp.Add, frac, dr.select(lit, w, 0.0), smp, lit)
        split = test & blocked
        dr.eval(frac, split)
        idx = dr.compress(split)
        nk = dr.width(idx)
        if nk == 0:
            break
        if lvl == pb.levels:
            # ---- the K×K cells still ambiguous: the leaf rays ----
            _leaf_rays(pb, geo, frac, dr.gather(UInt32, smp, idx), dr.gather(UInt32, ci, idx),
                       dr.gather(UInt32, cj, idx), side, cand)
            break
        # ---- children of the ambiguous cells ----
        kk = dr.arange(UInt32, 4 * nk)
        r = dr.gather(UInt32, idx, kk // 4)
        qd = kk & 3
        smp = dr.gather(UInt32, smp, r)
        ci = dr.gather(UInt32, ci, r) * 2 + (qd & 1)
        cj = dr.gather(UInt32, cj, r) * 2 + (qd >> 1)
        dr.eval(smp, ci, cj)


def _leaf_rays(pb: PointBeams, geo, frac: Float, smp: UInt32, ci: UInt32, cj: UInt32, side: int, cand):
    """Cells ``(smp, ci, cj)`` of the last level: ``J×J`` rays through the centres of each cell's
    sub-cells, each weighted by its own solid angle (``pb.leaf_table``), the lit ones added to ``frac``.

    Against candidates, one lane per cell tests all its ``J×J`` rays (a bit
    each) against each candidate; through the grid, one lane per ray.
    """
    P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, c, rho = geo
    J = pb.J
    fs = side * J
    k = dr.width(smp)
    pb.stats["leaf_rays"] += k * J * J
    pb.stats["leaf_cells"] += k
    if cand is not None:
        slots, count, sil = cand
        lit = _leaf_cells(pb.grid, sil, geo, pb.leaf_table, smp, ci, cj, fs, J, slots, count, pb.tmin_o)
        dr.scatter_reduce(dr.ReduceOp.Add, frac, lit, smp)
        dr.eval(frac)
        return
    kk = dr.arange(UInt32, k * J * J)
    r = kk // (J * J)
    sub = kk - r * (J * J)
    smp_r = dr.gather(UInt32, smp, r)
    fi = dr.gather(UInt32, ci, r) * J + sub % J
    fj = dr.gather(UInt32, cj, r) * J + sub // J
    pp, ob, uu, ss, tt, dd, ta, cc, rr = (dr.gather(type(x), x, smp_r)
                                          for x in (P0, O0, u, s_ax, t_ax, dist, tan_a, c, rho))
    w = _weight(pb.leaf_table, fs * fs, dr.gather(Float, sin_a, smp_r), fi + fs * fj, Bool(True))
    far = dd + rr
    a = (Float(fi) + 0.5) * (2.0 / fs) - 1.0
    b = (Float(fj) + 0.5) * (2.0 / fs) - 1.0
    target = pp + uu * far + (ss * a + tt * b) * (far * ta)
    d = dr.normalize(target - pp)
    tmax = _sphere_length(pp, d, cc, rr)
    blk = trace.occluded(pb.ray_grid, pp, d, tmax, tmin=pb.tmin, exclude=ob, active=w > 0) != NONE
    dr.scatter_reduce(dr.ReduceOp.Add, frac, dr.select(~blk, w, 0.0), smp_r, (w > 0) & ~blk)
    dr.eval(frac)


def _leaf_cells(grid, sil, geo, table, smp, ci, cj, fs, J, slots, count, tmin):
    """The lit weight of each leaf cell: its ``J×J`` sub-cell rays against its point's candidates
    (:func:`_leaf_vs_candidates`), the free ones' weights summed."""
    P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, c, rho = geo
    pp, uu, ss, tt, dd, ta, cc, rr = (dr.gather(type(x), x, smp) for x in (P0, u, s_ax, t_ax, dist, tan_a, c, rho))
    sa = dr.gather(Float, sin_a, smp)
    fi0, fj0 = ci * J, cj * J
    bits = _leaf_vs_candidates(grid, sil, pp, uu, ss, tt, dd + rr, ta, cc, rr, fi0, fj0, fs, J, slots, smp * M,
                               dr.gather(UInt32, sil.base, smp), dr.gather(UInt32, count, smp), tmin)
    lit = Float(0.0)
    for qj in range(J):
        for qi in range(J):
            q = qi + J * qj
            w = _weight(table, fs * fs, sa, (fi0 + qi) + fs * (fj0 + qj), Bool(True))
            lit += dr.select((bits & (1 << q)) == 0, w, 0.0)
    return lit


@dr.syntax
def _leaf_vs_candidates(grid, sil, pp: Array3f, uu: Array3f, ss: Array3f, tt: Array3f, far: Float, ta: Float,
                        c: Array3f, rho, fi0: UInt32, fj0: UInt32, fs: int, J: int, slots: UInt32, base: UInt32,
                        pbase: UInt32, count: UInt32, tmin: float) -> UInt32:
    """Per leaf cell, a bit per sub-cell ray (``q = qi + J qj``) blocked by one of the candidates:
    inside its silhouette's hull (2D, all ``J×J`` points at once), or clipped in 3D."""
    JJ = J * J
    full = (1 << JJ) - 1
    pts = [((Float(fi0 + qi) + 0.5) * (2.0 / fs) - 1.0, (Float(fj0 + qj) + 0.5) * (2.0 / fs) - 1.0)
           for qj in range(J) for qi in range(J)]
    bits = UInt32(0)                   # Bit q: ray q blocked
    j = UInt32(0)                      # Candidate slot
    while (j < count) & (bits != full):
        pair = pbase + j
        h = dr.gather(UInt32, sil.hull, pair)
        if h > 0:
            # ---- 2D: which of the J×J points of P′ lie in the silhouette's hull ----
            box = dr.gather(Array4f, sil.box, pair)
            inside = UInt32(0)
            for bit, (xa, xb) in enumerate(pts):
                inside |= dr.select((xa >= box.x) & (xa <= box.y) & (xb >= box.z) & (xb <= box.w),
                                    UInt32(1 << bit), UInt32(0))
            e = UInt32(0)
            while (inside != 0) & (e < h):
                ln = dr.gather(Array4f, sil.edges, pair * MAX_HULL + e)
                for bit, (xa, xb) in enumerate(pts):
                    inside &= dr.select(ln.x * xa + ln.y * xb <= ln.z, UInt32(0xFFFFFFFF),
                                        UInt32(0xFFFFFFFF ^ (1 << bit)))
                e += 1
            bits |= inside
        else:
            # ---- 3D: clip each ray against the candidate ----
            obj = dr.gather(UInt32, slots, base + j)
            q = UInt32(0)
            while q < JJ:
                qj = q // J
                qi = q - qj * J
                a = (Float(fi0 + qi) + 0.5) * (2.0 / fs) - 1.0
                b = (Float(fj0 + qj) + 0.5) * (2.0 / fs) - 1.0
                d = dr.normalize(uu * far + (ss * a + tt * b) * (far * ta))
                t_in, t_out, _ = trace.clip(grid, obj, pp, d)
                if (t_in <= t_out) & (t_out > tmin) & (t_in < _sphere_length(pp, d, c, rho)):
                    bits |= UInt32(1) << q
                q += 1
        j += 1
    return bits


def _cell(geo, table: Float, smp: UInt32, ci: UInt32, cj: UInt32, side: int):
    """Cell ``(ci, cj)`` of ``side × side`` for point ``smp``: its weight, the point, its receiver and
    axis, the cell's corners on ``P``, the fraction of the way to ``Q`` (the edge segments to the
    corners on ``Q``) and the cap plane's offset."""
    P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, c, rho = geo
    pp, ob, uu, ss, tt, dd, ta, rho = (dr.gather(type(x), x, smp) for x in (P0, O0, u, s_ax, t_ax, dist, tan_a, rho))
    w = _weight(table, side * side, dr.gather(Float, sin_a, smp), ci + side * cj, Bool(True))
    a0 = Float(ci) * (2.0 / side) - 1.0
    b0 = Float(cj) * (2.0 / side) - 1.0
    a1, b1 = a0 + 2.0 / side, b0 + 2.0 / side
    far = dd + rho
    R_P = far * ta

    def on_P(a, b):
        return pp + uu * far + (ss * a + tt * b) * R_P
    corners = [on_P(a0, b0), on_P(a1, b0), on_P(a1, b1), on_P(a0, b1)]
    return w, pp, ob, uu, corners, (dd - rho) / far, dr.dot(uu, pp) + far


def _level_cells(grid, sil, geo, table, smp, ci, cj, side, slots, count, eps, face_normals, tmin, edge_planes):
    """The cells of one level against their points' candidates: ``(weight, dark, blocked)``
    (:func:`_cell_vs_candidates`).

    Not frozen: ``dr.freeze`` (drjit 1.5) replayed the level-``side`` recording
    for another ``side`` here (wrong weights; measured), and tracing costs
    little beside the kernels."""
    w, pp, ob, uu, corners, near, cap_d = _cell(geo, table, smp, ci, cj, side)
    a0 = Float(ci) * (2.0 / side) - 1.0
    b0 = Float(cj) * (2.0 / side) - 1.0
    square = (a0, a0 + 2.0 / side, b0, b0 + 2.0 / side)
    segs = []
    for q in corners:
        v = (q - pp) * near
        L = dr.norm(v)
        segs.append((pp, v / L, L))
    beam = beams.Beam.pyramid(pp, *corners, uu, cap_d)
    dark, blocked = _cell_vs_candidates(grid, sil, beam, segs, square, slots, smp * M,
                                        dr.gather(UInt32, sil.base, smp), dr.gather(UInt32, count, smp), eps,
                                        face_normals, tmin, edge_planes, w > 0)
    return w, dark, blocked


def one_blocker(grid, segments, exclude: UInt32, active: Bool, tmin: float) -> Bool:
    """Whether every segment ``(a, b)`` of a lane is blocked, all by the same object (not ``exclude``).

    All segments of all lanes are traced in one wavefront (lane × segment) and
    reduced per lane by the smallest and largest blocker id (:data:`NONE` is the
    largest): one blocker iff both agree and are not ``NONE``.
    """
    n = dr.width(active)
    k = len(segments)
    if n == 0:
        return Bool(active)
    act = dr.full(Bool, True, n) & Bool(active)
    sel = dr.compress(act)
    m = dr.width(sel)
    out = dr.zeros(Bool, n)
    if m == 0:
        return out
    lane = dr.arange(UInt32, m * k)
    r = lane // k
    j = lane - r * k
    src = dr.gather(UInt32, sel, r)
    a = dr.zeros(Array3f, m * k)
    b = dr.zeros(Array3f, m * k)
    for i, (pa, pb_) in enumerate(segments):
        pa = dr.zeros(Array3f, n) + pa
        pb_ = dr.zeros(Array3f, n) + pb_
        a = dr.select(j == i, dr.gather(Array3f, pa, src), a)
        b = dr.select(j == i, dr.gather(Array3f, pb_, src), b)
    v = b - a
    L = dr.norm(v)
    ex = dr.gather(UInt32, dr.zeros(UInt32, n) + exclude, src)
    blk = trace.occluded(grid, a, v / L, L, tmin=tmin, exclude=ex)
    lo = dr.full(UInt32, NONE, m)
    hi = dr.zeros(UInt32, m)
    dr.scatter_reduce(dr.ReduceOp.Min, lo, blk, r)
    dr.scatter_reduce(dr.ReduceOp.Max, hi, blk, r)
    dr.scatter(out, (lo == hi) & (hi != NONE), sel)
    dr.eval(out)
    return out


def _light_constants(light):
    """The sphere's centre and radius as opaque values: one compiled kernel serves every light."""
    x, y, z = map(float, light.position)
    return Array3f(dr.opaque(Float, x), dr.opaque(Float, y), dr.opaque(Float, z)), dr.opaque(Float, float(light.radius))


def _count(mask) -> int:
    return int(np.array(dr.count(mask)).ravel()[0]) if dr.width(mask) else 0


def fraction_visibility(pb: PointBeams, base):
    """A :data:`shading.VisibilityFn`: sphere lights by :func:`point_fraction`, point lights by ``base``."""

    def visibility(ctx, k: int, p: Array3f, n: Array3f, obj: UInt32, sample: UInt32, active: Bool) -> Float:
        light = ctx.lights[k]
        if light.type != "sphere":
            return base(ctx, k, p, n, obj, sample, active)
        return pb.fraction(light, p, obj, active)

    return visibility


# ------------------------------------------------ the region's soft-shadow beam
def _tangent_side(p: Array3f, q: Array3f, e: Array3f, c: Array3f, rho: float):
    """Side plane through the edge ``p q``, tangent to the sphere, with the sphere and ``e`` inside.

    In the plane perpendicular to the edge, the outward normal ``n`` has
    ``n · (C − p) = −ρ`` (tangent, sphere inside); of the two such planes the one
    with the quad's interior (toward ``e``) inside bounds the hull of quad and sphere.
    """
    u = dr.normalize(q - p)
    w = c - p
    wp = w - u * dr.dot(w, u)
    h = dr.norm(wp)
    wh = wp / h
    v = dr.cross(u, wh)
    x = rho / h
    sigma = dr.select(dr.dot(v, e - p) > 0, -1.0, 1.0)
    n = wh * (-x) + v * (sigma * dr.safe_sqrt(1.0 - x * x))
    return n, dr.dot(n, p)


def soft_shadow_beam(corners, c: Array3f, rho: float):
    """The soft-shadow beam of quad ABCD and the sphere (``c``, ``rho``) (Figs. 10–11).

    Returns:
        ``dict`` with ``sides`` (four ``(n, d)``, outward), ``top`` (``P``:
        ``(m, d_P)``, outward ``m`` from ``e`` toward the light), ``far`` (``P′``,
        four corners), ``near_section`` (``Q′``: the corners on the plane
        parallel to ``P`` tangent to the sphere's near side) and ``valid``
        (the six planes bound the body with the eight vertices ABCD, ``P′``,
        and ABCD lies before ``Q``).
    """
    A = tuple(corners)
    e = (A[0] + A[1] + A[2] + A[3]) * 0.25   # Fig. 11: the midpoints' parallelogram's centre
    sides = [_tangent_side(A[i], A[(i + 1) % 4], e, c, rho) for i in range(4)]
    m = dr.normalize(c - e)
    d_P = dr.dot(m, c) + rho
    d_Q = d_P - 2.0 * rho
    valid = Bool(True)
    far, near_sec = [], []
    for i in range(4):
        n1, n2 = sides[(i + 3) % 4][0], sides[i][0]        # the two sides meeting at corner i
        line = dr.cross(n1, n2)
        line = dr.select(dr.dot(line, m) < 0, -line, line)
        lm = dr.dot(line, m)
        valid &= lm > 1e-6 * dr.norm(line)
        h = dr.dot(m, A[i])
        valid &= h < d_Q
        far.append(A[i] + line * ((d_P - h) / lm))
        near_sec.append(A[i] + line * ((d_Q - h) / lm))
    # The far corners inside the two sides that do not meet there: then P ∩ (side half-spaces) is P′.
    size = dr.norm(far[2] - far[0]) + dr.norm(far[3] - far[1])
    for i in range(4):
        for j in ((i + 1) % 4, (i + 2) % 4):
            n, d = sides[j]
            valid &= dr.dot(n, far[i]) - d <= 1e-5 * size
    return {"sides": sides, "top": (m, d_P), "far": far, "near_section": near_sec, "valid": valid, "e": e}


def classify_regions(grid, light, corners, n_f: Array3f, d_f: Float, obj: UInt32, active: Bool, eps: float,
                     face_normals: bool, tmin: float, stats: dict):
    """Light state of uniform regions ABCD (on the face ``n_f · x = d_f`` of ``obj``) under a sphere light (§3.2).

    Returns:
        ``(state, ok, lists)``: :data:`LIT`, :data:`SHADOW` or :data:`UNKNOWN`
        per region; whether the region is uniform for this light (lit or dark);
        and per region its candidate blockers (:class:`CandidateLists`, one row
        per region): the objects its soft-shadow beam may hold, the only ones
        that can block a segment from a point of ABCD to the light (no list for
        an invalid beam, a sphere partly behind the face, or more than
        :data:`M` objects).
    """
    c, rho = _light_constants(light)
    active = Bool(active)
    h = dr.dot(n_f, c) - d_f
    behind = active & (h <= -rho)                  # attached shadow: the whole sphere behind the face
    front = active & (h > rho * (1.0 + 1e-4))      # the whole sphere in front (partly: penumbra)
    beam = soft_shadow_beam(corners, c, rho)
    need = front & beam["valid"]
    m, d_P = beam["top"]
    # Every object the beam may hold (not only the first): the region's samples test these alone.
    count, lo4, hi4, tests = beams.frustum_candidates(grid, corners, beam["far"], (n_f, d_f), (m, d_P), obj, eps,
                                                      face_normals, need)
    blocked = need & (count > 0)
    lists = CandidateLists.from_beams(count, lo4, hi4, obj, need)
    stats["beams"] += _count(need)
    stats["object_tests"] += int(np.array(dr.sum(tests)).ravel()[0]) if dr.width(tests) else 0
    lit = need & ~blocked
    # ---- umbra: 32 segments from ABCD to the corners of P′ and Q′, one blocker ----
    cand = need & blocked
    ends = [(a, q) for a in corners for q in (*beam["far"], *beam["near_section"])]
    umbra = one_blocker(grid, ends, obj, cand, tmin)
    stats["umbra_segments"] += 32 * _count(cand)
    dark = behind | umbra
    state = dr.select(lit, UInt32(LIT), dr.select(dark, UInt32(SHADOW), UInt32(UNKNOWN)))
    return state, lit | dark, lists
