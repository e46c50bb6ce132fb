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
