"""Convex polyhedra: the only primitive of the scenes (paper §2).

A :class:`Polyhedron` holds its vertices and faces (the form stored on disk)
and what the renderers derive from them: outward face planes, edges and the
distinct edge directions used by the beam tests' separating planes (§2.1.1,
Fig. 4.d). The builders (:func:`box`, :func:`oriented_box`, :func:`prism`,
:func:`pyramid`, :func:`convex_hull`) all go through the convex hull of a point
set, so every polyhedron they return is valid by construction.

.. note::
   Planes are stored as ``(n, d)`` with ``|n| = 1`` and ``n · x = d`` on the
   face; the interior is ``n · x < d``. Faces list their vertex indices
   counter-clockwise seen from outside (right-handed about ``n``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Relative tolerance (of the polyhedron's size) for planarity and convexity.
REL_TOL = 1e-5


class PolyhedronError(ValueError):
    """Invalid polyhedron data; ``field`` names the offending part."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class Polyhedron:
    """A convex polyhedron.

    Attributes:
        vertices: ``(V, 3)`` float64 vertex positions.
        faces: tuple of faces, each a tuple of vertex indices (CCW from outside).
        planes: ``(F, 4)`` outward unit normals and offsets ``(nx, ny, nz, d)``.
        edges: ``(E, 2)`` vertex index pairs, each undirected edge once.
        edge_directions: ``(K, 3)`` distinct unit edge directions, up to sign.
    """

    vertices: np.ndarray
    faces: tuple[tuple[int, ...], ...]
    planes: np.ndarray = field(repr=False)
    edges: np.ndarray = field(repr=False)
    edge_directions: np.ndarray = field(repr=False)

    @staticmethod
    def from_faces(vertices, faces) -> "Polyhedron":
        """Validate vertices and faces and derive planes, edges, directions.

        Raises:
            PolyhedronError: degenerate, open, non-planar or non-convex input.
        """
        v = np.asarray(vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise PolyhedronError("vertices", "needs at least 4 points of 3 coordinates")
        if not np.all(np.isfinite(v)):
            raise PolyhedronError("vertices", "contains NaN or infinity")
        size = float(np.max(np.ptp(v, axis=0)))
        if size <= 0:
            raise PolyhedronError("vertices", "degenerate: all vertices coincide")
        tol = REL_TOL * size
        if len(faces) < 4:
            raise PolyhedronError("faces", "a closed polyhedron needs at least 4 faces")

        planes, faces_t = [], []
        for j, face in enumerate(faces):
            f = tuple(int(i) for i in face)
            if len(f) < 3 or len(set(f)) != len(f) or min(f) < 0 or max(f) >= len(v):
                raise PolyhedronError(f"faces[{j}]", "needs 3 or more distinct vertex indices in range")
            p = v[list(f)]
            # Newell's normal: robust for any planar polygon.
            n = np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)
            area2 = float(np.linalg.norm(n))
            if area2 <= (tol * size):
                raise PolyhedronError(f"faces[{j}]", "degenerate face (zero area)")
            n = n / area2
            d = float(np.mean(p @ n))
            if np.max(np.abs(p @ n - d)) > tol:
                raise PolyhedronError(f"faces[{j}]", "face is not planar")
            planes.append((*n, d))
            faces_t.append(f)
        planes = np.array(planes)

        # Closed and consistently oriented: each directed edge appears once,
        # and its reverse once, in another face.
        directed = {}
        for j, f in enumerate(faces_t):
            for a, b in zip(f, f[1:] + f[:1]):
                if (a, b) in directed:
                    raise PolyhedronError(f"faces[{j}]", f"edge {a}-{b} is used twice in the same direction (faces inconsistently oriented)")
                directed[(a, b)] = j
        for (a, b), j in directed.items():
            if (b, a) not in directed:
                raise PolyhedronError(f"faces[{j}]", f"edge {a}-{b} has no neighbouring face (polyhedron not closed)")
        used = sorted({i for f in faces_t for i in f})
        if len(used) != len(v):
            raise PolyhedronError("vertices", "some vertices belong to no face")

        # Convex with outward normals: every vertex on the inner side of every plane.
        dist = v @ planes[:, :3].T - planes[:, 3]
        if np.max(dist) > tol:
            j = int(np.argmax(np.max(dist, axis=0)))
            raise PolyhedronError(f"faces[{j}]", "polyhedron is not convex (a vertex lies outside this face's plane, or faces are oriented inward)")
        centroid = v.mean(axis=0)
        depth = planes[:, 3] - planes[:, :3] @ centroid
        if np.min(depth) <= tol:
            raise PolyhedronError("vertices", "degenerate polyhedron (zero volume)")

        edges = np.array(sorted({(min(a, b), max(a, b)) for a, b in directed}), dtype=np.int64)
        return Polyhedron(v, tuple(faces_t), planes, edges, _distinct_directions(v, edges))

    # --------------------------------------------------------------- queries
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(lo, hi)``."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def size(self) -> float:
        """The largest extent of the bounding box."""
        return float(np.max(np.ptp(self.vertices, axis=0)))

    def signed_distance_planes(self, points: np.ndarray) -> np.ndarray:
        """Max over faces of ``n · p - d``: negative strictly inside, positive outside.

        This is the exact distance inside, a lower bound of it outside.
        """
        p = np.atleast_2d(points)
        return np.max(p @ self.planes[:, :3].T - self.planes[:, 3], axis=1)

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """Whether points lie inside, deeper than ``margin`` from every face."""
        return self.signed_distance_planes(np.asarray(points, dtype=np.float64)) < -margin

    def distance(self, point) -> float:
        """Euclidean distance from a point to the solid (0 inside)."""
        p = np.asarray(point, dtype=np.float64)
        if self.signed_distance_planes(p)[0] <= 0:
            return 0.0
        best = np.inf
        for j, f in enumerate(self.faces):
            best = min(best, _point_polygon_distance(p, self.vertices[list(f)], self.planes[j, :3]))
        return float(best)

    def volume(self) -> float:
        c = self.vertices.mean(axis=0)
        vol = 0.0
        for j, f in enumerate(self.faces):
            p = self.vertices[list(f)]
            area = 0.5 * np.linalg.norm(np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0))
            vol += area * (self.planes[j, 3] - self.planes[j, :3] @ c) / 3.0
        return float(vol)

    def to_json(self) -> dict:
        return {"vertices": [[_r(x) for x in p] for p in self.vertices],
                "faces": [list(f) for f in self.faces]}


def _r(x: float) -> float:
    """Round a coordinate for storage: 1e-9 absolute (scenes are in metres).

    Enough for sub-pixel objects, and it hides last-bit differences of libm
    between machines, so generated scene files are byte-identical.
    """
    y = round(float(x), 9)
    return 0.0 if y == 0 else y


def _distinct_directions(v: np.ndarray, edges: np.ndarray, cos_tol: float = 1 - 1e-9) -> np.ndarray:
    dirs = v[edges[:, 1]] - v[edges[:, 0]]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    out: list[np.ndarray] = []
    for d in dirs:
        if not any(abs(float(d @ e)) >= cos_tol for e in out):
            # Canonical sign: first non-zero component positive.
            k = int(np.argmax(np.abs(d) > 1e-12))
            out.append(d if d[k] > 0 else -d)
    return np.array(out)


def _point_polygon_distance(p, poly, n) -> float:
    """Distance from p to a planar convex polygon (vertices CCW about n)."""
    q = p - ((p - poly[0]) @ n) * n
    inside = True
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        if np.cross(b - a, q - a) @ n < 0:
            inside = False
            break
    if inside:
        return float(abs((p - poly[0]) @ n))
    best = np.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        ab = b - a
        t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


# ------------------------------------------------------------------ builders
def convex_hull(points) -> Polyhedron:
    """The convex hull of a point set, coplanar hull triangles merged into faces.

    Raises:
        PolyhedronError: fewer than four points, or all points coplanar.
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise PolyhedronError("points", "a convex hull needs at least 4 points in 3D")
    if not np.all(np.isfinite(pts)):
        raise PolyhedronError("points", "contains NaN or infinity")
    try:
        hull = ConvexHull(pts)
    except QhullError as e:
        raise PolyhedronError("points", f"degenerate point set (coplanar or coincident): {str(e).splitlines()[0]}") from None
    size = float(np.max(np.ptp(pts, axis=0)))
    tol = 1e-9 * max(size, 1.0)

    # Group hull triangles by plane (qhull's equations are outward n, offset).
    groups: list[tuple[np.ndarray, float, set[int]]] = []
    for simplex, eq in zip(hull.simplices, hull.equations):
        n, off = eq[:3], -eq[3]
        for gn, gd, idx in groups:
            if gn @ n > 1 - 1e-9 and abs(gd - off) < tol * 100:
                idx.update(int(i) for i in simplex)
                break
        else:
            groups.append((n, off, {int(i) for i in simplex}))

    used = sorted({i for _, _, idx in groups for i in idx})
    remap = {old: new for new, old in enumerate(used)}
    verts = pts[used]
    faces = []
    for n, _, idx in groups:
        ids = sorted(idx)
        p = pts[ids]
        c = p.mean(axis=0)
        u = p[0] - c
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        ang = np.arctan2((p - c) @ w, (p - c) @ u)
        order = [remap[ids[k]] for k in np.argsort(ang, kind="stable")]
        # Start each face at its smallest index: a canonical, deterministic form.
        s = order.index(min(order))
        faces.append(tuple(order[s:] + order[:s]))
    faces.sort()
    return Polyhedron.from_faces(verts, faces)


def box(lo, hi) -> Polyhedron:
    """Axis-aligned box with opposite corners ``lo`` and ``hi``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(hi - lo <= 0):
        raise PolyhedronError("size", f"box needs hi > lo on every axis (got {lo.tolist()}..{hi.tolist()})")
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return convex_hull(corners)


def rotation(axis, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis by ``angle`` radians (Rodrigues)."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def oriented_box(center, half_extents, rot=None) -> Polyhedron:
    """Box of half extents ``half_extents`` rotated by ``rot`` (3×3) about ``center``."""
    h = np.asarray(half_extents, float)
    if np.any(h <= 0):
        raise PolyhedronError("size", f"box half extents must be positive (got {h.tolist()})")
    r = np.eye(3) if rot is None else np.asarray(rot, float)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    return convex_hull(np.asarray(center, float) + corners @ r.T)


def prism(base, height) -> Polyhedron:
    """Prism swept from a convex planar polygon ``base`` (K×3) along vector ``height``."""
    b = np.asarray(base, float)
    hv = np.asarray(height, float)
    if np.linalg.norm(hv) <= 0:
        raise PolyhedronError("size", "prism height must be non-zero")
    return convex_hull(np.vstack([b, b + hv]))


def pyramid(base, apex) -> Polyhedron:
    """Pyramid over a convex planar polygon ``base`` (K×3) with ``apex``."""
    return convex_hull(np.vstack([np.asarray(base, float), np.asarray(apex, float)[None]]))


# ------------------------------------------------------------- overlap (SAT)
def penetration(a: Polyhedron, b: Polyhedron) -> float:
    """Smallest overlap depth of two convex polyhedra over all separating axes.

    ``<= 0`` means they are separated or touch; ``> 0`` that their interiors
    intersect by at least that much along every candidate axis (face normals
    of both, cross products of their edge directions): the separating axis
    theorem makes this exact for convex polyhedra.
    """
    axes = [a.planes[:, :3], b.planes[:, :3]]
    cr = np.cross(a.edge_directions[:, None, :], b.edge_directions[None, :, :]).reshape(-1, 3)
    ln = np.linalg.norm(cr, axis=1)
    axes.append(cr[ln > 1e-9] / ln[ln > 1e-9, None])
    axes = np.vstack(axes)
    pa = a.vertices @ axes.T
    pb = b.vertices @ axes.T
    overlap = np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))
    return float(overlap.min())
