"""The soft-shadow beam of a region under a sphere light (paper §3.2, Figs. 10–11; DESIGN §5.6).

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

*Candidate blockers* (DESIGN §5.6). Every segment from a point of a region's
base ABCD to the sphere lies in the region's soft-shadow beam, so the objects
that beam may hold (all of them, not only the first:
:func:`.beams.frustum_candidates`, up to :data:`M`) are the only possible
blockers of all of its samples. :func:`classify_regions` returns them as one
row of :class:`CandidateLists` per region; the driver carries the row to the
corner records of the region's samples (and of its sub-regions', whose bases
lie in it), where the received fraction (:mod:`.fraction`) tests only them.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from .. import accel, beams
from ..backend import Array3f, Bool, Float, UInt32
from ..common import NONE, device, expand, f32, n_true, opaque3, total
from .regions import LIT, SHADOW, UNKNOWN

#: Candidate slots per list (:data:`.beams.MAX_CANDIDATES`).
M = beams.MAX_CANDIDATES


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
        lanes = expand(n, M)                   # (row, slot) lanes
        r, q = lanes.r, lanes.q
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
        return CandidateLists(*(device(UInt32, np.concatenate([np.array(getattr(x, f)) for x in parts]))
                                for f in ("slots", "count", "receiver")))

    @property
    def rows(self) -> int:
        return dr.width(self.count)


@dataclass
class CandidateTable:
    """The candidate lists of one chunk, per sphere light, in the order its levels add them."""

    parts: list     # Per sphere light: the CandidateLists of each level
    rows: list      # Per sphere light: rows so far

    @staticmethod
    def empty(n_lights: int) -> "CandidateTable":
        return CandidateTable([[] for _ in range(n_lights)], [0] * n_lights)

    def add(self, k: int, lists: CandidateLists) -> UInt32:
        """Append a level's lists for sphere light ``k``; returns each region's row (NONE: no list)."""
        base = self.rows[k]
        self.parts[k].append(lists)
        self.rows[k] += lists.rows
        return dr.select(lists.count != NONE, dr.arange(UInt32, lists.rows) + dr.opaque(UInt32, base), UInt32(NONE))

    def tables(self) -> list:
        """Per sphere light, all rows as one :class:`CandidateLists`."""
        return [CandidateLists.concat(parts) for parts in self.parts]


def one_blocker(rays, segments, exclude: UInt32, active: Bool, tmin: float) -> Bool:
    """Whether every segment ``(a, b)`` of a lane is blocked, all by the same object (not ``exclude``).

    ``rays``: the accelerator (:mod:`..accel`) the segments are traced through.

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
    if m == 0:      # an array, not a literal: the kernels reading it are those of a tested lane
        return dr.opaque(Bool, False, n)
    lane = dr.arange(UInt32, m * k)
    r = lane // k
    j = lane - r * k
    src = dr.gather(UInt32, sel, r)
    a = dr.zeros(Array3f, m * k)
    b = dr.zeros(Array3f, m * k)
    # The distinct end points, evaluated in one kernel: a gather evaluates its source, and one by one
    # each (lazy) point was a kernel of its own, the same code with its inputs in another order,
    # compiled anew (32 segments of 12 points: 12 kernels of one code on a fresh machine).
    points = {}
    for seg in segments:
        for q in seg:
            if id(q) not in points:
                points[id(q)] = dr.zeros(Array3f, n) + q
    dr.eval(*points.values())
    for i, (pa, pb_) in enumerate(segments):
        a = dr.select(j == i, dr.gather(Array3f, points[id(pa)], src), a)
        b = dr.select(j == i, dr.gather(Array3f, points[id(pb_)], src), b)
    v = b - a
    L = dr.norm(v)
    ex = dr.gather(UInt32, dr.zeros(UInt32, n) + exclude, src)
    blk = rays.occluded(a, v / L, L, tmin=tmin, exclude=ex)
    lo = dr.full(UInt32, NONE, m)
    hi = dr.zeros(UInt32, m)
    # Local: an expanded reduction bakes the target's size (a data-dependent count) into the kernel.
    dr.scatter_reduce(dr.ReduceOp.Min, lo, blk, r, mode=dr.ReduceMode.Local)
    dr.scatter_reduce(dr.ReduceOp.Max, hi, blk, r, mode=dr.ReduceMode.Local)
    dr.scatter(out, (lo == hi) & (hi != NONE), sel)
    dr.eval(out)
    return out


def light_constants(light):
    """The sphere's centre and radius as opaque values: one compiled kernel serves every light."""
    return opaque3(light.position), f32(light.radius)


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


@dataclass
class SoftShadowBeam:
    """The soft-shadow beam of a quad ABCD and a sphere light (Figs. 10–11), one lane per quad."""

    sides: list          # Four side planes (n, d), outward, each through an edge of ABCD, tangent to the sphere
    top: tuple           # P: (m, d_P), outward m from e toward the light, tangent to the sphere's far side
    far: list            # P′: the four corners the side planes cut from P
    near_section: list   # Q′: the four corners on Q, parallel to P, tangent to the sphere's near side
    valid: Bool          # The six planes bound the body ABCD–P′, and ABCD lies before Q
    e: Array3f           # The centre of ABCD (Fig. 11)


def soft_shadow_beam(corners, c: Array3f, rho: float) -> SoftShadowBeam:
    """The soft-shadow beam of quad ABCD and the sphere (``c``, ``rho``) (Figs. 10–11)."""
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
    return SoftShadowBeam(sides, (m, d_P), far, near_sec, valid, e)


@dataclass
class SoftShadowClass:
    """The light state of regions under one sphere light (:func:`classify_regions`), and its counts."""

    state: UInt32          # LIT, SHADOW or UNKNOWN (penumbra) per region
    ok: Bool               # Uniform for this light (lit or dark)
    lists: CandidateLists  # Per region (one row each) its candidate blockers
    beams: int             # Soft-shadow beams tested
    object_tests: int      # Object tests of their walks
    umbra_segments: int    # Umbra segments traced

    def add_to(self, stats: dict) -> None:
        """Add the counts to a ``Stats.soft`` dict."""
        stats["beams"] += self.beams
        stats["object_tests"] += self.object_tests
        stats["umbra_segments"] += self.umbra_segments


def classify_regions(grid, light, corners, n_f: Array3f, d_f: Float, obj: UInt32, active: Bool, eps: float,
                     face_normals: bool, tmin: float) -> SoftShadowClass:
    """Light state of uniform regions ABCD (on the face ``n_f · x = d_f`` of ``obj``) under a sphere light (§3.2).

    Returns the state per region (:data:`LIT`, :data:`SHADOW` or :data:`UNKNOWN`),
    whether the region is uniform for this light (lit or dark), and per region
    its candidate blockers (:class:`CandidateLists`, one row per region): the
    objects its soft-shadow beam may hold, the only ones that can block a
    segment from a point of ABCD to the light (no list for an invalid beam, a
    sphere partly behind the face, or more than :data:`M` objects).
    """
    c, rho = light_constants(light)
    active = Bool(active)
    h = dr.dot(n_f, c) - d_f
    behind = active & (h <= -rho)                  # attached shadow: the whole sphere behind the face
    front = active & (h > rho * (1.0 + 1e-4))      # the whole sphere in front (partly: penumbra)
    beam = soft_shadow_beam(corners, c, rho)
    need = front & beam.valid
    m, d_P = beam.top
    # Every object the beam may hold (not only the first): the region's samples test these alone.
    count, lo4, hi4, tests = beams.frustum_candidates(grid, corners, beam.far, (n_f, d_f), (m, d_P), obj, eps,
                                                      face_normals, need)
    blocked = need & (count > 0)
    lists = CandidateLists.from_beams(count, lo4, hi4, obj, need)
    n_beams, n_tests = n_true(need), total(tests)
    lit = need & ~blocked
    # ---- umbra: 32 segments from ABCD to the corners of P′ and Q′, one blocker ----
    cand = need & blocked
    ends = [(a, q) for a in corners for q in (*beam.far, *beam.near_section)]
    umbra = one_blocker(accel.GridAccel(grid), ends, obj, cand, tmin)   # part of the beam test: on its grid
    dark = behind | umbra
    state = dr.select(lit, UInt32(LIT), dr.select(dark, UInt32(SHADOW), UInt32(UNKNOWN)))
    return SoftShadowClass(state, lit | dark, lists, n_beams, n_tests, 32 * n_true(cand))


# ------------------------------------------------------ the point's beam
@dataclass
class LightCone:
    """Per penumbra point, the sphere light's cone seen from it (the beam from ``p`` to ``P′``)."""

    p: Array3f          # The point
    receiver: UInt32    # The object it lies on (never a blocker)
    u: Array3f          # Unit axis p → C
    s: Array3f          # First axis of P′ (orthogonal to u)
    t: Array3f          # Second axis of P′
    dist: Float         # |C − p| (at least ρ · 1.0001)
    sin_a: Float        # sin of the cone's half-angle, ρ / dist
    tan_a: Float        # its tangent
    c: Array3f          # The sphere's centre, per point
    rho: Float          # Its radius, per point
    n_l: Array3f        # The receiver's normal in the frame (u, s, t) (exact model; else unused)

    def gather(self, idx: UInt32) -> "LightCone":
        """The cones of points ``idx``."""
        return LightCone(*(dr.gather(type(v), v, idx) for v in (self.p, self.receiver, self.u, self.s, self.t,
                                                                 self.dist, self.sin_a, self.tan_a, self.c,
                                                                 self.rho, self.n_l)))
