"""Regular spatial subdivision (paper §2, DESIGN §4).

A uniform grid over the scene bounds with ``N³`` voxels (or ``Nx × Ny × Nz``);
each voxel lists the polyhedra that overlap it, in CSR arrays (``offsets``,
``indices``). A polyhedron is listed in a voxel only if it really overlaps it:
the separating-axis test between the voxel box and the convex polyhedron, with
the box axes, the polyhedron's face normals and the cross products of the box
axes with the polyhedron's edge directions (exact for two convex bodies).

The grid also carries the scene's polyhedra as flat Dr.Jit buffers (all face
planes, and each object's first plane), so that ray casting (:mod:`.trace`)
and the beam tests read one object.

.. note::
   Voxel ``(i, j, k)`` has linear index ``i + Nx (j + Ny k)``. The grid box is
   the scene bounds grown by a relative ``1e-4``, so that no face lies exactly
   on its boundary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import drjit as dr
import numpy as np

from .backend import Float, UInt32
from .common import device
from .errors import SettingsError
from .scene import Scene


@dataclass(eq=False)
class Grid:
    """The voxel grid and the polyhedra, on the device.

    Attributes:
        lo, hi: the grid box (world space). Static fields are tuples so that a
            grid is a Dr.Jit PyTree that ``dr.freeze`` can compare.
        res: voxels per axis ``(Nx, Ny, Nz)``.
        cell: voxel size per axis.
        offsets: ``UInt32[Nx Ny Nz + 1]``: voxel v lists ``indices[offsets[v]:offsets[v+1]]``.
        ranges: ``UInt32[2 Nx Ny Nz]``: ``(begin, end)`` of each voxel's list,
            packed so the walk reads both with one ``Array2u`` gather.
        indices: ``UInt32``: object ids.
        planes: every face plane of every polyhedron, ``(nx, ny, nz, d)`` packed
            in one ``Float`` buffer (gathered as ``Array4f``).
        first_plane: ``UInt32[n_objects + 1]``: object k owns planes ``first_plane[k]:first_plane[k+1]``.
        vertices, first_vertex: every vertex (flat xyz) and each object's first one.
        spheres: per object a bounding sphere ``(cx, cy, cz, r)`` (centroid of
            its vertices; ``r`` grown by 1e-6 relative so float32 keeps it bounding).
        edge_dirs, first_edge_dir: every distinct edge direction (flat xyz) and each object's first one
            (the beam tests' separating planes, paper Fig. 4.d).
        build_s: build time in seconds; ``nbytes``: device memory of the voxel lists.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    res: tuple[int, int, int]
    cell: tuple[float, float, float]
    offsets: UInt32
    ranges: UInt32
    indices: UInt32
    planes: Float
    first_plane: UInt32
    vertices: Float
    first_vertex: UInt32
    edge_dirs: Float
    first_edge_dir: UInt32
    spheres: Float
    n_objects: int
    # Set per grid by build(). Class variables, not fields: dr.freeze keys a recording on every
    # field of a PyTree, and a build time that differs from grid to grid re-recorded every frozen
    # beam test once per render (measured: cubes 256², three renders, three recordings).
    build_s: ClassVar[float] = 0.0
    stats: ClassVar[dict] = {}

    @property
    def nbytes(self) -> int:
        return 4 * (dr.width(self.offsets) + dr.width(self.ranges) + dr.width(self.indices))


def _bounding_spheres(scene: Scene) -> np.ndarray:
    out = []
    for o in scene.objects:
        v = o.polyhedron.vertices
        c = v.mean(axis=0)
        r = float(np.max(np.linalg.norm(v - c, axis=1)))
        out.append((*c, r * (1 + 1e-6) + 1e-6 * (np.abs(c).max() + r)))
    return np.array(out)


def parse_resolution(value) -> tuple[int, int, int]:
    """``70`` → (70, 70, 70); ``(40, 20, 40)`` or ``"40,20,40"`` as given."""
    if isinstance(value, str):
        parts = [p for p in value.replace("x", ",").split(",") if p.strip()]
        try:
            value = [int(p) for p in parts]
        except ValueError:
            raise SettingsError(f"--grid: expected N or Nx,Ny,Nz, got {value!r}") from None
        if len(value) == 1:
            value = value[0]
    if isinstance(value, (int, np.integer)):
        value = (int(value),) * 3
    res = tuple(int(v) for v in value)
    if len(res) != 3 or min(res) < 1:
        raise SettingsError(f"--grid: resolution must be a positive integer (or three), got {value!r}")
    if np.prod(res, dtype=np.int64) > 2 ** 28:
        raise SettingsError(f"--grid: {res} has too many voxels")
    return res  # type: ignore[return-value]


def _sat_axes(scene: Scene):
    """Per object: candidate axes (face normals, box-axis × edge directions) and
    the polyhedron's projection interval on each, padded to a common count."""
    axes_list, lo_list, hi_list = [], [], []
    eye = np.eye(3)
    for o in scene.objects:
        p = o.polyhedron
        cr = np.cross(eye[:, None, :], p.edge_directions[None, :, :]).reshape(-1, 3)
        ln = np.linalg.norm(cr, axis=1)
        cr = cr[ln > 1e-9] / ln[ln > 1e-9, None]
        ax = np.vstack([p.planes[:, :3], cr])
        proj = p.vertices @ ax.T
        axes_list.append(ax)
        lo_list.append(proj.min(axis=0))
        hi_list.append(proj.max(axis=0))
    m = max(len(a) for a in axes_list)
    n = len(axes_list)
    axes = np.zeros((n, m, 3))
    plo = np.full((n, m), -np.inf)
    phi = np.full((n, m), np.inf)
    for k, (a, l, h) in enumerate(zip(axes_list, lo_list, hi_list)):
        axes[k, :len(a)] = a
        plo[k, :len(a)] = l
        phi[k, :len(a)] = h
    return axes, plo, phi


def overlap_pairs(scene: Scene, lo: np.ndarray, cell: np.ndarray, res) -> tuple[np.ndarray, np.ndarray]:
    """All (voxel, object) pairs whose solids overlap, by the separating-axis test.

    Vectorised over the candidate pairs of each chunk of objects (those voxels
    that the object's bounding box touches).
    """
    res = np.asarray(res)
    axes, plo, phi = _sat_axes(scene)
    blo = np.array([o.polyhedron.bounds[0] for o in scene.objects])
    bhi = np.array([o.polyhedron.bounds[1] for o in scene.objects])
    i0 = np.clip(np.floor((blo - lo) / cell).astype(np.int64), 0, res - 1)
    i1 = np.clip(np.floor((bhi - lo) / cell).astype(np.int64), 0, res - 1)
    counts = np.prod(i1 - i0 + 1, axis=1)
    out_vox, out_obj = [], []
    half = cell / 2
    # Chunks of objects bound the temporary arrays (pairs × axes).
    order = np.arange(len(counts))
    chunk_pairs = 2_000_000
    start = 0
    while start < len(order):
        stop = start + 1
        total = counts[start]
        while stop < len(order) and total + counts[stop] <= chunk_pairs:
            total += counts[stop]
            stop += 1
        objs = order[start:stop]
        obj = np.repeat(objs, counts[objs])
        # Offset of each pair inside its object's box of voxels.
        first = np.repeat(np.cumsum(counts[objs]) - counts[objs], counts[objs])
        local = np.arange(len(obj)) - first
        ext = (i1 - i0 + 1)[obj]
        ix = i0[obj, 0] + local % ext[:, 0]
        iy = i0[obj, 1] + (local // ext[:, 0]) % ext[:, 1]
        iz = i0[obj, 2] + local // (ext[:, 0] * ext[:, 1])
        centre = lo + (np.stack([ix, iy, iz], axis=1) + 0.5) * cell
        ax = axes[obj]                                            # (P, M, 3)
        c = np.einsum("pmk,pk->pm", ax, centre)
        r = np.abs(ax) @ half                                     # (P, M)
        separated = np.any((c + r < plo[obj]) | (c - r > phi[obj]), axis=1)
        keep = ~separated
        out_vox.append((ix + res[0] * (iy + res[1] * iz))[keep])
        out_obj.append(obj[keep])
        start = stop
    return np.concatenate(out_vox), np.concatenate(out_obj)


def build(scene: Scene, resolution=70) -> Grid:
    """Build the grid for a scene at a resolution (``N`` or ``(Nx, Ny, Nz)``)."""
    t0 = time.perf_counter()
    res = parse_resolution(resolution)
    slo, shi = scene.bounds
    pad = 1e-4 * max(float(np.max(shi - slo)), 1e-6)
    lo, hi = slo - pad, shi + pad
    cell = (hi - lo) / np.array(res)
    vox, obj = overlap_pairs(scene, lo, cell, res)
    order = np.lexsort((obj, vox))
    vox, obj = vox[order], obj[order]
    n_vox = int(np.prod(res))
    offsets = np.zeros(n_vox + 1, dtype=np.uint32)
    np.cumsum(np.bincount(vox, minlength=n_vox), out=offsets[1:])

    planes = np.vstack([o.polyhedron.planes for o in scene.objects])
    first_plane = np.zeros(len(scene.objects) + 1, dtype=np.uint32)
    np.cumsum([len(o.polyhedron.faces) for o in scene.objects], out=first_plane[1:])
    verts = np.vstack([o.polyhedron.vertices for o in scene.objects])
    first_vertex = np.zeros(len(scene.objects) + 1, dtype=np.uint32)
    np.cumsum([len(o.polyhedron.vertices) for o in scene.objects], out=first_vertex[1:])
    dirs = np.vstack([o.polyhedron.edge_directions for o in scene.objects])
    first_dir = np.zeros(len(scene.objects) + 1, dtype=np.uint32)
    np.cumsum([len(o.polyhedron.edge_directions) for o in scene.objects], out=first_dir[1:])
    g = Grid(lo=tuple(map(float, lo)), hi=tuple(map(float, hi)), res=res, cell=tuple(map(float, cell)),
             offsets=device(UInt32, offsets), indices=device(UInt32, obj.astype(np.uint32)),
             ranges=device(UInt32, np.stack([offsets[:-1], offsets[1:]], axis=1).ravel()),
             planes=device(Float, planes.astype(np.float32).ravel()),
             first_plane=device(UInt32, first_plane),
             vertices=device(Float, verts.astype(np.float32).ravel()), first_vertex=device(UInt32, first_vertex),
             edge_dirs=device(Float, dirs.astype(np.float32).ravel()), first_edge_dir=device(UInt32, first_dir),
             spheres=device(Float, _bounding_spheres(scene).astype(np.float32).ravel()),
             n_objects=len(scene.objects))
    dr.eval(g.offsets, g.ranges, g.indices, g.planes, g.first_plane, g.vertices, g.first_vertex,
            g.edge_dirs, g.first_edge_dir, g.spheres)
    g.build_s = time.perf_counter() - t0
    per_voxel = np.diff(offsets)
    g.stats = {"resolution": list(res), "voxels": n_vox, "references": int(len(obj)),
               "empty_voxels": int(np.sum(per_voxel == 0)), "max_per_voxel": int(per_voxel.max()),
               "mean_per_nonempty_voxel": float(per_voxel[per_voxel > 0].mean()) if np.any(per_voxel) else 0.0,
               "build_s": g.build_s, "bytes": g.nbytes}
    return g


def voxel_lists_numpy(grid: Grid) -> list[np.ndarray]:
    """The voxel lists as numpy (for tests and inspection)."""
    off = np.array(grid.offsets)
    idx = np.array(grid.indices)
    return [idx[off[v]:off[v + 1]] for v in range(len(off) - 1)]
