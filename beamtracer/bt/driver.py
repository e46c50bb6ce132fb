"""The beam tracer's driver: the image quadtree over chunks and levels (paper §2, Fig. 1; DESIGN §5.1).

The paper's recursion runs breadth-first, one Dr.Jit wavefront per level;
Python loops over chunks of the image and over levels, never over regions.
:func:`render` reads top-down: prepare (:func:`.pipeline.prepare`, the render's
constants :class:`.env.BeamEnv`), then per chunk the quadtree
(:func:`_chunk`: trace corners, classify, split), then the regions' pixels
(:class:`.develop.Developer`), then the statistics.

**Regions and the lattice** (Fig. 1). Every region corner lies on the lattice
of the finest level, spacing ``1/N`` pixel (``N = --subdiv``). Level 0 splits
the image into ``T×T``-pixel tiles (``--tile``); a region at level ℓ has side
``S = T N / 2^ℓ`` lattice units, the same for the whole level. Corner records
live in a dense per-chunk lattice (:mod:`.lattice`): a lattice point is traced
once, the first time a region needs it, and children reuse their parent's
corners, tracing only the new edge midpoints and centres (a level cut into
leaves without beams traces none: :class:`Corners`).

Per level: every region is classified at once (:mod:`.classify`); uniform
regions are done; ambiguous regions larger than the limit split into four
(``dr.compress``, then gathers) and inherit their parent's candidate rows and
what its beams proved (:class:`.regions.KnownHit`: a uniform vision beam's face
and the lights found uniform; DESIGN §5.5);
ambiguous regions at the limit (and regions too small for beams to pay) are
the leaves, whose samples are traced.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass

import drjit as dr
import numpy as np

from .. import grid as grid_mod
from ..backend import UInt32
from ..common import NONE, Render, expand, id_layers, image_to_numpy, progress_bar, u32
from ..pipeline import prepare
from ..scene import Scene
from . import raytree
from .classify import Classified, classify
from .develop import Developer, ImageBuffers
from .env import BeamEnv
from .lattice import Lattice, trace_corners, trace_points
from .payoff import LevelYield, Tally, beams_pay
from .regions import AMBIGUOUS_VISION, CLASS_NAMES, UNIFORM, KnownHit, Regions, Stats
from .settings import BTSettings
from .softbeam import CandidateTable


def render(scene: Scene, settings: BTSettings = BTSettings(), progress: bool = True,
           grid: grid_mod.Grid | None = None) -> Render:
    """Render a scene with the beam tracer.

    Args:
        scene: the scene (its camera sets the resolution).
        settings: the beam tracer's settings (checked at the image first, :meth:`BTSettings.check_image`).
        progress: show a progress bar (tqdm) over chunks.
        grid: a prebuilt ray grid of the right resolution (else built here).
    """
    W, H = scene.camera.width, scene.camera.height
    settings.check_image(W, H)
    prep = prepare(scene, settings, "bt", grid)

    t1 = time.perf_counter()
    env = BeamEnv.build(scene, prep, settings)
    stats = Stats()
    film = ImageBuffers.empty(W * H, env.point_lights if settings.record_blockers else ())
    regions = []
    C = settings.chunk_pixels(W, H)    # whole tiles; the lattice budget bounds a chunk's memory
    chunks = [(x, y) for y in range(0, H, C) for x in range(0, W, C)]
    bar = progress_bar(len(chunks), progress, f"bt {settings.subdiv}x{settings.subdiv}")
    for cx, cy in chunks:
        _chunk(env, Lattice.empty(env, cx, cy, C), film, stats, regions)
        bar.update(1)
    bar.close()
    dr.sync_thread()
    render_s = time.perf_counter() - t1

    seen, seen_blk = prep.ctx.seen_ids()
    out = Render(image_to_numpy(film.image.value(), W, H),
                 {**id_layers(prep.ctx.scene, film.obj, film.face, film.blockers, W, H),
                  "depth": np.array(film.depth).reshape(H, W).astype(np.float32),
                  "class": np.array(film.cls).reshape(H, W).astype(np.float32)},
                 _statistics(env, prep, stats, render_s, seen, seen_blk))
    out.regions = regions
    out.seen = {"objects": seen, "blockers": seen_blk}
    return out


def _statistics(env: BeamEnv, prep, stats: Stats, render_s: float, seen, seen_blk) -> dict:
    """The render's ``OUT.json`` statistics."""
    s, scene = env.s, env.scene
    W, H = env.frame.width, env.frame.height
    pb = env.point_beams.stats
    stats = {
        "method": "bt", "settings": asdict(s), "width": W, "height": H, "scene": scene.name,
        "scene_hash": scene.content_hash(), "build_s": prep.build_s, "render_s": render_s, "grid": prep.grid.stats,
        "accel": prep.accel.stats(),
        "regions_per_level": stats.levels,
        "beams": stats.beams, "beams_inherited": stats.inherited, "object_tests": stats.object_tests,
        "separating_planes": {**stats.fp, "rate": stats.fp["false_positives"] / max(stats.fp["checked"], 1),
                              "planes": "paper + face normals" if s.face_normals else "paper"},
        "rays": {"traced": stats.traced_points + stats.full_rays, "corner_traversals": stats.traced_points,
                 "leaf_traversals": stats.full_rays, "known_object": stats.known_rays, "shadow": stats.shadow_rays,
                 "leaf_known_object": stats.known_leaves,
                 "corner_tree_secondary": stats.tree_rays,
                 "camera": stats.traced_points + stats.full_rays + stats.known_rays},
        # Sphere lights (§3): region beams and their umbra segments; per penumbra sample the cells of
        # P′ tested against its candidate blockers (its region's list, else one walk of its whole-light
        # pyramid: point_walks) or through the grid (points_grid: more than M candidates; the
        # grid path's cell_beams and cell_umbra_segments), and the J×J rays of each leaf cell.
        "soft": {"region_beams": stats.soft["beams"], "region_object_tests": stats.soft["object_tests"],
                 "region_umbra_segments": stats.soft["umbra_segments"],
                 "sample_points": pb["points"], "cell_beams": pb["cell_beams"],
                 "cell_umbra_segments": pb["umbra_segments"], "cell_leaf_rays": pb["leaf_rays"],
                 "cell_leaf_cells": pb["leaf_cells"], "candidate_cells": pb["candidate_cells"],
                 "points_region_list": pb["points_region_list"], "points_own_list": pb["points_own_list"],
                 "points_grid": pb["points_grid"], "point_walks": pb["point_walks"],
                 "leaf_rays_per_side": env.point_beams.J, "light_subdiv": s.light_subdiv},
        # Polygon lights: no region beams; per shaded point the candidates of its pyramid to the
        # light, then none (unoccluded), the exact visible share by silhouettes, or (fallback) its
        # light_subdiv² stratified shadow rays.
        "polygon": {"lights": sum(li.type == "polygon" for li in scene.lights),
                    "visibility": "exact by silhouettes; stratified shadow rays where that does not apply"
                    if env.polygon is not None else "stratified shadow rays at every point",
                    **(_polygon_counts(env.polygon.stats) if env.polygon is not None else {}),
                    "fallback_rays_per_point": s.light_subdiv ** 2},
        # Uniform pixels whose corners disagree by more than a quarter, shaded by sub-samples.
        "steep_pixels": stats.steep_pixels,
        "time": stats.time,
    }
    stats["seen"] = {"objects": len(seen), "blockers": len(seen_blk) if s.record_blockers else None}
    stats["rays_per_pixel"] = stats["rays"]["camera"] / (W * H)
    stats.update(prep.memory_stats())
    stats["traversals_per_pixel"] = stats["rays"]["traced"] / (W * H)
    return stats


def _polygon_counts(st: dict) -> dict:
    """The polygon lights' point counts in the statistics (:class:`.polylight.PolygonVisibility`)."""
    return {"points": st["points"], "points_unoccluded": st["unoccluded"], "points_exact": st["exact"],
            "points_fallback": st["fallback"], "candidate_pairs": st["candidate_pairs"]}


# ------------------------------------------------------------------ chunk
def _chunk(env: BeamEnv, lat: Lattice, film: ImageBuffers, stats: Stats, regions: list) -> None:
    """The quadtree of one chunk, level by level, then its pixels."""
    s, N, T = env.s, env.N, env.s.tile
    W, H = env.frame.width, env.frame.height
    C = lat.C
    table = CandidateTable.empty(len(env.sphere_lights))
    # Level 0: the tiles of this chunk that overlap the image.
    tx = (min(C, W - lat.cx) + T - 1) // T
    ty = (min(C, H - lat.cy) + T - 1) // T
    idx = dr.arange(UInt32, tx * ty)
    tx_o = dr.opaque(UInt32, tx)            # opaque: one kernel for every chunk and resolution
    ry = idx // tx_o
    S = T * N
    level = Regions((idx - ry * tx_o) * u32(S), ry * u32(S), S, 0, dr.full(UInt32, AMBIGUOUS_VISION, tx * ty),
                    [dr.full(UInt32, NONE, tx * ty) for _ in env.sphere_lights],
                    hit=KnownHit.nothing(tx * ty, len(env.state_lights)) if s.inherit_hits else None)
    uniform, leaves = [], []
    corners = Corners(level.X0, level.Y0, ((0, 0), (S, 0), (0, S), (S, S)))   # the tiles'
    previous = None                       # the yield of the level above (payoff.beams_pay)
    while level is not None and level.n:
        level.settle()
        row = stats.level(level.level, level.S / N)
        small = 1 < level.S < s.min_beam_cells and not s.classify_limit
        if small or (level.S > 1 and not beams_pay(s, N, previous, level.S, sphere_lights=bool(env.sphere_lights),
                                                   pixel_textures=env.split_texture)):
            # Too small for beams to pay (a beam test costs about as much as
            # several traced samples; DESIGN §5.1), or the level above found so few
            # regions uniform that this level's tests would cost more than
            # they save: go straight to the limit. Its corners are not traced:
            # sub-pixel cells get a ray at their centre, pixel cells (N = 1)
            # trace their own corners (_cut).
            leaves.extend(_limit_leaves(env, lat, level, stats))
            row["regions"] += level.n
            row["unclassified"] += level.n
            row["unpaid"] += 0 if small else level.n
            break
        if level.S == 1 and not s.classify_limit:
            # At the limit the render does not depend on the class: a pixel
            # region (N = 1) is the mean of its four traced corners, a
            # sub-pixel region gets one fully traced ray either way. The
            # beam tests would only cost time. (Children keep their parent's class.)
            if N == 1:
                corners.trace(env, lat, stats, ids=False)   # pixel leaves: their corners only shade
            row["regions"] += level.n
            row["unclassified"] += level.n
            leaves.append(level)
            break
        corners.trace(env, lat, stats)
        before, n = Tally.of(stats, row), level.n
        level, corners = _classify_level(env, lat, table, level, row, uniform, leaves, stats, regions)
        previous = LevelYield.since(before, n, stats, row)
    t0 = time.perf_counter()
    Developer(env, lat, table.tables(), stats).develop(uniform, leaves, film)
    stats.time["render"] += time.perf_counter() - t0


@dataclass
class Corners:
    """The lattice points a level's regions add, traced only if the level is classified (a level
    cut straight into leaves needs none: measured 60% of the corner rays of bt 8×8 on ``cubes``
    1024², 0.5 px regions under the beams' minimum): ``(X0 + dx, Y0 + dy)`` per offset."""

    X0: UInt32          # Per region of the level above (or per tile): its corner A
    Y0: UInt32
    offsets: tuple      # The ``(dx, dy)`` of the new points (lattice units)

    def trace(self, env: BeamEnv, lat: Lattice, stats: Stats, ids: bool = True) -> None:
        trace_corners(env, lat, self.X0, self.Y0, self.offsets, stats, ids)


def _classify_level(env: BeamEnv, lat: Lattice, table: CandidateTable, level: Regions, row: dict,
                    uniform: list, leaves: list, stats: Stats, regions: list) -> tuple:
    """Classify one level: keep its uniform regions, and return the children of the ambiguous ones
    and their new :class:`Corners` (``(None, None)`` when none is left, or at the limit, where
    they become leaves)."""
    t0 = time.perf_counter()
    c = classify(env, lat, table, level.X0, level.Y0, level.S, stats, level.hit)
    # A region without a list of its own keeps its parent's (its base lies in the parent's).
    rows = [dr.select(rw != NONE, rw, pr) for rw, pr in zip(c.rows, level.rows)]
    dr.eval(c.cls, c.obj, c.face, *c.states)
    stats.time["classify"] += time.perf_counter() - t0
    row["regions"] += level.n
    # One histogram kernel (a count per class was a kernel per class, its index a literal).
    counts = dr.zeros(UInt32, len(CLASS_NAMES))
    dr.scatter_reduce(dr.ReduceOp.Add, counts, UInt32(1), c.cls, mode=dr.ReduceMode.Local)
    for name, k in zip(CLASS_NAMES, counts.numpy().tolist()):
        row[name] += int(k)
    is_u = c.cls == UNIFORM
    sel = dr.compress(is_u)
    if dr.width(sel):
        g = lambda v: dr.gather(UInt32, v, sel)  # noqa: E731
        uniform.append(Regions(g(level.X0), g(level.Y0), level.S, level.level, UNIFORM, [g(rw) for rw in rows],
                               g(c.obj), g(c.face), [g(state) for state in c.states]))
        if env.s.record_regions:
            regions.append(_region_record(env, lat, uniform[-1], c, sel))
    sel = dr.compress(~is_u)
    if dr.width(sel) == 0:
        return None, None
    g = lambda v: dr.gather(UInt32, v, sel)  # noqa: E731
    amb = Regions(g(level.X0), g(level.Y0), level.S, level.level, g(c.cls), [g(rw) for rw in rows],
                  hit=None if c.hit is None else c.hit.gather(sel))
    known = () if amb.hit is None else (amb.hit.obj, amb.hit.face, *amb.hit.states)
    dr.eval(amb.X0, amb.Y0, amb.cls, *amb.rows, *known)
    del c, rows     # the level's beam intermediates: not held while the children's corners are traced
    if level.S == 1:
        leaves.append(amb)
        return None, None
    return _children(amb)


def _children(amb: Regions) -> tuple:
    """The four children (0,0), (1,0), (0,1), (1,1) of ambiguous regions, and their new corners
    (edge midpoints and centres; the others are their parents')."""
    h = amb.S // 2
    lanes = expand(amb.n, 4)
    r, q = lanes.r, lanes.q
    ho = u32(h)                             # opaque: one kernel for every level
    children = Regions(dr.gather(UInt32, amb.X0, r) + (q & 1) * ho, dr.gather(UInt32, amb.Y0, r) + (q >> 1) * ho,
                       h, amb.level + 1, dr.gather(UInt32, amb.cls, r), [dr.gather(UInt32, rw, r) for rw in amb.rows],
                       hit=None if amb.hit is None else amb.hit.gather(r))
    return children, Corners(amb.X0, amb.Y0, ((h, 0), (0, h), (h, h), (2 * h, h), (h, 2 * h)))


def _limit_leaves(env: BeamEnv, lat: Lattice, level: Regions, stats: Stats) -> list:
    """Regions too small for beams, cut into their finest cells (pixels when ``N = 1``, corners
    traced; sub-pixel cells get one ray at their centre, as always): one list of leaves, or two
    when some regions know their face (:class:`.regions.KnownHit`: those leaves first).

    The regions are split before they are cut: splitting the leaves themselves materialised
    every field of every leaf (440 MiB more at the peak, ``crowd`` 20,000 1024² bt 8×8)."""
    if env.N == 1:      # pixel leaves: their corners are lattice records, the proof is not used
        return [_cut(env, lat, dataclasses.replace(level, hit=None), stats)]
    return [_cut(env, lat, part, stats) for part, _ in level.split_by_hit()]


def _cut(env: BeamEnv, lat: Lattice, level: Regions, stats: Stats) -> Regions:
    """The finest cells of regions ``level``."""
    f = level.S                           # finest cells a side (the finest cell: a pixel when N = 1)
    lanes = expand(level.n, f * f)
    r, q = lanes.r, lanes.q
    fo = u32(f)                           # opaque: one kernel for every level's side
    qy = q // fo
    X = dr.gather(UInt32, level.X0, r) + (q - qy * fo)
    Y = dr.gather(UInt32, level.Y0, r) + qy
    if env.N == 1:
        # The (f + 1)² pixel corners of each region, each asked for once (four corners a pixel
        # asked for each point up to four times, and the claim of a point is paid per request).
        g = expand(level.n, (f + 1) * (f + 1))
        f1 = u32(f + 1)
        gy = g.q // f1
        trace_points(env, lat, dr.gather(UInt32, level.X0, g.r) + (g.q - gy * f1),
                     dr.gather(UInt32, level.Y0, g.r) + gy, stats, ids=False)
    return Regions(X, Y, 1, level.level + int(math.log2(f)), dr.gather(UInt32, level.cls, r),
                   [dr.gather(UInt32, pr, r) for pr in level.rows],
                   hit=None if level.hit is None else level.hit.gather(r))


def _region_record(env: BeamEnv, lat: Lattice, u: Regions, c: Classified, sel: UInt32) -> dict:
    """A uniform region set as numpy, with its ray-tree records (for tests: ``record_regions``)."""
    N = env.N
    K = raytree.tree_nodes(env.ctx.max_depth)
    lanes = expand(dr.width(sel), K)
    src = dr.gather(UInt32, sel, lanes.r) * K + lanes.q
    return {"X0": np.array(u.X0) + lat.cx * N, "Y0": np.array(u.Y0) + lat.cy * N, "S": u.S,
            "obj": np.array(u.obj), "face": np.array(u.face), "states": [np.array(x) for x in u.states],
            "tree": np.array(dr.gather(UInt32, c.tree_codes, src)).reshape(-1, K),
            "tree_states": [np.array(dr.gather(UInt32, state, src)).reshape(-1, K) for state in c.tree_states]}
