"""Reflection and refraction beams of the beam tracer (paper §2.1.2, Figs. 7–8; DESIGN §5.4).

A region whose four corner rays hit one face of a mirror or of a glass block
is uniform only if the **whole ray tree** of its corner rays is: at every node
the four corner rays hit the same face of the same object (or all miss), and
the beam that bounds the region's rays between the node's parent face and its
own face holds no other object. The colours still come from the rays
themselves (the renderer traces the secondary rays of every sample), so the
beams only decide where to subdivide, and refraction stays as exact as in ray
tracing (§3.2).

**Ray-tree corner records.** A corner ray whose first hit is specular gets a
record of its ray tree (:func:`trace_tree`), one wavefront per depth: nodes in
heap order (node ``k``: reflected child ``2k + 1``, refracted child
``2k + 2``), per node the packed ``object, face`` hit (:data:`NO_NODE` where
the branch does not exist, :data:`MISS` where its ray leaves the scene), and at
diffuse nodes, per point light, the first blocker. The records of the trees
live in a table beside the chunk's lattice (only corners on mirrors and glass
have one); trees deeper than :data:`MAX_TREE_DEPTH` are cut there and their
regions are ambiguous (a conservative cap).

**Beams** (:func:`classify`). One wavefront per depth over the (region, node)
pairs whose four corners agree. A node's beam starts on the quad of the four
corner hits on the parent's face, with the four secondary corner rays
(reflected, or refracted with exact Fresnel and total internal reflection):

- Each side plane goes through an edge of the quad and the *outer* of the two
  corner rays of that edge (Fig. 8.b–c). For a reflection of a pyramid the two
  coincide with the plane through the virtual eye (the apex mirrored in the
  face plane, Fig. 7), so one construction serves both. With the near plane
  (the parent face) and the far cap (the plane of the face the four rays hit,
  or a plane beyond the scene bounds when all four miss) the beam is a convex
  hexahedron: the four lateral edges (intersections of adjacent side planes)
  cut the far quad from the cap, and all eight vertices must satisfy all six
  planes (else ambiguous).
- In air the beam must hold no object but the two it joins (test:
  :meth:`.beams.Beam.frustum` and :func:`.beams.beam_blocked`, the separating
  planes of the vision beams); inside a glass block (after a refraction, or a total or
  Fresnel internal reflection) no other object can be inside, and the rays
  leave through one face if the far quad lies in that face (the pass through
  the convex polyhedron, Fig. 8.d–e).
- In every case the far quad must lie inside the face hit, so that no ray of
  the beam slips past the face's edges.
- At a diffuse node, per point light, the shadow beam of the far quad is
  classified like a primary shadow beam (attached; all lit and the pyramid
  light–quad empty; all four blocked by one object, only for beams with a
  point apex (no refraction on the way), where the convexity argument holds).
  Per sphere light, the far quad gets a soft-shadow beam
  (:func:`.soft.classify_regions`): lit, umbra, or a penumbra, which makes
  the region ambiguous above the pixel and is resolved at the pixel by the
  light fraction at its samples' secondary hits (as on diffuse faces, §3.3).

.. note::
   For pyramids (the camera's, and their reflections) the beam provably holds
   every ray of the region. For refracted rays it is the paper's claim (§2.1.2,
   Fig. 8) that the pseudo semi-pyramid contains them; the property test
   ``tests/test_specular.py`` checks the whole ray tree of 16×16 rays per
   uniform region against the classification.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from . import beams
from .backend import Array3f, Bool, Float, UInt32
from .grid import Grid
from .shading import DIELECTRIC, DIFFUSE, concat, fresnel, reflect, refract
from .trace import NONE, exit_point, hit, light_blockers, plane_of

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
    return max(len(o.polyhedron.faces) for o in scene.objects) < FACE_CODES and len(scene.objects) < (1 << 23)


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
        if depth > 1:
            obj, face = UInt32(NONE), UInt32(NONE)
        dr.make_opaque(o, d, obj, face, inside, exclude)   # the same recording at every depth
        obj, face, p, blk, spec, refl_d, refr_d, refr_ok = _tree_step(
            ctx.grid, ctx.obj_material, ctx.mat_kind, ctx.mat_ior, o, d, obj, face, inside, exclude,
            lights, float(ctx.tmin), depth == 1)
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
                parts.append([dr.gather(type(v), v, idx) for v in (p, dn, row, node * 2 + branch, ins, exc)])
        if not parts:
            break
        o, d, row, node, inside, exclude = (concat([pt[j] for pt in parts]) if len(parts) > 1 else parts[0][j]
                                            for j in range(6))
        dr.eval(o, d, row, node, inside, exclude)
    dr.eval(code, beyond, *blockers)
    return code, blockers, beyond


@dr.freeze
def _tree_step(grid, obj_material, mat_kind, mat_ior, o, d, obj, face, inside, exclude, lights, tmin, first):
    """One depth of :func:`trace_tree` (frozen: recorded once, replayed for every depth and level).

    Returns the hits, their points, the first blocker per light at diffuse
    hits (``NONE``: lit or turned away), which hits are specular, and the
    reflected and refracted directions (with whether refraction exists).
    """
    in_glass = inside != NONE
    if first:   # the camera ray's hit is known: a ray-plane intersection, as in radiance
        known = obj != NONE
        n_k, d_k = plane_of(grid, obj, face, known)
        t = dr.select(known, (d_k - dr.dot(n_k, o)) / dr.dot(n_k, d), dr.inf)
    else:
        t_air, obj_air, face_air = hit(grid, o, d, tmin=tmin, exclude=exclude, active=~in_glass)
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
    blk = light_blockers(grid, p, n_out, obj, lights, tmin, diffuse)
    spec = found & (kind != DIFFUSE)
    glass = found & (kind == DIELECTRIC)
    ior = dr.gather(Float, mat_ior, mat, glass)
    n_in = dr.select(in_glass, -n_out, n_out)
    eta = dr.select(in_glass, dr.rcp(ior), ior)
    cosi = dr.abs(dr.dot(d, n_out))
    F, cos_t = fresnel(cosi, eta)
    refl_d = reflect(d, n_in)
    refr_d = dr.normalize(refract(d, n_in, eta, cosi, cos_t))
    return obj, face, p, blk, spec, refl_d, refr_d, glass & (F < 1.0)


def record_corners(tr, lat, todo: UInt32, o: Array3f, d: Array3f, obj: UInt32, face: UInt32) -> None:
    """Hook of ``_BeamTracer._trace_corners``: ray trees of new lattice points on mirrors and glass."""
    if not tr.specular_beams:
        return
    spec = (obj != NONE) & ~dr.gather(Bool, tr.obj_diffuse, obj, obj != NONE)
    sel = dr.compress(spec)
    if dr.width(sel) == 0:
        return
    lights = tuple(tuple(float(x) for x in tr.scene.lights[li].position) for li in tr.point_lights)
    code, blk, beyond = trace_tree(tr.ctx, dr.gather(Array3f, o, sel), dr.gather(Array3f, d, sel),
                                   dr.gather(UInt32, obj, sel), dr.gather(UInt32, face, sel), lights)
    rows = lat.trees.append(code, blk, beyond)
    dr.scatter(lat.spec_row, rows, dr.gather(UInt32, todo, sel))
    dr.eval(lat.spec_row)
    tr.stats.tree_rays += int(np.count_nonzero(np.array(code) != NO_NODE)) - dr.width(sel)


# ----------------------------------------------------------------- geometry
def _oriented(n: Array3f, p: Array3f, inner: Array3f):
    """Plane ``(n, n · p)`` through ``p`` with ``inner`` on its negative side."""
    flip = dr.dot(n, inner - p) > 0
    n = dr.select(flip, -n, n)
    return n, dr.dot(n, p)


def side_planes(P, Dv):
    """The four side planes of the beam from quad ``P`` along corner rays ``Dv`` (Fig. 8.b–c).

    Each plane contains an edge of the quad and one of the edge's two corner
    rays: the outer one, the plane that has the other ray on its inner side.
    """
    centre = (P[0] + P[1] + P[2] + P[3]) * 0.25
    planes = []
    for i in range(4):
        j = (i + 1) % 4
        e = P[j] - P[i]
        n1, _ = _oriented(dr.normalize(dr.cross(e, Dv[i])), P[i], centre)
        n2, _ = _oriented(dr.normalize(dr.cross(e, Dv[j])), P[i], centre)
        n = dr.select(dr.dot(n1, Dv[j]) <= dr.dot(n2, Dv[i]), n1, n2)
        planes.append((n, dr.dot(n, P[i])))
    return planes


def far_quad(P, Dv, sides, n_f: Array3f, d_f: Float):
    """The far quad: the lateral edges (adjacent side planes meet) cut by the far plane.

    Returns ``(F, ok)``; ``ok`` is false where a lateral edge does not reach
    the far plane ahead of the quad.
    """
    F = []
    ok = Bool(True)
    for i in range(4):
        na, nb = sides[(i + 3) % 4][0], sides[i][0]
        u = dr.cross(na, nb)
        u = dr.select(dr.dot(u, Dv[i]) < 0, -u, u)
        den = dr.dot(n_f, u)
        t = (d_f - dr.dot(n_f, P[i])) / den
        ok &= (dr.abs(den) > 1e-12) & (t > 0) & (dr.dot(u, Dv[i]) > 0)
        F.append(P[i] + u * t)
    return F, ok


@dr.syntax
def inside_object(grid: Grid, obj: UInt32, p: Array3f, tol: float, active: Bool) -> Bool:
    """Whether ``p`` is within ``tol`` of convex polyhedron ``obj`` (inside every face plane)."""
    j = dr.gather(UInt32, grid.first_plane, obj, active)
    end = dr.gather(UInt32, grid.first_plane, obj + 1, active)
    ok = Bool(active)
    while ok & (j < end):
        plane = dr.gather(beams.Array4f, grid.planes, j)
        ok &= plane.x * p.x + plane.y * p.y + plane.z * p.z - plane.w <= tol
        j += 1
    return ok


@dr.freeze
def _node_beam(grid, beam_grid, P0, P1, P2, P3, D0, D1, D2, D3, n_src, src, tgt, tfc, same, miss, in_glass,
               lo, hi, size, tol, eps, face_normals):
    """The beam of one ray-tree node per lane, and whether it is uniform (frozen).

    Side planes from the quad ``P`` and the corner rays ``D`` (:func:`side_planes`),
    the near plane (the parent face), the far cap (the face hit, or beyond the
    scene bounds on a miss), the far quad; the eight vertices must satisfy the
    six planes and the far quad must lie in the face hit. In air the beam must
    hold no object but ``src`` and ``tgt``.

    Returns:
        ``(ok, tests, F, n_face, d_face)``: ``F`` the far quad, ``(n_face,
        d_face)`` the outward plane of the face hit.
    """
    P, Dv = (P0, P1, P2, P3), (D0, D1, D2, D3)
    hitf = same & ~miss
    sides = side_planes(P, Dv)
    centre = (P0 + P1 + P2 + P3) * 0.25
    ahead = (D0 + D1 + D2 + D3) * 0.25
    n0 = dr.select(dr.dot(n_src, ahead) > 0, -n_src, n_src)
    near = (n0, dr.dot(n0, centre))
    n_face, d_face = plane_of(grid, tgt, tfc, hitf)
    axis = dr.normalize(D0 + D1 + D2 + D3)
    bound = Float(-dr.inf)
    for x in (lo[0], hi[0]):
        for y in (lo[1], hi[1]):
            for z in (lo[2], hi[2]):
                bound = dr.maximum(bound, dr.dot(axis, Array3f(x, y, z)))
    n_f = dr.select(hitf, n_face, axis)
    d_f = dr.select(hitf, d_face, bound + 0.01 * size)
    n_f, d_f = _oriented_plane(n_f, d_f, centre)
    F, ok_f = far_quad(P, Dv, sides, n_f, d_f)
    ok = same & ok_f
    planes = [near, (n_f, d_f)] + sides
    for v in list(P) + F:
        for n_p, d_p in planes:
            ok &= dr.dot(n_p, v) - d_p <= 10 * tol + 1e-5 * dr.norm(v - centre)
    # The far quad inside the face hit (so no ray slips past its edges).
    for v in F:
        ok &= inside_object(grid, tgt, v, tol, hitf) | miss
    # Objects in the beam (in air; nothing else can be inside a glass block).
    test = ok & ~in_glass
    beam = beams.Beam.frustum(P, F, near, (n_f, d_f))
    blocked, tests, _ = beams.beam_blocked(beam_grid, beam, src, eps, face_normals, test, tgt)
    ok &= in_glass | ~blocked
    return ok, tests, F, n_face, d_face


# ----------------------------------------------------------- classification
REFLECTION, REFRACTION = 1, 2   # branch of a node (its number's parity)


def classify(tr, lat, ids, dirs, obj: UInt32, face: UInt32, active: Bool):
    """Beams of the ray trees of regions on a mirror or glass face (one wavefront per tree depth).

    Args:
        tr: the beam tracer (scene, context, settings, statistics).
        lat: the chunk's lattice, with its ray-tree records.
        ids: lattice indices of the corners A, B, C, D (one lane per region).
        dirs: directions of the four corner rays.
        obj, face: the first hit, common to the four corners.
        active: regions to classify (first hit specular, vision beam uniform).

    Returns:
        ``(ok, fail, codes, states, penumbra)``: ``ok`` where the whole tree is
        uniform; ``fail`` the region class that says which beam failed (0
        where ok); ``codes``/``states`` the per-node records and per-light
        states (``[region · nodes + node]``, lights in the order of
        ``tr.state_lights``: point lights, then sphere lights), for tests;
        ``penumbra`` where the only failure is a sphere light's penumbra at
        a diffuse node (uniform at the pixel: its samples' secondary rays
        compute their light fraction, :func:`.soft.point_fraction`).
    """
    from .beamtracer import AMBIGUOUS_REFLECTION, AMBIGUOUS_REFRACTION, AMBIGUOUS_SHADOW, AMBIGUOUS_SPECULAR, LIT
    from . import soft
    ctx, grid, s = tr.ctx, tr.ctx.grid, tr.s
    n_reg = dr.width(obj)
    K = lat.trees.nodes
    fail = dr.zeros(UInt32, n_reg)
    pen = dr.zeros(UInt32, n_reg)
    states = [dr.zeros(UInt32, n_reg * K) for _ in tr.state_lights]
    codes = dr.full(UInt32, NO_NODE, n_reg * K)
    active = Bool(active) & Bool(tr.specular_beams)
    if lat.trees.rows == 0 or _count(active) == 0:
        none = active & Bool(False)
        return none, fail, codes, states, none
    rows = [dr.gather(UInt32, lat.spec_row, i, active) for i in ids]
    have = active
    for rw in rows:
        have &= rw != NONE
    beyond = Bool(False)
    for rw in rows:
        beyond |= dr.gather(UInt32, lat.trees.beyond, rw, have) != 0
    dr.scatter(fail, UInt32(AMBIGUOUS_SPECULAR), dr.arange(UInt32, n_reg), active & (~have | beyond))
    eps = tr.eps
    tol = abs(eps)
    size = float(np.max(tr.scene.bounds[1] - tr.scene.bounds[0]))

    # ---- depth 1: the camera's pyramid, hits on the specular face ----
    sel = dr.compress(have & ~beyond)
    eye = Array3f(*map(float, tr.frame.eye))
    r = sel
    node = dr.zeros(UInt32, dr.width(sel))
    tgt = dr.gather(UInt32, obj, sel)
    tfc = dr.gather(UInt32, face, sel)
    n_t, d_t = plane_of(grid, tgt, tfc, Bool(True))
    Dv = [dr.gather(Array3f, dv, sel) for dv in dirs]
    H = [eye + dv * ((d_t - dr.dot(n_t, eye)) / dr.dot(n_t, dv)) for dv in Dv]
    inside = dr.full(UInt32, NONE, dr.width(sel))
    apex = dr.full(Bool, True, dr.width(sel))
    crow = [dr.gather(UInt32, rw, sel) for rw in rows]
    dr.scatter(codes, pack(tgt, tfc), r * K + node)
    for depth in range(2, tree_depth(ctx.max_depth) + 1):
        if dr.width(r) == 0:
            break
        # ---------------------------------------- children of the lanes
        mat = ctx.material(tgt, Bool(True))
        kind = ctx.kind(mat, Bool(True))
        in_glass = inside != NONE
        n_in = dr.select(in_glass, -n_t, n_t)
        ior = dr.gather(Float, ctx.mat_ior, mat, kind == DIELECTRIC)
        eta = dr.select(in_glass, dr.rcp(ior), ior)
        parts = []
        for branch in (REFLECTION, REFRACTION):
            child = node * 2 + branch
            exists = [dr.gather(UInt32, lat.trees.code, rw * K + child) != NO_NODE for rw in crow]
            all_e = exists[0] & exists[1] & exists[2] & exists[3]
            any_e = exists[0] | exists[1] | exists[2] | exists[3]
            cls = AMBIGUOUS_REFLECTION if branch == REFLECTION else AMBIGUOUS_REFRACTION
            dr.scatter_reduce(dr.ReduceOp.Max, fail, UInt32(cls), r, any_e & ~all_e)
            idx = dr.compress(all_e)
            if dr.width(idx) == 0:
                continue
            g = lambda v: dr.gather(type(v), v, idx)  # noqa: E731
            Dn = []
            for dv in Dv:
                dv = g(dv)
                nn = g(n_in)
                if branch == REFLECTION:
                    Dn.append(reflect(dv, nn))
                else:
                    cosi = dr.abs(dr.dot(dv, nn))
                    _, cos_t = fresnel(cosi, g(eta))
                    Dn.append(dr.normalize(refract(dv, nn, g(eta), cosi, cos_t)))
            ins = g(inside)
            ig = ins != NONE
            if branch == REFLECTION:
                new_in = dr.select(ig, g(tgt), NONE)
            else:
                new_in = dr.select(ig, NONE, g(tgt))
            parts.append(dict(r=g(r), node=g(child), P=[g(h) for h in H], D=Dn, n_src=g(n_t),
                              src=g(tgt), inside=UInt32(new_in), apex=g(apex) & (branch == REFLECTION),
                              crow=[g(c) for c in crow]))
        if not parts:
            break
        L = {key: _cat([p_[key] for p_ in parts]) for key in ("r", "node", "n_src", "src", "inside", "apex")}
        P = [_cat([p_["P"][i] for p_ in parts]) for i in range(4)]
        Dv = [_cat([p_["D"][i] for p_ in parts]) for i in range(4)]
        crow = [_cat([p_["crow"][i] for p_ in parts]) for i in range(4)]
        r, node, inside, apex = L["r"], L["node"], L["inside"], L["apex"]
        n = dr.width(r)
        kind_cls = dr.select((node & 1) == 1, UInt32(AMBIGUOUS_REFLECTION), UInt32(AMBIGUOUS_REFRACTION))
        # ---------------------------------------- the four corners agree
        cc = [dr.gather(UInt32, lat.trees.code, rw * K + node) for rw in crow]
        same = (cc[0] == cc[1]) & (cc[0] == cc[2]) & (cc[0] == cc[3])
        code = cc[0]
        miss = same & (code == MISS)
        tgt = dr.select(same & ~miss, code // FACE_CODES, NONE)
        tfc = dr.select(same & ~miss, code % FACE_CODES, NONE)
        hitf = same & ~miss
        in_glass = inside != NONE
        # ---------------------------------------- the beam, and objects in it
        ok, tests, F, n_face, d_face = _node_beam(
            grid, tr.beam_grid, *P, *Dv, L["n_src"], L["src"], tgt, tfc, same, miss, in_glass,
            tuple(float(x) for x in grid.lo), tuple(float(x) for x in grid.hi), size, tol, eps, s.face_normals)
        tr.stats.object_tests += _total(tests)
        n_refl = _count(same & ((node & 1) == 1))
        tr.stats.beams["reflection"] += n_refl
        tr.stats.beams["refraction"] += _count(same) - n_refl
        dr.scatter_reduce(dr.ReduceOp.Max, fail, kind_cls, r, ~ok)
        dr.scatter(codes, code, r * K + node, ok)
        # ---------------------------------------- shadow beams at diffuse nodes
        t_mat = ctx.material(tgt, hitf)
        t_kind = ctx.kind(t_mat, hitf)
        diffuse = ok & hitf & (t_kind == DIFFUSE)
        for k_l, li in enumerate(tr.point_lights):
            S_pos = Array3f(*tr.scene.lights[li].position)
            bl = [dr.gather(UInt32, lat.trees.blockers[k_l], rw * K + node, diffuse) for rw in crow]
            attached = dr.dot(n_face, S_pos) - d_face <= 0
            all_lit = (bl[0] == NONE) & (bl[1] == NONE) & (bl[2] == NONE) & (bl[3] == NONE)
            same_blk = (bl[0] == bl[1]) & (bl[0] == bl[2]) & (bl[0] == bl[3]) & (bl[0] != NONE)
            need = diffuse & ~attached & all_lit
            sblocked, stests, _ = beams.blocked(tr.beam_grid, S_pos, F, n_face, d_face, tgt, eps, s.face_normals,
                                                need)
            tr.stats.object_tests += _total(stests)
            tr.stats.beams["shadow"] += _count(need)
            lit = need & ~sblocked
            dark = attached | (same_blk & apex)
            dr.scatter_reduce(dr.ReduceOp.Max, fail, UInt32(AMBIGUOUS_SHADOW), r, diffuse & ~(lit | dark))
            dr.scatter(states[k_l], dr.select(lit, UInt32(LIT), UInt32(0)), r * K + node, diffuse)
        # Sphere lights: the soft-shadow beam of the far quad (§3.2; valid for any convex quad that
        # holds the hits of the region's rays: the far quad does, by the node beam).
        for k_s, li in enumerate(tr.sphere_lights):
            st, sok, _lists = soft.classify_regions(tr.beam_grid, tr.scene.lights[li], F, n_face, d_face, tgt,
                                                    diffuse, eps, s.face_normals, float(ctx.tmin), tr.stats.soft)
            dr.scatter(pen, 1, r, diffuse & ~sok)
            dr.scatter(states[len(tr.point_lights) + k_s], st, r * K + node, diffuse)
        # ---------------------------------------- next depth: specular hits
        nxt = ok & hitf & (t_kind != DIFFUSE)
        if depth == ctx.max_depth:
            break
        idx = dr.compress(nxt)
        g = lambda v: dr.gather(type(v), v, idx)  # noqa: E731
        ts = [(d_face - dr.dot(n_face, P[i])) / dr.dot(n_face, Dv[i]) for i in range(4)]
        H = [g(P[i] + Dv[i] * ts[i]) for i in range(4)]
        Dv = [g(dv) for dv in Dv]
        crow = [g(c) for c in crow]
        r, node, tgt, tfc, inside, apex = g(r), g(node), g(tgt), g(tfc), g(inside), g(apex)
        # The target's outward normal (n_f was oriented away from the beam: the same for a hit from outside).
        n_t, _ = plane_of(grid, tgt, tfc, Bool(True))
        dr.eval(r, node, tgt, tfc, inside, apex, n_t, *H, *Dv, *crow)
    ok = active & (fail == 0)
    return ok & (pen == 0), fail, codes, states, ok & (pen != 0)


def _oriented_plane(n: Array3f, d: Float, inner: Array3f):
    flip = dr.dot(n, inner) - d > 0
    return dr.select(flip, -n, n), dr.select(flip, -d, d)


def _cat(vals):
    return vals[0] if len(vals) == 1 else concat(vals)


def _count(mask) -> int:
    return int(np.array(dr.count(mask)).ravel()[0]) if dr.width(mask) else 0


def _total(x) -> int:
    return int(np.array(dr.sum(x)).ravel()[0]) if dr.width(x) else 0
