"""The class of every region of a level: vision, shadow, soft-shadow and ray-tree beams (paper §2.1, §3.2; DESIGN §5.2–5.3).

Per level, for all regions at once (one wavefront each):

- vision (Fig. 2): different objects or some misses (case 1), or different
  faces of one object (case 2): ambiguous. All four on one face (case 3): the
  pyramid eye–ABCD, truncated at the face plane, must contain no other object.
  No hit at all (case 4): the same test with the pyramid truncated at the
  virtual background plane (parallel to the image plane through the grid
  corner farthest from the eye, Fig. 5).
- shadows, per point light, for case-3 regions (:func:`.shadows.point_shadow`).
- soft shadows, per sphere light, for case-3 regions
  (:func:`.softbeam.classify_regions`); a penumbra at or below the pixel is
  not subdivided further (§3.3): its samples get the received fraction.
- on a mirror or glass face: the vision beam as in case 3, then the
  reflection and refraction beams of the whole ray tree
  (:func:`.reflection.classify_trees`).

A region is uniform only if every one of its beams is; otherwise its class
names the beam that failed, by the priority of :data:`.regions.PRIORITY`.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from .. import beams
from ..backend import Array3f, Bool, UInt32
from ..camera import generate_rays
from ..common import NONE, device, n_true, total, u32
from ..trace import plane_of
from . import softbeam
from .env import BeamEnv
from .lattice import Lattice
from .reflection import classify_trees
from .regions import (AMBIGUOUS_PENUMBRA, AMBIGUOUS_SHADOW, AMBIGUOUS_SPECULAR, AMBIGUOUS_VISION, LIT, SHADOW,
                      UNIFORM, UNKNOWN, KnownHit, Stats, first_match)
from .shadows import point_shadow


@dataclass
class Classified:
    """The classes of one level's regions and what the uniform ones know."""

    cls: UInt32          # Region class
    obj: UInt32          # The object of corner A (all four corners where uniform)
    face: UInt32         # Its face
    states: list         # Per light (point lights, then sphere lights): the region's light state
    rows: list           # Per sphere light: the region's row of candidate blockers (NONE: none)
    tree_codes: UInt32   # Per (region, node): the ray tree's agreed record (tests: record_regions)
    tree_states: list    # Per light, per (region, node): the light state at the node
    hit: KnownHit | None  # Where the vision beam was uniform on a diffuse face: the face and the uniform
                          # lights (None without BTSettings.inherit_hits)


@dataclass
class Vision:
    """The vision beams of a level's regions (Fig. 2)."""

    ids: list            # Lattice indices of the corners A, B, C, D
    obj: UInt32          # Object of corner A
    face: UInt32         # Its face
    case3: Bool          # The four corners on one diffuse face
    spec3: Bool          # ... on one mirror or glass face, beams built
    specular: Bool       # ... on one mirror or glass face
    all_miss: Bool       # No corner hits anything (case 4)
    ok: Bool             # The vision beam holds no other object
    dirs: list           # The four corner rays' directions
    P: list              # The corner rays' points on the cap plane (the face, or the background plane)
    n_f: Array3f         # The face's outward plane (valid on case3 | spec3)
    d_f: object
    inherited: Bool      # Case 3 on the face the parent's uniform vision beam proved: no walk


def classify(env: BeamEnv, lat: Lattice, table: softbeam.CandidateTable, X0: UInt32, Y0: UInt32, S: int,
             stats: Stats, hit: KnownHit | None = None) -> Classified:
    """Classify the regions ``(X0, Y0)`` of side ``S`` (lattice units) of one chunk.

    A region's row lists the candidate blockers of its soft-shadow beam
    (:func:`.softbeam.classify_regions`), valid for every point of its base: its
    own samples and those of its sub-regions (``table``, per chunk).

    ``hit``: what the regions' parents proved (:class:`.regions.KnownHit`). A region
    inside a parent whose vision beam was uniform, and whose four corners hit that
    face, walks no vision beam (its pyramid lies inside the parent's), nor the shadow
    beam of a light whose state the parent proved: those are inherited (counted in
    ``Stats.inherited``).
    """
    vis = _vision(env, lat, X0, Y0, S, stats, hit)
    # Evaluated here (a level is a few thousand lanes): what the lights' tests read is then arrays
    # whatever path computed them, so their kernels have one text in every scene (DESIGN §9).
    dr.eval(vis)
    case3_ok = vis.case3 & vis.ok
    shadow_ok, states, hit_states = Bool(True), [], []
    for k_l in range(len(env.point_lights)):
        bl = [dr.gather(UInt32, lat.blockers[k_l], i) for i in vis.ids]
        known = vis.inherited & (hit.states[k_l] != UNKNOWN) if hit is not None else Bool(False)
        sh = point_shadow(env, env.point_positions[k_l], vis.P, (vis.n_f, vis.d_f), vis.obj, bl,
                          case3_ok & ~known)
        _sample_false_positives(env, env.point_positions[k_l], vis.P, sh.blocked & sh.need,
                                sh.blocker, stats)
        stats.object_tests += total(sh.tests)
        stats.beams["shadow"] += n_true(sh.need)
        if hit is not None:
            stats.inherited["shadow"] += n_true(known)
        ok = sh.ok | known
        shadow_ok &= ok | ~vis.case3
        state = dr.select(sh.lit, UInt32(LIT), UInt32(SHADOW))
        states.append(UInt32(dr.select(known, hit.states[k_l], state)) if hit is not None else state)
        hit_states.append(dr.select(ok, states[-1], UInt32(UNKNOWN)))
        dr.eval(states[-1], hit_states[-1], shadow_ok)     # a light at a time: one text whatever the count
    # Soft-shadow beams, per sphere light, for case-3 regions whose vision beam is uniform (§3.2).
    soft_ok, rows = Bool(True), []
    for k_s, li in enumerate(env.sphere_lights):
        sc = softbeam.classify_regions(env.beam_grid, env.scene.lights[li], vis.P, vis.n_f, vis.d_f, vis.obj,
                                       case3_ok, env.eps, env.s.face_normals, env.ctx.tmin)
        sc.add_to(stats.soft)
        soft_ok &= sc.ok | ~vis.case3
        states.append(sc.state)
        hit_states.append(sc.state)      # UNKNOWN in a penumbra: the fraction at each sample
        rows.append(table.add(k_s, sc.lists))
    # Reflection and refraction beams of the ray tree.
    tc = classify_trees(env, lat, vis.ids, vis.dirs, vis.obj, vis.face, vis.spec3 & vis.ok)
    tc.add_to(stats)
    stats.beams["soft_shadow"] = stats.soft["beams"]
    # Penumbrae subdivide to the pixel, no further (§3.3): at a pixel or below, a region
    # whose only ambiguity is a penumbra is uniform, and its samples get the light
    # fraction (state UNKNOWN) instead of sub-pixel rays.
    at_pixel = Bool(S <= env.N)
    penumbra_done = at_pixel | soft_ok
    uniform = (case3_ok & shadow_ok & penumbra_done) | (vis.all_miss & vis.ok) | tc.ok | (tc.penumbra & at_pixel)
    cls = first_match([(uniform, UNIFORM),
                       (tc.penumbra, AMBIGUOUS_PENUMBRA),
                       (vis.spec3 & vis.ok, tc.fail),
                       (vis.specular & ~vis.spec3, AMBIGUOUS_SPECULAR),
                       (case3_ok & ~shadow_ok, AMBIGUOUS_SHADOW),
                       (case3_ok, AMBIGUOUS_PENUMBRA)], AMBIGUOUS_VISION)
    known = None
    if env.s.inherit_hits:
        # Evaluated here: left lazy, it held every intermediate of the level's beams alive while the
        # children's corners were traced (260 MiB more at the peak, crowd 20,000 1024² bt 8×8).
        known = KnownHit(UInt32(dr.select(case3_ok, vis.obj, NONE)), vis.face, [UInt32(h) for h in hit_states])
        dr.eval(known.obj, known.face, *known.states)
    return Classified(cls, vis.obj, vis.face, states, rows, tc.codes, tc.states, known)


def _vision(env: BeamEnv, lat: Lattice, X0: UInt32, Y0: UInt32, S: int, stats: Stats,
            hit: KnownHit | None = None) -> Vision:
    """The four cases of Fig. 2 and the vision beam of every region (§2.1.1); a case-3 region on
    the face its parent's uniform vision beam proved (``hit``) inherits the verdict."""
    ctx = env.ctx
    So = u32(S)                     # the level's side, opaque: one kernel for every level
    ids = [lat.index(X0, Y0), lat.index(X0 + So, Y0), lat.index(X0 + So, Y0 + So), lat.index(X0, Y0 + So)]  # A B C D
    objs = [dr.gather(UInt32, lat.obj, i) for i in ids]
    faces = [dr.gather(UInt32, lat.face, i) for i in ids]
    same_obj = (objs[0] == objs[1]) & (objs[0] == objs[2]) & (objs[0] == objs[3])
    same_face = same_obj & (faces[0] == faces[1]) & (faces[0] == faces[2]) & (faces[0] == faces[3])
    obj, face = objs[0], faces[0]
    all_miss = same_obj & (obj == NONE)
    on_face = same_face & (obj != NONE)
    diffuse = dr.gather(Bool, env.obj_diffuse, obj, on_face)
    specular = on_face & ~diffuse
    case3 = on_face & diffuse
    # Mirror and glass: the vision beam, then the ray tree's beams.
    spec3 = specular & Bool(env.specular_beams)

    # Corner rays and their far points A, B, C, D on the cap plane.
    corners_xy = [(X0, Y0), (X0 + So, Y0), (X0 + So, Y0 + So), (X0, Y0 + So)]
    eye = env.frame.device.eye
    dirs = [generate_rays(env.frame, lat.raster(env.N, x, y))[1] for x, y in corners_xy]
    n_f, d_f = plane_of(ctx.grid, obj, face, case3 | spec3)
    fwd = env.frame.device.forward
    cap_n = dr.select(case3 | spec3, n_f, fwd)
    cap_d = dr.select(case3 | spec3, d_f, env.bg_d)
    P = [eye + d * ((cap_d - dr.dot(cap_n, eye)) / dr.dot(cap_n, d)) for d in dirs]
    inherited = Bool(False)
    if hit is not None:
        inherited = case3 & (obj == hit.obj) & (face == hit.face)
        stats.inherited["vision"] += n_true(inherited)
    test = (case3 | spec3 | all_miss) & ~inherited
    blocked, tests, blocker = beams.blocked(env.beam_grid, eye, P, cap_n, cap_d,
                                            dr.select(case3 | spec3, obj, NONE),
                                            env.eps, env.s.face_normals, test)
    _sample_false_positives(env, eye, P, blocked & test, blocker, stats)
    stats.object_tests += total(tests)
    stats.beams["vision"] += n_true((case3 | spec3) & ~inherited)
    stats.beams["background"] += n_true(all_miss)
    ok = ((test & ~blocked) | inherited) & _lights_outside(env, eye, dirs, cap_n, cap_d, case3 | spec3)
    return Vision(ids, obj, face, case3, spec3, specular, all_miss, ok, dirs, P, n_f, d_f, inherited)


def _lights_outside(env: BeamEnv, eye: Array3f, dirs: list, cap_n: Array3f, cap_d, capped: Bool) -> Bool:
    """Regions whose vision beam (the pyramid from the eye through the corner rays ``dirs``,
    capped by the face ``cap_n · x = cap_d`` where ``capped``) holds no polygon light: the
    light's corners all outside one side plane, or all behind the cap or the eye (a
    separating-plane test, conservative). A polygon light is seen by the rays (DESIGN §2): a
    region that may see one is ambiguous and subdivides to the limit, where every sample is
    traced (DESIGN §5.5)."""
    out = Bool(True)
    if not env.ctx.has_polygon_lights:
        return out
    centre = dirs[0] + dirs[1] + dirs[2] + dirs[3]
    fwd = env.frame.device.forward
    for light, values in zip(env.scene.lights, env.ctx.light_values):
        if light.type != "polygon":
            continue
        rel = [c - eye for c in values.corners]
        sep = Bool(True)
        for c in rel:                                        # behind the eye
            sep &= dr.dot(c, fwd) <= 0
        eye_side = dr.dot(cap_n, eye) - cap_d
        behind = Bool(capped)
        for c in values.corners:                             # beyond the receiver's face
            behind &= (dr.dot(cap_n, c) - cap_d) * eye_side < 0
        sep |= behind
        for i in range(4):
            n = dr.cross(dirs[i], dirs[(i + 1) % 4])
            n = dr.select(dr.dot(n, centre) >= 0, n, -n)     # inward
            side = Bool(True)
            for c in rel:
                side &= dr.dot(n, c) < 0
            sep |= side
        out &= sep
    return out


def _sample_false_positives(env: BeamEnv, apex, P, blocked, blocker, stats: Stats, per_call: int = 16):
    """Check a few "intersects" verdicts with the exact test (numpy): false positives (statistics)."""
    fp = stats.fp
    if fp["checked"] >= env.s.false_positive_sample:
        return
    idx = np.flatnonzero(np.array(blocked))
    if len(idx) == 0:
        return
    take = idx[np.linspace(0, len(idx) - 1, min(per_call, len(idx))).astype(int)]
    # Always per_call lanes (repeated): a gather's kernel bakes its width in, one compiled per width.
    sel = device(UInt32, np.resize(take, per_call).astype(np.uint32))   # aligned: one kernel text
    ap = np.array(dr.gather(Array3f, dr.zeros(Array3f, dr.width(blocked)) + apex, sel)).T
    cs = [np.array(dr.gather(Array3f, c, sel)).T for c in P]
    objs = np.array(dr.gather(UInt32, blocker, sel))
    for k in range(len(take)):
        poly = env.scene.objects[int(objs[k])].polyhedron
        exact = beams.exact_intersects(ap[k], [c[k] for c in cs], poly)
        fp["checked"] += 1
        fp["false_positives"] += int(not exact)
