"""The analytic reference: the box-filtered pixel integral computed, not sampled (DESIGN §7.1).

``render()`` reads top-down: prepare (camera, front faces), the visible pieces
of every pixel (hidden-surface removal by clipping, :mod:`.visibility`), the
pieces split by what shades them (exact diffuse, checker cells, sampled), then
per point light the lit parts (shadow polygons, :mod:`.shadows`), per polygon
light the received and the seen light (:mod:`.polylights`), per sphere light
its closed form or its bounded estimate (:mod:`.spheres`), the quadrature
(:mod:`.quadrature`), mirrors by their virtual eyes (:mod:`.mirrors`,
the same stages one level deeper), and the film: background times the uncovered
area of each pixel, exact.

It shares no code with the beam tracer (``beamtracer/bt/``) and none of its
classifications: only the scene model and the shading model's contract
(DESIGN §2), and Mitsuba's reference integrator for the pieces it samples.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from beamtracer.camera import Frame
from beamtracer.common import progress_bar
from beamtracer.scene import Scene

from . import mirrors, polylights, quadrature, sampled, shadows, textures
from . import spheres as spheres_mod
from .faces import Faces, front_faces
from .polygons import Polygons, concat
from .screen import Projection
from .visibility import Pieces, visible_pieces

#: Pieces integrated at once (memory: about 2 kB a piece at the main rule).
QUAD_CHUNK = 1 << 16


@dataclass
class Analytic:
    """An analytic reference render.

    Attributes:
        image: ``(H, W, 3)`` float64 linear RGB, the box-filtered pixel integral.
        error: ``(H, W, 3)`` per pixel the quadrature's error estimate plus, where pieces are
            sampled, their standard error (:attr:`sampled_se`).
        sampled_se: ``(H, W, 3)`` the standard error of the sampled pieces alone (0 where exact).
        pieces: ``(H, W)`` visible pieces in the pixel (after hidden-surface removal, before shadows).
        small: ``(H, W)`` of those, the pieces smaller than :data:`SMALL_PIECE`.
        exact: ``(H, W)`` 1 where nothing in the pixel was sampled.
        object: ``(H, W)`` the object (``Scene.object_group``: a mesh counts as one) that covers most of
            the pixel, −1 where the background does: the id layer every reference writes (DESIGN §5.7).
        face: ``(H, W)`` likewise the face (global index, ``scene.polyhedra``) that covers most of it.
        coverage: ``(H, W)`` the pixel's area (pixels²) where the camera rays meet something: its
            visible pieces and, unless ``hide_lights``, the polygon lights' fronts seen over the
            background; ``1 − coverage`` is the background's share of the pixel.
        blockers: per point light ``k`` (its index in ``scene.lights``), ``(H, W)`` the polyhedron whose
            shadow from ``k`` covers most of the pixel's visible diffuse faces turned toward ``k``, −1
            where the pixel's area outside every such shadow is larger (:func:`_blockers`).
        stats: counts and times (the JSON's ``analytic`` record).
    """

    image: np.ndarray
    error: np.ndarray
    sampled_se: np.ndarray
    pieces: np.ndarray
    small: np.ndarray
    exact: np.ndarray
    object: np.ndarray
    face: np.ndarray = None
    blockers: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    coverage: np.ndarray = None


class _Film:
    """Per-pixel sums, added piece by piece (``np.bincount``, in a fixed order)."""

    def __init__(self, n: int):
        self.n = n
        self.L = np.zeros((n, 3))
        self.err = np.zeros((n, 3))
        self.var = np.zeros((n, 3))
        self.area = np.zeros(n)

    def add(self, pixel: np.ndarray, value: np.ndarray, target: np.ndarray) -> None:
        for c in range(value.shape[1]):
            target[:, c] += np.bincount(pixel, value[:, c], self.n)


def _kinds(scene: Scene, faces: Faces, pieces: Pieces) -> tuple[np.ndarray, np.ndarray]:
    """Per piece: diffuse with no texture or a checkerboard (exact but for sphere lights), and
    checkerboard."""
    mats = scene.materials
    diffuse = np.array([m.type == "diffuse" for m in mats])
    checker = np.array([m.texture is not None and m.texture.type == "checkerboard" for m in mats])
    image = np.array([m.texture is not None and m.texture.type == "image" for m in mats])
    mat = scene.object_material[faces.obj[pieces.face]]
    exact = diffuse[mat] & ~image[mat]
    return exact, exact & checker[mat]


def _point_light(scene: Scene, faces: Faces, proj: Projection, face: np.ndarray, poly: Polygons,
                 albedo: np.ndarray, S: np.ndarray, I: np.ndarray, sh: shadows.Shadows, pixel: np.ndarray,
                 film: _Film, lit_area: np.ndarray | None = None) -> int:
    """Add ``albedo/π ∫ I (h_S − d) / r³`` over the lit parts of the pieces; returns the parts.
    ``lit_area``: the parts' area is added to it per pixel."""
    parts, parent = shadows.lit_parts(pixel, face, poly, sh, proj.width, len(faces))
    if lit_area is not None:
        lit_area += np.bincount(pixel[parent], parts.area(), len(lit_area))
    for s in range(0, len(parts), QUAD_CHUNK):
        sel = np.arange(s, min(s + QUAD_CHUNK, len(parts)))
        f = face[parent[sel]]
        n, d = faces.n[f], faces.d[f]
        height = n @ S - d

        def E(xy, n=n, d=d, height=height):
            X = proj.points(n, d, xy)
            r2 = np.sum((S - X) ** 2, axis=-1)
            return (height[:, None] / (r2 * np.sqrt(r2)))[..., None]

        val, err = quadrature.integrate(parts.take(sel), E)
        coef = albedo[parent[sel]] * (I / math.pi)
        film.add(pixel[parent[sel]], val * coef, film.L)
        film.add(pixel[parent[sel]], err * coef, film.err)
    return len(parts)


#: Pieces smaller than this (pixels²) are counted per pixel (the ``small_pieces`` AOV): a Monte
#: Carlo estimate of a few thousand samples a pixel rarely meets them, and its standard error,
#: estimated from its samples, then leaves them out.
SMALL_PIECE = 1e-3
#: Side of the square tiles the image is rendered in (memory: a tile's pairs and pieces at once).
TILE = 256


@dataclass
class _Context:
    """What every tile reads: the scene, the camera, the front faces, the lights, the film."""

    scene: Scene
    proj: Projection
    faces: Faces
    points: list            # (position, intensity) of each point light
    point_index: list       # the index in scene.lights of each point light
    film: _Film
    seed: int
    sampler: sampled.Sampler | None = None
    blockers: list = field(default_factory=list)   # per point light its blocker layer (_Cover)
    polys: list = field(default_factory=list)      # the polygon lights (polylights.lights)
    light_inside: list = field(default_factory=list)  # per polygon light, per pixel: its pieces' area in the light's region
    counts: dict = field(default_factory=lambda: {"pieces": 0, "whole_pixel_pieces": 0, "checker_parts": 0,
                                                  "lit_parts": 0, "mirror_pieces": 0, "sampled_pieces": 0,
                                                  "samples": 0, "polygon_light_parts": 0,
                                                  "polygon_light_sampled": 0,
                                                  "sphere_light_bounded_parts": 0,
                                                  "sphere_light_sampled": 0})


def render(scene: Scene, *, seed: int = 0, progress: bool = True) -> Analytic:
    """The analytic reference of ``scene`` at its camera's resolution (DESIGN §7.1).

    Args:
        scene: the project's scene (convex polyhedra).
        seed: seed of the sampled pieces' random numbers.
        progress: show a progress bar over the tiles.
    """
    t0 = time.perf_counter()
    W, H = scene.camera.width, scene.camera.height
    proj = Projection.of(Frame.of(scene.camera))
    points = [(np.asarray(l.position, np.float64), np.asarray(l.intensity, np.float64))
              for l in scene.lights if l.type == "point"]
    point_index = [k for k, l in enumerate(scene.lights) if l.type == "point"]
    ctx = _Context(scene, proj, front_faces(scene, proj), points, point_index, _Film(W * H), seed)
    cover = _Covers(W * H, scene, len(points))
    ctx.blockers = cover.blockers
    ctx.polys = polylights.lights(scene)
    ctx.light_inside = [np.zeros(W * H) for _ in ctx.polys]
    tiles = [(i, j, min(i + TILE, W), min(j + TILE, H)) for j in range(0, H, TILE) for i in range(0, W, TILE)]
    bar = progress_bar(len(tiles), progress, f"{scene.name} analytic", unit="tile")
    count = np.zeros(W * H, np.int64)
    small = np.zeros(W * H, np.int64)
    exact_px = np.ones(W * H, bool)
    for k, window in enumerate(tiles):
        pixel, small_pixel, sampled_pixel = _tile(ctx, window, k, cover)
        count += np.bincount(pixel, minlength=W * H)
        small += np.bincount(small_pixel, minlength=W * H)
        exact_px[sampled_pixel] = False
        bar.update()
    bar.close()

    # ------------------------- Develop: background, AOVs -------------------------
    film = ctx.film
    uncovered = np.clip(1.0 - film.area, 0.0, 1.0)
    film.L += uncovered[:, None] * np.asarray(scene.background)
    coverage = film.area.copy()
    if not scene.hide_lights:         # polygon lights seen over the background (polylights)
        every = np.arange(W * H)
        for light, covered in zip(ctx.polys, ctx.light_inside):
            seen = np.clip(polylights.inside(proj, every, light) - covered, 0.0, 1.0)
            film.L += seen[:, None] * light[1]
            coverage += seen
    sampled_se = np.sqrt(film.var)
    stats = {**ctx.counts, "front_faces": int(len(ctx.faces)), "tiles": len(tiles),
             "exact_pixels": int(np.count_nonzero(exact_px)), "pixels": W * H,
             "quadrature": f"Gauss-Legendre conical product {quadrature.ORDER}x{quadrature.ORDER} a triangle "
                           f"(exact to degree {2 * quadrature.ORDER - 2}), error from order {quadrature.ORDER - 1}",
             "max_pieces_per_pixel": int(count.max(initial=0)), "time": {"total_s": time.perf_counter() - t0}}
    shape = (H, W, 3)
    return Analytic(film.L.reshape(shape), (film.err + sampled_se).reshape(shape), sampled_se.reshape(shape),
                    count.reshape(H, W).astype(np.int32), small.reshape(H, W).astype(np.int32),
                    exact_px.reshape(H, W).astype(np.int32), cover.object.ids(uncovered).reshape(H, W),
                    cover.face.ids(uncovered).reshape(H, W),
                    {k: c.ids(1.0 - c.shadowed).reshape(H, W) for k, c in zip(point_index, cover.blockers)}, stats,
                    np.clip(coverage, 0.0, 1.0).reshape(H, W))


class _Cover:
    """Per pixel the id (an object, a face, a blocker) that covers most of it (an id layer)."""

    def __init__(self, n: int, group: np.ndarray):
        self.area = np.zeros(n)
        self.obj = np.full(n, -1, np.int32)
        self.group = np.asarray(group, np.int64)
        self.shadowed = np.zeros(n)     # a blocker layer's: the pixel's area in some shadow of its light

    def add(self, pixel: np.ndarray, obj: np.ndarray, area: np.ndarray) -> None:
        """The visible pieces ``(pixel, obj, area)`` of whole pixels (a tile's): each object's area
        summed per pixel, the largest wins (ties: the smaller id)."""
        if len(pixel) == 0:
            return
        g = self.group[obj]
        key, inv = np.unique(pixel.astype(np.int64) * (int(self.group.max(initial=0)) + 1) + g, return_inverse=True)
        total = np.bincount(inv.ravel(), area)
        px, og = np.divmod(key, int(self.group.max(initial=0)) + 1)
        order = np.lexsort((og, -total, px))
        first = order[np.r_[True, px[order][1:] != px[order][:-1]]]
        self.area[px[first]] = total[first]
        self.obj[px[first]] = og[first]

    def ids(self, uncovered: np.ndarray) -> np.ndarray:
        """The layer: −1 where ``uncovered`` (the background's area, the unshadowed area) is larger."""
        return np.where(uncovered > self.area, -1, self.obj).astype(np.int32)


class _Covers:
    """The id layers of the analytic reference, built tile by tile: ``object``, ``face`` and per point
    light its ``blocker_<k>``."""

    def __init__(self, n: int, scene: Scene, point_lights: int):
        ids = np.arange(max(len(scene.objects), 1))
        self.object = _Cover(n, scene.object_group)
        self.face = _Cover(n, np.arange(max(int(scene.polyhedra.first_face[-1]), 1)))
        self.blockers = [_Cover(n, ids) for _ in range(point_lights)]


def _on_diffuse(scene: Scene, faces: Faces, pieces: Pieces) -> np.ndarray:
    """Which pieces lie on diffuse faces."""
    diffuse = np.array([m.type == "diffuse" for m in scene.materials])
    return diffuse[scene.object_material[faces.obj[pieces.face]]]


def _blockers(faces: Faces, sampled: Pieces, pieces: Pieces, S: np.ndarray, sh: shadows.Shadows, W: int,
              lit: np.ndarray, cover: _Cover) -> None:
    """The ``blocker_<k>`` layer of point light ``S`` over a tile's first hits ``pieces`` (those on
    diffuse faces; not what mirrors show): each shadow polygon's area on the pieces turned toward
    ``S`` (its occluder's, :func:`.shadows.shadow_areas`), and the area in some shadow: the pieces
    less their lit parts (``lit``: the exact pieces' per pixel, as shaded; the lit parts of the
    ``sampled`` ones are added here). The pixel's blocker is the occluder whose shadow covers most
    of it, −1 where the area outside every shadow (lit, turned away, the background, mirrors and
    glass) is larger: as the ``object`` layer, the id that covers most of the pixel. The
    receiver's own polyhedron never blocks (:func:`.shadows.candidates`)."""
    def facing(p: Pieces) -> Pieces:
        return p.take(np.flatnonzero(faces.n[p.face] @ S - faces.d[p.face] > 0))
    pieces, sampled = facing(pieces), facing(sampled)
    parent, occluder, area = shadows.shadow_areas(pieces.pixel, pieces.face, pieces.poly, sh, W, len(faces))
    cover.add(pieces.pixel[parent], occluder, area)
    if len(sampled):
        parts, owner = shadows.lit_parts(sampled.pixel, sampled.face, sampled.poly, sh, W, len(faces))
        lit = lit + np.bincount(sampled.pixel[owner], parts.area(), len(lit))
    cover.shadowed += np.bincount(pieces.pixel, pieces.poly.area(), len(lit)) - lit


def _tile(ctx: _Context, window: tuple[int, int, int, int], k: int,
          cover: _Covers) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render the pixels of ``window`` into the film; returns the pixel of each visible piece, of
    each small one (:data:`SMALL_PIECE`), and of each sampled one."""
    faces = ctx.faces.within(window)
    pieces = visible_pieces(faces, ctx.proj)
    area = pieces.poly.area()
    ctx.film.add(pieces.pixel, area[:, None], ctx.film.area[:, None])
    cover.object.add(pieces.pixel, faces.obj[pieces.face], area)
    cover.face.add(pieces.pixel, faces.face[pieces.face], area)
    ctx.counts["pieces"] += len(pieces)
    ctx.counts["whole_pixel_pieces"] += int(np.count_nonzero(pieces.whole))
    beta = np.ones((len(pieces), 3))
    sampled_pixel = _shade(ctx, ctx.proj, faces, pieces, beta, 1, window, k)
    return pieces.pixel, pieces.pixel[area < SMALL_PIECE], sampled_pixel


def _shade(ctx: _Context, proj: Projection, faces: Faces, pieces: Pieces, beta: np.ndarray, depth: int,
           window: tuple[int, int, int, int], k: int) -> np.ndarray:
    """Add the radiance of the visible ``pieces`` (seen by ``proj``, at path segment ``depth``,
    weighted by ``beta``) to the film; returns the pixels of the pieces it sampled."""
    scene, film = ctx.scene, ctx.film

    # ----------------- Split by what shades them: cells, mirrors, sampled -----------------
    exact, checker = _kinds(scene, faces, pieces)
    spheres = [(np.asarray(l.position, np.float64), np.asarray(l.intensity, np.float64), float(l.radius))
               for l in scene.lights if l.type == "sphere"]
    # Per piece and sphere light: free of it or wholly below (its closed form, or nothing), else
    # its bounded estimate (_received).
    free = np.ones((len(pieces), len(spheres)), bool)
    if spheres and exact.any():
        idx = np.flatnonzero(exact)
        free[idx] = spheres_mod.free_of(scene, proj, faces, pieces.face[idx], pieces.poly.take(idx))
    mat = scene.object_material[faces.obj[pieces.face]]
    mirror = np.array([m.type == "mirror" for m in scene.materials])[mat] & ~exact
    plain = np.flatnonzero(exact & ~checker)
    tex_idx = np.flatnonzero(checker)
    cells, over = textures.split(scene, faces, pieces.face[tex_idx], pieces.poly.take(tex_idx), proj)
    mat_albedo = np.array([m.albedo for m in scene.materials], np.float64)
    e_src = np.concatenate([plain, tex_idx[cells.parent]])
    e_face, e_pixel = pieces.face[e_src], pieces.pixel[e_src]
    e_poly = _cat_polys(pieces.poly.take(plain), cells.poly)
    e_albedo = np.concatenate([mat_albedo[mat[plain]], cells.albedo]) * beta[e_src]
    reflect = mirror & (depth < scene.max_depth)
    sampled_idx = np.concatenate([np.flatnonzero(~exact & ~mirror), tex_idx[over]])

    # -- Polygon and occluded sphere lights received: exact or bounded at the quadrature points --
    bad = _received(ctx, proj, faces, len(pieces), e_src, e_face, e_poly, e_albedo, e_pixel, spheres, free)
    if bad.any():
        keep = np.flatnonzero(~bad[e_src])
        e_src, e_face, e_pixel, e_albedo, e_poly = e_src[keep], e_face[keep], e_pixel[keep], e_albedo[keep], \
            e_poly.take(keep)
        exact &= ~bad
        sampled_idx = np.concatenate([sampled_idx, np.flatnonzero(bad)])
    _seen_lights(ctx, proj, faces, pieces, beta, depth, sampled_idx)

    # ------------------------------- Ambient: exact -------------------------------
    film.add(e_pixel, e_albedo * np.asarray(scene.ambient) * e_poly.area()[:, None], film.L)

    # ------------------- Point lights: the lit parts, integrated -------------------
    # At the first hits, also the blocker_<k> layers (_blockers), from the same shadow polygons.
    blocking = _on_diffuse(scene, faces, pieces) if depth == 1 else np.zeros(len(pieces), bool)
    seen = np.union1d(e_face, pieces.face[blocking])
    for (S, I), c in zip(ctx.points, ctx.blockers):
        sh = shadows.shadow_polygons(scene, faces, seen, S, proj, window)
        idx = np.flatnonzero(faces.n[e_face] @ S - faces.d[e_face] > 0)
        lit = np.zeros(film.n) if depth == 1 else None
        ctx.counts["lit_parts"] += _point_light(scene, faces, proj, e_face[idx], e_poly.take(idx), e_albedo[idx],
                                                S, I, sh, e_pixel[idx], film, lit)
        if depth == 1:
            _blockers(faces, pieces.take(np.flatnonzero(blocking & ~exact)), pieces.take(np.flatnonzero(blocking)),
                      S, sh, proj.width, lit, c)
    # Sphere lights over the parts free of them: wholly above (a point light at the centre, no
    # shadow), or wholly below (nothing), :mod:`.spheres`.
    for j, (C, I, rho) in enumerate(spheres):
        idx = np.flatnonzero((faces.n[e_face] @ C - faces.d[e_face] >= rho) & free[e_src, j])
        ctx.counts["lit_parts"] += _point_light(scene, faces, proj, e_face[idx], e_poly.take(idx), e_albedo[idx],
                                                C, I, shadows.NO_SHADOWS, e_pixel[idx], film)
    ctx.counts["checker_parts"] += len(cells.parent)

    # ------------------ Mirrors: the virtual eye, one level deeper ------------------
    out = [_mirrors(ctx, proj, faces, pieces.take(np.flatnonzero(reflect)), beta[reflect], depth, window, k)]

    # ------------- Sampled pieces (Mitsuba shades the whole camera path) -------------
    if len(sampled_idx):
        if ctx.sampler is None:
            ctx.sampler = sampled.Sampler(scene, ctx.seed)
        rng = np.random.default_rng([ctx.seed, k, depth])
        val, se, n = sampled.integrate(ctx.sampler, pieces.poly.take(sampled_idx), rng)
        film.add(pieces.pixel[sampled_idx], val, film.L)
        film.add(pieces.pixel[sampled_idx], se ** 2, film.var)
        ctx.counts["samples"] += n
        ctx.counts["sampled_pieces"] += len(sampled_idx)
    return np.concatenate(out + [pieces.pixel[sampled_idx]])


def _received(ctx: _Context, proj: Projection, faces: Faces, n_pieces: int, e_src, e_face, e_poly, e_albedo,
              e_pixel, spheres: list, free: np.ndarray) -> np.ndarray:
    """Add the polygon lights' light (:func:`.polylights.received`) and the sphere lights' where a
    part is not free of them (``free``, per piece and sphere light; :func:`.spheres.received`) on
    the exact parts ``e_*``; returns which pieces are to be sampled instead (a part past the exact
    path's limits), whose parts it leaves out."""
    bad = np.zeros(n_pieces, bool)
    if not len(e_src) or not (ctx.polys or spheres):
        return bad
    received, sphere_bad = [], np.zeros(n_pieces, bool)
    for light in ctx.polys:
        v, e, ok = polylights.received(ctx.scene, proj, faces, e_face, e_poly, e_albedo, light)
        bad[e_src[~ok]] = True
        received.append((v, e))
    for j, (C, I, rho) in enumerate(spheres):
        todo = np.flatnonzero(~free[e_src, j])
        v, e = np.zeros((len(e_src), 3)), np.zeros((len(e_src), 3))
        v[todo], e[todo], ok = spheres_mod.received(ctx.scene, proj, faces, e_face[todo], e_poly.take(todo),
                                                    e_albedo[todo], C, I, rho)
        sphere_bad[e_src[todo[~ok]]] = True
        received.append((v, e))
        ctx.counts["sphere_light_bounded_parts"] += int(np.count_nonzero(ok))
    keep = ~(bad | sphere_bad)[e_src]
    for v, e in received:
        ctx.film.add(e_pixel[keep], v[keep], ctx.film.L)
        ctx.film.add(e_pixel[keep], e[keep], ctx.film.err)
    ctx.counts["polygon_light_sampled"] += int(bad.sum())
    ctx.counts["polygon_light_parts"] += int(keep.sum()) * len(ctx.polys)
    ctx.counts["sphere_light_sampled"] += int(sphere_bad.sum())
    return bad | sphere_bad


def _seen_lights(ctx: _Context, proj: Projection, faces: Faces, pieces: Pieces, beta: np.ndarray, depth: int,
                 sampled_idx: np.ndarray) -> None:
    """Polygon lights seen in front of the pieces (not the sampled ones: their camera paths see
    them); at the first hits also the pieces' area inside each light's region, for the
    background's part (:mod:`.polylights`)."""
    if ctx.scene.hide_lights or not ctx.polys:
        return
    own = np.ones(len(pieces), bool)
    own[sampled_idx] = False
    for j, light in enumerate(ctx.polys):
        nearer, inside = polylights.seen(proj, faces, pieces.face, pieces.poly, light)
        ctx.film.add(pieces.pixel[own], (nearer[own, None] * light[1]) * beta[own], ctx.film.L)
        if depth == 1:
            ctx.light_inside[j] += np.bincount(pieces.pixel, inside, ctx.film.n)


def _mirrors(ctx: _Context, proj: Projection, faces: Faces, pieces: Pieces, beta: np.ndarray, depth: int,
             window, k: int) -> np.ndarray:
    """Shade the mirror pieces by what their virtual eyes see (:mod:`.mirrors`): a loop over the
    mirror faces among them (one virtual camera each), each pass vectorised over its pieces."""
    scene, out = ctx.scene, []
    refl = np.array([m.reflectance for m in scene.materials], np.float64)
    for f in np.unique(pieces.face):
        sel = np.flatnonzero(pieces.face == f)
        mp = pieces.take(sel)
        vproj = mirrors.virtual(proj, faces.n[f], float(faces.d[f]))
        vfaces = mirrors.reflected_faces(scene, vproj, faces.n[f], float(faces.d[f]), int(faces.obj[f]))
        seen, parent = mirrors.seen_in(vfaces, vproj, mp, window)
        b = beta[sel] * refl[scene.object_material[faces.obj[f]]]
        ctx.counts["mirror_pieces"] += len(seen)
        # The background where the reflected view meets nothing.
        uncovered = mp.poly.area() - np.bincount(parent, seen.poly.area(), len(mp))
        ctx.film.add(mp.pixel, np.clip(uncovered, 0, None)[:, None] * b * np.asarray(scene.background), ctx.film.L)
        out.append(_shade(ctx, vproj, vfaces, seen, b[parent], depth + 1, window, k))
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def _cat_polys(a: Polygons, b: Polygons) -> Polygons:
    return concat([a, b], 4)
