"""Beams as bounding volumes: is any object inside a beam? (paper §2.1.1, §2.1.2, §3; Figs. 3–4; DESIGN §5.2)

A beam is a convex body between a near quad and a far quad. The paper's
vision and shadow beams are pyramids with apex ``E`` (the eye, a light, a
virtual eye) over a planar quad ``ABCD`` (where the four edge rays meet a
face, or the virtual background plane); reflection, refraction and
soft-shadow beams start at a face quad instead (:meth:`Beam.frustum`). This
module answers, one Dr.Jit lane per beam, whether any object other than the
excluded ones may intersect it:

1. **Voxels** (Fig. 3): the beam is walked in slabs perpendicular to the
   major axis of its central direction; each slab is bounded by the box of
   the beam's cross-sections at its two faces (the intersections of the
   beam's edges with the slab planes, and the vertices inside the slab). A
   convex body lies in the hull of those points, so no voxel it touches is
   missed.
2. **Objects** listed in those voxels are tested by separating planes: the
   paper's (Fig. 4) the near plane (for a pyramid the apex plane, normal
   along the beam axis), the far cap, the four side planes, and the planes
   that contain a lateral beam edge ``e`` with normal ``e × E`` for each edge
   direction ``E`` of the polyhedron; with ``face_normals`` also the
   polyhedron's own face planes. The beam's own planes are tried first
   against the object's bounding sphere (one dot product each), then against
   its vertices. Each plane is exact for itself, so any subset is
   conservative: a missed separation costs a needless split, never quality.

.. note::
   A separation must clear a margin ``eps`` (about 1e-6 of the scene size):
   float32 round-off can then only make the test say "intersects".
"""

from __future__ import annotations

import drjit as dr

from .backend import Array2u, Array3f, Array3i, Array4f, Array4u, Bool, Float, Int32, UInt32
from .common import NONE, as_opaque, distinct, free_width, frozen, widths
from .grid import Grid

INF = float("inf")


def _sel3(v: Array3f, a: Int32) -> Float:
    return dr.select(a == 0, v.x, dr.select(a == 1, v.y, v.z))


def _oriented(n: Array3f, d: Float, inner: Array3f) -> tuple[Array3f, Float]:
    """The plane ``n · x = d`` with its normal turned away from the point ``inner``."""
    flip = dr.dot(n, inner) - d > 0
    return dr.select(flip, -n, n), dr.select(flip, -d, d)


class Beam:
    """A beam: the convex body between a near quad and a far quad (outward planes, vertices, edges).

    Corners run in the same order (A, B, C, D) on both quads, and side ``i``
    (through near edge ``i → i+1`` and far edge ``i → i+1``) must be planar:
    that holds for every beam the tracer builds, whose far corners are where
    adjacent side planes meet the far cap. :meth:`pyramid` is the special case
    of the paper's vision and shadow beams (all four near corners at the
    apex); :meth:`frustum` is the general one (a reflection beam from the
    mirror face, a refracted pseudo semi-pyramid, a soft-shadow beam between a
    receiver quad and the light's tangent plane).

    Each side plane's offset is the largest over its four corners, so round-off
    in a caller's corners can only make the beam larger: conservative.
    """

    def __init__(self, near, far, near_plane, far_plane, apex: Array3f | None = None):
        self.apex = apex                    # set for a pyramid (Python-level: selects the code path)
        self.near, self.far = tuple(near), tuple(far)
        self.corners = self.far
        near_c = (near[0] + near[1] + near[2] + near[3]) * 0.25
        far_c = (far[0] + far[1] + far[2] + far[3]) * 0.25
        inner = (near_c + far_c) * 0.5
        self.axis = dr.normalize(far_c - near_c)
        planes = [_oriented(*near_plane, inner), _oriented(*far_plane, inner)]
        for i in range(4):
            p, q, p2, q2 = near[i], near[(i + 1) % 4], far[i], far[(i + 1) % 4]
            # The diagonals of the planar side p q q2 p2: non-zero even where p = q (an apex).
            n = dr.normalize(dr.cross(q2 - p, p2 - q))
            n, _ = _oriented(n, dr.dot(n, p), inner)
            d = dr.maximum(dr.maximum(dr.dot(n, p), dr.dot(n, q)), dr.maximum(dr.dot(n, p2), dr.dot(n, q2)))
            planes.append((n, d))
        self.planes = planes
        ring = [(far[i], far[(i + 1) % 4]) for i in range(4)]
        self.lateral = [(near[i], far[i]) for i in range(4)]
        if apex is not None:
            self.verts = (apex, *far)
            self.edges = [*self.lateral, *ring]
        else:
            self.verts = (*near, *far)
            self.edges = [*self.lateral, *ring, *[(near[i], near[(i + 1) % 4]) for i in range(4)]]

    @classmethod
    def pyramid(cls, apex: Array3f, A: Array3f, B: Array3f, C: Array3f, D: Array3f,
                cap_n: Array3f, cap_d: Float) -> "Beam":
        """The pyramid apex–ABCD truncated at the cap plane (through ABCD): the apex
        plane has its normal along the beam axis."""
        axis = dr.normalize((A + B + C + D) * 0.25 - apex)
        return cls((apex,) * 4, (A, B, C, D), (-axis, -dr.dot(axis, apex)), (cap_n, cap_d), apex=apex)

    @classmethod
    def frustum(cls, near, far, near_plane, far_plane) -> "Beam":
        """The beam between the near quad (on ``near_plane``) and the far quad (on ``far_plane``)."""
        return cls(near, far, near_plane, far_plane)


@dr.syntax
def separated(grid: Grid, beam: Beam, obj: UInt32, eps: float, face_normals: bool, active: Bool,
               edge_planes: bool = True) -> Bool:
    """Whether one of the separating planes proves object ``obj`` outside the beam (``edge_planes``:
    also the planes through a lateral edge, Fig. 4.d)."""
    # ---- bounding sphere against the beam's planes: a cheap first try ----
    sphere = dr.gather(Array4f, grid.spheres, obj, active)
    centre = Array3f(sphere.x, sphere.y, sphere.z)
    sep = Bool(False)
    for n_b, d_b in beam.planes:
        sep |= dr.dot(n_b, centre) - d_b > sphere.w + eps
    # ---- the beam's planes: the whole polyhedron outside one of them ----
    if ~sep:
        k = dr.gather(UInt32, grid.first_vertex, obj, active)
        k_end = dr.gather(UInt32, grid.first_vertex, obj + 1, active)
        m0, m1, m2, m3, m4, m5 = (Float(INF) for _ in range(6))
        while active & (k < k_end):
            v = dr.gather(Array3f, grid.vertices, k)
            m0 = dr.minimum(m0, dr.dot(beam.planes[0][0], v))
            m1 = dr.minimum(m1, dr.dot(beam.planes[1][0], v))
            m2 = dr.minimum(m2, dr.dot(beam.planes[2][0], v))
            m3 = dr.minimum(m3, dr.dot(beam.planes[3][0], v))
            m4 = dr.minimum(m4, dr.dot(beam.planes[4][0], v))
            m5 = dr.minimum(m5, dr.dot(beam.planes[5][0], v))
            k += 1
        for m, (_, d) in zip((m0, m1, m2, m3, m4, m5), beam.planes):
            sep |= m - d > eps
    # ---- the polyhedron's own face planes: the whole beam outside one of them ----
    if face_normals & ~sep:
        j = dr.gather(UInt32, grid.first_plane, obj, active)
        j_end = dr.gather(UInt32, grid.first_plane, obj + 1, active)
        while active & (j < j_end) & ~sep:
            plane = dr.gather(Array4f, grid.planes, j)
            n = Array3f(plane.x, plane.y, plane.z)
            lo = Float(INF)
            for v in beam.verts:
                lo = dr.minimum(lo, dr.dot(n, v))
            sep |= lo - plane.w > eps
            j += 1
    # ---- planes through a lateral beam edge e with normal e × E (Fig. 4.d) ----
    if edge_planes & ~sep:
        q = dr.gather(UInt32, grid.first_edge_dir, obj, active)
        q_end = dr.gather(UInt32, grid.first_edge_dir, obj + 1, active)
        while active & (q < q_end) & ~sep:
            E = dr.gather(Array3f, grid.edge_dirs, q)
            for p, c in beam.lateral:
                axis = dr.cross(c - p, E)
                ln = dr.norm(axis)
                axis = axis / dr.maximum(ln, 1e-30)
                b_lo, b_hi = Float(INF), Float(-INF)
                for v in beam.verts:
                    x = dr.dot(axis, v)
                    b_lo = dr.minimum(b_lo, x)
                    b_hi = dr.maximum(b_hi, x)
                o_lo, o_hi = _project(grid, obj, axis, active)
                sep |= (ln > 1e-12) & ((o_lo - b_hi > eps) | (b_lo - o_hi > eps))
            q += 1
    return sep


@dr.syntax
def _project(grid: Grid, obj: UInt32, axis: Array3f, active: Bool) -> tuple[Float, Float]:
    k = dr.gather(UInt32, grid.first_vertex, obj, active)
    k_end = dr.gather(UInt32, grid.first_vertex, obj + 1, active)
    lo, hi = Float(INF), Float(-INF)
    while active & (k < k_end):
        x = dr.dot(axis, dr.gather(Array3f, grid.vertices, k))
        lo = dr.minimum(lo, x)
        hi = dr.maximum(hi, x)
        k += 1
    return lo, hi


def _lateral_box(lateral, s0: Float, s1: Float):
    """Box in (b, c) of the four lateral edges (clamped to their ends) between planes a = s0, s1."""
    b_lo, b_hi, c_lo, c_hi = Float(INF), Float(-INF), Float(INF), Float(-INF)
    for (pa, pb, pc), (qa, qb, qc) in lateral:
        inv = dr.rcp(qa - pa)
        for s in (s0, s1):
            t = dr.clip((s - pa) * inv, 0.0, 1.0)
            xb = dr.fma(t, qb - pb, pb)
            xc = dr.fma(t, qc - pc, pc)
            b_lo, b_hi = dr.minimum(b_lo, xb), dr.maximum(b_hi, xb)
            c_lo, c_hi = dr.minimum(c_lo, xc), dr.maximum(c_hi, xc)
    return b_lo, b_hi, c_lo, c_hi


def _full_box(vabc, edges, s0: Float, s1: Float):
    """Box in (b, c) of the pyramid between planes a = s0 and a = s1: its
    vertices inside the slab and its eight edges' crossings of both planes."""
    b_lo, b_hi, c_lo, c_hi = Float(INF), Float(-INF), Float(INF), Float(-INF)
    for x, vb, vc in vabc:
        inside = (x >= s0) & (x <= s1)
        b_lo = dr.select(inside, dr.minimum(b_lo, vb), b_lo)
        b_hi = dr.select(inside, dr.maximum(b_hi, vb), b_hi)
        c_lo = dr.select(inside, dr.minimum(c_lo, vc), c_lo)
        c_hi = dr.select(inside, dr.maximum(c_hi, vc), c_hi)
    for (pa, pb, pc), (qa, qb, qc) in edges:
        den = qa - pa
        inv = dr.rcp(den)
        for s in (s0, s1):
            t = (s - pa) * inv
            cross = (den != 0) & (t >= 0) & (t <= 1)
            xb = dr.fma(t, qb - pb, pb)
            xc = dr.fma(t, qc - pc, pc)
            b_lo = dr.select(cross, dr.minimum(b_lo, xb), b_lo)
            b_hi = dr.select(cross, dr.maximum(b_hi, xb), b_hi)
            c_lo = dr.select(cross, dr.minimum(c_lo, xc), c_lo)
            c_hi = dr.select(cross, dr.maximum(c_hi, xc), c_hi)
    return b_lo, b_hi, c_lo, c_hi


def _seen_by(grid: Grid, obj: UInt32, exclude: UInt32) -> Bool:
    """Whether a beam leaving ``exclude`` tests ``obj``: always, but under
    ``BTSettings.mesh_blind_for_testing`` (``grid.blind``), which skips the other pieces of the
    receiver's mesh, the rule a non-convex mesh needs (DESIGN §3.1) removed, to show the tests catch it."""
    if grid.blind is None:
        return Bool(True)
    own = exclude != NONE
    return ~own | (dr.gather(UInt32, grid.blind, obj) != dr.gather(UInt32, grid.blind, exclude, own))


def _put4(a: Array4u, i: UInt32, v: UInt32) -> Array4u:
    """``a`` with slot ``i`` (per lane) set to ``v``."""
    return Array4u(*(dr.select(i == q, v, a[q]) for q in range(4)))


class _SlabWalk:
    """The voxels of one slab's box and the objects they list (loop constants held here)."""

    def __init__(self, grid, wk: "_Walk", beam, exclude, exclude2, eps, face_normals, edge_planes: bool = False):
        self.grid, self.beam, self.eps, self.face_normals = grid, beam, eps, face_normals
        self.exclude, self.exclude2, self.edge_planes = exclude, exclude2, edge_planes
        # The walk's strides and the cross-section's grid axes (b, c), from the beam's major axis a.
        self.st_a, self.st_b, self.st_c = wk.st_a, wk.st_b, wk.st_c
        self.lo_b, self.lo_c, self.cell_b, self.cell_c, self.res_b, self.res_c = \
            wk.lo_b, wk.lo_c, wk.cell_b, wk.cell_c, wk.res_b, wk.res_c

    def cells(self, b_lo: Float, b_hi: Float, c_lo: Float, c_hi: Float):
        """The voxel index ranges ``[u0, u1] × [w0, w1]`` of a slab's cross-section box (clamped to the grid)."""
        def index(x, lo, cell, res):
            return Int32(dr.clip(dr.floor((x - lo) / cell), 0, Float(res - 1)))
        return (index(b_lo, self.lo_b, self.cell_b, self.res_b), index(b_hi, self.lo_b, self.cell_b, self.res_b),
                index(c_lo, self.lo_c, self.cell_c, self.res_c), index(c_hi, self.lo_c, self.cell_c, self.res_c))

    @dr.syntax
    def slab(self, k: Int32, b_lo: Float, b_hi: Float, c_lo: Float, c_hi: Float, blocked: Bool, tests: UInt32,
             blocker: UInt32, seen: Array4u, slot: UInt32):
        """One slab of :func:`beam_blocked`. ``seen``: the last four objects proved outside the
        beam (its separating planes hold for the whole beam, not the slab), skipped when met
        again in a later voxel or slab; ``slot``: the next one to replace."""
        grid, beam, exclude, exclude2 = self.grid, self.beam, self.exclude, self.exclude2
        u0, u1, w0, w1 = self.cells(b_lo, b_hi, c_lo, c_hi)
        u = Int32(u0)
        while (u <= u1) & ~blocked & (b_lo <= b_hi):
            w = Int32(w0)
            while (w <= w1) & ~blocked:
                vox = UInt32(k * self.st_a + u * self.st_b + w * self.st_c)
                rng = dr.gather(Array2u, grid.ranges, vox)
                i, end = UInt32(rng.x), UInt32(rng.y)
                while (i < end) & ~blocked:
                    obj = dr.gather(UInt32, grid.indices, i)
                    if (obj != exclude) & (obj != exclude2) & ~dr.any(seen == obj) & _seen_by(grid, obj, exclude):
                        tests += 1
                        blocked = ~separated(grid, beam, obj, self.eps, self.face_normals, Bool(True))
                        blocker = dr.select(blocked, obj, blocker)
                        seen = _put4(seen, slot, obj)
                        slot = (slot + 1) & 3
                    i += 1
                w += 1
            u += 1
        return blocked, tests, blocker, seen, slot


def _permuted(beam: Beam, a: Int32, b: Int32, c: Int32):
    """The beam's vertices, edges and lateral edges in (a, b, c) coordinates (loop invariants)."""
    vabc = [(_sel3(v, a), _sel3(v, b), _sel3(v, c)) for v in beam.verts]
    index = {id(v): i for i, v in enumerate(beam.verts)}
    edges = [(vabc[index[id(p)]], vabc[index[id(q)]]) for p, q in beam.edges]
    lateral = [(vabc[index[id(p)]], vabc[index[id(q)]]) for p, q in beam.lateral]
    return vabc, edges, lateral


def _a_range(vabc, first: int, last: int):
    lo = hi = vabc[first][0]
    for x, _, _ in vabc[first + 1:last]:
        lo = dr.minimum(lo, x)
        hi = dr.maximum(hi, x)
    return lo, hi


class _Walk:
    """Set-up of the slab walk of one beam through the grid (loop invariants; :func:`beam_blocked`)."""

    def __init__(self, grid: Grid, beam: Beam):
        lo_g, cell, res = grid.lo_v, grid.cell_v, grid.res_v
        # Major axis of the beam direction, and the two others.
        ax = dr.abs(beam.axis)
        a = Int32(dr.select((ax.x >= ax.y) & (ax.x >= ax.z), 0, dr.select(ax.y >= ax.z, 1, 2)))
        b = (a + 1) % 3
        c = (a + 2) % 3
        res_a, self.res_b, self.res_c = (Int32(_sel3(Array3f(res), k)) for k in (a, b, c))
        self.lo_a, self.lo_b, self.lo_c = (_sel3(lo_g, k) for k in (a, b, c))
        self.cell_a, self.cell_b, self.cell_c = (_sel3(cell, k) for k in (a, b, c))
        stride = Array3i(1, res.x, res.x * res.y)
        self.st_a, self.st_b, self.st_c = (Int32(_sel3(Array3f(stride), k)) for k in (a, b, c))
        self.a, self.b, self.c = a, b, c

        self.vabc, self.edges, self.lateral = _permuted(beam, a, b, c)
        self.min_a, self.max_a = _a_range(self.vabc, 0, len(self.vabc))
        self.k0 = Int32(dr.clip(dr.floor((self.min_a - self.lo_a) / self.cell_a), 0, Float(res_a - 1)))
        self.k1 = Int32(dr.clip(dr.floor((self.max_a - self.lo_a) / self.cell_a), 0, Float(res_a - 1)))

        # Slabs that neither cap crosses are bounded by the four lateral edges
        # alone (clamped at an apex): a cheap box, linear in the slab's position.
        # Only the few slabs a cap crosses need every edge and vertex.
        n_near = 1 if beam.apex is not None else 4
        self.near_lo, self.near_hi = _a_range(self.vabc, 0, n_near)
        self.cap_lo, self.cap_hi = _a_range(self.vabc, n_near, len(self.vabc))
        if beam.apex is not None:  # the clamped lateral edges already hold the apex
            self.near_lo, self.near_hi = Float(INF), Float(-INF)

    @dr.syntax
    def box(self, k: Int32):
        """The slab ``k``'s box in (b, c)."""
        s0 = dr.maximum(self.lo_a + Float(k) * self.cell_a, self.min_a)
        s1 = dr.minimum(self.lo_a + Float(k + 1) * self.cell_a, self.max_a)
        cheap = ((s1 < self.cap_lo) | (s0 > self.cap_hi)) & ((s1 < self.near_lo) | (s0 > self.near_hi))
        if cheap:
            b_lo, b_hi, c_lo, c_hi = _lateral_box(self.lateral, s0, s1)
        else:
            b_lo, b_hi, c_lo, c_hi = _full_box(self.vabc, self.edges, s0, s1)
        return b_lo, b_hi, c_lo, c_hi


@dr.syntax
def beam_blocked(grid: Grid, beam: Beam, exclude: UInt32, eps: float, face_normals: bool = True,
                 active: Bool = True, exclude2: UInt32 = NONE) -> tuple[Bool, UInt32, UInt32]:
    """Whether any object but ``exclude`` (and ``exclude2``) may intersect the beam (one lane per beam).

    Returns:
        ``(blocked, tests, blocker)``: ``blocked`` is conservative (true
        whenever an object intersects; sometimes also when none does);
        ``tests`` counts the object tests of each lane; ``blocker`` is the
        object that no plane separated (``NONE`` when not blocked).
    """
    active = Bool(active)
    exclude2 = UInt32(exclude2)
    wk = _Walk(grid, beam)
    walk = _SlabWalk(grid, wk, beam, exclude, exclude2, eps, face_normals)
    blocked = Bool(False)
    tests = UInt32(0)
    blocker = UInt32(NONE)
    seen = Array4u(NONE)       # Objects proved outside (the last four)
    slot = UInt32(0)           # The next slot of seen to replace
    k = Int32(wk.k0)
    while active & (k <= wk.k1) & ~blocked:
        b_lo, b_hi, c_lo, c_hi = wk.box(k)
        blocked, tests, blocker, seen, slot = walk.slab(k, b_lo, b_hi, c_lo, c_hi, blocked, tests, blocker, seen,
                                                        slot)
        k += 1
    return blocked, tests, blocker


#: Candidate slots of :func:`beam_candidates` (two ``Array4u``).
MAX_CANDIDATES = 8


class _CollectWalk(_SlabWalk):
    """:class:`_SlabWalk` that collects the objects no plane separates, up to :data:`MAX_CANDIDATES`."""

    @dr.syntax
    def collect(self, k: Int32, b_lo: Float, b_hi: Float, c_lo: Float, c_hi: Float, count: UInt32,
                lo4: Array4u, hi4: Array4u, tests: UInt32, seen: Array4u, slot: UInt32):
        """One slab of :func:`beam_candidates` (``seen``, ``slot``: as :meth:`_SlabWalk.slab`)."""
        grid, beam, exclude, exclude2 = self.grid, self.beam, self.exclude, self.exclude2
        u0, u1, w0, w1 = self.cells(b_lo, b_hi, c_lo, c_hi)
        u = Int32(u0)
        while (u <= u1) & (count <= MAX_CANDIDATES) & (b_lo <= b_hi):
            w = Int32(w0)
            while (w <= w1) & (count <= MAX_CANDIDATES):
                vox = UInt32(k * self.st_a + u * self.st_b + w * self.st_c)
                rng = dr.gather(Array2u, grid.ranges, vox)
                i, end = UInt32(rng.x), UInt32(rng.y)
                while (i < end) & (count <= MAX_CANDIDATES):
                    obj = dr.gather(UInt32, grid.indices, i)
                    known = dr.any(lo4 == obj) | dr.any(hi4 == obj) | dr.any(seen == obj)
                    if (obj != exclude) & (obj != exclude2) & ~known & _seen_by(grid, obj, exclude):
                        tests += 1
                        if ~separated(grid, beam, obj, self.eps, self.face_normals, Bool(True), self.edge_planes):
                            for q in range(4):
                                lo4[q] = dr.select(count == q, obj, lo4[q])
                                hi4[q] = dr.select(count == q + 4, obj, hi4[q])
                            count += 1
                        else:
                            seen = _put4(seen, slot, obj)
                            slot = (slot + 1) & 3
                    i += 1
                w += 1
            u += 1
        return count, lo4, hi4, tests, seen, slot


@dr.syntax
def beam_candidates(grid: Grid, beam: Beam, exclude: UInt32, eps: float, face_normals: bool = True,
                    active: Bool = True, exclude2: UInt32 = NONE, edge_planes: bool = True):
    """The objects but ``exclude`` (and ``exclude2``) that may intersect the beam: all of them, up to
    :data:`MAX_CANDIDATES` (one lane per beam).

    The whole beam is walked as in :func:`beam_blocked` (which stops at the
    first such object); every object of the voxels met that no separating
    plane proves outside is kept once. Conservative: every object that
    intersects the beam is listed (and maybe some that do not; more of them
    without the ``edge_planes`` of Fig. 4.d, which cost the most to trace).

    Returns:
        ``(count, slots, tests)``: ``count`` objects (``MAX_CANDIDATES + 1``:
        more than fit, the list is incomplete), ``slots`` two ``Array4u`` of
        object ids (:data:`NONE` past ``count``), ``tests`` the object tests.
    """
    active = Bool(active)
    exclude2 = UInt32(exclude2)
    wk = _Walk(grid, beam)
    walk = _CollectWalk(grid, wk, beam, exclude, exclude2, eps, face_normals, edge_planes)
    count = UInt32(0)                  # Objects found (MAX_CANDIDATES + 1: too many)
    lo4 = Array4u(NONE)                # Slots 0-3
    hi4 = Array4u(NONE)                # Slots 4-7
    tests = UInt32(0)                  # Object tests
    seen = Array4u(NONE)               # Objects proved outside (the last four)
    slot = UInt32(0)                   # The next slot of seen to replace
    k = Int32(wk.k0)
    while active & (k <= wk.k1) & (count <= MAX_CANDIDATES):
        b_lo, b_hi, c_lo, c_hi = wk.box(k)
        count, lo4, hi4, tests, seen, slot = walk.collect(k, b_lo, b_hi, c_lo, c_hi, count, lo4, hi4, tests,
                                                          seen, slot)
        k += 1
    return count, (lo4, hi4), tests


@frozen
def _blocked_frozen(grid: Grid, apex: Array3f, A: Array3f, B: Array3f, C: Array3f, D: Array3f,
                    cap_n: Array3f, cap_d: Float, exclude: UInt32, eps: float, face_normals: bool,
                    active: Bool):
    beam = Beam.pyramid(apex, A, B, C, D, cap_n, cap_d)
    return beam_blocked(grid, beam, exclude, eps, face_normals, active)


@frozen
def _frustum_blocked_frozen(grid: Grid, near: tuple, far: tuple, near_n: Array3f, near_d: Float, far_n: Array3f,
                            far_d: Float, exclude: UInt32, exclude2: UInt32, eps: float, face_normals: bool,
                            active: Bool):
    beam = Beam.frustum(near, far, (near_n, near_d), (far_n, far_d))
    return beam_blocked(grid, beam, exclude, eps, face_normals, active, exclude2)


def _broadcast(n: int):
    def full(v, t):
        v = t(v) if not isinstance(v, t) else v
        return v if dr.width(v) == n else dr.zeros(t, n) + v
    return full


def _on_active(fn, grid: Grid, args: tuple, consts: tuple, active: Bool, fill: tuple) -> tuple:
    """``fn(grid, *args, *consts, active)`` run on the active lanes only, its results scattered
    back (``fill`` on the other lanes; ``args`` are arrays and tuples of arrays, all of
    ``active``'s width; ``consts`` Python values).

    A beam test is a loop that a SIMD packet runs until its slowest lane is done, so a packet
    with one active lane costs as much as a full one. The callers' masks leave most lanes out
    (a level's vision beams are its case-3 regions, its shadow beams the lit ones), so the
    beams are compressed into a wavefront of their own first. The same verdicts lane by lane.
    Measured: bt 8×8, ``cubes`` 1024², 13-34% of the lanes active (DESIGN §9).

    One recording serves every call (DESIGN §9): no variable reaches ``fn`` twice
    (:func:`.common.distinct`), and the wavefront is padded with inactive lanes past a width
    that would make ``dr.freeze`` record again (:func:`.common.free_width`: 1, and the widths of
    the grid's tables).
    """
    n = dr.width(active)
    # The arguments and the mask in one kernel: a gather evaluates its source, and one by one each
    # lazy argument (a beam's corners) was a kernel of its own, the same code with its inputs in
    # another order, so compiled anew (12 such kernels, 2.2 s of LLVM in a fresh machine's first
    # bt 8×8 of cubes). In every case, none tested included: a lazy argument left so (the first
    # hit's object) made the caller's later kernels another text, compiled anew (DESIGN §9).
    dr.eval(*args, active)
    idx = dr.compress(active)
    m = dr.width(idx)
    if m == 0:      # arrays, not literals: the kernels reading them are the same as when lanes were tested
        return tuple(dr.opaque(t, value, n) for t, value in fill)
    w = free_width(m, widths(grid) | {1})
    if m == n and w == n:
        return fn(grid, *distinct(args), *consts, active)
    lane = dr.arange(UInt32, w)
    real = lane < dr.opaque(UInt32, m)    # opaque: one kernel whatever the count of active lanes
    if w > m:   # padding lanes repeat the first active lane, inactive
        idx = dr.gather(UInt32, idx, dr.select(real, lane, 0))
    pick = lambda v: tuple(pick(x) for x in v) if isinstance(v, tuple) else dr.gather(type(v), v, idx)  # noqa: E731
    res = []
    for v, (t, value) in zip(fn(grid, *distinct(tuple(pick(a) for a in args)), *consts,
                                dr.gather(Bool, active, idx) & real), fill):
        full = dr.full(t, value, n)
        dr.scatter(full, v, idx, real)
        res.append(full)
    return tuple(res)


#: The results of a beam test on a lane it does not test: not blocked, no tests, no blocker;
#: of a candidate walk: no candidates (two empty slot quads), no tests.
_NOT_BLOCKED = ((Bool, False), (UInt32, 0), (UInt32, NONE))
_NO_CANDIDATES = ((UInt32, 0), (Array4u, NONE), (Array4u, NONE), (UInt32, 0))


def blocked(grid: Grid, apex: Array3f, corners, cap_n: Array3f, cap_d: Float, exclude: UInt32, eps: float,
            face_normals: bool, active: Bool) -> tuple[Bool, UInt32, UInt32]:
    """:func:`beam_blocked` for the pyramid apex–ABCD, as a frozen function.

    Tracing the nested loops of the beam test in Python costs more than running
    them; ``dr.freeze`` records the kernels once and replays them for every
    level and chunk. All arguments are broadcast to the width of ``active``.
    """
    full = _broadcast(dr.width(active))
    A, B, C, D = (full(c, Array3f) for c in corners)
    return _on_active(_blocked_frozen, grid,
                      (full(apex, Array3f), A, B, C, D, full(cap_n, Array3f), full(cap_d, Float),
                       full(exclude, UInt32)),
                      (as_opaque(Float, eps), bool(face_normals)), full(active, Bool), _NOT_BLOCKED)


def frustum_blocked(grid: Grid, near, far, near_plane, far_plane, exclude: UInt32, eps: float,
                    face_normals: bool, active: Bool, exclude2: UInt32 = NONE) -> tuple[Bool, UInt32, UInt32]:
    """:func:`beam_blocked` for the beam between the quads ``near`` and ``far`` (frozen).

    ``near_plane``/``far_plane`` are ``(n, d)`` with ``n · x = d``; side ``i``
    runs through ``near[i] near[i+1] far[i+1] far[i]`` and must be planar (see
    :class:`Beam`). Objects ``exclude`` and ``exclude2`` are not tested (the
    receiver, and the mirror or glass the beam leaves). Arguments are broadcast
    to the width of ``active``.
    """
    full = _broadcast(dr.width(active))
    near = tuple(full(c, Array3f) for c in near)
    far = tuple(full(c, Array3f) for c in far)
    return _on_active(_frustum_blocked_frozen, grid,
                      (near, far, full(near_plane[0], Array3f), full(near_plane[1], Float), full(far_plane[0], Array3f),
                       full(far_plane[1], Float), full(exclude, UInt32), full(exclude2, UInt32)),
                      (as_opaque(Float, eps), bool(face_normals)), full(active, Bool), _NOT_BLOCKED)


@frozen
def _candidates_frozen(grid: Grid, near: tuple, far: tuple, near_n: Array3f, near_d: Float, far_n: Array3f,
                       far_d: Float, exclude: UInt32, eps: float, face_normals: bool, active: Bool):
    beam = Beam.frustum(near, far, (near_n, near_d), (far_n, far_d))
    count, (lo4, hi4), tests = beam_candidates(grid, beam, exclude, eps, face_normals, active)
    return count, lo4, hi4, tests


@frozen
def _pyramid_candidates_frozen(grid: Grid, apex: Array3f, A: Array3f, B: Array3f, C: Array3f, D: Array3f,
                               cap_n: Array3f, cap_d: Float, exclude: UInt32, eps: float, face_normals: bool,
                               active: Bool):
    beam = Beam.pyramid(apex, A, B, C, D, cap_n, cap_d)
    count, (lo4, hi4), tests = beam_candidates(grid, beam, exclude, eps, face_normals, active, edge_planes=False)
    return count, lo4, hi4, tests


def frustum_candidates(grid: Grid, near, far, near_plane, far_plane, exclude: UInt32, eps: float,
                       face_normals: bool, active: Bool):
    """:func:`beam_candidates` for the beam between the quads ``near`` and ``far`` (frozen; as
    :func:`frustum_blocked`). Returns ``(count, lo4, hi4, tests)``: slots 0–3 and 4–7."""
    full = _broadcast(dr.width(active))
    near = tuple(full(c, Array3f) for c in near)
    far = tuple(full(c, Array3f) for c in far)
    return _on_active(_candidates_frozen, grid,
                      (near, far, full(near_plane[0], Array3f), full(near_plane[1], Float), full(far_plane[0], Array3f),
                       full(far_plane[1], Float), full(exclude, UInt32)),
                      (as_opaque(Float, eps), bool(face_normals)), full(active, Bool), _NO_CANDIDATES)


def pyramid_candidates(grid: Grid, apex: Array3f, corners, cap_n: Array3f, cap_d: Float, exclude: UInt32,
                       eps: float, face_normals: bool, active: Bool):
    """:func:`beam_candidates` for the pyramid apex–ABCD (frozen; as :func:`blocked`), without the
    edge planes (a list, not a verdict: the callers test each candidate exactly).
    Returns ``(count, lo4, hi4, tests)``."""
    full = _broadcast(dr.width(active))
    A, B, C, D = (full(c, Array3f) for c in corners)
    return _on_active(_pyramid_candidates_frozen, grid,
                      (full(apex, Array3f), A, B, C, D, full(cap_n, Array3f), full(cap_d, Float),
                       full(exclude, UInt32)),
                      (as_opaque(Float, eps), bool(face_normals)), full(active, Bool), _NO_CANDIDATES)


def exact_intersects(apex, corners, poly) -> bool:
    """Exact test (numpy, float64): does the pyramid apex–ABCD intersect polyhedron ``poly``?"""
    import numpy as np
    return hull_intersects(np.vstack([np.asarray(apex, np.float64)[None], np.asarray(corners, np.float64)]), poly)


def hull_intersects(points, poly) -> bool:
    """Exact test (numpy, float64): does the convex hull of ``points`` (a beam's vertices) intersect ``poly``?

    The separating-axis theorem with every candidate axis of two convex
    polyhedra: the reference the separating-plane test is measured against.
    The hull is not built: every face of it holds a triangle of the points and
    every edge is a pair of them, so the normals of all triangles and the
    cross products of all point pairs with the polyhedron's edge directions
    (with its face normals) hold every axis the theorem needs; extra axes only
    add tests that two convex bodies which intersect always pass. A flat point
    set (no volume) counts as intersecting, the conservative side. (Building
    the hull with qhull cost 6 ms a test and a 1.7 s import of scipy in a
    fresh process.)
    """
    import itertools

    import numpy as np
    p = np.asarray(points, np.float64)
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if sv[-1] <= 1e-9 * max(float(sv[0]), 1e-300):
        return True
    i, j, k = np.array(list(itertools.combinations(range(len(p)), 3))).T
    a, b = np.array(list(itertools.combinations(range(len(p)), 2))).T
    edges = p[b] - p[a]
    cands = [np.cross(p[j] - p[i], p[k] - p[i]),
             np.cross(edges[:, None, :], poly.edge_directions[None, :, :]).reshape(-1, 3)]
    axes = [poly.planes[:, :3]]
    for c in cands:
        ln = np.linalg.norm(c, axis=1)
        keep = ln > 1e-12 * max(float(ln.max()), 1e-300)
        axes.append(c[keep] / ln[keep, None])
    axes = np.vstack(axes)
    pa, pb = p @ axes.T, poly.vertices @ axes.T
    overlap = np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))
    return float(overlap.min()) > 0
