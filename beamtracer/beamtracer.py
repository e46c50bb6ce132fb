"""The beam tracer: adaptive image subdivision with vision and shadow beams (paper §2, DESIGN §5).

The paper's recursion runs breadth-first, one Dr.Jit wavefront per level;
Python loops over chunks of the image and over levels, never over regions.

**Regions and the lattice** (§5.1, Fig. 1). Every region corner lies on the
lattice of the finest level, spacing ``1/N`` pixel (``N = --subdiv``). Level 0
splits the image into ``T×T``-pixel tiles (``--tile``); a region at level ℓ has
side ``S = T N / 2^ℓ`` lattice units, the same for the whole level. Corner
records (nearest hit object and face, and per point light the first blocker)
live in a dense per-chunk lattice: a lattice point is traced once, the first
time a region needs it, and children reuse their parent's corners, tracing
only the new edge midpoints and centres.

**Classification** (§2.1.1, Fig. 2; DESIGN §5.2–5.3), per level, for all
regions at once:

- vision: different objects or some misses (case 1), or different faces of
  one object (case 2): ambiguous. All four on one face (case 3): the pyramid
  eye–ABCD, truncated at the face plane, must contain no other object. No hit
  at all (case 4): the same test with the pyramid truncated at the virtual
  background plane (parallel to the image plane through the grid corner
  farthest from the eye).
- shadows, per point light, for case-3 regions: the face turned away from
  the light: attached shadow. All four corners lit: the pyramid light–ABCD
  must hold no object but the receiver. All four blocked by one object: in
  shadow (a convex blocker meeting all four edges blocks the whole pyramid).
  Otherwise ambiguous.
- A region is uniform only if its vision beam and every shadow beam are.
- On a mirror or glass face (§2.1.2, Figs. 7–8): the vision beam as in case
  3, then the reflection and refraction beams of the whole ray tree, from the
  corners' ray-tree records (:mod:`.specular`), with shadow beams (point
  lights) and soft-shadow beams (sphere lights) at the diffuse nodes.

**Rendering** (§2.2.1; DESIGN §5.5). A region of a pixel or more colours each
of its pixels by the mean of the pixel's four corner rays, whose object, face
and shadow state are known (uniform) or were traced (ambiguous at the
``--subdiv 1`` limit): a ray–plane intersection, no traversal, no shadow rays.
On mirrors and glass the first hit is known the same way and the secondary
rays are traced, so colours come from the rays (refraction exact).
On a textured diffuse face (``--texture-filter pixel``, the default) the
texture is left out of the corner rays' radiance and filtered over the
pixel's own quad ABCD instead (§2.2.2, Fig. 9; :func:`texture.lookup_footprint`):
pixel = filtered texture × mean of the corners' untextured radiance. The mean
of four lookups, each over a pixel-sized quad around its corner (the paper's
rule, ``corners``), is a filter two pixels wide that blurs the texture.
On a mirror or glass the same holds for every textured diffuse node of the
(uniform) ray tree: its texture is filtered over the quad of the pixel's four
corner rays' hits at that node (:meth:`_BeamTracer._node_textures`).
A region smaller than a pixel contributes one ray through its middle (known
object where uniform, fully traced where ambiguous at the limit), weighted by
its area, to the pixel that holds it (box filter).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import drjit as dr
import numpy as np

from . import beams, soft
from . import grid as grid_mod
from . import specular as specular_mod
from .backend import Array2f, Array3f, Bool, Float, UInt32
from .camera import Frame, generate_rays
from .errors import SettingsError
from .raytracer import Render, _bar, _ids_to_numpy, _to_numpy, validate_common
from .scene import Scene
from .shading import DIFFUSE, KIND, Rays, ShadingContext, concat, radiance, shadow_ray_visibility
from .trace import NONE, hit, light_blockers, plane_of

#: Region classes (the ``class`` AOV): uniform, or which beam made it ambiguous.
#: ``ambiguous-specular``: on a mirror or glass where its beams are not built (``--no-specular-beams``,
#: a ray tree deeper than ``specular_mod.MAX_TREE_DEPTH``); reflection / refraction: a beam of
#: that kind in the region's ray tree was not uniform (``specular``); penumbra: a soft-shadow beam,
#: on the region's face or at a diffuse node of its ray tree.
UNIFORM, AMBIGUOUS_VISION, AMBIGUOUS_SHADOW, AMBIGUOUS_SPECULAR = 0, 1, 2, 3
AMBIGUOUS_REFLECTION, AMBIGUOUS_REFRACTION = 4, 5
#: A sphere light's soft-shadow beam found a penumbra (§3.2).
AMBIGUOUS_PENUMBRA = 6
CLASS_NAMES = ("uniform", "ambiguous-vision", "ambiguous-shadow", "ambiguous-specular", "ambiguous-reflection",
               "ambiguous-refraction", "ambiguous-penumbra")
#: How a uniform pixel's texture is filtered: over the pixel's quad ABCD, or the paper's mean of
#: the four corner rays' own lookups (each over a pixel-sized quad around its corner).
TEXTURE_FILTERS = ("pixel", "corners")
#: Light state of a uniform region, per light (sphere lights also ``soft.UNKNOWN``: penumbra, computed per sample).
LIT, SHADOW = 1, 0


@dataclass(frozen=True)
class BTSettings:
    """Settings of a beam-traced render (saved beside every result)."""

    grid: int | tuple = 70
    subdiv: int = 1
    tile: int = 16
    face_normals: bool = True     # add the polyhedra's face planes to the paper's separating planes
    beam_grid: int | tuple | None = None  # grid the beams walk (default: the ray grid)
    classify_limit: bool = False  # run the beam tests at every level, the limit included (same image, slower)
    min_beam_cells: int = 8       # regions smaller than this many finest cells a side are not beam-tested
    record_regions: bool = False  # keep every uniform region in Render.regions (for tests)
    false_positive_sample: int = 256  # "intersects" verdicts checked by an exact test (statistics)
    weaken_for_testing: float = 0.0  # > 0: call objects within this distance of a beam "outside" (wrong!)
    chunk: int = 512              # chunk side in pixels (rounded up to whole tiles)
    light_subdiv: int = 8         # sphere lights: P′ split to at most K×K cells per penumbra sample (§3.3)
    soft_candidates: bool = True  # sphere lights: test the split against candidate blockers (False: the grid walks)
    specular_beams: bool = True   # reflection and refraction beams (False: mirror and glass regions ambiguous)
    texture_filter: str = "pixel"  # uniform pixels: texture over the pixel's ABCD ("pixel") or the corner mean
    seed: int = 0
    max_depth: int | None = None

    def validate(self) -> "BTSettings":
        validate_common(self)
        if self.tile < 1 or self.tile & (self.tile - 1):
            raise SettingsError(f"--tile must be a power of two, got {self.tile}")
        if self.chunk < 1:
            raise SettingsError(f"chunk must be positive, got {self.chunk}")
        soft.validate_light_subdiv(self.light_subdiv)
        if self.texture_filter not in TEXTURE_FILTERS:
            raise SettingsError(f"--texture-filter must be one of {', '.join(TEXTURE_FILTERS)}, "
                                f"got {self.texture_filter!r}")
        return self


@dataclass
class _Lattice:
    """Corner records of one chunk, dense over its lattice points."""

    side: int                       # lattice points per row (C N + 1)
    obj: UInt32
    face: UInt32
    blockers: list                  # per point light: UInt32 first blocker (NONE: lit)
    traced: UInt32                  # 1 once traced
    spec_row: UInt32 = None         # row of the point's ray-tree record (first hit specular), else NONE
    trees: specular_mod.Trees = None    # the ray-tree records of this chunk


@dataclass
class _Stats:
    levels: list = field(default_factory=list)
    traced_points: int = 0
    shadow_rays: int = 0
    known_rays: int = 0
    full_rays: int = 0
    tree_rays: int = 0              # secondary rays of the corner ray trees (mirrors and glass)
    object_tests: int = 0
    beams: dict = field(default_factory=lambda: {"vision": 0, "background": 0, "shadow": 0, "reflection": 0,
                                                 "refraction": 0, "soft_shadow": 0})
    soft: dict = field(default_factory=lambda: {"beams": 0, "object_tests": 0, "umbra_segments": 0})
    time: dict = field(default_factory=lambda: {"trace_corners": 0.0, "classify": 0.0, "render": 0.0})


def render(scene: Scene, settings: BTSettings = BTSettings(), progress: bool = True,
           grid: grid_mod.Grid | None = None) -> Render:
    """Render a scene with the beam tracer."""
    settings.validate()
    W, H = scene.camera.width, scene.camera.height
    t0 = time.perf_counter()
    g = grid if grid is not None else grid_mod.build(scene, settings.grid)
    ctx = ShadingContext.build(scene, g, settings.max_depth)
    frame = Frame.of(scene.camera)
    dr.sync_thread()
    build_s = time.perf_counter() - t0

    t1 = time.perf_counter()
    tr = _BeamTracer(scene, ctx, frame, settings)
    image = dr.zeros(Array3f, W * H)
    depth = dr.zeros(UInt32, W * H)
    klass = dr.zeros(UInt32, W * H)
    obj_aov = dr.full(UInt32, NONE, W * H)
    # Chunks hold whole tiles: a tile as large as the image is the paper's single root.
    C = min(_ceil_to(settings.chunk, settings.tile), _ceil_to(max(W, H), settings.tile))
    chunks = [(x, y) for y in range(0, H, C) for x in range(0, W, C)]
    bar = _bar(len(chunks), progress, f"bt {settings.subdiv}x{settings.subdiv}")
    for cx, cy in chunks:
        tr.chunk(cx, cy, C, image, depth, klass, obj_aov)
        bar.update(1)
    bar.close()
    dr.sync_thread()
    render_s = time.perf_counter() - t1

    st = tr.stats
    stats = {
        "method": "bt", "settings": asdict(settings), "width": W, "height": H, "scene": scene.name,
        "scene_hash": scene.content_hash(), "build_s": build_s, "render_s": render_s, "grid": g.stats,
        "regions_per_level": st.levels,
        "beams": st.beams, "object_tests": st.object_tests,
        "separating_planes": {**tr.fp, "rate": tr.fp["false_positives"] / max(tr.fp["checked"], 1),
                              "planes": "paper + face normals" if settings.face_normals else "paper"},
        "rays": {"traced": st.traced_points + st.full_rays, "corner_traversals": st.traced_points,
                 "leaf_traversals": st.full_rays, "known_object": st.known_rays, "shadow": st.shadow_rays,
                 "corner_tree_secondary": st.tree_rays,
                 "camera": st.traced_points + st.full_rays + st.known_rays},
        # Sphere lights (§3): region beams and their umbra segments; per penumbra sample the cells of
        # P′ tested against its candidate blockers (its region's list, else one walk of its whole-light
        # pyramid: point_walks) or through the grid (points_grid: more than soft.M candidates; the
        # grid path's cell_beams and cell_umbra_segments), and the J×J rays of each leaf cell.
        "soft": {"region_beams": st.soft["beams"], "region_object_tests": st.soft["object_tests"],
                 "region_umbra_segments": st.soft["umbra_segments"],
                 "sample_points": tr.point_beams.stats["points"], "cell_beams": tr.point_beams.stats["cell_beams"],
                 "cell_umbra_segments": tr.point_beams.stats["umbra_segments"],
                 "cell_leaf_rays": tr.point_beams.stats["leaf_rays"],
                 "cell_leaf_cells": tr.point_beams.stats["leaf_cells"],
                 "candidate_cells": tr.point_beams.stats["candidate_cells"],
                 "points_region_list": tr.point_beams.stats["points_region_list"],
                 "points_own_list": tr.point_beams.stats["points_own_list"],
                 "points_grid": tr.point_beams.stats["points_grid"],
                 "point_walks": tr.point_beams.stats["point_walks"],
                 "leaf_rays_per_side": tr.point_beams.J,
                 "light_subdiv": settings.light_subdiv},
        "time": st.time,
    }
    seen, seen_blk = ctx.seen_ids()
    stats["seen"] = {"objects": len(seen), "blockers": len(seen_blk)}
    stats["rays_per_pixel"] = stats["rays"]["camera"] / (W * H)
    stats["traversals_per_pixel"] = stats["rays"]["traced"] / (W * H)
    layers = {"object": _ids_to_numpy(obj_aov, W, H),
              "depth": np.array(depth).reshape(H, W).astype(np.float32),
              "class": np.array(klass).reshape(H, W).astype(np.float32)}
    out = Render(_to_numpy(image, W, H), layers, stats)
    out.regions = tr.regions
    out.seen = {"objects": seen, "blockers": seen_blk}
    return out


def _count(mask) -> int:
    """Number of true lanes (a Python int; synchronises)."""
    return int(np.array(dr.count(mask)).ravel()[0]) if dr.width(mask) else 0


def _total(x) -> int:
    return int(np.array(dr.sum(x)).ravel()[0]) if dr.width(x) else 0


def _ceil_to(x: int, m: int) -> int:
    return (x + m - 1) // m * m


@dr.freeze
def _corner_records(grid: grid_mod.Grid, o: Array3f, d: Array3f, lights: tuple, tmin: float):
    """Corner records of rays: nearest hit, and per point light the first blocker.

    Faces turned away from a light get no shadow ray (``NONE``: attached shadow
    is decided from the face plane, not from the blocker). Frozen: recorded
    once, replayed for every level and chunk.
    """
    t, obj, face = hit(grid, o, d, tmin=tmin)
    found = obj != NONE
    p = o + d * t
    n_f, _ = plane_of(grid, obj, face, found)
    return obj, face, light_blockers(grid, p, n_f, obj, lights, tmin, found)


class _BeamTracer:
    def __init__(self, scene: Scene, ctx: ShadingContext, frame: Frame, settings: BTSettings):
        self.scene, self.ctx, self.frame, self.s = scene, ctx, frame, settings
        self.N = settings.subdiv
        self.point_lights = [k for k, l in enumerate(scene.lights) if l.type == "point"]
        self.sphere_lights = [k for k, l in enumerate(scene.lights) if l.type == "sphere"]
        #: Light states of a region, in this order: point lights, then sphere lights.
        self.state_lights = self.point_lights + self.sphere_lights
        size = float(np.max(scene.bounds[1] - scene.bounds[0]))
        self.eps = 2e-6 * max(size, 1.0) - settings.weaken_for_testing
        self.regions = []
        self.fp = {"checked": 0, "false_positives": 0}
        self.stats = _Stats()
        self.beam_grid = ctx.grid if settings.beam_grid is None else grid_mod.build(scene, settings.beam_grid)
        self.pixel_angle = 2.0 * frame.tan_half / frame.height
        self.split_texture = settings.texture_filter == "pixel" and ctx.textures is not None
        # Fully traced samples: one shadow ray per point light, the light fraction of
        # the recursive split of P′ per sphere light (§3.3).
        # Candidate blockers are collected through a coarser grid (a quarter of the resolution a
        # side): a whole beam is walked, and the list is filtered by the separating planes anyway.
        self.walk_grid = grid_mod.build(scene, tuple(max(2, r // 4) for r in self.beam_grid.res)) \
            if self.sphere_lights else self.beam_grid
        self.point_beams = soft.PointBeams(self.beam_grid, settings.light_subdiv, self.eps, settings.face_normals,
                                           float(ctx.tmin), ray_grid=ctx.grid, walk_grid=self.walk_grid,
                                           candidates=settings.soft_candidates)
        self.visibility = soft.fraction_visibility(self.point_beams, shadow_ray_visibility(1, settings.seed))
        # Virtual background plane: parallel to the image plane, through the grid
        # corner farthest from the eye (§2.1.1, Fig. 5).
        lo, hi = np.array(ctx.grid.lo), np.array(ctx.grid.hi)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        self.bg_d = float(np.max((corners - frame.eye) @ frame.forward) + frame.forward @ frame.eye)
        # Material kind per object (diffuse or not), for the vision classification.
        kinds = [KIND[scene.materials[o.material].type] for o in scene.objects]
        self.obj_diffuse = Bool(np.array([k == DIFFUSE for k in kinds]))
        self.specular_beams = settings.specular_beams and not all(k == DIFFUSE for k in kinds) \
            and specular_mod.supported(scene)

    # ---------------------------------------------------------------- chunk
    def chunk(self, cx: int, cy: int, C: int, image, depth_aov, class_aov, obj_aov):
        s, N, T = self.s, self.N, self.s.tile
        W, H = self.frame.width, self.frame.height
        side = C * N + 1
        n_lat = side * side
        lat = _Lattice(side, dr.full(UInt32, NONE, n_lat), dr.full(UInt32, NONE, n_lat),
                       [dr.full(UInt32, NONE, n_lat) for _ in self.point_lights], dr.zeros(UInt32, n_lat),
                       dr.full(UInt32, NONE, n_lat),
                       specular_mod.Trees.empty(specular_mod.tree_nodes(self.ctx.max_depth), len(self.point_lights)))
        self.cx, self.cy = cx, cy
        self._lists = [[] for _ in self.sphere_lights]       # soft.CandidateLists of this chunk's levels
        self._list_rows = [0 for _ in self.sphere_lights]
        # Level 0: the tiles of this chunk that overlap the image.
        tx = (min(C, W - cx) + T - 1) // T
        ty = (min(C, H - cy) + T - 1) // T
        idx = dr.arange(UInt32, tx * ty)
        ry = idx // tx
        X0 = (idx - ry * tx) * (T * N)
        Y0 = ry * (T * N)
        S = T * N
        uniform = []   # (X0, Y0, S, obj, face, light states, level) of uniform regions
        leaves = []    # (X0, Y0, S, class, level) of regions ambiguous at the limit
        level = 0
        self._trace_corners(lat, X0, Y0, S, offsets=((0, 0), (S, 0), (0, S), (S, S)))
        parent_cls = dr.full(UInt32, AMBIGUOUS_VISION, dr.width(X0))
        parent_rows = [dr.full(UInt32, NONE, dr.width(X0)) for _ in self.sphere_lights]
        while True:
            n = dr.width(X0)
            if n == 0:
                break
            while len(self.stats.levels) <= level:
                self.stats.levels.append({"size_px": S / N, "regions": 0, "unclassified": 0,
                                          **{c: 0 for c in CLASS_NAMES}})
            row = self.stats.levels[level]
            if 1 < S < s.min_beam_cells and not s.classify_limit:
                # Too small for beams to pay (measured: a beam test costs about
                # as much as ten traced samples): go straight to the limit.
                # Pixel-sized leaves (N = 1) need their corners traced; sub-pixel
                # leaves get one fully traced ray at their centre, as always.
                T = 1  # the finest cell: a pixel when N = 1
                f = S // T
                k = dr.arange(UInt32, n * f * f)
                r = k // (f * f)
                q = k - r * (f * f)
                qy = q // f
                X = dr.gather(UInt32, X0, r) + (q - qy * f) * T
                Y = dr.gather(UInt32, Y0, r) + qy * T
                if N == 1:
                    self._trace_corners(lat, X, Y, T, offsets=((0, 0), (T, 0), (0, T), (T, T)))
                row["regions"] += n
                row["unclassified"] += n
                leaves.append((X, Y, T, dr.gather(UInt32, parent_cls, r), level + int(math.log2(f)),
                               [dr.gather(UInt32, pr, r) for pr in parent_rows]))
                break
            if S == 1 and not s.classify_limit:
                # At the limit the render does not depend on the class: a pixel
                # region (N = 1) is the mean of its four traced corners, a
                # sub-pixel region gets one fully traced ray either way. The
                # beam tests would only cost time. (Children keep their parent's class.)
                row["regions"] += n
                row["unclassified"] += n
                leaves.append((X0, Y0, S, parent_cls, level, parent_rows))
                break
            t0 = time.perf_counter()
            cls, obj, face, states, rows = self._classify(lat, X0, Y0, S)
            # A region without a list of its own keeps its parent's (its base lies in the parent's).
            rows = [dr.select(rw != NONE, rw, pr) for rw, pr in zip(rows, parent_rows)]
            dr.eval(cls, obj, face, *states)
            self.stats.time["classify"] += time.perf_counter() - t0
            counts = [_count(cls == k) for k in range(len(CLASS_NAMES))]
            row["regions"] += n
            for name, c in zip(CLASS_NAMES, counts):
                row[name] += c
            is_u = cls == UNIFORM
            sel = dr.compress(is_u)
            if dr.width(sel):
                uniform.append((dr.gather(UInt32, X0, sel), dr.gather(UInt32, Y0, sel), S,
                                dr.gather(UInt32, obj, sel), dr.gather(UInt32, face, sel),
                                [dr.gather(UInt32, st, sel) for st in states], level,
                                UNIFORM, [dr.gather(UInt32, rw, sel) for rw in rows]))
                if s.record_regions:
                    u = uniform[-1]
                    self.regions.append({"X0": np.array(u[0]) + cx * N, "Y0": np.array(u[1]) + cy * N,
                                         "S": S, "obj": np.array(u[3]), "face": np.array(u[4]),
                                         "states": [np.array(x) for x in u[5]],
                                         **self._spec_record(sel)})
            sel = dr.compress(~is_u)
            if dr.width(sel) == 0:
                break
            aX, aY, acls = (dr.gather(UInt32, v, sel) for v in (X0, Y0, cls))
            arows = [dr.gather(UInt32, rw, sel) for rw in rows]
            if S == 1:
                leaves.append((aX, aY, S, acls, level, arows))
                break
            h = S // 2
            # Children (0,0), (1,0), (0,1), (1,1); trace their new corners (deduplicated).
            m = dr.width(aX)
            k = dr.arange(UInt32, 4 * m)
            r = k // 4
            q = k - r * 4
            X0 = dr.gather(UInt32, aX, r) + (q & 1) * h
            Y0 = dr.gather(UInt32, aY, r) + (q >> 1) * h
            parent_cls = dr.gather(UInt32, acls, r)
            parent_rows = [dr.gather(UInt32, rw, r) for rw in arows]
            self._trace_corners(lat, aX, aY, h, offsets=((h, 0), (0, h), (h, h), (2 * h, h), (h, 2 * h)))
            S = h
            level += 1
        t0 = time.perf_counter()
        self._render(lat, uniform, leaves, image, depth_aov, class_aov, obj_aov)
        self.stats.time["render"] += time.perf_counter() - t0

    # -------------------------------------------------------- corner rays
    def _raster(self, X: UInt32, Y: UInt32) -> Array2f:
        N = self.N
        return Array2f(Float(X) * (1.0 / N) + float(self.cx), Float(Y) * (1.0 / N) + float(self.cy))

    def _trace_corners(self, lat: _Lattice, X0: UInt32, Y0: UInt32, S: int, offsets):
        """Trace the lattice points ``(X0 + dx, Y0 + dy)`` not traced yet."""
        t0 = time.perf_counter()
        m = dr.width(X0)
        k = dr.arange(UInt32, len(offsets) * m)
        r = k // len(offsets)
        q = k - r * len(offsets)
        dx = UInt32(0)
        dy = UInt32(0)
        for j, (ox, oy) in enumerate(offsets):
            dx = dr.select(q == j, ox, dx)
            dy = dr.select(q == j, oy, dy)
        X = dr.gather(UInt32, X0, r) + dx
        Y = dr.gather(UInt32, Y0, r) + dy
        idx = X + lat.side * Y
        # Mark, then take each untraced point once.
        need = dr.zeros(UInt32, lat.side * lat.side)
        dr.scatter(need, 1, idx)
        todo = dr.compress((need == 1) & (lat.traced == 0))
        n = dr.width(todo)
        if n:
            Yt = todo // lat.side
            Xt = todo - Yt * lat.side
            o, d = generate_rays(self.frame, self._raster(Xt, Yt))
            lights = tuple(tuple(float(x) for x in self.scene.lights[li].position) for li in self.point_lights)
            obj, face, blockers = _corner_records(self.ctx.grid, o, d, lights, float(self.ctx.tmin))
            dr.scatter(lat.obj, obj, todo)
            dr.scatter(lat.face, face, todo)
            for k_l, b in enumerate(blockers):
                dr.scatter(lat.blockers[k_l], b, todo)
            self.ctx.mark_seen(obj, blockers)
            specular_mod.record_corners(self, lat, todo, o, d, obj, face)
            dr.scatter(lat.traced, 1, todo)
            dr.eval(lat.obj, lat.face, lat.traced, *lat.blockers)
            self.stats.traced_points += n
            self.stats.shadow_rays += n * len(self.point_lights)
        self.stats.time["trace_corners"] += time.perf_counter() - t0

    # ----------------------------------------------------- classification
    def _classify(self, lat: _Lattice, X0: UInt32, Y0: UInt32, S: int):
        """Classify regions: ``(class, obj, face, per-light states, per-sphere-light candidate rows)``.

        A region's row lists the candidate blockers of its soft-shadow beam
        (:func:`soft.classify_regions`), valid for every point of its base: its
        own samples and those of its sub-regions (``self._lists``, per chunk).
        """
        ctx, side = self.ctx, lat.side
        ids = [X0 + side * Y0, X0 + S + side * Y0, X0 + S + side * (Y0 + S), X0 + side * (Y0 + S)]  # A B C D
        objs = [dr.gather(UInt32, lat.obj, i) for i in ids]
        faces = [dr.gather(UInt32, lat.face, i) for i in ids]
        same_obj = (objs[0] == objs[1]) & (objs[0] == objs[2]) & (objs[0] == objs[3])
        same_face = same_obj & (faces[0] == faces[1]) & (faces[0] == faces[2]) & (faces[0] == faces[3])
        obj, face = objs[0], faces[0]
        all_miss = same_obj & (obj == NONE)
        on_face = same_face & (obj != NONE)
        diffuse = dr.gather(Bool, self.obj_diffuse, obj, on_face)
        specular = on_face & ~diffuse
        case3 = on_face & diffuse
        # Mirror and glass: the vision beam, then the ray tree's beams.
        spec3 = specular & Bool(self.specular_beams)

        # Corner rays and their far points A, B, C, D on the cap plane.
        corners_xy = [(X0, Y0), (X0 + S, Y0), (X0 + S, Y0 + S), (X0, Y0 + S)]
        eye = Array3f(*map(float, self.frame.eye))
        dirs = [generate_rays(self.frame, self._raster(x, y))[1] for x, y in corners_xy]
        n_f, d_f = plane_of(ctx.grid, obj, face, case3 | spec3)
        fwd = Array3f(*map(float, self.frame.forward))
        cap_n = dr.select(case3 | spec3, n_f, fwd)
        cap_d = dr.select(case3 | spec3, d_f, self.bg_d)
        P = [eye + d * ((cap_d - dr.dot(cap_n, eye)) / dr.dot(cap_n, d)) for d in dirs]
        test = case3 | spec3 | all_miss
        blocked, tests, blocker = beams.blocked(self.beam_grid, eye, P, cap_n, cap_d,
                                                dr.select(case3 | spec3, obj, NONE),
                                                self.eps, self.s.face_normals, test)
        self._sample_false_positives(eye, P, blocked & test, blocker)
        self.stats.object_tests += _total(tests)
        self.stats.beams["vision"] += _count(case3 | spec3)
        self.stats.beams["background"] += _count(all_miss)
        vision_ok = test & ~blocked

        # Shadow beams, per point light, for case-3 regions whose vision beam is uniform.
        shadow_ok = Bool(True)
        states = []
        for k_l, li in enumerate(self.point_lights):
            light = self.scene.lights[li]
            S_pos = Array3f(*light.position)
            bl = [dr.gather(UInt32, lat.blockers[k_l], i) for i in ids]
            attached = dr.dot(n_f, S_pos) - d_f <= 0
            all_lit = (bl[0] == NONE) & (bl[1] == NONE) & (bl[2] == NONE) & (bl[3] == NONE)
            same_blk = (bl[0] == bl[1]) & (bl[0] == bl[2]) & (bl[0] == bl[3]) & (bl[0] != NONE)
            need = case3 & vision_ok & ~attached & all_lit
            sblocked, stests, sblocker = beams.blocked(self.beam_grid, S_pos, P, n_f, d_f, obj, self.eps,
                                                       self.s.face_normals, need)
            self._sample_false_positives(S_pos, P, sblocked & need, sblocker)
            self.stats.object_tests += _total(stests)
            self.stats.beams["shadow"] += _count(need)
            lit = need & ~sblocked
            dark = attached | same_blk
            ok = lit | dark
            shadow_ok &= ok | ~case3
            states.append(dr.select(lit, UInt32(LIT), UInt32(SHADOW)))
        # Soft-shadow beams, per sphere light, for case-3 regions whose vision beam is uniform (§3.2).
        soft_ok = Bool(True)
        rows = []   # per sphere light: the regions' rows of candidate blockers (NONE: no list)
        for k_s, li in enumerate(self.sphere_lights):
            st, ok, lists = soft.classify_regions(self.beam_grid, self.scene.lights[li], P, n_f, d_f, obj,
                                                  case3 & vision_ok, self.eps, self.s.face_normals, float(ctx.tmin),
                                                  self.stats.soft)
            soft_ok &= ok | ~case3
            states.append(st)
            base = self._list_rows[k_s]
            self._lists[k_s].append(lists)
            self._list_rows[k_s] += lists.rows
            rows.append(dr.select(lists.count != NONE, dr.arange(UInt32, lists.rows) + base, UInt32(NONE)))
        # Reflection and refraction beams of the ray tree (specular_mod.classify).
        spec_ok, spec_fail, self._spec_codes, self._spec_states, spec_pen = specular_mod.classify(
            self, lat, ids, dirs, obj, face, spec3 & vision_ok)
        self.stats.beams["soft_shadow"] = self.stats.soft["beams"]
        # Penumbrae subdivide to the pixel, no further (§3.3): at a pixel or below, a region
        # whose only ambiguity is a penumbra is uniform, and its samples get the light
        # fraction (state soft.UNKNOWN) instead of sub-pixel rays.
        penumbra_done = Bool(S <= self.N) | soft_ok
        uniform = (case3 & vision_ok & shadow_ok & penumbra_done) | (all_miss & vision_ok) | spec_ok | \
            (spec_pen & Bool(S <= self.N))
        cls = dr.select(uniform, UNIFORM,
                        dr.select(spec_pen, AMBIGUOUS_PENUMBRA,
                        dr.select(spec3 & vision_ok, spec_fail,
                                  dr.select(specular & ~spec3, AMBIGUOUS_SPECULAR,
                                            dr.select(case3 & vision_ok & ~shadow_ok, AMBIGUOUS_SHADOW,
                                                      dr.select(case3 & vision_ok, AMBIGUOUS_PENUMBRA,
                                                                AMBIGUOUS_VISION))))))
        return UInt32(cls), obj, face, states, rows

    def _spec_record(self, sel: UInt32) -> dict:
        """The ray-tree records of the uniform regions ``sel`` (for tests: ``record_regions``)."""
        K = specular_mod.tree_nodes(self.ctx.max_depth)
        k = dr.arange(UInt32, dr.width(sel) * K)
        src = dr.gather(UInt32, sel, k // K) * K + k % K
        return {"tree": np.array(dr.gather(UInt32, self._spec_codes, src)).reshape(-1, K),
                "tree_states": [np.array(dr.gather(UInt32, st, src)).reshape(-1, K) for st in self._spec_states]}

    def _sample_false_positives(self, apex, P, blocked, blocker, per_call: int = 16):
        """Check a few "intersects" verdicts with the exact test (numpy): false positives."""
        if self.fp["checked"] >= self.s.false_positive_sample:
            return
        idx = np.flatnonzero(np.array(blocked))
        if len(idx) == 0:
            return
        take = idx[np.linspace(0, len(idx) - 1, min(per_call, len(idx))).astype(int)]
        sel = UInt32(take.astype(np.uint32))
        ap = np.array(dr.gather(Array3f, dr.zeros(Array3f, dr.width(blocked)) + apex, sel)).T
        cs = [np.array(dr.gather(Array3f, c, sel)).T for c in P]
        objs = np.array(dr.gather(UInt32, blocker, sel))
        for k in range(len(take)):
            poly = self.scene.objects[int(objs[k])].polyhedron
            exact = beams.exact_intersects(ap[k], [c[k] for c in cs], poly)
            self.fp["checked"] += 1
            self.fp["false_positives"] += int(not exact)

    # --------------------------------------------------------- rendering
    def _render(self, lat: _Lattice, uniform, leaves, image, depth_aov, class_aov, obj_aov):
        N = self.N
        W, H = self.frame.width, self.frame.height
        C = (lat.side - 1) // N
        cside = C + 1
        # ---- pixel corners of regions >= 1 pixel: one record per corner ----
        c_obj = dr.full(UInt32, NONE, cside * cside)
        c_face = dr.full(UInt32, NONE, cside * cside)
        c_state = [dr.full(UInt32, SHADOW, cside * cside) for _ in self.state_lights]
        c_known = dr.zeros(UInt32, cside * cside)   # 1: known object (uniform), 2: traced (full)
        # Per sphere light, the row of candidate blockers of a region that has the corner as a sample
        # (any such row holds the corner's blockers; the smallest wins, so a list beats none).
        c_rows = [dr.full(UInt32, NONE, cside * cside) for _ in self.sphere_lights]
        pix_regions = []
        sub_samples = []  # (X, Y lattice centre ×2, weight, obj, face, states, known)
        for (X0, Y0, S, obj, face, states, level, cls, rows) in uniform:
            if S >= N:
                P = S // N
                m = dr.width(X0)
                k = dr.arange(UInt32, m * (P + 1) * (P + 1))
                r = k // ((P + 1) * (P + 1))
                q = k - r * ((P + 1) * (P + 1))
                qy = q // (P + 1)
                qx = q - qy * (P + 1)
                cx = dr.gather(UInt32, X0, r) // N + qx
                cy = dr.gather(UInt32, Y0, r) // N + qy
                ci = cx + cside * cy
                dr.scatter(c_obj, dr.gather(UInt32, obj, r), ci)
                dr.scatter(c_face, dr.gather(UInt32, face, r), ci)
                for k_l in range(len(self.state_lights)):
                    dr.scatter(c_state[k_l], dr.gather(UInt32, states[k_l], r), ci)
                for k_s, rw in enumerate(rows):
                    dr.scatter_reduce(dr.ReduceOp.Min, c_rows[k_s], dr.gather(UInt32, rw, r), ci)
                dr.scatter(c_known, 1, ci)
                pix_regions.append((X0, Y0, S, level, UNIFORM, obj, face))
            else:
                sub_samples.append((X0, Y0, S, level, UNIFORM, obj, face, states, rows))
        for (X0, Y0, S, cls, level, rows) in leaves:
            if S >= N:  # N = 1: the pixel is the mean of its four traced corners
                for dx, dy in ((0, 0), (S, 0), (0, S), (S, S)):
                    li = (X0 + dx) + lat.side * (Y0 + dy)
                    ci = (X0 + dx) // N + cside * ((Y0 + dy) // N)
                    # The corner's own record: its hit and its shadow rays are known.
                    dr.scatter(c_obj, dr.gather(UInt32, lat.obj, li), ci)
                    dr.scatter(c_face, dr.gather(UInt32, lat.face, li), ci)
                    for k_l in range(len(self.point_lights)):
                        b = dr.gather(UInt32, lat.blockers[k_l], li)
                        dr.scatter(c_state[k_l], dr.select(b == NONE, UInt32(LIT), UInt32(SHADOW)), ci)
                    for k_l in range(len(self.point_lights), len(self.state_lights)):
                        dr.scatter(c_state[k_l], UInt32(soft.UNKNOWN), ci)  # the fraction, at the corner
                    for k_s, rw in enumerate(rows):
                        dr.scatter_reduce(dr.ReduceOp.Min, c_rows[k_s], rw, ci)
                    dr.scatter(c_known, 2, ci)
                pix_regions.append((X0, Y0, S, level, cls, None, None))
            else:
                sub_samples.append((X0, Y0, S, level, cls, None, None, None, rows))
        self._chunk_lists = [soft.CandidateLists.concat(parts) for parts in self._lists]
        # Evaluate every marked pixel corner once. With the pixel texture filter the corners'
        # textures are kept apart (corner_T; a diffuse first hit's radiance is texture × L).
        split = self.split_texture
        corner_L = dr.zeros(Array3f, cside * cside)
        corner_T = dr.full(Array3f, 1.0, cside * cside) if split else None
        nodes = None        # the textured diffuse nodes of the corners' ray trees (split only)
        marked = dr.compress(c_known != 0)
        if dr.width(marked):
            Yc = marked // cside
            Xc = marked - Yc * cside
            raster = Array2f(Float(Xc) + float(self.cx), Float(Yc) + float(self.cy))
            # Known object (uniform regions) or traced record (corners of
            # regions ambiguous at the N = 1 limit): no traversal either way.
            rec = {} if split else None
            L = self._shade_known(raster, dr.gather(UInt32, c_obj, marked), dr.gather(UInt32, c_face, marked),
                                  [dr.gather(UInt32, st, marked) for st in c_state],
                                  self.pixel_angle, Bool(True), key=self._global_key(Xc * N, Yc * N),
                                  rows=[dr.gather(UInt32, rw, marked) for rw in c_rows], records=rec)
            dr.scatter(corner_L, L, marked)
            if split:
                dr.scatter(corner_T, rec["texture"], marked)
                if rec.get("nodes"):
                    nodes = self._node_table(rec["nodes"], marked, cside)
            dr.eval(corner_L, corner_T)
        # Pixels of regions >= 1 pixel: mean of the four corners.
        for (X0, Y0, S, level, cls, obj, face) in pix_regions:
            P = S // N
            m = dr.width(X0)
            k = dr.arange(UInt32, m * P * P)
            r = k // (P * P)
            q = k - r * (P * P)
            qy = q // P
            qx = q - qy * P
            px = dr.gather(UInt32, X0, r) // N + qx
            py = dr.gather(UInt32, Y0, r) // N + qy
            valid = (px + self.cx < W) & (py + self.cy < H)
            ci = px + cside * py
            quad = (ci, ci + 1, ci + cside + 1, ci + cside)         # A B C D
            Lc = [dr.gather(Array3f, corner_L, i) for i in quad]
            if not split:
                L = (Lc[0] + Lc[1] + Lc[2] + Lc[3]) * 0.25
            else:
                Tc = [dr.gather(Array3f, corner_T, i) for i in quad]
                L = (Tc[0] * Lc[0] + Tc[1] * Lc[1] + Tc[2] * Lc[2] + Tc[3] * Lc[3]) * 0.25
                if obj is not None:
                    # A uniform pixel on a textured diffuse face: the texture filtered over the
                    # pixel's own ABCD times the mean of the corners' untextured radiance.
                    o_r, f_r = dr.gather(UInt32, obj, r), dr.gather(UInt32, face, r)
                    T, textured = self._pixel_texture(px, py, o_r, f_r)
                    L = dr.select(textured, T * ((Lc[0] + Lc[1] + Lc[2] + Lc[3]) * 0.25), L)
                    if nodes is not None:
                        # On a mirror or glass: the textures seen through it, filtered the same way.
                        L += self._node_textures(nodes, quad, px, py, o_r)
            pix = (px + self.cx) + W * (py + self.cy)
            dr.scatter(image, L, pix, valid)
            dr.scatter_reduce(dr.ReduceOp.Max, depth_aov, UInt32(level), pix, valid)
            klass = UInt32(cls) if isinstance(cls, int) else dr.gather(UInt32, cls, r)
            dr.scatter_reduce(dr.ReduceOp.Max, class_aov, klass, pix, valid)
            if obj is not None:
                ids = dr.gather(UInt32, obj, r)
            else:  # the traced record of the pixel's top-left corner
                ids = dr.gather(UInt32, lat.obj, px * N + lat.side * (py * N))
            dr.scatter(obj_aov, ids, pix, valid)
        # Sub-pixel regions: one ray through the middle, weighted by area.
        for (X0, Y0, S, level, cls, obj, face, states, rows) in sub_samples:
            centre = Array2f(Float(X0) * (1.0 / N) + (S * 0.5 / N) + float(self.cx),
                             Float(Y0) * (1.0 / N) + (S * 0.5 / N) + float(self.cy))
            key = self._global_key(X0 + S // 2, Y0 + S // 2) if S > 1 else self._global_key(X0, Y0) * 2 + 1
            spread = self.pixel_angle * S / N
            if obj is not None:
                L = self._shade_known(centre, obj, face, states, spread, Bool(True), key=key, rows=rows)
                ids = obj
            else:
                rec = {}
                L = self._shade_full(centre, spread, Bool(True), key=key, records=rec, rows=rows)
                ids = rec["object"]
            px = UInt32(dr.floor(centre.x))
            py = UInt32(dr.floor(centre.y))
            valid = (px < W) & (py < H)
            pix = px + W * py
            w = (S / N) ** 2
            dr.scatter_reduce(dr.ReduceOp.Add, image, L * w, pix, valid)
            dr.scatter_reduce(dr.ReduceOp.Max, depth_aov, UInt32(level), pix, valid)
            dr.scatter_reduce(dr.ReduceOp.Max, class_aov, UInt32(cls), pix, valid)
            dr.scatter(obj_aov, ids, pix, valid)
        dr.eval(image, depth_aov, class_aov, obj_aov)

    def _global_key(self, X: UInt32, Y: UInt32) -> UInt32:
        """A global id of lattice point (X, Y) of this chunk (seeds random numbers)."""
        N = self.N
        row = self.frame.width * N + 1
        return (X + dr.opaque(UInt32, self.cx * N)) + row * (Y + dr.opaque(UInt32, self.cy * N))

    def _pixel_texture(self, px: UInt32, py: UInt32, obj: UInt32, face: UInt32):
        """The texture of pixels ``(px, py)`` of this chunk, all on face ``face`` of ``obj``, filtered over
        each pixel's quad ABCD (``ShadingContext.pixel_texture``); and which of them are textured."""
        ctx = self.ctx
        hit_ = obj != NONE                      # uniform background regions have no object
        mat = ctx.material(obj, hit_)
        textured = ctx.textured(mat, hit_) & (ctx.kind(mat, hit_) == DIFFUSE)
        if not _count(textured):
            return Array3f(1.0), textured
        n_k, d_k = plane_of(ctx.grid, obj, face, textured)
        fwd = Array3f(*map(float, self.frame.forward))
        pts, depth = [], []
        for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1)):
            raster = Array2f(Float(px + dx) + float(self.cx), Float(py + dy) + float(self.cy))
            o, d = generate_rays(self.frame, raster)
            t = (d_k - dr.dot(n_k, o)) / dr.dot(n_k, d)
            pts.append(o + d * t)
            depth.append(t * dr.dot(d, fwd))
        return ctx.pixel_texture(obj, face, mat, pts, depth, textured), textured

    def _node_table(self, recs: list, marked: UInt32, cside: int) -> dict:
        """Per pixel corner with a ray tree, its textured diffuse nodes (``radiance``'s ``nodes``
        records, one wavefront per depth): a dense table of ``K`` heap nodes per such corner."""
        K = specular_mod.tree_nodes(self.ctx.max_depth)
        cat = {key: (concat([r[key] for r in recs]) if len(recs) > 1 else recs[0][key]) for key in recs[0]}
        keep = dr.compress(cat["node"] < K)
        cat = {key: dr.gather(type(v), v, keep) for key, v in cat.items()}
        n_marked = dr.width(marked)
        has = dr.zeros(UInt32, n_marked)
        dr.scatter(has, 1, cat["sample"])
        with_tree = dr.compress(has != 0)
        row_of = dr.full(UInt32, NONE, n_marked)
        dr.scatter(row_of, dr.arange(UInt32, dr.width(with_tree)), with_tree)
        corner_row = dr.full(UInt32, NONE, cside * cside)
        dr.scatter(corner_row, dr.gather(UInt32, row_of, with_tree), dr.gather(UInt32, marked, with_tree))
        slot = dr.gather(UInt32, row_of, cat["sample"]) * K + cat["node"]
        size = dr.width(with_tree) * K
        tab = {"row": corner_row, "K": K, "code": dr.full(UInt32, NONE, size)}
        dr.scatter(tab["code"], specular_mod.pack(cat["obj"], cat["face"]), slot)
        for key, T in (("C", Array3f), ("T", Array3f), ("p", Array3f), ("length", Float)):
            tab[key] = dr.zeros(T, size)
            dr.scatter(tab[key], cat[key], slot)
        dr.eval(*(v for v in tab.values() if not isinstance(v, int)))
        return tab

    def _node_textures(self, tab: dict, quad, px: UInt32, py: UInt32, obj: UInt32) -> Array3f:
        """For pixels of uniform regions on mirrors and glass: per textured diffuse node of their
        (uniform) ray tree, the texture filtered over the quad of the four corner rays' hits there
        instead of the mean of the corners' own lookups. Returns the change of the pixels' colour.

        The node's hits lie on one face (the tree is uniform); inverse depths are those of the
        unfolded path (exact through mirrors: a virtual camera; close through glass)."""
        ctx = self.ctx
        n = dr.width(px)
        out = dr.zeros(Array3f, n)
        spec = (obj != NONE) & (ctx.kind(ctx.material(obj, obj != NONE), obj != NONE) != DIFFUSE)
        pix = dr.compress(spec)
        if dr.width(pix) == 0:
            return out
        K = tab["K"]
        lane = dr.arange(UInt32, dr.width(pix) * K)
        pi = dr.gather(UInt32, pix, lane // K)
        nd = lane % K
        rows = [dr.gather(UInt32, tab["row"], dr.gather(UInt32, c, pi)) for c in quad]
        ok = (rows[0] != NONE) & (rows[1] != NONE) & (rows[2] != NONE) & (rows[3] != NONE)
        slots = [rw * K + nd for rw in rows]
        codes = [dr.gather(UInt32, tab["code"], sl, ok) for sl in slots]
        ok &= (codes[0] == codes[1]) & (codes[0] == codes[2]) & (codes[0] == codes[3]) & (codes[0] != NONE)
        sel = dr.compress(ok)
        if dr.width(sel) == 0:
            return out
        pi = dr.gather(UInt32, pi, sel)
        slots = [dr.gather(UInt32, sl, sel) for sl in slots]
        code = dr.gather(UInt32, codes[0], sel)
        C = [dr.gather(Array3f, tab["C"], sl) for sl in slots]
        T = [dr.gather(Array3f, tab["T"], sl) for sl in slots]
        pts = [dr.gather(Array3f, tab["p"], sl) for sl in slots]
        fwd = Array3f(*map(float, self.frame.forward))
        depth = []
        for (dx, dy), sl in zip(((0, 0), (1, 0), (1, 1), (0, 1)), slots):
            raster = Array2f(Float(dr.gather(UInt32, px, pi) + dx) + float(self.cx),
                             Float(dr.gather(UInt32, py, pi) + dy) + float(self.cy))
            _, d = generate_rays(self.frame, raster)
            depth.append(dr.gather(Float, tab["length"], sl) * dr.dot(d, fwd))
        n_obj, n_face = code // specular_mod.FACE_CODES, code % specular_mod.FACE_CODES
        mat = ctx.material(n_obj, Bool(True))
        Tpix = ctx.pixel_texture(n_obj, n_face, mat, pts, depth, Bool(True))
        delta = Tpix * ((C[0] + C[1] + C[2] + C[3]) * 0.25) - \
            (T[0] * C[0] + T[1] * C[1] + T[2] * C[2] + T[3] * C[3]) * 0.25
        dr.scatter_reduce(dr.ReduceOp.Add, out, delta, pi)
        return out

    def _shade_known(self, raster: Array2f, obj: UInt32, face: UInt32, states, spread: float, active,
                     key: UInt32, rows=None, records: dict | None = None) -> Array3f:
        """Shade samples whose first hit and light states are known; ``rows``: per sphere light the
        samples' rows of candidate blockers (``self._chunk_lists``), for the light fraction;
        ``records``: if given, the first hits' textures are kept apart in ``records["texture"]``
        (``radiance(split_texture=True)``)."""
        o, d = generate_rays(self.frame, raster)
        n = dr.width(o)
        rays = Rays(o, d, Array3f(1.0), dr.arange(UInt32, n), dr.full(UInt32, NONE, n), dr.full(UInt32, NONE, n),
                    dr.zeros(Float, n), dr.full(Float, spread, n), UInt32(key))
        act = Bool(active)
        vis = [None] * len(self.scene.lights)
        for k_s, k in enumerate(self.state_lights):
            vis[k] = dr.select(states[k_s] == LIT, 1.0, 0.0)
        if self.sphere_lights:
            # Penumbra at the limit (soft.UNKNOWN): the light fraction at the known hit point.
            known = act & (obj != NONE)
            n_k, d_k = plane_of(self.ctx.grid, obj, face, known)
            p = o + d * ((d_k - dr.dot(n_k, o)) / dr.dot(n_k, d))
            for k_s, k in enumerate(self.state_lights):
                if self.scene.lights[k].type == "sphere":
                    unknown = known & (states[k_s] == soft.UNKNOWN) & (dr.dot(n_k, Array3f(*self.scene.lights[k].position) - p) > 0)
                    j = k_s - len(self.point_lights)
                    lists = None if rows is None else (self._chunk_lists[j], dr.zeros(UInt32, n) + rows[j])
                    f = self.point_beams.fraction(self.scene.lights[k], p, obj, unknown, lists)
                    vis[k] = dr.select(unknown, f, vis[k])
        L = radiance(self.ctx, rays, n, self.visibility, first_hit=(dr.select(act, obj, NONE), face),
                     first_visibility=vis, records=records, split_texture=records is not None)
        self.stats.known_rays += _count(act) if dr.width(act) > 1 else n
        return L

    def _shade_full(self, raster: Array2f, spread: float, active, key: UInt32, records=None, rows=None) -> Array3f:
        """Shade fully traced samples; ``rows``: per sphere light the samples' rows of candidate
        blockers (their region's, valid where the first hit is its receiver), for the light
        fraction at the first hit."""
        o, d = generate_rays(self.frame, raster)
        n = dr.width(o)
        rays = Rays(o, d, Array3f(1.0), dr.arange(UInt32, n), dr.full(UInt32, NONE, n), dr.full(UInt32, NONE, n),
                    dr.zeros(Float, n), dr.full(Float, spread, n), UInt32(key))
        act = Bool(active)

        def first(sel=None):
            """Per light, the first hits' visibility: the fraction with the rows for sphere lights."""
            if rows is None or not self.sphere_lights:
                return None
            out = [None] * len(self.scene.lights)
            for j, k in enumerate(self.sphere_lights):
                rw = dr.zeros(UInt32, n) + rows[j]
                rw = rw if sel is None else dr.gather(UInt32, rw, sel)
                light, table = self.scene.lights[k], self._chunk_lists[j]
                out[k] = lambda ctx, k_, p, nrm, obj, sample, act_, light=light, table=table, rw=rw: \
                    self.point_beams.fraction(light, p, obj, act_, (table, rw))
            return out
        if dr.width(act) > 1:
            sel = dr.compress(act)
            out = dr.zeros(Array3f, n)
            if dr.width(sel):
                sub = rays.gather(sel)
                sub.sample = dr.arange(UInt32, dr.width(sel))
                rec = {}
                Ls = radiance(self.ctx, sub, dr.width(sel), self.visibility, rec, first_visibility=first(sel))
                dr.scatter(out, Ls, sel)
                self.stats.full_rays += dr.width(sel)
            return out
        L = radiance(self.ctx, rays, n, self.visibility, records, first_visibility=first())
        self.stats.full_rays += n
        return L
