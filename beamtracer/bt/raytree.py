"""Ray-tree records of corner rays on mirrors and glass (paper §2.1.2; DESIGN §5.4).

**Ray-tree corner records.** A corner ray whose first hit is specular gets a
record of its ray tree (:func:`trace_tree`), one wavefront per depth: nodes in
heap order (node ``k``: reflected child ``2k + 1``, refracted child
``2k + 2``), per node the packed ``object, face`` hit (:data:`NO_NODE` where
the branch does not exist, :data:`MISS` where its ray leaves the scene), and at
diffuse nodes, per point light, the first blocker. The records of the trees
live in a table beside the chunk's lattice (only corners on mirrors and glass
have one); trees deeper than :data:`MAX_TREE_DEPTH` are cut there and their
regions are ambiguous (a conservative cap).

The reflection and refraction beams that read these records are in
:mod:`.reflection`.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from .. import accel as accel_mod
from ..backend import Array3f, Bool, Float, UInt32
from ..common import NONE, concat, plane_t, two_lanes
from ..shading import DIELECTRIC, DIFFUSE, interface, reflect, refracted
from ..trace import exit_point, plane_of

#: Deepest ray-tree level recorded (31 nodes); deeper trees make a region ambiguous.
MAX_TREE_DEPTH = 5
#: Node records: the branch does not exist / its ray misses everything.
NO_NODE, MISS = NONE, NONE - 1
#: Faces per object that fit the packed ``object · FACE_CODES + face``.
FACE_CODES = 256


def tree_depth(max_depth: int) -> int:
    return min(int(max_depth), MAX_TREE_DEPTH)


def tree_nodes(max_depth: int) -> int:
    return 2 ** tree_depth(max_depth) - 1


def pack(obj: UInt32, face: UInt32) -> UInt32:
    return dr.select(obj == NONE, UInt32(MISS), obj * FACE_CODES + face)


def supported(scene) -> bool:
    """Whether the packed node codes can name every face of the scene."""
    return int(np.diff(scene.polyhedra.first_face).max()) < FACE_CODES and len(scene.objects) < (1 << 23)


# ------------------------------------------------------------------ records
@dataclass
class Trees:
    """Ray-tree records of the corner rays on mirrors and glass, one row per ray."""

    nodes: int
    code: UInt32          # [row · nodes + node]: packed object and face, MISS or NO_NODE
    blockers: list        # per point light: [row · nodes + node] first blocker at diffuse nodes (NONE: lit)
    beyond: UInt32        # [row]: 1 if the tree goes deeper than MAX_TREE_DEPTH
    rows: int = 0

    @staticmethod
    def empty(nodes: int, n_lights: int) -> "Trees":
        return Trees(nodes, UInt32(), [UInt32() for _ in range(n_lights)], UInt32(), 0)

    def append(self, code, blockers, beyond) -> UInt32:
        """Add rows; returns their row numbers."""
        n = dr.width(beyond)
        rows = dr.arange(UInt32, n) + dr.opaque(UInt32, self.rows)
        if self.rows == 0:
            self.code, self.blockers, self.beyond = code, list(blockers), beyond
        else:
            self.code = concat([self.code, code])
            self.blockers = [concat([a, b]) for a, b in zip(self.blockers, blockers)]
            self.beyond = concat([self.beyond, beyond])
        self.rows += n
        dr.eval(self.code, self.beyond, *self.blockers)
        return rows


def trace_tree(ctx, o: Array3f, d: Array3f, obj: UInt32, face: UInt32, lights: tuple, points: dict | None = None):
    """The ray trees of camera rays whose first hit ``(obj, face)`` is known.

    The same rays as :func:`.shading.radiance` traces (same branches, origins,
    exclusions and Fresnel test), one wavefront per depth, recorded in heap
    order. Returns ``(code, blockers, beyond)`` as in :class:`Trees`; with
    ``points`` (a dict, for tests) also ``points["p"]``, the hit point of
    every node (``[row · nodes + node]``).
    """
    n = dr.width(o)
    D = tree_depth(ctx.max_depth)
    K = 2 ** D - 1
    code = dr.full(UInt32, NO_NODE, n * K)
    blockers = [dr.full(UInt32, NONE, n * K) for _ in lights]
    beyond = dr.zeros(UInt32, n)
    row = dr.arange(UInt32, n)
    node = dr.zeros(UInt32, n)
    inside = dr.full(UInt32, NONE, n)
    exclude = dr.full(UInt32, NONE, n)
    for depth in range(1, D + 1):
        if dr.width(row) == 0:
            break
        if dr.width(row) == 1:
            # One lane, twice: a kernel of one lane is a kernel of its own (DESIGN §9), compiled at
            # whatever resolution first gives a lone mirror or glass corner; every write below is
            # a plain scatter, which the copy repeats with the same value.
            two = dr.zeros(UInt32, 2)
            o, d, row, node, inside, exclude, obj, face = (
                dr.gather(type(v), v, two) if dr.width(v) == 1 else v
                for v in (o, d, row, node, inside, exclude, obj, face))
        if depth > 1:
            obj, face = UInt32(NONE), UInt32(NONE)
        dr.make_opaque(o, d, obj, face, inside, exclude)   # the same recording at every depth
        step = _tree_step(ctx.accel, Materials(ctx.obj_material, ctx.mat_kind, ctx.mat_ior),
                          TreeRays(o, d, obj, face, inside, exclude), lights, ctx.tmin, depth == 1)
        obj, face, p, blk, spec, refl_d, refr_d, refr_ok = \
            step.obj, step.face, step.p, step.blockers, step.specular, step.reflected, step.refracted, step.refracts
        slot = row * K + node
        dr.scatter(code, pack(obj, face), slot)
        if points is not None:
            if "p" not in points:
                points["p"] = dr.zeros(Array3f, n * K)
            dr.scatter(points["p"], p, slot)
        for k_l, b in enumerate(blk):
            dr.scatter(blockers[k_l], b, slot, b != NONE)
        if depth == ctx.max_depth:
            break
        if depth == D:
            dr.scatter(beyond, 1, row, spec)
            break
        # Children, as in shading.radiance: reflected (mirror, glass), refracted (glass, no TIR).
        in_glass = inside != NONE
        parts = []
        for mask, dn, branch, ins, exc in (
                (spec, refl_d, 1, dr.select(in_glass, obj, NONE), dr.select(in_glass, NONE, obj)),
                (refr_ok, refr_d, 2, dr.select(in_glass, NONE, obj), dr.select(in_glass, obj, NONE))):
            idx = dr.compress(mask)
            if dr.width(idx):
                idx = two_lanes(idx)    # a lone child twice, as a lone lane above
                parts.append([dr.gather(type(v), v, idx) for v in (p, dn, row, node * 2 + branch, ins, exc)])
        if not parts:
            break
        dr.eval(*[v for pt in parts for v in pt])      # every part in one kernel
        o, d, row, node, inside, exclude = (concat([pt[j] for pt in parts]) if len(parts) > 1 else parts[0][j]
                                            for j in range(6))
        dr.eval(o, d, row, node, inside, exclude)
    dr.eval(code, beyond, *blockers)
    return code, blockers, beyond


@dataclass
class Materials:
    """The material tables the ray tree reads (from the shading context)."""

    obj_material: UInt32    # Per object: its material
    mat_kind: UInt32        # Per material: DIFFUSE, MIRROR or DIELECTRIC
    mat_ior: Float          # Per material: index of refraction


@dataclass
class TreeRays:
    """The rays of one depth of the ray trees."""

    o: Array3f
    d: Array3f
    obj: UInt32             # Depth 1: the known first hit (else NONE)
    face: UInt32
    inside: UInt32          # The glass the ray travels in (NONE: air)
    exclude: UInt32         # The object it leaves


@dataclass
class TreeStep:
    """One depth's hits and their children (:func:`_tree_step`)."""

    obj: UInt32
    face: UInt32
    p: Array3f              # The hit points
    blockers: list          # Per point light: the first blocker at diffuse hits (NONE: lit or turned away)
    specular: Bool          # The hit is a mirror or glass
    reflected: Array3f      # The reflected direction
    refracted: Array3f      # The refracted direction
    refracts: Bool          # A refracted ray exists (glass, no total internal reflection)


@accel_mod.frozen(wavefront=(1,))
def _tree_step(acc: accel_mod.Accel, mats: Materials, rays: TreeRays, lights, tmin, first) -> TreeStep:
    """One depth of :func:`trace_tree` (frozen on the grid: recorded once, replayed for every depth and level)."""
    grid = acc.grid
    obj_material, mat_kind, mat_ior = mats.obj_material, mats.mat_kind, mats.mat_ior
    o, d, obj, face, inside, exclude = rays.o, rays.d, rays.obj, rays.face, rays.inside, rays.exclude
    in_glass = inside != NONE
    if first:   # the camera ray's hit is known: a ray-plane intersection, as in radiance
        known = obj != NONE
        n_k, d_k = plane_of(grid, obj, face, known)
        t = dr.select(known, plane_t(n_k, d_k, o, d), dr.inf)
    else:
        t_air, obj_air, face_air = acc.hit(o, d, tmin=tmin, exclude=exclude, active=~in_glass)
        t_glass, face_glass = exit_point(grid, inside, o, d, active=in_glass)
        t = dr.select(in_glass, t_glass, t_air)
        obj = dr.select(in_glass, inside, obj_air)
        face = dr.select(in_glass, face_glass, face_air)
    found = obj != NONE
    p = o + d * t
    n_out, _ = plane_of(grid, obj, face, found)
    mat = dr.gather(UInt32, obj_material, obj, found)
    kind = dr.gather(UInt32, mat_kind, mat, found)
    diffuse = found & (kind == DIFFUSE)
    blk = accel_mod.light_blockers(acc, p, n_out, obj, lights, tmin, diffuse)
    spec = found & (kind != DIFFUSE)
    glass = found & (kind == DIELECTRIC)
    ior = dr.gather(Float, mat_ior, mat, glass)
    itf = interface(d, n_out, ior, in_glass)
    refl_d = reflect(d, itf.n_in)
    refr_d = refracted(d, itf)
    return TreeStep(obj, face, p, blk, spec, refl_d, refr_d, glass & (itf.F < 1.0))
