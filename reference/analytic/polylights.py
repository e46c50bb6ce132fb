"""Polygon lights in the analytic reference (DESIGN §7.1).

*Received*: on a diffuse piece, ``albedo/π · L · E_vis(X)``, ``E_vis`` the irradiance (per unit
radiance) of the part of the light that ``X`` sees, exact at every quadrature point: the light
clipped at the point's horizon less the silhouettes of the occluders on its plane, by Lambert's
formula (:func:`beamtracer.polyshadow.visible_irradiance`, float64; tested against a twin on
GEOS). Inside a penumbra ``E_vis`` has kinks (where a silhouette edge crosses a light corner),
so there the rule is not exact: the error estimate ``|Q4 − Q3|`` (:mod:`.quadrature`) says by how
much, pixel by pixel. The occluders tried for a piece: the polyhedra whose boxes meet the box of
the piece and the light, and that reach between the piece's plane and the light's (conservative).
A piece with more than :data:`MAX_CANDIDATES` of them, or where the silhouette subtraction passes
its limits, is sampled instead (:mod:`.sampled`, with its standard error).

*Seen*: a ray that crosses a light's front before its hit gains ``L`` (DESIGN §2; a light blocks
nothing), so a pixel gains ``L`` times the area of its part where the light's front region lies
in front of what it shows: per visible piece, the piece clipped by the light's region and by the
half-plane where the light's plane is nearer (``1/t`` is affine, :meth:`.screen.Projection.nearness`),
and the uncovered (background) part of the pixel inside the region. Not where the scene hides
its lights (``hide_lights``), nor in a mirror's background.
"""

from __future__ import annotations

import math

import numpy as np

from beamtracer import polyshadow
from beamtracer.scene import Scene

from . import quadrature
from .faces import Faces, edge_half_spaces
from .polygons import EMPTY_AREA, Polygons, clip_all
from .screen import Projection, unit

#: Occluders a piece may have (the silhouette subtraction's inclusion–exclusion runs over their
#: subsets); a piece with more is sampled.
MAX_CANDIDATES = 12
#: Pieces handed to the silhouette subtraction at once (its arrays: points × occluders × vertices).
PIECE_CHUNK = 128
#: Relative tolerance (of the scene size) of the candidates' plane tests.
TOL = 1e-9


def lights(scene: Scene) -> list:
    """``(vertices, L, n, d)`` of each polygon light: its corners, radiance, front plane."""
    from beamtracer.arealight import polygon_frame
    out = []
    for light in scene.lights:
        if light.type == "polygon":
            v = np.asarray(light.vertices, np.float64)
            c, n, _ = polygon_frame(v)
            out.append((v, np.asarray(light.intensity, np.float64), n, float(n @ c)))
    return out


def candidates(scene: Scene, X: np.ndarray, rows: np.ndarray, own: np.ndarray, n: np.ndarray, d: np.ndarray,
                light) -> tuple[np.ndarray, np.ndarray]:
    """Per piece (world corners ``X``, ``(m, M, 3)``, used rows ``rows``), the polyhedra that may
    block some of ``light`` from some of it: ``(m, K)`` ids (−1: none) and their count."""
    V, _, nl, dl = light
    ps = scene.polyhedra
    lo, hi = ps.bounds
    big = np.where(rows[..., None], 0.0, np.inf)
    plo = np.minimum(np.min(X + big, axis=1), V.min(0))
    phi = np.maximum(np.max(X - big, axis=1), V.max(0))
    tol = TOL * float(np.max(phi.max(0) - plo.min(0)) + 1.0)
    near = np.all((lo[None] < phi[:, None] - tol) & (hi[None] > plo[:, None] + tol), axis=2)     # (m, objects)
    near &= own[:, None] != np.arange(len(ps))[None]
    # Reaching between the two planes: some vertex above the piece's plane and in front of the light's.
    m_idx, o_idx = np.nonzero(near)
    first, counts = ps.first_vertex, np.diff(ps.first_vertex)
    seg = np.repeat(np.arange(len(o_idx)), counts[o_idx])
    vid = first[o_idx][seg] + (np.arange(len(seg)) - np.repeat(np.cumsum(counts[o_idx]) - counts[o_idx], counts[o_idx]))
    P = ps.vertices[vid]
    above = np.einsum("vk,vk->v", P, n[m_idx][seg]) - d[m_idx][seg] > tol
    before = P @ nl - dl > tol
    both = np.zeros(len(o_idx), bool)
    np.logical_or.at(both, seg, above & before)
    near[m_idx[~both], o_idx[~both]] = False
    count = near.sum(axis=1)
    K = int(max(count.max(initial=0), 1))
    ids = np.full((len(near), K), -1, np.int64)
    r, c = np.nonzero(near)
    ids[r, np.arange(len(r)) - np.repeat(np.cumsum(count) - count, count)] = c
    return ids, count


def piece_corners(proj: Projection, faces: Faces, face: np.ndarray, poly: Polygons):
    """The pieces' planes ``(n, d)``, their world corners ``X`` ``(m, M, 3)`` and which corner rows
    are used."""
    n, d = faces.n[face], faces.d[face]
    rows = np.arange(poly.xy.shape[1])[None, :] < np.maximum(poly.k, 1)[:, None]
    return n, d, proj.points(n, d, poly.xy), rows


def occluder_table(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every polyhedron's vertices (float64), first vertex, vertex count and whether it is a flat
    polygon in order (:func:`beamtracer.polyshadow.ordered_polygons`): what the silhouette
    subtraction gathers its occluders from."""
    ps = scene.polyhedra
    verts, first = np.asarray(ps.vertices, np.float64), np.asarray(ps.first_vertex, np.int64)
    return verts, first, np.diff(first), polyshadow.ordered_polygons(verts, first)


def occluder_rows(table, rid: np.ndarray, live: np.ndarray | None = None):
    """Per row (a quadrature point) of candidate ids ``rid`` ``(R, K)`` (−1: none), what the
    silhouette subtraction takes (:func:`beamtracer.polyshadow.visible_irradiance`): their vertices
    ``(R, K, V, 3)``, vertex counts (0: no candidate, or one not ``live`` for the point) and whether
    each is a flat polygon in order; ``table``: :func:`occluder_table`."""
    verts, first, nv_all, flat_all = table
    r = np.maximum(rid, 0)
    nv = np.where((rid >= 0) if live is None else live, nv_all[r], 0)
    V = int(max(nv.max(initial=0), 1))
    idx = np.minimum(first[r][:, :, None] + np.arange(V), len(verts) - 1)
    return verts[idx], nv, flat_all[r]


def received(scene: Scene, proj: Projection, faces: Faces, face: np.ndarray, poly: Polygons, albedo: np.ndarray,
             light) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece (diffuse, on the front faces ``face``) ``∫ albedo/π · L · E_vis`` over it, its
    error estimate, and whether it was computed (``False``: to be sampled; module docstring)."""
    V, L, nl, dl = light
    m = len(face)
    val, err, ok = np.zeros((m, 3)), np.zeros((m, 3)), np.ones(m, bool)
    if m == 0:
        return val, err, ok
    n, d, X, rows = piece_corners(proj, faces, face, poly)
    # Pieces wholly behind the light (every corner behind its plane) or that see none of it (every
    # light corner below the piece's plane) receive nothing.
    h_light = np.einsum("mvk,k->mv", X, nl) - dl
    front = np.any((h_light > 0) & rows, axis=1) & np.any(V @ n.T - d > 0, axis=0)
    ids, count = candidates(scene, X, rows, faces.obj[face], n, d, light)
    ok = ~front | (count <= MAX_CANDIDATES)
    table = occluder_table(scene)
    todo = np.flatnonzero(front & ok)
    for s in range(0, len(todo), PIECE_CHUNK):
        sel = todo[s:s + PIECE_CHUNK]
        C = int(max(count[sel].max(initial=0), 1))
        sid = ids[sel, :C]
        out, good = [], np.ones(len(sel), bool)
        for order in (quadrature.ORDER, quadrature.ORDER - 1):
            xy, w = quadrature.points(poly.take(sel), order)
            P = xy.shape[1]
            pts = proj.points(n[sel], d[sel], xy).reshape(-1, 3)
            nrm = np.repeat(n[sel], P, axis=0)
            occ, nv, flat = occluder_rows(table, np.repeat(sid, P, axis=0))
            res = polyshadow.visible_irradiance(V, pts, nrm, occ, nv, flat)
            good &= res.ok.reshape(len(sel), P).all(axis=1)
            out.append(np.einsum("np,np->n", res.visible.reshape(len(sel), P), w))
        coef = albedo[sel] * (L / math.pi)
        val[sel] = out[0][:, None] * coef
        err[sel] = np.abs(out[0] - out[1])[:, None] * coef
        ok[sel] = good
    return val, err, ok


def region(proj: Projection, light) -> tuple[np.ndarray, np.ndarray] | None:
    """The raster half-planes of ``light``'s front as the eye of ``proj`` sees it, or None where
    the eye is behind it."""
    V, _, nl, dl = light
    if nl @ proj.eye - dl <= 0:
        return None
    a, b, valid = edge_half_spaces(nl[None], V[None], np.array([len(V)]))
    hs = np.concatenate([proj.half_planes(nl[None], np.array([dl]), a, b), proj.horizon(nl[None], np.array([dl]))[:, None]],
                        axis=1)
    return hs[0], np.concatenate([valid[0], [True]])


def seen(proj: Projection, faces: Faces, face: np.ndarray, poly: Polygons, light) -> tuple[np.ndarray, np.ndarray]:
    """Per piece, the area of its part where ``light``'s front lies in front of it; and the area
    of the piece inside the light's region at all (for the background's part, :func:`inside`)."""
    reg = region(proj, light)
    m = len(face)
    if reg is None or m == 0:
        return np.zeros(m), np.zeros(m)
    hs, valid = reg
    V, _, nl, dl = light
    inside = clip_all(poly, np.broadcast_to(hs, (m,) + hs.shape), np.broadcast_to(valid, (m,) + valid.shape))
    w = proj.nearness(faces.n[face], faces.d[face])
    wl = proj.nearness(nl[None], np.array([dl]))[0]
    h = unit(wl[None] - w)                            # ≥ 0 where the light is nearer
    nearer = clip_all(inside, h[:, None, :], np.ones((m, 1), bool))
    return nearer.area() * (nearer.area() > EMPTY_AREA), inside.area()


def inside(proj: Projection, pixels: np.ndarray, light) -> np.ndarray:
    """The area of each pixel (row-major indices) inside ``light``'s front region."""
    reg = region(proj, light)
    if reg is None or len(pixels) == 0:
        return np.zeros(len(pixels))
    hs, valid = reg
    W = proj.width
    sq = Polygons.squares(pixels % W, pixels // W)
    m = len(pixels)
    return clip_all(sq, np.broadcast_to(hs, (m,) + hs.shape), np.broadcast_to(valid, (m,) + valid.shape)).area()
