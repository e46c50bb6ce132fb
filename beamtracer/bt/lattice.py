"""Corner records on the lattice of a chunk (paper §2.1, Fig. 1; DESIGN §5.1).

Every region corner lies on the lattice of the finest level, spacing ``1/N``
pixel (``N = --subdiv``). A lattice point is traced once, the first time a
region needs it: its nearest hit (object, face), per point light its first
blocker, and, where the hit is a mirror or glass, the record of its whole ray
tree (:mod:`.raytree`). Children reuse their parent's corners and trace only
the new edge midpoints and centres.
"""

from __future__ import annotations

import time
import functools
from dataclasses import dataclass

import drjit as dr
import numpy as np

from .. import accel as accel_mod
from ..backend import Array2f, Array3f, Bool, Float, UInt32
from ..camera import generate_rays
from ..common import NONE, expand, reduce_mode
from ..trace import plane_of
from . import raytree
from .env import BeamEnv
from .regions import Stats


#: ``Lattice.obj`` of a point not traced yet (object ids stay far below it; NONE is a miss).
UNTRACED = NONE - 1


@dataclass
class Lattice:
    """Corner records of one chunk, dense over its lattice points (``side × side``)."""

    side: int                       # Stored points per row (C N / step + 1)
    step: int                       # Lattice units between stored points (BTSettings.lattice_step)
    C: int                          # The chunk's side in pixels
    cx: int                         # The chunk's first pixel column
    cy: int                         # Its first pixel row
    obj: UInt32                     # Nearest hit's object (NONE: miss; UNTRACED: not traced yet)
    face: UInt32                    # Its face
    blockers: list                  # Per point light: the first blocker (NONE: lit; undefined untraced)
    spec_row: UInt32 | None         # Row of the point's ray-tree record (first hit specular), else NONE;
                                    # None without reflection and refraction beams
    trees: raytree.Trees            # The ray-tree records of this chunk

    @staticmethod
    def empty(env: BeamEnv, cx: int, cy: int, C: int) -> "Lattice":
        """The lattice of the chunk at pixel ``(cx, cy)`` of side ``C`` pixels, nothing traced."""
        side = env.s.lattice_side(C)
        n = side * side
        # A point's blockers are written when it is traced and read only then (uninitialised
        # until: a memset of the 16.8 M points of a chunk at 8×8 cost 12 ms an array).
        return Lattice(side, env.s.lattice_step(), C, cx, cy, dr.full(UInt32, UNTRACED, n), dr.full(UInt32, NONE, n),
                       [dr.empty(UInt32, n) for _ in env.point_lights],
                       dr.full(UInt32, NONE, n) if env.specular_beams else None,
                       raytree.Trees.empty(raytree.tree_nodes(env.ctx.max_depth), len(env.point_lights)))

    def raster(self, N: int, X: UInt32, Y: UInt32) -> Array2f:
        """Raster position of lattice points ``(X, Y)`` (pixels, image-relative)."""
        inv_n = dr.opaque(Float, 1.0 / N)
        return Array2f(Float(X) * inv_n + dr.opaque(Float, float(self.cx)),
                       Float(Y) * inv_n + dr.opaque(Float, float(self.cy)))

    # The side and the step reach kernels as opaque values, so that one compiled kernel serves
    # every chunk size, resolution and subdivision (DESIGN §9): the step, a power of two, as a shift.
    @functools.cached_property
    def side_o(self) -> UInt32:
        return dr.opaque(UInt32, self.side)

    @functools.cached_property
    def shift_o(self) -> UInt32:
        return dr.opaque(UInt32, self.step.bit_length() - 1)

    def index(self, X: UInt32, Y: UInt32) -> UInt32:
        """The record of lattice point ``(X, Y)`` (multiples of ``step``)."""
        if self.step == 1:
            return X + self.side_o * Y
        shift = self.shift_o
        return (X >> shift) + self.side_o * (Y >> shift)

    def point(self, i: UInt32) -> tuple:
        """The lattice point ``(X, Y)`` of record ``i``."""
        side = self.side_o
        Y = i // side
        X = i - Y * side
        if self.step == 1:
            return X, Y
        shift = self.shift_o
        return X << shift, Y << shift


@accel_mod.frozen(wavefront=(0, 1))
def _corner_records(acc: accel_mod.Accel, o: Array3f, d: Array3f, lights: tuple, tmin: float, ids: bool):
    """Corner records of rays: nearest hit, and per point light the first blocker
    (``ids=False``: :data:`.accel.SOME_BLOCKER` for a blocked segment, its blocker not looked for).

    Faces turned away from a light get no shadow ray (``NONE``: attached shadow
    is decided from the face plane, not from the blocker). Frozen: recorded
    once (per ``ids``), replayed for every level and chunk.
    """
    t, obj, face = acc.hit(o, d, tmin=tmin)
    found = obj != NONE
    p = o + d * t
    n_f, _ = plane_of(acc.grid, obj, face, found)
    return obj, face, accel_mod.light_blockers(acc, p, n_f, obj, lights, tmin, found, ids=ids)


def trace_corners(env: BeamEnv, lat: Lattice, X0: UInt32, Y0: UInt32, offsets, stats: Stats,
                  ids: bool = True) -> None:
    """Trace the lattice points ``(X0 + dx, Y0 + dy)`` (``(dx, dy)`` in ``offsets``) not traced yet
    (``ids``: as :func:`trace_points`; the corners of regions to classify need their blockers)."""
    lanes = expand(dr.width(X0), len(offsets))
    r, q = lanes.r, lanes.q
    # The offsets a table in memory: one kernel for every level, the tiles' four corners and the
    # children's five new points alike (a select per offset was one kernel per count).
    dx = dr.gather(UInt32, UInt32([ox for ox, _ in offsets]), q)
    dy = dr.gather(UInt32, UInt32([oy for _, oy in offsets]), q)
    trace_points(env, lat, dr.gather(UInt32, X0, r) + dx, dr.gather(UInt32, Y0, r) + dy, stats, ids)


def trace_points(env: BeamEnv, lat: Lattice, X: UInt32, Y: UInt32, stats: Stats, ids: bool = True) -> None:
    """Trace the lattice points ``(X, Y)`` not traced yet (a point may be asked for more than once).

    ``ids=False``: the points' shadow rays ask only whether they are blocked
    (:data:`.accel.SOME_BLOCKER`), for points that only shade (the corners of pixel leaves,
    never of a region classified after them); unless the render records blockers.
    """
    t0 = time.perf_counter()
    idx = lat.index(X, Y)
    # Each untraced point once: the first lane that asks for it claims it (deterministic), in the
    # point's face record, NONE until it is traced (no scratch array: 4 bytes a point less). Over
    # the requests only: marking the whole lattice and compressing it (16.8 M points a chunk at
    # 8×8) cost more than the corner rays of a level (DESIGN §9 has the measurement).
    lane = dr.arange(UInt32, dr.width(idx))
    fresh = dr.gather(UInt32, lat.obj, idx) == UNTRACED
    dr.scatter_reduce(dr.ReduceOp.Min, lat.face, lane, idx, fresh, mode=reduce_mode(idx, lat.face))
    todo = dr.gather(UInt32, idx, dr.compress(fresh & (dr.gather(UInt32, lat.face, idx, fresh) == lane)))
    del fresh   # an unevaluated gather of lat.obj: the scatter below would copy the whole lattice
    n = dr.width(todo)
    if n:
        Xt, Yt = lat.point(todo)
        o, d = generate_rays(env.frame, lat.raster(env.N, Xt, Yt))
        obj, face, blockers = _corner_records(env.ctx.accel, o, d, env.point_positions, env.ctx.tmin,
                                              ids or env.ctx.record_blockers)
        dr.scatter(lat.obj, obj, todo)
        dr.scatter(lat.face, face, todo)
        for k_l, b in enumerate(blockers):
            dr.scatter(lat.blockers[k_l], b, todo)
        env.ctx.mark_seen(obj, blockers)
        stats.tree_rays += record_trees(env, lat, todo, o, d, obj, face)
        dr.eval(lat.obj, lat.face, *lat.blockers)
        stats.traced_points += n
        stats.shadow_rays += n * len(env.point_lights)
    stats.time["trace_corners"] += time.perf_counter() - t0


def record_trees(env: BeamEnv, lat: Lattice, todo: UInt32, o: Array3f, d: Array3f, obj: UInt32,
                 face: UInt32) -> int:
    """The ray trees of the new lattice points ``todo`` on mirrors and glass; returns their secondary rays."""
    if not env.specular_beams:
        return 0
    spec = (obj != NONE) & ~dr.gather(Bool, env.obj_diffuse, obj, obj != NONE)
    sel = dr.compress(spec)
    if dr.width(sel) == 0:
        return 0
    code, blk, beyond = raytree.trace_tree(env.ctx, dr.gather(Array3f, o, sel), dr.gather(Array3f, d, sel),
                                           dr.gather(UInt32, obj, sel), dr.gather(UInt32, face, sel),
                                           env.point_positions)
    rows = lat.trees.append(code, blk, beyond)
    dr.scatter(lat.spec_row, rows, dr.gather(UInt32, todo, sel))
    dr.eval(lat.spec_row)
    return int(np.count_nonzero(np.array(code) != raytree.NO_NODE)) - dr.width(sel)
