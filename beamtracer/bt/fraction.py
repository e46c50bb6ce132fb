"""The received light fraction of a sphere light at a point (paper §3.3, Figs. 12–13; DESIGN §5.6).

One Dr.Jit wavefront per split level (Python loops over levels, never over
samples or cells). The region's soft-shadow beam (§3.2) is in :mod:`.softbeam`,
the silhouettes of candidates on ``P′`` in :mod:`.silhouettes`, the cells'
weights and moments in :mod:`.weights`.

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
Monte Carlo (0.050 at ``K = 8``; 0.012 with the leaf rays).

*Candidate blockers* (DESIGN §5.6): a sample tests the cells only against
the objects its region's soft-shadow beam may hold (a row of
:class:`.softbeam.CandidateLists` carried to its corner records), else the
objects of its own whole-light pyramid ``p``–``P′`` (one walk of a coarser
grid, :func:`.beams.pyramid_candidates`), one wavefront per level with a
symbolic loop per cell over its candidate slots: in 2D and exactly against a
candidate's silhouette on ``P`` (:class:`Silhouettes`) where it lies wholly
between ``p`` and ``Q``, else in 3D and conservatively (four edge segments to
``Q`` for dark, the separating planes of :func:`.beams.separated` for lit, leaf
rays clipped against it). More than :data:`M` candidates, or
``candidates=False`` (the reference): the *grid path*, segments traced and
cell pyramids walked through the grid (:func:`.beams.blocked`); both paths give
the same fraction to 1e-3 (tests/test_soft.py).

The paper splits the region's base together with ``P′`` (Fig. 12). Here a
penumbra sample's base is the sample point itself (a pixel corner at
``--subdiv 1``, a sub-pixel centre otherwise), so the sub-beams are pyramids and
only ``P′`` is split; the base is covered by the image subdivision
(``--subdiv``). Under the ``paper`` model the light within a cell is shaded as
a point light at the sphere's centre (``E = I cos θ / r²`` times the visible
fraction, DESIGN §2).

*The exact model* (DESIGN §2, §5.6; ``PointBeams(exact=True)``): the same
split, each lit cell weighted by its share of the projected solid angle,
``n_l · m̂`` of its cosine moment (:func:`.weights.cell_moments`, exact for a
cell above the receiver's horizon); a cell wholly below the horizon is
dropped, one across it split like an ambiguous cell down to the leaf rays,
each ray weighted by its sub-cell's moment clamped at zero. The sum, times
``π sin²α`` over the unoccluded horizon-clipped irradiance
(:func:`.shading.cap_projected_solid_angle`), is the visible share of the
irradiance that :func:`.shading.direct` multiplies back.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import drjit as dr

from .. import accel, beams, trace
from ..backend import Array3f, Array4f, Bool, Float, UInt32
from ..common import NONE, ExactSum, expand, f32, freeze, n_true
from ..shading import OUTSIDE, orthonormal_frame
from .settings import validate_light_subdiv
from .silhouettes import MAX_HULL, Silhouettes, silhouettes
from .softbeam import M, CandidateLists, LightCone, light_constants, one_blocker
from .weights import (SIN_MAX, WEIGHT_ROWS, Level, cell_cosine, cell_moments, cell_weights,  # noqa: F401 - the tables
                      free_weights, irradiance_share, leaf_cosine, weight)

#: Finest sub-cells of the leaf rays: ``K · J ≤ MAX_LEAF_SIDE`` (``J`` rays a side per leaf cell).
MAX_LEAF_SIDE = 64
#: Most leaf rays a side of a leaf cell: ``J² ≤ 32``, a bit per ray in one ``UInt32``.
MAX_LEAF_RAYS = 5
#: Default ``J`` of each model. ``exact``: 5 (on `pillars` floor points in penumbra at ``K = 8``,
#: against 25 600 stratified samples, the largest gap in the irradiance was 0.0063 of the
#: unoccluded one, 0.0092 with 4); ``paper``: 4, as before the exact model (its images unchanged).
LEAF_RAYS_EXACT, LEAF_RAYS_PAPER = 5, 4


@dataclass
class Candidates:
    """Per point its candidate blockers (``M`` slots a point, ``count`` used) and their silhouettes."""

    slots: UInt32
    count: UInt32
    sil: Silhouettes


class PointBeams:
    """The fraction of :func:`point_fraction` with its constants (grid, tables, counters).

    Args:
        candidates: test a point's cells against its candidate blockers (a list
            from its region's soft-shadow beam, else one collected by walking its
            whole-light pyramid); ``False``: every cell's pyramid walks the grid
            (:func:`.beams.blocked`) and every segment is traced through it (the
            reference path; also the fallback of points with more than :data:`M`
            candidates).
        leaf_rays: ``J``: a cell still ambiguous at ``K×K`` is decided by
            ``J×J`` rays through the centres of its sub-cells, each weighted by
            its own solid angle (``J`` is lowered so that ``K J ≤``
            :data:`MAX_LEAF_SIDE`); default :data:`LEAF_RAYS_EXACT` or
            :data:`LEAF_RAYS_PAPER`.
        exact: the ``exact`` model (DESIGN §2): each lit cell (each leaf ray)
            weighted by its cosine moment (:func:`.weights.cell_moments`) for the
            receiver's normal, cells that cross its horizon split like ambiguous
            ones, and the sum returned as the visible share of the unoccluded,
            horizon-clipped irradiance; else the solid-angle fraction.
    """

    def __init__(self, grid, light_subdiv: int, eps: float, face_normals: bool, tmin, rays=None,
                 test_whole_light: bool = True, candidates: bool = True, leaf_rays: int | None = None,
                 edge_planes: bool = False, walk_grid=None, exact: bool = False):
        self.grid, self.K, self.eps, self.face_normals, self.tmin = grid, validate_light_subdiv(light_subdiv), \
            eps, face_normals, tmin
        # The accelerator of the segments and rays (the beams walk ``grid``): default, the grid itself.
        self.rays = accel.GridAccel(grid) if rays is None else rays
        self.test_whole_light = test_whole_light
        self.candidates = candidates
        self.edge_planes = edge_planes
        # Opaque: the candidate kernels' code does not depend on the scene (one compilation serves all).
        # ``tmin``: a float, or already opaque (``ShadingContext.tmin``).
        self.eps_o, self.tmin_o = f32(eps), tmin if isinstance(tmin, Float) else f32(tmin)
        self.walk_grid = grid if walk_grid is None else walk_grid   # the whole-light pyramids' candidate walks
        self.levels = int(round(math.log2(self.K)))
        leaf_rays = (LEAF_RAYS_EXACT if exact else LEAF_RAYS_PAPER) if leaf_rays is None else leaf_rays
        self.J = max(1, min(int(leaf_rays), MAX_LEAF_RAYS, MAX_LEAF_SIDE // self.K))   # a bit per ray
        self.exact = bool(exact)
        self.stats = {"cell_beams": 0, "umbra_segments": 0, "leaf_rays": 0, "points": 0, "leaf_cells": 0,
                      "candidate_cells": 0, "points_region_list": 0, "points_own_list": 0, "points_grid": 0,
                      "point_walks": 0}

    # The weight tables, built on first use: a scene without sphere lights never needs them (their
    # numpy integration is a cost of its own in a fresh process).
    @functools.cached_property
    def tables(self) -> list:
        """Per split level, the cells' solid-angle weights (:func:`.weights.cell_weights`)."""
        return [Float(t.ravel()) for t in cell_weights(self.K)]

    @functools.cached_property
    def leaf_table(self) -> Float:
        """The weights of the ``K J × K J`` sub-cells of the leaf rays."""
        return Float(cell_weights(self.K * self.J, max(8 * self.K * self.J, 256))[-1].ravel())

    @functools.cached_property
    def moments(self) -> list:
        """Per split level, the cells' cosine moments (the exact model, :func:`.weights.cell_moments`)."""
        return [Float(t.ravel()) for t in cell_moments(self.K)]

    @functools.cached_property
    def leaf_moments(self) -> Float:
        return Float(cell_moments(self.K * self.J, max(8 * self.K * self.J, 256))[-1].ravel())

    def fraction(self, light, p: Array3f, obj: UInt32, active, lists: tuple | None = None,
                 nrm: Array3f | None = None) -> Float:
        """``lists``: ``(CandidateLists, row)`` with a row per point (:data:`NONE`: none); ``nrm``: the
        receivers' normals (the exact model's cosines)."""
        return point_fraction(self, light, p, obj, active, lists, nrm)


def _sphere_length(p: Array3f, d: Array3f, c: Array3f, rho: float) -> Float:
    """Distance along unit ``d`` from ``p`` to the sphere (nearest hit), or to the point nearest ``C`` on a miss."""
    to_c = c - p
    bq = dr.dot(d, to_c)
    disc = bq * bq - (dr.squared_norm(to_c) - rho * rho)
    return dr.select(disc > 0, bq - dr.safe_sqrt(disc), bq)


@dataclass
class SlotView:
    """Per lane (a cell of some point), where its point's candidates are."""

    slots: UInt32       # All points' candidate slots (M a point)
    base: UInt32        # Per lane: its point's first slot (point · M)
    pbase: UInt32       # Per lane: its point's first (point, candidate) pair of the silhouettes
    count: UInt32       # Per lane: its point's candidates


def _slot_view(cand: Candidates, smp: UInt32) -> SlotView:
    return SlotView(cand.slots, smp * M, dr.gather(UInt32, cand.sil.base, smp), dr.gather(UInt32, cand.count, smp))


@dataclass
class CellLanes:
    """Per lane (a cell of some point) what its test against the point's candidates reads (as
    :func:`_cell`, :meth:`.weights.Level.square`, :class:`SlotView`) and whether it is tested."""

    p: Array3f
    corners: tuple      # The cell's four corners on ``P``
    u: Array3f
    cap_d: Float
    near: Float
    square: tuple       # (a0, a1, b0, b1)
    base: UInt32
    pbase: UInt32
    count: UInt32
    active: Bool


@freeze(wavefront=(3,))
def _cells_vs_candidates(grid, sil, slots: UInt32, lanes: CellLanes, eps: Float, tmin: Float, face_normals: bool,
                         edge_planes: bool):
    """:func:`_cell_vs_candidates` of the cells ``lanes``, frozen: tracing its nested symbolic
    loops in Python cost more than running them (``room_soft`` 256², bt 8×8, warm: 0.70 of 1.89 s
    under a profiler), and with the level's side opaque (:class:`.weights.Level`) one recording
    serves every level and call (DESIGN §9)."""
    segs = []
    for q in lanes.corners:
        v = (q - lanes.p) * lanes.near
        L = dr.norm(v)
        segs.append((lanes.p, v / L, L))
    beam = beams.Beam.pyramid(lanes.p, *lanes.corners, lanes.u, lanes.cap_d)
    return _cell_vs_candidates(grid, sil, beam, segs, lanes.square,
                               SlotView(slots, lanes.base, lanes.pbase, lanes.count), lanes.active,
                               eps, tmin, face_normals, edge_planes)


@dr.syntax
def _cell_vs_candidates(grid, sil, beam, segments, square, view: SlotView, active: Bool, eps: Float, tmin: Float,
                        face_normals: bool, edge_planes: bool):
    """Per cell ``(dark, blocked)`` against its candidates: one of them blocks all of it; one of them
    may block part of it. A candidate with a silhouette (``sil``, :class:`Silhouettes`) is tested
    in 2D against the cell's ``square`` ``(a0, a1, b0, b1)`` of ``P′`` (exact); one without, in 3D:
    it blocks the four edge ``segments`` ``(o, unit d, length)`` to ``Q`` (dark), it is not
    separated from the cell's pyramid ``beam`` (blocked)."""
    slots, base, pbase, count = view.slots, view.base, view.pbase, view.count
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
                blocked = ~beams.separated(grid, beam, obj, eps, face_normals, Bool(True), edge_planes)
        j += 1
    return dark, blocked

def point_fraction(pb: PointBeams, light, p: Array3f, obj: UInt32, active, lists: tuple | None = None,
                   nrm: Array3f | None = None) -> Float:
    """Visible solid-angle fraction of sphere ``light`` from points ``p`` (receiver ``obj`` excluded);
    with ``pb.exact``, the visible share of the irradiance of the points of normals ``nrm``.

    The recursive four-way split of ``P′`` (Fig. 12), one wavefront per level,
    against each point's candidate blockers where it has at most :data:`M`
    (``lists``: rows of :class:`CandidateLists`, else collected here), through
    the grid otherwise; see the module docstring.
    """
    if pb.exact and nrm is None:
        raise ValueError("point_fraction: the exact model needs the receivers' normals")
    n = dr.width(p)
    out = dr.zeros(Float, n)
    act = Bool(active) | Bool(False)
    if dr.width(act) < n:
        act = dr.full(Bool, True, n) & act
    sel = dr.compress(act)
    m = dr.width(sel)
    if m == 0:      # an array, not a literal: the kernels reading it are those of a penumbra
        return dr.opaque(Float, 0.0, n)
    pb.stats["points"] += m
    c, rho = light_constants(light)
    P0 = dr.gather(Array3f, p, sel)
    O0 = dr.gather(UInt32, dr.zeros(UInt32, n) + obj, sel)
    to_c = c - P0
    dist = dr.maximum(dr.norm(to_c), rho * OUTSIDE)
    u = to_c / dist
    sin_a = rho / dist
    tan_a = sin_a / dr.safe_sqrt(1.0 - sin_a * sin_a)
    s_ax, t_ax = orthonormal_frame(u)
    dr.eval(P0, O0, u, sin_a, tan_a, s_ax, t_ax, dist)
    frac = ExactSum(Float, m)   # the lit weights: the same sum whatever order the threads add in
    # The sphere per point too (gathered with the rest).
    C = dr.zeros(Array3f, m) + c
    R = dr.zeros(Float, m) + rho
    n_l = dr.zeros(Array3f, m)
    if pb.exact:
        N0 = dr.gather(Array3f, dr.zeros(Array3f, n) + nrm, sel)
        n_l = Array3f(dr.dot(N0, u), dr.dot(N0, s_ax), dr.dot(N0, t_ax))
    dr.eval(C, R, n_l)
    geo = LightCone(P0, O0, u, s_ax, t_ax, dist, sin_a, tan_a, C, R, n_l)
    if pb.candidates:
        slots, count = _point_candidates(pb, geo, sel, lists)
        has = count != NONE
        sil = silhouettes(pb.grid, geo, slots, count)
        _split(pb, geo, frac, dr.compress(has), Candidates(slots, count, sil))
        _split(pb, geo, frac, dr.compress(~has), None)
    else:
        pb.stats["points_grid"] += m
        _split(pb, geo, frac, dr.arange(UInt32, m), None)
    lit = frac.value()
    dr.scatter(out, irradiance_share(lit, n_l.x, sin_a) if pb.exact else lit, sel)
    return out


def _point_candidates(pb: PointBeams, geo, sel: UInt32, lists):
    """Per point ``(slots, count)``: ``M`` slots a point, from its region's list where it has one
    (same receiver), else collected from its whole-light pyramid ``p``–``P′``; ``count`` is
    :data:`NONE` where more than :data:`M` objects may block (those points walk the grid)."""
    O0 = geo.receiver
    m = dr.width(geo.p)
    count = dr.full(UInt32, NONE, m)
    slots = dr.full(UInt32, NONE, m * M)
    lanes = expand(m, M)                       # (point, slot) lanes
    r, q = lanes.r, lanes.q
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
        pb.stats["points_region_list"] += n_true(has)
    need = dr.compress(count == NONE)
    nn = dr.width(need)
    if nn:
        # ---- collected: the objects in the pyramid p–P′ (it holds every segment to the sphere) ----
        g = geo.gather(need)
        pp, uu = g.p, g.u
        far = g.dist + g.rho
        R_P = far * g.tan_a
        corners = [pp + uu * far + (g.s * a + g.t * b) * R_P for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        cnt, lo4, hi4, _tests = beams.pyramid_candidates(pb.walk_grid, pp, corners, uu, dr.dot(uu, pp) + far,
                                                         dr.gather(UInt32, O0, need), pb.eps, pb.face_normals,
                                                         dr.full(Bool, True, nn))
        pb.stats["point_walks"] += nn
        own = CandidateLists.from_beams(cnt, lo4, hi4, dr.gather(UInt32, O0, need), Bool(True))
        dr.scatter(count, own.count, need)
        lanes = expand(nn, M)
        dr.scatter(slots, own.slots, dr.gather(UInt32, need, lanes.r) * M + lanes.q)
        dr.eval(count, slots)
        pb.stats["points_own_list"] += n_true(own.count != NONE)
    pb.stats["points_grid"] += n_true(count == NONE)
    return slots, count


def _split(pb: PointBeams, geo, frac: ExactSum, start: UInt32, cand):
    """The recursive split of ``P′`` for the points ``start``, adding the lit weights to ``frac``.

    ``cand``: the points' :class:`Candidates` (every test against the
    point's candidates, down to the ``K×K`` cells, whose ambiguous ones get the
    leaf rays), or ``None`` (the grid: :func:`.beams.blocked`, traced segments;
    every ``K×K`` cell gets the leaf rays).
    """
    # Cells of the current level: (sample, i, j); level 0 is the whole P′.
    smp = UInt32(start)
    ci = dr.zeros(UInt32, dr.width(smp))
    cj = dr.zeros(UInt32, dr.width(smp))
    for lvl in range(pb.levels + 1):
        k = dr.width(smp)
        if k == 0:
            break
        side = 2 ** lvl
        level = Level(side)
        if lvl == pb.levels and cand is None:
            _leaf_rays(pb, geo, frac, smp, ci, cj, side, None)
            break
        skip = lvl == 0 and not pb.test_whole_light
        if cand is not None:
            # ---- against the point's candidates: umbra (one blocks all of the cell), pyramid ----
            w, dark, blocked = _level_cells(pb, geo, cand, pb.tables[lvl], smp, ci, cj, level)
            live = w > 0
            if skip:
                blocked = Bool(True)
            pb.stats["candidate_cells"] += n_true(live)
            test = live & ~dark
        else:
            w, pp, ob, uu, corners, near, cap_d = _cell(geo, pb.tables[lvl], smp, ci, cj, level)
            live = w > 0
            # ---- umbra first (four rays, cheaper than a beam): the edge segments to the
            # cell's corners on Q, all blocked by one object ----
            dark = one_blocker(pb.rays, [(pp, pp + (q - pp) * near) for q in corners], ob, live, pb.tmin_o)
            pb.stats["umbra_segments"] += 4 * n_true(live)
            test = live & ~dark
            if skip:   # split the whole light without testing it: a penumbra sample's is always blocked
                blocked = Bool(True)
            else:
                blocked, _tests, _blk = beams.blocked(pb.grid, pp, corners, uu, cap_d, ob, pb.eps, pb.face_normals,
                                                      test)
                pb.stats["cell_beams"] += n_true(test)
        if pb.exact:
            # ---- exact: the cell's cosine moment; below the horizon no light, across it split ----
            g = geo.gather(smp)
            w, above, below = cell_cosine(pb.moments[lvl], level, g.sin_a, g.tan_a, g.n_l, ci, cj)
            test &= ~below
            blocked |= ~above
        lit = test & ~blocked
        frac.add(w, smp, lit)
        split = test & blocked
        dr.eval(*frac.parts, split)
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
        lanes = expand(nk, 4)                  # (cell, quadrant) lanes
        r = dr.gather(UInt32, idx, lanes.r)
        qd = lanes.q
        smp = dr.gather(UInt32, smp, r)
        ci = dr.gather(UInt32, ci, r) * 2 + (qd & 1)
        cj = dr.gather(UInt32, cj, r) * 2 + (qd >> 1)
        dr.eval(smp, ci, cj)


def _leaf_rays(pb: PointBeams, geo, frac: ExactSum, smp: UInt32, ci: UInt32, cj: UInt32, side: int, cand):
    """Cells ``(smp, ci, cj)`` of the last level: ``J×J`` rays through the centres of each cell's
    sub-cells, each weighted by its own solid angle (``pb.leaf_table``), the lit ones added to ``frac``.

    Against candidates, one lane per cell tests all its ``J×J`` rays (a bit
    each) against each candidate; through the grid, one lane per ray.
    """
    J = pb.J
    fs = side * J
    k = dr.width(smp)
    pb.stats["leaf_rays"] += k * J * J
    pb.stats["leaf_cells"] += k
    if cand is not None:
        lit = _leaf_cells(pb, geo, cand, smp, ci, cj, fs)
        frac.add(lit, smp)
        frac.eval()
        return
    lanes = expand(k, J * J)                   # (cell, sub-cell ray) lanes
    r, sub = lanes.r, lanes.q
    smp_r = dr.gather(UInt32, smp, r)
    fi = dr.gather(UInt32, ci, r) * J + sub % J
    fj = dr.gather(UInt32, cj, r) * J + sub // J
    g = geo.gather(smp_r)
    pp = g.p
    w = weight(pb.leaf_table, fs * fs, g.sin_a, fi + fs * fj, Bool(True))
    if pb.exact:   # each ray by its sub-cell's cosine moment (none below the horizon)
        w = leaf_cosine(pb.leaf_moments, fs * fs, g.sin_a, fi + fs * fj, g.n_l, w)
    far = g.dist + g.rho
    a = (Float(fi) + 0.5) * (2.0 / fs) - 1.0
    b = (Float(fj) + 0.5) * (2.0 / fs) - 1.0
    target = pp + g.u * far + (g.s * a + g.t * b) * (far * g.tan_a)
    d = dr.normalize(target - pp)
    tmax = _sphere_length(pp, d, g.c, g.rho)
    blk = pb.rays.blocked(pp, d, tmax, tmin=pb.tmin_o, exclude=g.receiver, active=w > 0)
    frac.add(w, smp_r, (w > 0) & ~blk)
    frac.eval()


def _leaf_cells(pb: PointBeams, geo: LightCone, cand: Candidates, smp, ci, cj, fs: int):
    """The lit weight of each leaf cell: its ``J×J`` sub-cell rays against its point's candidates
    (:func:`_leaf_vs_candidates`), the free ones' weights summed."""
    J, table, sil = pb.J, pb.leaf_table, cand.sil
    g = geo.gather(smp)
    sa = g.sin_a
    fi0, fj0 = ci * J, cj * J
    bits = _leaf_vs_candidates(pb, sil, g, fi0, fj0, fs, _slot_view(cand, smp))
    return free_weights(table, pb.leaf_moments if pb.exact else None, J, fs, sa, g.n_l, fi0, fj0, bits)


@dr.syntax
def _leaf_vs_candidates(pb: "PointBeams", sil, g: LightCone, fi0: UInt32, fj0: UInt32, fs: int,
                        view: SlotView) -> UInt32:
    """Per leaf cell (its point's cone ``g``), a bit per sub-cell ray (``q = qi + J qj``) blocked by
    one of the candidates: inside its silhouette's hull (2D, all ``J×J`` points at once), or clipped
    in 3D."""
    grid, J, tmin = pb.grid, pb.J, pb.tmin_o
    slots, base, pbase, count = view.slots, view.base, view.pbase, view.count
    pp, uu, ss, tt, ta, c, rho = g.p, g.u, g.s, g.t, g.tan_a, g.c, g.rho
    far = g.dist + g.rho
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


def _cell(geo, table: Float, smp: UInt32, ci: UInt32, cj: UInt32, level: Level):
    """Cell ``(ci, cj)`` of ``level`` for point ``smp``: its weight, the point, its receiver and
    axis, the cell's corners on ``P``, the fraction of the way to ``Q`` (the edge segments to the
    corners on ``Q``) and the cap plane's offset."""
    g = geo.gather(smp)
    pp, ob, uu, ss, tt, dd, ta, rho = g.p, g.receiver, g.u, g.s, g.t, g.dist, g.tan_a, g.rho
    w = weight(table, level.cells, g.sin_a, level.index(ci, cj), Bool(True))
    a0, a1, b0, b1 = level.square(ci, cj)
    far = dd + rho
    R_P = far * ta

    def on_P(a, b):
        return pp + uu * far + (ss * a + tt * b) * R_P
    corners = [on_P(a0, b0), on_P(a1, b0), on_P(a1, b1), on_P(a0, b1)]
    return w, pp, ob, uu, corners, (dd - rho) / far, dr.dot(uu, pp) + far


def _level_cells(pb: PointBeams, geo: LightCone, cand: Candidates, table, smp, ci, cj, level: Level):
    """The cells of one level against their points' candidates: ``(weight, dark, blocked)``
    (:func:`_cells_vs_candidates`). The weights stay outside the frozen test: a level's table
    has a width of its own."""
    w, pp, ob, uu, corners, near, cap_d = _cell(geo, table, smp, ci, cj, level)
    view = _slot_view(cand, smp)
    lanes = CellLanes(pp, tuple(corners), uu, cap_d, near, level.square(ci, cj), view.base, view.pbase, view.count,
                      w > 0)
    dark, blocked = _cells_vs_candidates(pb.grid, cand.sil, view.slots, lanes, pb.eps_o, pb.tmin_o,
                                         bool(pb.face_normals), bool(pb.edge_planes))
    return w, dark, blocked

def fraction_visibility(pb: PointBeams, base, polygon=None):
    """A :data:`shading.VisibilityFn`: sphere lights by :func:`point_fraction`, polygon lights by
    ``polygon`` (:class:`.polylight.PolygonVisibility`; default ``base``), point lights by ``base``."""

    def visibility(ctx, k: int, p: Array3f, n: Array3f, obj: UInt32, sample: UInt32, active: Bool) -> Float:
        light = ctx.lights[k]
        if light.type == "polygon" and polygon is not None:
            return polygon(ctx, k, p, n, obj, sample, active)
        if light.type != "sphere":
            return base(ctx, k, p, n, obj, sample, active)
        return pb.fraction(light, p, obj, active, nrm=n)

    return visibility
