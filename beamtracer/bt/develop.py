"""Rendering of classified regions: pixels from corner rays, sub-pixel samples, texture filters (paper §2.2; DESIGN §5.5).

A region of a pixel or more colours each of its pixels by the mean of the
pixel's four corner rays, whose object, face and shadow state are known
(uniform) or were traced (ambiguous at the ``--subdiv 1`` limit): a ray–plane
intersection, no traversal, no shadow rays. On mirrors and glass the first
hit is known the same way and the secondary rays are traced, so colours come
from the rays (refraction exact).

On a textured diffuse face (``--texture-filter pixel``, the default) the
texture is left out of the corner rays' radiance and filtered over the
pixel's own quad ABCD instead (§2.2.2, Fig. 9; :func:`.texture.lookup_footprint`):
pixel = filtered texture × mean of the corners' untextured radiance. The mean
of four lookups, each over a pixel-sized quad around its corner (the paper's
rule, ``corners``), is a filter two pixels wide that blurs the texture. On a
mirror or glass the same holds for every textured diffuse node of the
(uniform) ray tree: its texture is filtered over the quad of the pixel's four
corner rays' hits at that node (:meth:`Developer.node_textures`).

A region smaller than a pixel contributes one ray through its middle (known
object where uniform, fully traced where ambiguous at the limit), weighted by
its area, to the pixel that holds it (box filter).
"""

from __future__ import annotations

import drjit as dr

from ..backend import Array2f, Array3f, Bool, Float, UInt32
from ..camera import generate_rays
from ..common import NONE, ExactSum, expand, f32, full_opaque, n_true, plane_t, reduce_mode, shift_of, two_lanes, u32
from ..shading import DIFFUSE, FirstHits, Rays, Records, TexturedNodes, radiance
from ..trace import plane_of
from . import raytree
from .env import BeamEnv
from .lattice import Lattice
from .buffers import UNNAMED, CornerTable, ImageBuffers, NodeTable
from .regions import LIT, SHADOW, UNKNOWN, Regions, Stats

#: Sub-pixel samples shaded in one wavefront at most (as the ray tracer's ``chunk_rays``): a
#: chunk's leaves at 8×8 are millions of rays, whose ray-tree state would otherwise be held at once.
SUB_PIXEL_BLOCK = 1 << 21
#: A uniform pixel whose corners' luminance spans more than this share of the largest is shaded
#: by known-hit samples at its N×N sub-pixel centres, under a polygon light at most
#: STEEP_POLYGON_SAMPLES² (each sample's exact share is a silhouette subtraction in numpy;
#: :meth:`Developer.steep_pixels`).
STEEP_SPREAD, STEEP_POLYGON_SAMPLES = 0.25, 4


class Developer:
    """Shades one chunk's classified regions into the film (one wavefront per list of regions)."""

    def __init__(self, env: BeamEnv, lat: Lattice, lists: list, stats: Stats):
        self.env, self.lat, self.stats = env, lat, stats
        self.lists = lists          # Per sphere light: the chunk's CandidateLists
        self.cx, self.cy = lat.cx, lat.cy
        # The chunk's offset as opaque values: one compiled kernel serves every chunk (as literals,
        # each chunk of an image compiled its own shading kernels).
        self.ox, self.oy = dr.opaque(Float, float(lat.cx)), dr.opaque(Float, float(lat.cy))
        self.ux, self.uy = dr.opaque(UInt32, lat.cx), dr.opaque(UInt32, lat.cy)

    def develop(self, uniform: list, leaves: list, film: ImageBuffers) -> None:
        """Shade the uniform regions and the leaves of the chunk into ``film``."""
        N = self.env.N
        table, pixel_regions = self.corner_table(uniform, leaves)
        sub_samples = [reg for reg in uniform + leaves if reg.S < N]
        corner_L, corner_T, nodes = self.shade_corners(table)
        for reg in pixel_regions:
            self.pixels(reg, table, corner_L, corner_T, nodes, film)
        for reg in sub_samples:
            for part in _blocks(reg, SUB_PIXEL_BLOCK):
                self.sub_pixel(part, film)
        dr.eval(*film.image.parts, film.depth, film.cls, film.obj, film.face, *film.blockers.values())

    # ------------------------------------------------------ corner records
    def corner_table(self, uniform: list, leaves: list) -> tuple:
        """The records of the pixel corners of regions of a pixel or more, and those regions."""
        env, lat, N = self.env, self.lat, self.env.N
        cside = lat.C + 1
        n = cside * cside
        t = CornerTable(cside, dr.full(UInt32, NONE, n), dr.full(UInt32, NONE, n),
                        [dr.full(UInt32, SHADOW, n) for _ in env.state_lights], dr.zeros(UInt32, n),
                        [dr.full(UInt32, NONE, n) for _ in env.sphere_lights], dr.zeros(UInt32, n),
                        [dr.full(UInt32, NONE, n) for _ in env.point_lights] if env.ctx.record_blockers else [])
        pixel_regions, writes = [], []
        # A corner on the edge of two uniform regions gets one record, whole: the first writer (in
        # region order) claims it by a min-reduction. Racing scatters kept whichever thread came last,
        # object and face possibly from different regions, and the rerun differed.
        claim = dr.full(UInt32, NONE, n)
        first = 0
        for reg in uniform:
            if reg.S < N:
                continue
            P = reg.S // N
            lanes = expand(reg.n, (P + 1) * (P + 1))
            r, q = lanes.r, lanes.q
            side, to_px = u32(P + 1), shift_of(N)      # opaque: one kernel for every level and subdivision
            qy = q // side
            qx = q - qy * side
            ci = ((dr.gather(UInt32, reg.X0, r) >> to_px) + qx) + t.cside_o * ((dr.gather(UInt32, reg.Y0, r) >> to_px) + qy)
            key = dr.arange(UInt32, dr.width(ci)) + dr.opaque(UInt32, first)
            first += dr.width(ci)
            dr.scatter_reduce(dr.ReduceOp.Min, claim, key, ci, mode=reduce_mode(ci, n))
            writes.append((reg, r, ci, key))
            pixel_regions.append(reg)
        dr.eval(claim)
        for reg, r, ci, key in writes:
            win = dr.gather(UInt32, claim, ci) == key
            dr.scatter(t.obj, dr.gather(UInt32, reg.obj, r), ci, win)
            dr.scatter(t.face, dr.gather(UInt32, reg.face, r), ci, win)
            for k_l in range(len(env.state_lights)):
                dr.scatter(t.states[k_l], dr.gather(UInt32, reg.states[k_l], r), ci, win)
            for k_s, rw in enumerate(reg.rows):
                # Any such row holds the corner's blockers; the smallest wins, so a list beats none.
                dr.scatter_reduce(dr.ReduceOp.Min, t.rows[k_s], dr.gather(UInt32, rw, r), ci, mode=reduce_mode(ci, n))
            dr.scatter(t.known, 1, ci, win)
        # Then the leaves' corners, evaluated apart so that they override: their own traced records
        # (every leaf writes the same record at a shared corner).
        dr.eval(t.obj, t.face, t.known, *t.states, *t.rows, *t.blockers)
        pixel_leaves = [reg for reg in leaves if reg.S >= N]
        if pixel_leaves:
            # N = 1: the pixel is the mean of its four traced corners. Mark them, then take every
            # marked corner's own record (its hit and its shadow rays) from the lattice in one dense
            # pass: at N = 1 the lattice is the grid of pixel corners (gathers and scatters of each
            # record, four a pixel, had cost a tenth of a bt 1×1 render: town 1024²).
            assert N == 1 and lat.side == cside
            for reg in pixel_leaves:
                for dx, dy in ((0, 0), (reg.S, 0), (0, reg.S), (reg.S, reg.S)):
                    ci = (reg.X0 + dx) + t.cside_o * (reg.Y0 + dy)
                    for k_s, rw in enumerate(reg.rows):
                        dr.scatter_reduce(dr.ReduceOp.Min, t.rows[k_s], rw, ci, mode=reduce_mode(ci, n))
                    dr.scatter(t.known, 2, ci)
                pixel_regions.append(reg)
            dr.eval(t.known, *t.rows)
            leaf = t.known == 2
            t.obj = dr.select(leaf, lat.obj, t.obj)
            t.face = dr.select(leaf, lat.face, t.face)
            for k_l, b in enumerate(lat.blockers):
                t.states[k_l] = dr.select(leaf, dr.select(b == NONE, UInt32(LIT), UInt32(SHADOW)), t.states[k_l])
            t.blockers = [dr.select(leaf, b, tb) for b, tb in zip(lat.blockers, t.blockers)]  # traced: named
            for k_l in range(len(env.point_lights), len(env.state_lights)):
                t.states[k_l] = dr.select(leaf, UInt32(UNKNOWN), t.states[k_l])  # the fraction, at the corner
        # The corners where some uniform region's own record lost (to another region's, or to a
        # leaf's traced one): only the pixels at such corners need :meth:`own_corners`.
        dr.eval(t.obj, t.face, t.known, *t.states, *t.rows, *t.blockers)
        for reg, r, ci, key in writes:
            o_r = dr.gather(UInt32, reg.obj, r)
            other = (dr.gather(UInt32, t.obj, ci) != o_r) | \
                (dr.gather(UInt32, t.face, ci) != dr.gather(UInt32, reg.face, r))
            for state, mine in zip(t.states, reg.states):
                other |= (dr.gather(UInt32, state, ci) != dr.gather(UInt32, mine, r)) & (o_r != NONE)  # a miss: no states
            dr.scatter(t.contested, 1, ci, other)
        dr.eval(t.contested)
        return t, pixel_regions

    def shade_corners(self, t: CornerTable) -> tuple:
        """Evaluate every marked pixel corner once: ``(corner_L, corner_T, nodes)``.

        With the pixel texture filter the corners' textures are kept apart
        (``corner_T``; a diffuse first hit's radiance is texture × L), and the
        textured diffuse nodes of their ray trees tabulated (``nodes``). With
        ``record_blockers`` the corners' blockers (``Records.blockers``) replace
        ``t.blockers``, the pixels' ``blocker_<k>``.
        """
        split = self.env.split_texture
        cside = t.cside
        corner_L = dr.zeros(Array3f, cside * cside)
        corner_T = dr.full(Array3f, 1.0, cside * cside) if split else None
        nodes = None
        marked = dr.compress(t.known != 0)
        if dr.width(marked):
            Yc = marked // t.cside_o
            Xc = marked - Yc * t.cside_o
            raster = Array2f(Float(Xc) + self.ox, Float(Yc) + self.oy)
            # Known object (uniform regions) or traced record (corners of
            # regions ambiguous at the N = 1 limit): no traversal either way.
            N = self.env.N
            obj, face = dr.gather(UInt32, t.obj, marked), dr.gather(UInt32, t.face, marked)
            states = [dr.gather(UInt32, state, marked) for state in t.states]
            blockers = None
            if t.blockers:      # a leaf's corner: its traced blockers; a region's: what its states say
                leaf = dr.gather(UInt32, t.known, marked) == 2
                blockers = [dr.select(leaf, dr.gather(UInt32, b, marked), kb)
                            for b, kb in zip(t.blockers, known_blockers(self.env, obj, face, states))]
            L, rec = self.shade_known(raster, obj, face, states,
                                      self.env.pixel_angle, Bool(True), key=self.global_key(Xc * u32(N), Yc * u32(N)),
                                      rows=[dr.gather(UInt32, rw, marked) for rw in t.rows], split_texture=split,
                                      blockers=blockers)
            dr.scatter(corner_L, L, marked)
            for b, k in zip(t.blockers, self.env.point_lights):
                dr.scatter(b, rec.blockers[k], marked)
            if split:
                dr.scatter(corner_T, rec.texture, marked)
                if rec.nodes:
                    nodes = self.node_table(rec.nodes, marked, cside)
            dr.eval(corner_L, corner_T, *t.blockers)
        return corner_L, corner_T, nodes

    # -------------------------------------------------------------- pixels
    def pixels(self, reg: Regions, t: CornerTable, corner_L, corner_T, nodes, film: ImageBuffers) -> None:
        """Pixels of regions of a pixel or more: the mean of their four corners (textures filtered)."""
        env, N = self.env, self.env.N
        W, H = env.frame.device.width, env.frame.device.height
        cside = t.cside_o
        P = reg.S // N
        lanes = expand(reg.n, P * P)
        r, q = lanes.r, lanes.q
        to_px = shift_of(N)                         # opaque: one kernel for every level and subdivision
        qy = q >> shift_of(P)
        qx = q - qy * u32(P)
        px = (dr.gather(UInt32, reg.X0, r) >> to_px) + qx
        py = (dr.gather(UInt32, reg.Y0, r) >> to_px) + qy
        valid = (px + self.ux < W) & (py + self.uy < H)
        ci = px + cside * py
        quad = (ci, ci + 1, ci + cside + 1, ci + cside)         # A B C D
        Lc = [dr.gather(Array3f, corner_L, i) for i in quad]
        Tc = [dr.gather(Array3f, corner_T, i) for i in quad] if env.split_texture else None
        if reg.known:
            self.own_corners(reg, r, px, py, quad, t, Lc, Tc)
        if not env.split_texture:
            L = (Lc[0] + Lc[1] + Lc[2] + Lc[3]) * 0.25
            if reg.known and env.N > 1 and not env.sphere_lights:    # 1×1: the paper's corner mean
                L = self.steep_pixels(reg, r, px, py, Lc, L, valid)
        else:
            L = (Tc[0] * Lc[0] + Tc[1] * Lc[1] + Tc[2] * Lc[2] + Tc[3] * Lc[3]) * 0.25
            if reg.known:
                # A uniform pixel on a textured diffuse face: the texture filtered over the
                # pixel's own ABCD times the mean of the corners' untextured radiance.
                o_r, f_r = dr.gather(UInt32, reg.obj, r), dr.gather(UInt32, reg.face, r)
                T, textured = self.pixel_texture(px, py, o_r, f_r)
                L = dr.select(textured, T * ((Lc[0] + Lc[1] + Lc[2] + Lc[3]) * 0.25), L)
                if nodes is not None:
                    # On a mirror or glass: the textures seen through it, filtered the same way.
                    L += self.node_textures(nodes, quad, px, py, o_r)
        pix = (px + self.ux) + W * (py + self.uy)
        # A pixel of a region of a pixel or more is that region's alone (regions tile the image, chunks
        # are whole pixels): its only term, written by plain scatters (no atomics).
        film.image.put(L, pix, valid)
        dr.scatter(film.depth, u32(reg.level), pix, valid)
        klass = UInt32(reg.cls) if isinstance(reg.cls, int) else dr.gather(UInt32, reg.cls, r)
        dr.scatter(film.cls, klass, pix, valid)
        if reg.known:
            ids, face = dr.gather(UInt32, reg.obj, r), dr.gather(UInt32, reg.face, r)
        else:  # the traced record of the pixel's top-left corner
            i = self.lat.index(px * N, py * N)
            ids, face = dr.gather(UInt32, self.lat.obj, i), dr.gather(UInt32, self.lat.face, i)
        dr.scatter(film.obj, ids, pix, valid)
        dr.scatter(film.face, face, pix, valid)
        for b, k in zip(t.blockers, env.point_lights):     # the top-left corner's record
            dr.scatter(film.blockers[k], dr.gather(UInt32, b, quad[0]), pix, valid)

    def steep_pixels(self, reg: Regions, r: UInt32, px: UInt32, py: UInt32, Lc: list, L: Array3f,
                     valid: Bool) -> Array3f:
        """Uniform pixels on a diffuse face whose corners' luminance spans more than
        :data:`STEEP_SPREAD` of the largest, where the corner mean is not the pixel's integral: a
        shadow edge sharp inside the pixel under a polygon light (a contact shadow), the hot spot
        of a light close to the face. Those pixels become the mean of known-hit samples at the
        centres of the pixel's N×N sub-pixels (the ray tracer's samples; under a polygon light
        :data:`STEEP_POLYGON_SAMPLES`² at most), each shaded with its region's face and light
        states (a polygon light's exact share; DESIGN §5.6). At 2×2 and finer (at 1×1 a pixel is
        the mean of its corners, paper §2.2.1), in untextured scenes without sphere lights: a
        textured pixel keeps its filter, and a sphere light's fraction at 16 samples a pixel cost
        ``pillars`` 22 % of its render for 0.24 dB."""
        env, N = self.env, self.env.N
        lum = [c.x * 0.2126 + c.y * 0.7152 + c.z * 0.0722 for c in Lc]
        hi = dr.maximum(dr.maximum(lum[0], lum[1]), dr.maximum(lum[2], lum[3]))
        lo = dr.minimum(dr.minimum(lum[0], lum[1]), dr.minimum(lum[2], lum[3]))
        o_r = dr.gather(UInt32, reg.obj, r)
        diffuse = dr.gather(Bool, env.obj_diffuse, o_r, o_r != NONE)
        sel = dr.compress(valid & diffuse & (o_r != NONE) & (hi - lo > STEEP_SPREAD * dr.maximum(hi, 1e-6)))
        n = dr.width(sel)
        if n == 0:
            return L
        M = N if env.polygon is None else min(N, STEEP_POLYGON_SAMPLES)
        lanes = expand(n, M * M)                    # opaque M (a power of two): one kernel for every subdivision
        pix = dr.gather(UInt32, sel, lanes.r)
        qy = lanes.q >> shift_of(M)
        qx = lanes.q & u32(M - 1)
        X, Y = dr.gather(UInt32, px, pix), dr.gather(UInt32, py, pix)
        inv_m = f32(1.0 / M)
        raster = Array2f(Float(X) + (Float(qx) + 0.5) * inv_m + self.ox,
                         Float(Y) + (Float(qy) + 0.5) * inv_m + self.oy)
        rr = dr.gather(UInt32, r, pix)
        # Keys of lattice points inside the pixel (seeds of any fallback rays; not its corners).
        step = max(1, N // M)
        key = self.global_key(X * u32(N) + qx * u32(step) + u32(step // 2 if N > 1 else 0),
                              Y * u32(N) + qy * u32(step) + u32(step // 2 if N > 1 else 0))
        Ls, _ = self.shade_known(raster, dr.gather(UInt32, reg.obj, rr), dr.gather(UInt32, reg.face, rr),
                                 [dr.gather(UInt32, state, rr) for state in reg.states], env.pixel_angle / M,
                                 Bool(True), key=key, rows=[dr.gather(UInt32, rw, rr) for rw in reg.rows])
        acc = ExactSum(Array3f, n)
        acc.add(Ls, lanes.r, Bool(True))
        out = Array3f(L)
        dr.scatter(out, acc.value() * f32(1.0 / (M * M)), sel)
        self.stats.steep_pixels += n
        return out

    def own_corners(self, reg: Regions, r: UInt32, px: UInt32, py: UInt32, quad: tuple, t: CornerTable,
                    Lc: list, Tc: list | None) -> None:
        """A uniform pixel's corners whose shared record is not its region's, shaded with its own.

        A pixel corner holds one record (the first region's, or a leaf's traced one). Where an
        edge of a face lies exactly on a lattice line (a tie: ``town``'s camera looks straight
        down a box's vertical edge), the region on each side is uniform on its own face, and the
        record of their shared corners is one face's: the other side's pixel then mixed the two
        faces' shading (up to 0.088 on ``town`` at 256², bt 8×8, Embree). The point lies on both
        faces, so its shading with the region's own face, object and light states is as exact,
        and the pixel stays the mean of its region's corners (paper §2.2.1). Rare, so only those
        corners are shaded again (``Lc``, ``Tc`` updated in place)."""
        env, N = self.env, self.env.N
        # First the pixels with a contested corner (few, often none), then the exact test on those.
        some = dr.compress((dr.gather(UInt32, t.contested, quad[0]) | dr.gather(UInt32, t.contested, quad[1]) |
                            dr.gather(UInt32, t.contested, quad[2]) | dr.gather(UInt32, t.contested, quad[3])) != 0)
        n_some = dr.width(some)
        if n_some == 0:
            return
        some = two_lanes(some)      # one pixel: twice (a wavefront of one lane compiles kernels of its own)
        copies = dr.width(some) // n_some
        r_s = dr.gather(UInt32, r, some)
        o_r, f_r = dr.gather(UInt32, reg.obj, r_s), dr.gather(UInt32, reg.face, r_s)
        s_r = [dr.gather(UInt32, state, r_s) for state in reg.states]
        for k, (i, (dx, dy)) in enumerate(zip(quad, ((0, 0), (1, 0), (1, 1), (0, 1)))):
            i = dr.gather(UInt32, i, some)
            other = (dr.gather(UInt32, t.obj, i) != o_r) | (dr.gather(UInt32, t.face, i) != f_r)
            for state, mine in zip(t.states, s_r):
                other |= (dr.gather(UInt32, state, i) != mine) & (o_r != NONE)   # a miss has no light states
            sel_s = dr.compress(other)
            n = dr.width(sel_s) // copies             # the pixels (a repeated one once)
            if n == 0:
                continue
            # The pixels' lanes in the region's wavefront: a lone one twice, the same value written twice.
            sel = two_lanes(dr.gather(UInt32, some, sel_s))
            rr = dr.gather(UInt32, r, sel)
            # The corner's offset and N opaque: one kernel for the four corners and every subdivision.
            Xc, Yc = dr.gather(UInt32, px, sel) + u32(dx), dr.gather(UInt32, py, sel) + u32(dy)
            L, rec = self.shade_known(Array2f(Float(Xc) + self.ox, Float(Yc) + self.oy),
                                      dr.gather(UInt32, reg.obj, rr), dr.gather(UInt32, reg.face, rr),
                                      [dr.gather(UInt32, state, rr) for state in reg.states], env.pixel_angle, Bool(True),
                                      key=self.global_key(Xc * u32(N), Yc * u32(N)),
                                      rows=[dr.gather(UInt32, rw, rr) for rw in reg.rows], split_texture=Tc is not None)
            self.stats.known_rays -= dr.width(sel) - n      # the repeats counted once
            Lc[k] = Array3f(Lc[k])
            dr.scatter(Lc[k], L, sel)
            if Tc is not None:
                Tc[k] = Array3f(Tc[k])
                dr.scatter(Tc[k], rec.texture, sel)

    def sub_pixel(self, reg: Regions, film: ImageBuffers) -> None:
        """Sub-pixel regions: one ray through the middle, weighted by area (box filter).

        A leaf under a uniform vision beam (:class:`.regions.KnownHit`) shades its known face
        (a ray–plane intersection) and traces shadow rays only to the lights still unknown."""
        # The driver's limit leaves come split by their regions already (one part, no gathers).
        for part, inherited in reg.split_by_hit():
            self._sub_pixel(part, film, inherited)

    def _sub_pixel(self, reg: Regions, film: ImageBuffers, inherited: bool) -> None:
        env, N = self.env, self.env.N
        reg.settle()        # leaves cut from a level or left by one: one radiance kernel for both
        W, H = env.frame.device.width, env.frame.device.height
        X0, Y0, S = reg.X0, reg.Y0, reg.S
        # The level's side and the subdivision as opaque values: one kernel for every level.
        inv_n, half_cell = f32(1.0 / N), f32(S * 0.5 / N)
        centre = Array2f(Float(X0) * inv_n + half_cell + self.ox,
                         Float(Y0) * inv_n + half_cell + self.oy)
        key = self.global_key(X0 + u32(S // 2), Y0 + u32(S // 2)) if S > 1 else self.global_key(X0, Y0) * 2 + 1
        spread = env.pixel_angle * S / N
        if reg.known:
            L, rec = self.shade_known(centre, reg.obj, reg.face, reg.states, spread, Bool(True), key=key,
                                      rows=reg.rows)
            ids, face = reg.obj, reg.face
        elif inherited:
            h = reg.hit
            L, rec = self.shade_known(centre, h.obj, h.face, h.states, spread, Bool(True), key=key, rows=reg.rows,
                                      trace_unknown=True)
            ids, face = h.obj, h.face
            self.stats.known_leaves += reg.n
        else:
            L, rec = self.shade_full(centre, spread, Bool(True), key=key, rows=reg.rows)
            ids, face = rec.object, rec.face
        px = UInt32(dr.floor(centre.x))
        py = UInt32(dr.floor(centre.y))
        valid = (px < W) & (py < H)
        pix = px + W * py
        w = f32((S / N) ** 2)
        film.image.add(L * w, pix, valid)
        # Local: few terms a pixel, and an expanded reduction would bake the film's size into the kernel.
        dr.scatter_reduce(dr.ReduceOp.Max, film.depth, u32(reg.level), pix, valid, mode=dr.ReduceMode.Local)
        dr.scatter_reduce(dr.ReduceOp.Max, film.cls, UInt32(reg.cls), pix, valid, mode=dr.ReduceMode.Local)
        # The object AOV: the cell holding the pixel's centre (one writer a pixel, as in the ray tracer).
        half, in_px, So = u32(N // 2), u32(N - 1), u32(S)
        mid = ((X0 & in_px) <= half) & (half < (X0 & in_px) + So) & ((Y0 & in_px) <= half) & (half < (Y0 & in_px) + So)
        dr.scatter(film.obj, ids, pix, valid & mid)
        dr.scatter(film.face, face, pix, valid & mid)
        for k, b in film.blockers.items():
            dr.scatter(b, rec.blockers[k], pix, valid & mid)

    def global_key(self, X: UInt32, Y: UInt32) -> UInt32:
        """A global id of lattice point (X, Y) of this chunk (seeds random numbers)."""
        N = self.env.N
        row = u32(self.env.frame.width * N + 1)
        return (X + u32(self.cx * N)) + row * (Y + u32(self.cy * N))

    def pixel_texture(self, px: UInt32, py: UInt32, obj: UInt32, face: UInt32):
        """The texture of pixels ``(px, py)`` of this chunk, all on face ``face`` of ``obj``, filtered over
        each pixel's quad ABCD (``ShadingContext.pixel_texture``); and which of them are textured."""
        ctx = self.env.ctx
        hit_ = obj != NONE                      # uniform background regions have no object
        mat = ctx.material(obj, hit_)
        textured = ctx.textured(mat, hit_) & (ctx.kind(mat, hit_) == DIFFUSE)
        if not n_true(textured):
            return Array3f(1.0), textured
        n_k, d_k = plane_of(ctx.grid, obj, face, textured)
        fwd = self.env.frame.device.forward
        pts, depth = [], []
        for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1)):
            raster = Array2f(Float(px + dx) + self.ox, Float(py + dy) + self.oy)
            o, d = generate_rays(self.env.frame, raster)
            t = plane_t(n_k, d_k, o, d)
            pts.append(o + d * t)
            depth.append(t * dr.dot(d, fwd))
        return ctx.pixel_texture(obj, face, mat, pts, depth, textured), textured

    def node_table(self, recs: list[TexturedNodes], marked: UInt32, cside: int) -> NodeTable:
        """Per pixel corner with a ray tree, its textured diffuse nodes (``radiance``'s
        ``Records.nodes``, one wavefront per depth): a dense table of ``K`` heap nodes per such corner."""
        K = raytree.tree_nodes(self.env.ctx.max_depth)
        nd = TexturedNodes.cat(recs)
        keep = dr.compress(nd.node < K)
        nd = nd.gather(keep)
        n_marked = dr.width(marked)
        has = dr.zeros(UInt32, n_marked)
        dr.scatter(has, 1, nd.sample)
        with_tree = dr.compress(has != 0)
        row_of = dr.full(UInt32, NONE, n_marked)
        dr.scatter(row_of, dr.arange(UInt32, dr.width(with_tree)), with_tree)
        corner_row = dr.full(UInt32, NONE, cside * cside)
        dr.scatter(corner_row, dr.gather(UInt32, row_of, with_tree), dr.gather(UInt32, marked, with_tree))
        slot = dr.gather(UInt32, row_of, nd.sample) * K + nd.node
        size = dr.width(with_tree) * K
        tab = NodeTable(corner_row, K, dr.full(UInt32, NONE, size), dr.zeros(Array3f, size), dr.zeros(Array3f, size),
                        dr.zeros(Array3f, size), dr.zeros(Float, size))
        dr.scatter(tab.code, raytree.pack(nd.obj, nd.face), slot)
        for key in ("C", "T", "p", "length"):
            dr.scatter(getattr(tab, key), getattr(nd, key), slot)
        dr.eval(tab.row, tab.code, tab.C, tab.T, tab.p, tab.length)
        return tab

    def node_textures(self, tab: NodeTable, quad, px: UInt32, py: UInt32, obj: UInt32) -> Array3f:
        """For pixels of uniform regions on mirrors and glass: per textured diffuse node of their
        (uniform) ray tree, the texture filtered over the quad of the four corner rays' hits there
        instead of the mean of the corners' own lookups. Returns the change of the pixels' colour.

        The node's hits lie on one face (the tree is uniform); inverse depths are those of the
        unfolded path (exact through mirrors: a virtual camera; close through glass)."""
        ctx = self.env.ctx
        n = dr.width(px)
        out = ExactSum(Array3f, n)
        spec = (obj != NONE) & (ctx.kind(ctx.material(obj, obj != NONE), obj != NONE) != DIFFUSE)
        pix = dr.compress(spec)
        if dr.width(pix) == 0:
            return out.value()
        K = tab.K
        lane = dr.arange(UInt32, dr.width(pix) * K)
        pi = dr.gather(UInt32, pix, lane // K)
        nd = lane % K
        rows = [dr.gather(UInt32, tab.row, dr.gather(UInt32, c, pi)) for c in quad]
        ok = (rows[0] != NONE) & (rows[1] != NONE) & (rows[2] != NONE) & (rows[3] != NONE)
        slots = [rw * K + nd for rw in rows]
        codes = [dr.gather(UInt32, tab.code, sl, ok) for sl in slots]
        ok &= (codes[0] == codes[1]) & (codes[0] == codes[2]) & (codes[0] == codes[3]) & (codes[0] != NONE)
        sel = dr.compress(ok)
        if dr.width(sel) == 0:
            return out.value()
        pi = dr.gather(UInt32, pi, sel)
        slots = [dr.gather(UInt32, sl, sel) for sl in slots]
        code = dr.gather(UInt32, codes[0], sel)
        C = [dr.gather(Array3f, tab.C, sl) for sl in slots]
        T = [dr.gather(Array3f, tab.T, sl) for sl in slots]
        pts = [dr.gather(Array3f, tab.p, sl) for sl in slots]
        fwd = self.env.frame.device.forward
        depth = []
        for (dx, dy), sl in zip(((0, 0), (1, 0), (1, 1), (0, 1)), slots):
            raster = Array2f(Float(dr.gather(UInt32, px, pi) + dx) + self.ox,
                             Float(dr.gather(UInt32, py, pi) + dy) + self.oy)
            _, d = generate_rays(self.env.frame, raster)
            depth.append(dr.gather(Float, tab.length, sl) * dr.dot(d, fwd))
        n_obj, n_face = code // raytree.FACE_CODES, code % raytree.FACE_CODES
        mat = ctx.material(n_obj, Bool(True))
        Tpix = ctx.pixel_texture(n_obj, n_face, mat, pts, depth, Bool(True))
        delta = Tpix * ((C[0] + C[1] + C[2] + C[3]) * 0.25) - \
            (T[0] * C[0] + T[1] * C[1] + T[2] * C[2] + T[3] * C[3]) * 0.25
        out.add(delta, pi)
        return out.value()

    def shade_known(self, raster: Array2f, obj: UInt32, face: UInt32, states, spread: float, active,
                    key: UInt32, rows=None, split_texture: bool = False,
                    trace_unknown: bool = False, blockers: list | None = None) -> tuple[Array3f, Records]:
        """Shade samples whose first hit and light states are known: their radiance and
        :class:`.shading.Records`. ``rows``: per sphere light the samples' rows of candidate
        blockers (``self.lists``), for the light fraction; ``split_texture``: the first hits'
        textures are kept apart in ``Records.texture`` (:func:`.shading.radiance`);
        ``trace_unknown``: a point light's state may be ``UNKNOWN`` (a :class:`.regions.KnownHit`),
        and those samples trace its shadow ray; ``blockers``: per point light the blocker known at the
        samples (default, with ``record_blockers``: :func:`known_blockers` of the states)."""
        o, d = generate_rays(self.env.frame, raster)
        n = dr.width(o)
        rays = Rays(o, d, Array3f(1.0), dr.arange(UInt32, n), dr.full(UInt32, NONE, n), dr.full(UInt32, NONE, n),
                    dr.zeros(Float, n), full_opaque(Float, spread, n), UInt32(key))
        act = Bool(active)
        vis = [None] * len(self.env.scene.lights)
        for k_s, k in enumerate(self.env.state_lights):
            vis[k] = dr.select(states[k_s] == LIT, 1.0, 0.0)
            if trace_unknown and k_s < len(self.env.point_lights):
                state, known_v, trace_v = states[k_s], vis[k], self.env.visibility
                vis[k] = lambda ctx, k_, p, nrm, o_, smp, act_, state=state, v=known_v, f=trace_v: \
                    dr.select(state == UNKNOWN, f(ctx, k_, p, nrm, o_, smp, act_ & (state == UNKNOWN)), v)
        if self.env.sphere_lights:
            # Penumbra at the limit (UNKNOWN): the light fraction at the known hit point, where some
            # of the sphere is above the horizon (paper model: its centre, DESIGN §2).
            known = act & (obj != NONE)
            n_k, d_k = plane_of(self.env.ctx.grid, obj, face, known)
            p = o + d * plane_t(n_k, d_k, o, d)
            for k_s, k in enumerate(self.env.state_lights):
                light, values = self.env.scene.lights[k], self.env.ctx.light_values[k]
                if light.type == "sphere":
                    above = -values.radius if self.env.ctx.exact else 0.0
                    unknown = known & (states[k_s] == UNKNOWN) & (dr.dot(n_k, values.position - p) > above)
                    j = k_s - len(self.env.point_lights)
                    lists = None if rows is None else (self.lists[j], dr.zeros(UInt32, n) + rows[j])
                    f = self.env.point_beams.fraction(light, p, obj, unknown, lists, nrm=n_k)
                    vis[k] = dr.select(unknown, f, vis[k])
        known_b = None
        if self.env.ctx.record_blockers and self.env.point_lights:
            known_b = dict(zip(self.env.point_lights, blockers if blockers is not None else
                               known_blockers(self.env, obj, face, states)))
        L, rec = radiance(self.env.ctx, rays, n, self.env.visibility,
                          FirstHits(dr.select(act, obj, NONE), face, vis, known_b), split_texture=split_texture)
        self.stats.known_rays += n_true(act) if dr.width(act) > 1 else n
        return L, rec

    def shade_full(self, raster: Array2f, spread: float, active, key: UInt32,
                   rows=None) -> tuple[Array3f, Records]:
        """Shade fully traced samples: their radiance and :class:`.shading.Records` (none where
        ``active`` picks lanes: those records would be of the picked lanes). ``rows``: per sphere
        light the samples' rows of candidate blockers (their region's, valid where the first hit is
        its receiver), for the light fraction at the first hit."""
        o, d = generate_rays(self.env.frame, raster)
        n = dr.width(o)
        rays = Rays(o, d, Array3f(1.0), dr.arange(UInt32, n), dr.full(UInt32, NONE, n), dr.full(UInt32, NONE, n),
                    dr.zeros(Float, n), full_opaque(Float, spread, n), UInt32(key))
        act = Bool(active)

        def first(sel=None):
            """Per light, the first hits' visibility: the fraction with the rows for sphere lights."""
            if rows is None or not self.env.sphere_lights:
                return None
            out = [None] * len(self.env.scene.lights)
            for j, k in enumerate(self.env.sphere_lights):
                rw = dr.zeros(UInt32, n) + rows[j]
                rw = rw if sel is None else dr.gather(UInt32, rw, sel)
                light, table = self.env.scene.lights[k], self.lists[j]
                out[k] = lambda ctx, k_, p, nrm, obj, sample, act_, light=light, table=table, rw=rw: \
                    self.env.point_beams.fraction(light, p, obj, act_, (table, rw), nrm=nrm)
            return out
        if dr.width(act) > 1:
            sel = dr.compress(act)
            out = dr.zeros(Array3f, n)
            if dr.width(sel):
                sub = rays.gather(sel)
                sub.sample = dr.arange(UInt32, dr.width(sel))
                Ls, _ = radiance(self.env.ctx, sub, dr.width(sel), self.env.visibility,
                                 FirstHits(visibility=first(sel)))
                dr.scatter(out, Ls, sel)
                self.stats.full_rays += dr.width(sel)
            return out, Records()
        L, rec = radiance(self.env.ctx, rays, n, self.env.visibility, FirstHits(visibility=first()))
        self.stats.full_rays += n
        return L, rec


def known_blockers(env: BeamEnv, obj: UInt32, face: UInt32, states: list) -> list:
    """Per point light, the blocker known at samples on ``face`` of ``obj`` in light states ``states``:
    none (lit, the face turned away from the light, or still to trace) or, in a shadow a beam
    proved, :data:`.buffers.UNNAMED` (the beam names no blocker; DESIGN §5.7)."""
    on = obj != NONE
    n_f, d_f = plane_of(env.ctx.grid, obj, face, on)
    return [dr.select((state == SHADOW) & on & (dr.dot(n_f, pos) - d_f > 0), UInt32(UNNAMED), UInt32(NONE))
            for state, pos in zip(states, env.point_positions)]


def _blocks(reg: Regions, size: int) -> list:
    """``reg`` in consecutive parts of at most ``size`` lanes (itself when it fits)."""
    if reg.n <= size:
        return [reg]
    return [reg.gather(dr.arange(UInt32, min(size, reg.n - start)) + dr.opaque(UInt32, start))
            for start in range(0, reg.n, size)]
