"""The ray-casting accelerator both renderers trace their rays through (DESIGN §4).

One interface, two implementations, chosen in one place (:func:`build`, from
the ``accel`` setting):

- :class:`GridAccel` (``"grid"``): the regular grid of :mod:`.grid`, walked by
  3D-DDA (:func:`.trace.hit`, :func:`.trace.occluded`): the paper's structure
  (paper §2), which Fig. 13 and Fig. 14 measure.
- :class:`EmbreeAccel` (``"embree"``): the scene's polyhedra as one triangle
  mesh in a Mitsuba 3 scene (Embree on the LLVM variants, OptiX on CUDA),
  queried by ``ray_intersect_preliminary``. Each triangle carries its
  polyhedron and face (the per-triangle ids of the Mitsuba export, DESIGN
  §3), gathered by the hit's ``prim_index``.

Both answer the same questions with the same semantics (``Intersect`` and
``IntersectP``): :meth:`Accel.hit` the nearest hit ``(t, object, face)`` with
``t ∈ (tmin, tmax)``, :meth:`Accel.occluded` the first blocker of a segment
(its object), :meth:`Accel.blocked` only whether there is one. ``face`` is
the polyhedron's face (plane) index, and ``t`` of a hit is always the
ray–plane distance to that face (:func:`.common.plane_t`), so a known-object
ray lands bit-identically where either accelerator's traced ray lands.

.. note::
   ``exclude`` is the object a ray leaves. A convex polyhedron cannot be met
   again by a ray leaving it, except at ``t ≈ 0`` by round-off (or, for a ray
   leaving into it, once more where it exits). The grid skips the object in its
   candidate loop; Embree has no per-ray exclusion, so :class:`EmbreeAccel`
   re-traces from just past an excluded hit, at most :data:`MAX_SKIPS` times,
   in a short symbolic loop.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import ClassVar

import drjit as dr
import numpy as np

from . import trace
from .backend import MITSUBA_VARIANT, Array3f, Bool, Float, UInt32
from .common import INF, NONE, device, freeze, frozen, plane_t
from .errors import one_of
from .grid import Grid
from .scene import SOLID, Scene

#: The accelerators, by setting name (``--accel``).
ACCELS = ("embree", "grid")
#: Most excluded hits an Embree ray steps past (round-off re-hits of the object it leaves).
MAX_SKIPS = 6
#: :meth:`EmbreeAccel.blocked`: its ``ray_test`` starts this many ``skip`` past where a segment
#: leaves the object it leaves (round-off re-hits lie within ``ε / |n · d|`` of it, ``ε`` a few
#: ulps of the scene's coordinates), and a segment grazes a face when ``|n · d|`` is under
#: ``GRAZE`` there (those take the nearest-hit loop).
LEAVE_STEP = 4.0
GRAZE = 0.1


def validate(name) -> str:
    """``--accel``: one of :data:`ACCELS`."""
    return one_of("--accel", name, ACCELS)


class Accel:
    """Nearest hits and first blockers of rays (the interface; see the module's docstring).

    Attributes:
        grid: the scene's polyhedra (their planes give every hit's ``t``; the beam tests walk it).
        freezable: whether the accelerator may be an argument of a ``dr.freeze`` function.
    """

    kind: ClassVar[str]
    freezable: ClassVar[bool]
    grid: Grid

    def hit(self, o: Array3f, d: Array3f, tmin=0.0, tmax=INF, exclude=None, active=True):
        """Nearest hit of rays ``o + t d``, ``t ∈ (tmin, tmax)``: ``(t, obj, face)``, ``(inf, NONE, NONE)``
        on a miss; ``exclude``: the object each ray leaves (never hit), or ``None``."""
        raise NotImplementedError

    def occluded(self, o: Array3f, d: Array3f, tmax, tmin=0.0, exclude=None, active=True) -> UInt32:
        """A blocker of the segments ``o + t d``, ``t ∈ (tmin, tmax)``: its object, :data:`NONE` if free."""
        raise NotImplementedError

    def blocked(self, o: Array3f, d: Array3f, tmax, tmin=0.0, exclude=None, active=True) -> Bool:
        """Whether the segments ``o + t d``, ``t ∈ (tmin, tmax)`` are blocked."""
        return self.occluded(o, d, tmax, tmin=tmin, exclude=exclude, active=active) != NONE

    def stats(self) -> dict:
        """What the render's statistics record of the accelerator."""
        return {"kind": self.kind}


@dataclass(eq=False)
class GridAccel(Accel):
    """The regular grid, walked by 3D-DDA (DESIGN §4; :mod:`.trace`)."""

    kind: ClassVar[str] = "grid"
    freezable: ClassVar[bool] = True
    grid: Grid

    def hit(self, o, d, tmin=0.0, tmax=INF, exclude=None, active=True):
        return trace.hit(self.grid, o, d, tmin=tmin, tmax=tmax, exclude=exclude, active=active)

    def occluded(self, o, d, tmax, tmin=0.0, exclude=None, active=True) -> UInt32:
        return trace.occluded(self.grid, o, d, tmax, tmin=tmin, exclude=exclude, active=active)


@dataclass(eq=False)
class EmbreeAccel(Accel):
    """The polyhedra as one triangle mesh in a Mitsuba scene (Embree or OptiX).

    A frozen function may take it: drjit 1.5 records anew for every ``mi.Scene``
    it is given (even one of the same geometry), so :func:`build_embree` keeps
    the Mitsuba scene of the last scene built and hands it out again, and a
    second render of a scene replays the first one's recordings.

    Attributes:
        scene: the ``mi.Scene``.
        tri_obj, tri_face: per triangle, its polyhedron and that polyhedron's face.
        tri_back: per triangle, the face of its back side when the triangle is a flat mesh piece's
            (DESIGN §3.1: the front's triangles serve both sides), else ``NONE``.
        skip: the least step past an excluded hit (an opaque ``1e-6`` of the scene's size).
        coherent: queries flagged coherent. The project's ray wavefronts are: camera rays in
            packets of neighbouring pixels, shadow rays from them to one light, a sample's
            light rays in one cone, reflections of neighbouring rays. Measured (cubes and town,
            1024², one query of every pixel): 2.6-3.6× faster on camera rays and 1.8× on
            shadow rays than incoherent queries; 2.2× slower on random directions.
        build_s: seconds to triangulate and build.
    """

    kind: ClassVar[str] = "embree"
    freezable: ClassVar[bool] = True
    grid: Grid
    scene: object
    tri_obj: UInt32
    tri_face: UInt32
    tri_back: UInt32
    skip: Float
    coherent: bool = True   # Embree's coherent ray queries (faster on camera and shadow rays; DESIGN §4)
    # Set per accelerator by build_embree(); not fields, which dr.freeze would key on.
    triangles: ClassVar[int] = 0
    build_s: ClassVar[float] = 0.0

    def hit(self, o, d, tmin=0.0, tmax=INF, exclude=None, active=True):
        tmin, tmax, active = Float(tmin), Float(tmax), Bool(active)
        if exclude is None:     # camera rays: one query, no loop
            obj, face = _embree_nearest(self, o, d, tmin, tmax, active)
        else:
            obj, face = _embree_first(self, o, d, tmin, tmax, _exclude(exclude), active)
        found = obj != NONE
        n, dist = trace.plane_of(self.grid, obj, face, found)
        return dr.select(found, plane_t(n, dist, o, d), INF), obj, face

    def occluded(self, o, d, tmax, tmin=0.0, exclude=None, active=True) -> UInt32:
        """``ray_test`` first (an any-hit query: it stops at the first triangle); only the segments
        it finds blocked look for their blocker, by the nearest-hit loop that also steps past the
        object left (3% of the blocked shadow rays of ``cubes``' leaves first met their own object,
        by round-off).

        Measured (``cubes`` 1024², shadow rays to one light from 8.2 M hits of the beam tracer's
        leaves, 37% blocked): ``ray_test`` 23 ns a ray; the loop on every ray 113 ns, after
        ``ray_test`` 92-111 ns (the same with the blocked lanes compressed into a wavefront of
        their own: a blocked ray's nearest hit alone costs 150-200 ns). The same blockers."""
        tmin, tmax, active = Float(tmin), Float(tmax), Bool(active)
        blocked = self._any_hit(o, d, tmin, tmax, active)
        if exclude is None:
            return _embree_nearest(self, o, d, tmin, tmax, blocked)[0]
        return _embree_first(self, o, d, tmin, tmax, _exclude(exclude), blocked)[0]

    def _any_hit(self, o, d, tmin: Float, tmax: Float, active: Bool) -> Bool:
        """Whether any triangle lies on the segment ``(tmin, tmax)`` (``ray_test``; false on
        inactive lanes, where Mitsuba's answer is not masked: measured true on some)."""
        import mitsuba as mi
        ray = mi.Ray3f(mi.Point3f(o + d * tmin), mi.Vector3f(d))
        ray.maxt = mi.Float(tmax - tmin)
        return Bool(self.scene.ray_test(ray, mi.Bool(self.coherent), mi.Bool(active))) & active

    def blocked(self, o, d, tmax, tmin=0.0, exclude=None, active=True) -> Bool:
        """``ray_test`` from where the nearest-hit loop of :meth:`occluded` would start, and for a
        blocked segment that does not graze the object ``X`` it leaves (:func:`.trace.clip`'s ``graze``,
        :data:`GRAZE`), ``ray_test`` again from :data:`LEAVE_STEP` ``× skip`` further on: a hit
        there cannot be ``X`` (convex, left for good; its round-off re-hits lie nearer), so it is
        the verdict. Only grazing segments and those hit only within the step take the loop.
        A verdict can differ from :meth:`occluded`'s only at a tie (a blocker met at a triangle
        edge from one origin and not from the other): none in the renders of DESIGN §4.

        Measured (interleaved in one process, against :meth:`occluded`): bt 8×8 0.78× the
        render time on ``cubes`` 1024², 0.92× on ``town`` (a blocked ray's nearest hit costs
        150-200 ns, its ``ray_test`` 23 ns)."""
        tmin, tmax, active = Float(tmin), Float(tmax), Bool(active)
        if exclude is None:
            return self._any_hit(o, d, tmin, tmax, active)
        ex = _exclude(exclude)
        has_ex = active & (ex != NONE)
        step = self.skip * LEAVE_STEP
        t0, graze = _start(self.grid, ex, o, d, tmin, has_ex, graze=(step, GRAZE))
        # From where the loop would start (a segment that ends inside the object it leaves is free).
        any_hit = self._any_hit(o, d, t0, tmax, active & (t0 < tmax))
        past = has_ex & ~graze & any_hit
        beyond = self._any_hit(o, d, t0 + step, tmax, past & (t0 + step < tmax))
        sure = any_hit & (~has_ex | (past & beyond))            # a hit that cannot be the object left
        check = any_hit & ~sure
        first = _embree_first(self, o, d, tmin, tmax, ex, check, t0)[0]
        return sure | (check & (first != NONE))

    def stats(self) -> dict:
        return {"kind": self.kind, "triangles": self.triangles, "build_s": self.build_s,
                "variant": MITSUBA_VARIANT}


def _start(grid: Grid, exclude: UInt32, o: Array3f, d: Array3f, tmin: Float, has_ex: Bool, graze=None):
    """Where a query of rays leaving convex ``exclude`` starts: the end of their clip interval
    (:func:`.trace.clip`; after it the ray is outside for good), at least ``tmin``. With
    ``graze=(near, slope)``: ``(start, grazing)``, the clip's grazing test from the same pass."""
    t_in, t_out, *rest = trace.clip(grid, exclude, o, d, has_ex, graze)
    t0 = dr.select(has_ex & (t_in <= t_out), dr.maximum(tmin, t_out), tmin)
    return t0 if graze is None else (t0, rest[1])


def _exclude(exclude) -> UInt32:
    return UInt32(NONE) if exclude is None else UInt32(exclude)


def _embree_nearest(acc: EmbreeAccel, o: Array3f, d: Array3f, tmin: Float, tmax: Float, active: Bool):
    """The nearest triangle hit in ``(tmin, tmax)``: ``(obj, face)`` (:func:`_embree_first` with
    nothing excluded, whose loop would run once)."""
    import mitsuba as mi
    ray = mi.Ray3f(mi.Point3f(o + d * tmin), mi.Vector3f(d))
    ray.maxt = mi.Float(tmax - tmin)
    pi = acc.scene.ray_intersect_preliminary(ray, mi.Bool(acc.coherent), mi.Bool(active))
    valid = Bool(pi.is_valid()) & active
    prim = UInt32(pi.prim_index)
    obj = dr.select(valid, dr.gather(UInt32, acc.tri_obj, prim, valid), NONE)
    return obj, dr.select(valid, _facing(acc, prim, obj, d, valid), NONE)


def _facing(acc: "EmbreeAccel", prim: UInt32, obj: UInt32, d: Array3f, valid: Bool) -> UInt32:
    """The face a ray meets on triangle ``prim``: its own, or on a flat piece seen from behind
    (``d`` along the front's normal) the back."""
    face = dr.gather(UInt32, acc.tri_face, prim, valid)
    back = dr.gather(UInt32, acc.tri_back, prim, valid)
    n, _ = trace.plane_of(acc.grid, obj, face, valid & (back != NONE))
    return dr.select((back != NONE) & (dr.dot(n, d) > 0), back, face)


@dr.syntax
def _embree_first(acc: EmbreeAccel, o: Array3f, d: Array3f, tmin: Float, tmax: Float, exclude: UInt32,
                  active: Bool, start: Float | None = None):
    """The nearest triangle hit in ``(tmin, tmax)`` that is not on ``exclude``: ``(obj, face)``.

    The query starts where the ray leaves the excluded polyhedron (its clip
    interval's end, :func:`.trace.clip`: after it the ray is outside for good,
    the polyhedron being convex); a hit still on it (round-off at ``t ≈ 0``, or
    along a face the ray grazes) is stepped past, the ray re-traced from just
    beyond it, at most :data:`MAX_SKIPS` times; a ray still on it after that
    reports no hit. ``start``: that start (:func:`_start`), when the caller has it.
    Measured on ``cubes`` at 1024², shadow rays from every camera hit to the
    light (back faces included, so that some graze and some pass through their
    receiver): the same blocked/free verdict as the grid on every ray.
    """
    import mitsuba as mi
    if start is None:
        start = _start(acc.grid, exclude, o, d, tmin, active & (exclude != NONE))
    t0 = Float(start)               # Where the query starts
    obj = UInt32(NONE)              # The hit's polyhedron
    face = UInt32(NONE)             # Its face
    skips = UInt32(0)               # Excluded hits stepped past
    searching = Bool(active)        # Lanes still looking
    while searching:
        ray = mi.Ray3f(mi.Point3f(o + d * t0), mi.Vector3f(d))
        ray.maxt = mi.Float(tmax - t0)
        pi = acc.scene.ray_intersect_preliminary(ray, mi.Bool(acc.coherent), mi.Bool(searching))
        valid = Bool(pi.is_valid()) & searching
        prim = UInt32(pi.prim_index)
        ob = dr.gather(UInt32, acc.tri_obj, prim, valid)
        if valid & (ob == exclude) & (skips < MAX_SKIPS):
            # Past the hit by a step growing 4× a time: a ray grazing a face of the object it
            # leaves meets its triangles again and again while within round-off of the plane.
            t0 = t0 + Float(pi.t) + acc.skip * Float(UInt32(1) << (2 * skips))
            skips += 1
        else:
            if valid & (ob != exclude):
                obj = ob
                face = _facing(acc, prim, ob, d, valid)
            searching = Bool(False)
    return obj, face


def mitsuba():
    """Mitsuba, with the variant of the chosen Dr.Jit backend (:mod:`.backend`)."""
    import mitsuba as mi
    if mi.variant() != MITSUBA_VARIANT:
        mi.set_variant(MITSUBA_VARIANT)
    return mi


def triangles(scene: Scene) -> dict[str, np.ndarray]:
    """Every polyhedron's faces as a fan of triangles: ``positions`` (V, 3), ``faces`` (T, 3), and per
    triangle its ``object`` and ``face`` (as the Mitsuba export's per-triangle ids, DESIGN §3)."""
    ps = scene.polyhedra                       # flat arrays of all polyhedra: no loop over objects
    n_faces = np.diff(ps.first_face)
    obj = np.repeat(np.arange(len(n_faces)), n_faces)                          # per face
    local = np.arange(len(obj)) - np.repeat(ps.first_face[:-1], n_faces)       # per face
    size = np.diff(ps.first_index)
    flat = ps.index + np.repeat(ps.first_vertex[:-1][obj], size)              # global vertex ids
    start = ps.first_index[:-1]
    tri_face = np.repeat(np.arange(len(size)), size - 2)                         # a fan: faces are convex
    k = np.arange(len(tri_face)) - np.repeat(np.cumsum(size - 2) - (size - 2), size - 2) + 1
    s0 = start[tri_face]
    tris = np.stack([flat[s0], flat[s0 + k], flat[s0 + k + 1]], axis=1)
    back = np.where(scene.object_sides[obj[tri_face]] != SOLID, 1, NONE)
    return {"positions": ps.vertices, "faces": tris.astype(np.uint32),
            "object": obj[tri_face].astype(np.uint32), "face": local[tri_face].astype(np.uint32),
            "back": back.astype(np.uint32)}


@frozen
def _settle(acc: "EmbreeAccel", x: Float) -> Bool:
    """One frozen query on a new accelerator. A frozen function's first call makes the literals
    of a new Mitsuba scene's objects opaque (Dr.Jit's registry traversal), so the layout it
    records is one that no later call has: the first frozen function of a render recorded
    twice (once a render, a single call of it) and the second render recorded it again."""
    import mitsuba as mi
    ray = mi.Ray3f(mi.Point3f(x, x, x), mi.Vector3f(x, x, x + 1.0))
    return Bool(acc.scene.ray_test(ray, mi.Bool(acc.coherent), mi.Bool(x > 0.0)))


#: The last scene's accelerator: ``(scene, EmbreeAccel)``; see :class:`EmbreeAccel`.
_last_embree: list = []


def build_embree(scene: Scene, grid: Grid) -> EmbreeAccel:
    """The Mitsuba scene of the polyhedra (one mesh; its vertices shared within a polyhedron).

    The same ``scene`` object as the last call's gets the same Mitsuba scene
    (with ``grid``); its ``build_s`` is then the time of this look-up.
    """
    import time
    t0 = time.perf_counter()
    if _last_embree and _last_embree[0][0] is scene:
        acc = dataclasses.replace(_last_embree[0][1], grid=grid)
        acc.triangles = _last_embree[0][1].triangles
        acc.build_s = time.perf_counter() - t0
        return acc
    mi = mitsuba()
    soup = triangles(scene)
    mesh = mi.Mesh("polyhedra", len(soup["positions"]), len(soup["faces"]), props=mi.Properties(),
                   has_vertex_normals=False, has_vertex_texcoords=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(soup["positions"].astype(np.float32).ravel())
    params["faces"] = mi.UInt32(soup["faces"].ravel())
    params.update()
    ms = mi.load_dict({"type": "scene", "polyhedra": mesh})
    size = float(np.max(scene.bounds[1] - scene.bounds[0]))
    acc = EmbreeAccel(grid, ms, device(UInt32, soup["object"]), device(UInt32, soup["face"]),
                      device(UInt32, soup["back"]),
                      dr.opaque(Float, 1e-6 * max(size, 1e-6)))
    dr.eval(acc.tri_obj, acc.tri_face, acc.tri_back)
    _settle(acc, dr.zeros(Float, 2))
    acc.triangles = len(soup["faces"])
    acc.build_s = time.perf_counter() - t0
    _last_embree[:] = [(scene, acc)]
    return acc


def build(scene: Scene, grid: Grid, kind: str = "grid") -> Accel:
    """The accelerator ``kind`` (:data:`ACCELS`) for a scene whose polyhedra ``grid`` holds."""
    validate(kind)
    return GridAccel(grid) if kind == "grid" else build_embree(scene, grid)


#: :func:`light_blockers` ``(ids=False)``: the segment is blocked, by an object not looked for.
SOME_BLOCKER = NONE - 2


def light_blockers(acc: Accel, p: Array3f, n: Array3f, obj: UInt32, lights, tmin, active, ids: bool = True) -> list:
    """Per point light (a position), the first blocker of the segment from each hit ``p`` to it.

    Hits whose face (normal ``n``) turns away from a light get no shadow ray
    and report :data:`NONE`: attached shadow is decided from the face plane,
    not from a blocker. The receiver ``obj`` is excluded (a convex object
    cannot shadow its own front face). ``ids=False``: only whether each segment
    is blocked (:meth:`Accel.blocked`), :data:`SOME_BLOCKER` where it is.
    """
    out = []
    for pos in lights:
        to_l = Array3f(*pos) - p
        dist = dr.norm(to_l)
        front = active & (dr.dot(n, to_l) > 0)
        if ids:
            out.append(acc.occluded(p, to_l / dist, dist, tmin=tmin, exclude=obj, active=front))
        else:
            hit = acc.blocked(p, to_l / dist, dist, tmin=tmin, exclude=obj, active=front)
            out.append(dr.select(hit, UInt32(SOME_BLOCKER), UInt32(NONE)))
    return out


def frozen(fn=None, *, wavefront: tuple[int, ...] = ()):
    """``fn(acc, ...)`` frozen (:func:`.common.freeze`) when ``acc`` may be frozen, else called as it is.

    Tracing the grid's nested loops in Python costs more than running them, so
    their functions are recorded once and replayed (DESIGN §9); so did tracing
    the Embree calls of the corner records (cubes 1024², bt 1×1: 0.8 s against
    0.4 s for the grid's frozen ones). ``wavefront``: the positions of the
    per-ray arguments after ``acc``, padded as :func:`.common.freeze` says.
    """
    if fn is None:
        return functools.partial(frozen, wavefront=wavefront)
    rec = freeze(fn, wavefront=tuple(i + 1 for i in wavefront))

    def call(acc: Accel, *args, **kwargs):
        return (rec if acc.freezable else fn)(acc, *args, **kwargs)
    functools.update_wrapper(call, fn)
    call.recording = rec.recording
    return call
