"""Reflection and refraction beams of the ray tree (paper §2.1.2, Figs. 7–8; DESIGN §5.4).

A region whose four corner rays hit one face of a mirror or of a glass block
is uniform only if the **whole ray tree** of its corner rays is (the records
of :mod:`.raytree`): at every node the four corner rays hit the same face of
the same object (or all miss), and the beam that bounds the region's rays
between the node's parent face and its own face holds no other object. The
colours still come from the rays themselves, so the beams only decide where
to subdivide, and refraction stays as exact as in ray tracing.

**Beams** (:func:`classify_trees`). One wavefront per depth over the (region,
node) pairs whose four corners agree. A node's beam starts on the quad of the
four corner hits on the parent's face, with the four secondary corner rays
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
  classified like a primary shadow beam (:func:`.classify.point_shadow`; "all
  four blocked by one object" only for beams with a point apex, no refraction
  on the way, where the convexity argument holds). Per sphere light, the far
  quad gets a soft-shadow beam (:func:`.softbeam.classify_regions`): lit,
  umbra, or a penumbra, which makes the region ambiguous above the pixel and is
  resolved at the pixel by the light fraction at its samples' secondary hits
  (as on diffuse faces, §3.3).

.. note::
   For pyramids (the camera's, and their reflections) the beam provably holds
   every ray of the region. For refracted rays it is the paper's claim (§2.1.2,
   Fig. 8) that the pseudo semi-pyramid contains them; the property test
   ``tests/test_specular.py`` checks the whole ray tree of 16×16 rays per
   uniform region against the classification.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import drjit as dr

from .. import beams
from ..backend import Array3f, Bool, Float, UInt32
from ..common import NONE, cat, f32, freeze, n_true, plane_t, total
from ..grid import Grid
from ..shading import DIELECTRIC, DIFFUSE, interface, reflect, refracted
from ..trace import plane_of
from . import softbeam
from .shadows import point_shadow
from .env import BeamEnv
from .raytree import FACE_CODES, MISS, NO_NODE, pack, tree_depth
from .regions import AMBIGUOUS_REFLECTION, AMBIGUOUS_REFRACTION, AMBIGUOUS_SHADOW, AMBIGUOUS_SPECULAR, LIT, SHADOW

#: Per-region flags reduce within a SIMD packet: an expanded reduction bakes the regions' count into
#: the kernel (a new kernel for every count; DESIGN §9).
LOCAL = dr.ReduceMode.Local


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



@dataclass(frozen=True)
class BeamTolerances:
    """The constants of the node beams: opaque values, inputs of the frozen function and not
    literals of its kernels (DESIGN §9, "Opaque values"); ``face_normals`` a part of its key."""

    lo: Array3f         # The grid's lower corner
    hi: Array3f         # Its upper corner
    size: Float         # The scene's largest extent
    tol: Float          # |eps|: the slack of the plane tests
    eps: Float          # The separating-plane tolerance of the beam walks
    face_normals: bool  # The polyhedra's face planes among the separating planes


@dataclass
class NodeBeam:
    """One ray-tree node per lane: the beam's near quad and rays, and what the four rays hit."""

    P: tuple            # The four corner hits on the parent face (A, B, C, D)
    D: tuple            # The four corner rays' directions
    n_src: Array3f      # The parent face's outward normal
    src: UInt32         # The parent object
    tgt: UInt32         # The object the four rays hit (NONE unless they agree and hit)
    tfc: UInt32         # Its face
    same: Bool          # The four corners' records agree
    miss: Bool          # ... and all four miss
    in_glass: Bool      # The rays travel inside a glass block


@freeze(wavefront=(2,))
def _node_beam(grid, beam_grid, nb: NodeBeam, c: BeamTolerances):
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
    P, Dv = nb.P, nb.D
    P0, P1, P2, P3 = P
    D0, D1, D2, D3 = Dv
    n_src, src, tgt, tfc, same, miss, in_glass = nb.n_src, nb.src, nb.tgt, nb.tfc, nb.same, nb.miss, nb.in_glass
    lo, hi, size, tol, eps, face_normals = c.lo, c.hi, c.size, c.tol, c.eps, c.face_normals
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


def _oriented_plane(n: Array3f, d: Float, inner: Array3f):
    flip = dr.dot(n, inner) - d > 0
    return dr.select(flip, -n, n), dr.select(flip, -d, d)


# ----------------------------------------------------------- classification
REFLECTION, REFRACTION = 1, 2   # branch of a node (its number's parity)


@dataclass
class TreeClass:
    """The ray-tree classification of regions on mirrors and glass (:func:`classify_trees`)."""

    ok: Bool             # The whole tree is uniform
    fail: UInt32         # The class that says which beam failed (0 where ok)
    codes: UInt32        # Per (region, node): the agreed record (tests)
    states: list         # Per light (point, then sphere), per (region, node): the light state
    penumbra: Bool       # The only failure is a sphere light's penumbra at a diffuse node
    object_tests: int = 0
    beams: dict = field(default_factory=lambda: {"reflection": 0, "refraction": 0, "shadow": 0})
    soft: dict = field(default_factory=lambda: {"beams": 0, "object_tests": 0, "umbra_segments": 0})

    def add_to(self, stats) -> None:
        """Add the counts to the render's :class:`.regions.Stats`."""
        stats.object_tests += self.object_tests
        for k, v in self.beams.items():
            stats.beams[k] += v
        for k, v in self.soft.items():
            stats.soft[k] += v


@dataclass
class Hits:
    """The (region, node) lanes of one depth whose four corner rays hit one face."""

    r: UInt32            # The region of the lane
    node: UInt32         # Its heap node
    tgt: UInt32          # The object hit
    tfc: UInt32          # Its face
    n_t: Array3f         # The face's outward normal
    H: list              # The four corner hits on it
    D: list              # The four corner rays' directions
    inside: UInt32       # The glass the rays travel in (NONE: air)
    apex: Bool           # The beam has a point apex (no refraction on the way)
    crow: list           # Per corner: its ray-tree record row


def classify_trees(env: BeamEnv, lat, ids, dirs, obj: UInt32, face: UInt32, active: Bool) -> TreeClass:
    """Beams of the ray trees of regions on a mirror or glass face (one wavefront per tree depth).

    Args:
        env: the render's constants.
        lat: the chunk's lattice, with its ray-tree records.
        ids: lattice indices of the corners A, B, C, D (one lane per region).
        dirs: directions of the four corner rays.
        obj, face: the first hit, common to the four corners.
        active: regions to classify (first hit specular, vision beam uniform).
    """
    n_reg = dr.width(obj)
    K = lat.trees.nodes
    out = TreeClass(Bool(False), dr.zeros(UInt32, n_reg), dr.full(UInt32, NO_NODE, n_reg * K),
                    [dr.zeros(UInt32, n_reg * K) for _ in env.state_lights], Bool(False))
    pen = dr.zeros(UInt32, n_reg)
    active = Bool(active) & Bool(env.specular_beams)
    if lat.trees.rows == 0 or n_true(active) == 0:
        out.ok = out.penumbra = active & Bool(False)
        return out
    rows = [dr.gather(UInt32, lat.spec_row, i, active) for i in ids]
    have = active
    for rw in rows:
        have &= rw != NONE
    beyond = Bool(False)
    for rw in rows:
        beyond |= dr.gather(UInt32, lat.trees.beyond, rw, have) != 0
    dr.scatter(out.fail, UInt32(AMBIGUOUS_SPECULAR), dr.arange(UInt32, n_reg), active & (~have | beyond))
    hits = _first_hits(env, lat, dirs, obj, face, rows, have & ~beyond, out, K)
    consts = BeamTolerances(env.ctx.grid.lo_v, env.ctx.grid.hi_v, f32(env.size), f32(abs(env.eps)), f32(env.eps),
                            env.s.face_normals)
    for depth in range(2, tree_depth(env.ctx.max_depth) + 1):
        if dr.width(hits.r) == 0:
            break
        nodes = _children(env, lat, hits, K, out)
        if nodes is None:
            break
        hits = _node_beams(env, lat, nodes, K, consts, out, pen, last=depth == env.ctx.max_depth)
        if hits is None:
            break
    ok = active & (out.fail == 0)
    out.ok, out.penumbra = ok & (pen == 0), ok & (pen != 0)
    return out


def _first_hits(env: BeamEnv, lat, dirs, obj, face, rows, sel_mask, out: TreeClass, K: int) -> Hits:
    """Depth 1: the camera's pyramid, its corner hits on the specular face."""
    grid = env.ctx.grid
    sel = dr.compress(sel_mask)
    eye = env.frame.device.eye
    node = dr.zeros(UInt32, dr.width(sel))
    tgt = dr.gather(UInt32, obj, sel)
    tfc = dr.gather(UInt32, face, sel)
    n_t, d_t = plane_of(grid, tgt, tfc, Bool(True))
    dr.eval(*dirs)      # in one kernel, not one a corner (a gather evaluates its source)
    Dv = [dr.gather(Array3f, dv, sel) for dv in dirs]
    H = [eye + dv * plane_t(n_t, d_t, eye, dv) for dv in Dv]
    dr.scatter(out.codes, pack(tgt, tfc), sel * K + node)
    return Hits(sel, node, tgt, tfc, n_t, H, Dv, dr.full(UInt32, NONE, dr.width(sel)),
                dr.full(Bool, True, dr.width(sel)), [dr.gather(UInt32, rw, sel) for rw in rows])


def _children(env: BeamEnv, lat, h: Hits, K: int, out: TreeClass):
    """The reflected and refracted children of the lanes whose four corners all have that child."""
    ctx = env.ctx
    mat = ctx.material(h.tgt, Bool(True))
    kind = ctx.kind(mat, Bool(True))
    ior = dr.gather(Float, ctx.mat_ior, mat, kind == DIELECTRIC)
    in_glass = h.inside != NONE
    parts = []
    for branch in (REFLECTION, REFRACTION):
        child = h.node * 2 + branch
        exists = [dr.gather(UInt32, lat.trees.code, rw * K + child) != NO_NODE for rw in h.crow]
        all_e = exists[0] & exists[1] & exists[2] & exists[3]
        any_e = exists[0] | exists[1] | exists[2] | exists[3]
        cls = AMBIGUOUS_REFLECTION if branch == REFLECTION else AMBIGUOUS_REFRACTION
        dr.scatter_reduce(dr.ReduceOp.Max, out.fail, UInt32(cls), h.r, any_e & ~all_e, mode=LOCAL)
        idx = dr.compress(all_e)
        if dr.width(idx) == 0:
            continue
        g = lambda v: dr.gather(type(v), v, idx)  # noqa: E731
        Dn = []
        for dv in h.D:
            itf = interface(g(dv), g(h.n_t), g(ior), g(in_glass))
            Dn.append(reflect(g(dv), itf.n_in) if branch == REFLECTION else refracted(g(dv), itf))
        ig = g(h.inside) != NONE
        new_in = dr.select(ig, g(h.tgt), NONE) if branch == REFLECTION else dr.select(ig, NONE, g(h.tgt))
        parts.append(dict(r=g(h.r), node=g(child), P=[g(p) for p in h.H], D=Dn, n_src=g(h.n_t), src=g(h.tgt),
                          inside=UInt32(new_in), apex=g(h.apex) & (branch == REFLECTION),
                          crow=[g(c) for c in h.crow]))
    if not parts:
        return None
    dr.eval(parts)      # every part of every field in one kernel (each field's was a kernel of its own)
    lanes = {key: cat([p_[key] for p_ in parts]) for key in ("r", "node", "n_src", "src", "inside", "apex")}
    for key in ("P", "D", "crow"):
        lanes[key] = [cat([p_[key][i] for p_ in parts]) for i in range(4)]
    return lanes


def _node_beams(env: BeamEnv, lat, L: dict, K: int, consts: BeamTolerances, out: TreeClass, pen: UInt32,
                last: bool):
    """One depth's nodes: the four corners agree, the node's beam is uniform, the shadow beams at
    diffuse nodes; returns the next depth's :class:`Hits` (specular nodes), or ``None``."""
    r, node, inside, apex, P, Dv, crow = L["r"], L["node"], L["inside"], L["apex"], L["P"], L["D"], L["crow"]
    kind_cls = dr.select((node & 1) == 1, UInt32(AMBIGUOUS_REFLECTION), UInt32(AMBIGUOUS_REFRACTION))
    # ---------------------------------------- the four corners agree
    cc = [dr.gather(UInt32, lat.trees.code, rw * K + node) for rw in crow]
    same = (cc[0] == cc[1]) & (cc[0] == cc[2]) & (cc[0] == cc[3])
    code = cc[0]
    miss = same & (code == MISS)
    tgt = dr.select(same & ~miss, code // FACE_CODES, NONE)
    tfc = dr.select(same & ~miss, code % FACE_CODES, NONE)
    hitf = same & ~miss
    # ---------------------------------------- the beam, and objects in it
    nb = NodeBeam(tuple(P), tuple(Dv), L["n_src"], L["src"], tgt, tfc, same, miss, inside != NONE)
    ok, tests, F, n_face, d_face = _node_beam(env.ctx.grid, env.beam_grid, nb, consts)
    out.object_tests += total(tests)
    n_refl = n_true(same & ((node & 1) == 1))
    out.beams["reflection"] += n_refl
    out.beams["refraction"] += n_true(same) - n_refl
    dr.scatter_reduce(dr.ReduceOp.Max, out.fail, kind_cls, r, ~ok, mode=LOCAL)
    dr.scatter(out.codes, code, r * K + node, ok)
    # ---------------------------------------- shadow beams at diffuse nodes
    t_kind = env.ctx.kind(env.ctx.material(tgt, hitf), hitf)
    diffuse = ok & hitf & (t_kind == DIFFUSE)
    _node_shadows(env, lat, DiffuseNodes(r, node, crow, F, n_face, d_face, tgt, apex, diffuse), K, out, pen)
    # ---------------------------------------- next depth: specular hits
    if last:
        return None
    idx = dr.compress(ok & hitf & (t_kind != DIFFUSE))
    g = lambda v: dr.gather(type(v), v, idx)  # noqa: E731
    H = [g(P[i] + Dv[i] * plane_t(n_face, d_face, P[i], Dv[i])) for i in range(4)]
    Dv = [g(dv) for dv in Dv]
    crow = [g(c) for c in crow]
    r, node, tgt, tfc, inside, apex = g(r), g(node), g(tgt), g(tfc), g(inside), g(apex)
    # The target's outward normal (n_f was oriented away from the beam: the same for a hit from outside).
    n_t, _ = plane_of(env.ctx.grid, tgt, tfc, Bool(True))
    dr.eval(r, node, tgt, tfc, inside, apex, n_t, *H, *Dv, *crow)
    return Hits(r, node, tgt, tfc, n_t, H, Dv, inside, apex, crow)


@dataclass
class DiffuseNodes:
    """The (region, node) lanes of one depth whose node beam ends on a diffuse face."""

    r: UInt32            # The region of the lane
    node: UInt32         # Its heap node
    crow: list           # Per corner: its ray-tree record row
    F: list              # The node beam's far quad on the face
    n_face: Array3f      # The face's outward plane
    d_face: Float
    tgt: UInt32          # The object
    apex: Bool           # The beam has a point apex (no refraction on the way)
    diffuse: Bool        # The lane is such a node (ok, hit, diffuse)


def _node_shadows(env: BeamEnv, lat, nd: DiffuseNodes, K: int, out: TreeClass, pen: UInt32) -> None:
    """Per light, the shadow beam of the far quad ``F`` of every diffuse node (point lights:
    :func:`.shadows.point_shadow`; sphere lights: the soft-shadow beam, valid for any convex quad
    that holds the hits of the region's rays, which the far quad does by the node beam)."""
    r, node, crow, F, n_face, d_face, tgt, apex, diffuse = \
        nd.r, nd.node, nd.crow, nd.F, nd.n_face, nd.d_face, nd.tgt, nd.apex, nd.diffuse
    for k_l in range(len(env.point_lights)):
        bl = [dr.gather(UInt32, lat.trees.blockers[k_l], rw * K + node, diffuse) for rw in crow]
        sh = point_shadow(env, env.point_positions[k_l], F, (n_face, d_face), tgt, bl, diffuse, apex=apex)
        out.object_tests += total(sh.tests)
        out.beams["shadow"] += n_true(sh.need)
        dr.scatter_reduce(dr.ReduceOp.Max, out.fail, UInt32(AMBIGUOUS_SHADOW), r, diffuse & ~sh.ok, mode=LOCAL)
        dr.scatter(out.states[k_l], dr.select(sh.lit, UInt32(LIT), UInt32(SHADOW)), r * K + node, diffuse)
    for k_s, li in enumerate(env.sphere_lights):
        sc = softbeam.classify_regions(env.beam_grid, env.scene.lights[li], F, n_face, d_face, tgt, diffuse,
                                       env.eps, env.s.face_normals, env.ctx.tmin)
        sc.add_to(out.soft)
        dr.scatter(pen, 1, r, diffuse & ~sc.ok)
        dr.scatter(out.states[len(env.point_lights) + k_s], sc.state, r * K + node, diffuse)
