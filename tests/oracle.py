"""Slow, obviously correct versions that the vectorised code is checked against."""

from __future__ import annotations

import numpy as np


def first_hit(scene, o: np.ndarray, d: np.ndarray, tmin: float = 1e-6):
    """Nearest hit of rays (o, d) with the scene's polyhedra by brute force (float64).

    Each ray is clipped against every polyhedron's planes (Haines); rays whose
    bounding-box slab test fails skip the polyhedron.

    Returns:
        ``(t, object, face)`` with ``t = inf``, ``object = face = -1`` on a miss.
    """
    n = len(o)
    best_t = np.full(n, np.inf)
    best_obj = np.full(n, -1, dtype=np.int64)
    best_face = np.full(n, -1, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        for k, obj in enumerate(scene.objects):
            poly = obj.polyhedron
            lo, hi = poly.bounds
            t0 = (lo - o) * inv
            t1 = (hi - o) * inv
            tn = np.nanmax(np.minimum(t0, t1), axis=1)
            tf = np.nanmin(np.maximum(t0, t1), axis=1)
            cand = np.flatnonzero((tn <= tf) & (tf > tmin) & (tn < best_t))
            if len(cand) == 0:
                continue
            oc, dc = o[cand], d[cand]
            nrm, off = poly.planes[:, :3], poly.planes[:, 3]
            num = off[None, :] - oc @ nrm.T       # n·(p - o) for p on the plane
            den = dc @ nrm.T
            t = num / den
            enter = den < 0
            t_in = np.where(enter, t, -np.inf)
            t_out = np.where(~enter, t, np.inf)
            # Parallel to a plane and outside it: no hit.
            outside = (den == 0) & (num < 0)
            tin = t_in.max(axis=1)
            face = t_in.argmax(axis=1)
            tout = t_out.min(axis=1)
            hit = (tin <= tout) & (tin > tmin) & ~outside.any(axis=1)
            closer = hit & (tin < best_t[cand])
            idx = cand[closer]
            best_t[idx] = tin[closer]
            best_obj[idx] = k
            best_face[idx] = face[closer]
    return best_t, best_obj, best_face


def polyhedron(vertices, faces):
    """A polyhedron validated face by face, edge by edge (the checks of
    ``polyhedra.check`` in their order, each face against its own extent).

    Returns:
        ``(None, planes, edges, directions)`` for a valid polyhedron, else
        ``((field, message), None, None, None)`` for the first failed check.
    """
    from beamtracer.polyhedra import ABS_TOL, PARALLEL_COS, REL_TOL

    def bad(field, msg):
        return (field, msg), None, None, None

    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(v) < 4:
        return bad("vertices", "needs at least 4 points of 3 coordinates")
    if not np.all(np.isfinite(v)):
        return bad("vertices", "contains NaN or infinity")
    if np.max(np.ptp(v, axis=0)) <= 0:
        return bad("vertices", "degenerate: all vertices coincide")
    if len(faces) < 4:
        return bad("faces", "a closed polyhedron needs at least 4 faces")
    planes, tols = [], []
    for j, f in enumerate(faces):
        f = [int(i) for i in f]
        if len(f) < 3 or len(set(f)) != len(f) or min(f) < 0 or max(f) >= len(v):
            return bad(f"faces[{j}]", "needs 3 or more distinct vertex indices in range")
        p = v[f]
        n = np.zeros(3)
        for a, b in zip(p, np.roll(p, -1, axis=0)):
            n = n + np.cross(a, b)
        extent = max(np.linalg.norm(b - a) for a, b in zip(p, np.roll(p, -1, axis=0)))
        tol = REL_TOL * extent + ABS_TOL
        if np.linalg.norm(n) <= REL_TOL * extent ** 2:
            return bad(f"faces[{j}]", "degenerate face (zero area)")
        n = n / np.linalg.norm(n)
        d = float(np.mean(p @ n))
        if np.max(np.abs(p @ n - d)) > tol:
            return bad(f"faces[{j}]", "face is not planar")
        planes.append((*n, d))
        tols.append(tol)
    planes, tols = np.array(planes), np.array(tols)
    directed = {}
    for j, f in enumerate(faces):
        for a, b in zip(f, list(f[1:]) + [f[0]]):
            if (a, b) in directed:
                return bad(f"faces[{j}]", f"edge {a}-{b} is used twice in the same direction "
                                          "(faces inconsistently oriented)")
            directed[(a, b)] = j
    for (a, b), j in directed.items():
        if (b, a) not in directed:
            return bad(f"faces[{j}]", f"edge {a}-{b} has no neighbouring face (polyhedron not closed)")
    if len({i for f in faces for i in f}) != len(v):
        return bad("vertices", "some vertices belong to no face")
    for j in range(len(faces)):
        if np.max(v @ planes[j, :3] - planes[j, 3]) > tols[j]:
            return bad(f"faces[{j}]", "polyhedron is not convex (a vertex lies outside this face's plane, "
                                      "or faces are oriented inward)")
    c = v.mean(axis=0)
    if np.any(planes[:, 3] - planes[:, :3] @ c <= tols):
        return bad("vertices", "degenerate polyhedron (zero volume)")
    edges = np.array(sorted({(min(a, b), max(a, b)) for a, b in directed}), dtype=np.int64)
    dirs = []
    for a, b in edges:
        d = (v[b] - v[a]) / np.linalg.norm(v[b] - v[a])
        if not any(abs(float(d @ e)) >= PARALLEL_COS for e in dirs):
            k = int(np.argmax(np.abs(d) > 1e-12))
            dirs.append(d if d[k] > 0 else -d)
    return None, planes, edges, np.array(dirs)


def box_pairs(lo, hi, tol):
    """Every pair ``i < j`` of boxes overlapping deeper than ``tol`` on every axis, by brute force."""
    out = []
    for i in range(len(lo)):
        for j in range(i + 1, len(lo)):
            if np.all((lo[i] < hi[j] - tol) & (hi[i] > lo[j] + tol)):
                out.append((i, j))
    return out
