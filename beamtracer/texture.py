"""Textures: checkerboards and images as prefiltered mip-map pyramids (DESIGN §2, paper §2.2.2).

Every textured material gets one square tile of texels that repeats over the
(u, v) plane: a checkerboard is rasterised as its 2×2-check period (check
edges on texel edges, so level 0 looked up at the nearest texel *is* the
procedural checkerboard), an image is its own tile. Each tile is box-filtered
down to 1×1 (Williams 1983); all levels of all textures live in one flat
buffer.

A lookup takes the footprint of the sample in texture space as an *area*
(``compression``: the paper's texture compression, area of ABCD in texture
space over the area of a pixel, §2.2.2, Fig. 9) and picks the level
``λ = ½ log2(area in texels²)``, interpolating linearly between the two
nearest levels (trilinear; nearest texel at level 0 for ``λ ≤ 0``). :func:`lookup_footprint`
filters over a whole pixel's quad, anisotropically (several such lookups
along the footprint's major axis).

.. note::
   Texture coordinates come from each face's planar frame: ``u = (p − o)·U``,
   ``v = (p − o)·V``. A checkerboard of check size ``s`` has period ``2s``;
   ``color0`` where ``⌊u/s⌋ + ⌊v/s⌋`` is even (Mitsuba's convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from .backend import Array2f, Array3f, Bool, Float, Int32, UInt32
from .common import ExactSum, device, expand, f32
from .scene import Scene

#: Texels per side of a rasterised checkerboard tile (two checks).
CHECKER_TILE = 512


@dataclass(eq=False)
class Textures:
    """All texture pyramids of a scene, on the device.

    Attributes:
        texels: flat ``Float`` buffer, RGB interleaved, every level of every texture.
        level_offset: ``UInt32[T * L]``: first texel of level l of texture t.
        size: per texture the side of level 0 (tiles are square or rectangular: ``width``/``height``).
        levels: number of levels per texture (``L``, the maximum; unused slots repeat the last).
        texels_per_unit: per texture, texels of level 0 per uv unit (``(su, sv)``).
        count: number of textures.
        point_sampled: every lookup at level 0, nearest texel, whatever its footprint (the
            settings' ``texture_footprint=False``: a diagnostic, Mitsuba's point-sampled
            ``checkerboard``).
    """

    texels: Float
    level_offset: UInt32
    level_width: UInt32
    level_height: UInt32
    texels_per_unit_u: Float
    texels_per_unit_v: Float
    n_levels: UInt32
    max_levels: int
    count: int
    nearest_level0: Bool
    point_sampled: bool = False


def pyramid(tile: np.ndarray) -> list[np.ndarray]:
    """Box-filtered mip levels of an (H, W, 3) tile down to 1×1 (odd sizes: edge replicated)."""
    levels = [tile.astype(np.float32)]
    while max(levels[-1].shape[:2]) > 1:
        a = levels[-1]
        h, w = a.shape[:2]
        if h % 2:
            a = np.concatenate([a, a[-1:]], axis=0)
        if w % 2:
            a = np.concatenate([a, a[:, -1:]], axis=1)
        a = 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])
        levels.append(a.astype(np.float32))
    return levels


def checker_tile(color0, color1, n: int = CHECKER_TILE) -> np.ndarray:
    half = n // 2
    i = (np.arange(n) >= half).astype(int)
    parity = (i[:, None] + i[None, :]) % 2
    return np.where(parity[..., None] == 0, np.asarray(color0, np.float32), np.asarray(color1, np.float32))


def build(scene: Scene) -> tuple[Textures | None, list[int]]:
    """Pyramids for every textured material; returns them and, per material, its texture id (-1 none)."""
    tiles, per_unit, nearest, ids = [], [], [], []
    for m in scene.materials:
        t = m.texture
        if t is None:
            ids.append(-1)
            continue
        ids.append(len(tiles))
        if t.type == "checkerboard":
            tile = checker_tile(t.color0, t.color1)
            per_unit.append((CHECKER_TILE / (2 * t.scale),) * 2)
            nearest.append(True)
        else:
            # Image rows go down the picture; v goes up: flip so v = 0 is the bottom row.
            tile = t.image[::-1]
            per_unit.append((tile.shape[1] / t.scale, tile.shape[0] / t.scale))
            nearest.append(False)
        tiles.append(tile)
    if not tiles:
        return None, ids
    pyramids = [pyramid(t) for t in tiles]
    L = max(len(p) for p in pyramids)
    offsets, widths, heights, chunks = [], [], [], []
    cursor = 0
    for p in pyramids:
        for l in range(L):
            a = p[min(l, len(p) - 1)]
            if l < len(p):
                offsets.append(cursor)
                chunks.append(a.reshape(-1))
                cursor += a.shape[0] * a.shape[1]
            else:
                offsets.append(offsets[-1])
            widths.append(a.shape[1])
            heights.append(a.shape[0])
    tex = Textures(
        texels=device(Float, np.concatenate(chunks)), level_offset=device(UInt32, np.array(offsets, np.uint32)),
        level_width=device(UInt32, np.array(widths, np.uint32)),
        level_height=device(UInt32, np.array(heights, np.uint32)),
        texels_per_unit_u=device(Float, np.array([u for u, _ in per_unit], np.float32)),
        texels_per_unit_v=device(Float, np.array([v for _, v in per_unit], np.float32)),
        n_levels=device(UInt32, np.array([len(p) for p in pyramids], np.uint32)), max_levels=L,
        count=len(tiles), nearest_level0=device(Bool, np.array(nearest)))
    return tex, ids


def _texel(tex: Textures, base: UInt32, w: UInt32, h: UInt32, x: Int32, y: Int32, active) -> Array3f:
    """Texel (x, y) of a level, wrapped (the tile repeats)."""
    wi, hi = Int32(w), Int32(h)
    xm = x - wi * dr.floor(Float(x) / Float(wi))
    ym = y - hi * dr.floor(Float(y) / Float(hi))
    xm = Int32(dr.clip(xm, 0, wi - 1))
    ym = Int32(dr.clip(ym, 0, hi - 1))
    idx = base + UInt32(ym) * w + UInt32(xm)
    return dr.gather(Array3f, tex.texels, idx, active)


def _level(tex: Textures, t: UInt32, level: UInt32, uv_texels: Array2f, nearest: Bool, active) -> Array3f:
    k = t * tex.max_levels + level
    base = dr.gather(UInt32, tex.level_offset, k, active)
    w = dr.gather(UInt32, tex.level_width, k, active)
    h = dr.gather(UInt32, tex.level_height, k, active)
    w0 = dr.gather(UInt32, tex.level_width, t * tex.max_levels, active)
    h0 = dr.gather(UInt32, tex.level_height, t * tex.max_levels, active)
    # Level-0 texel coordinates → this level's.
    x = uv_texels.x * (Float(w) / Float(w0))
    y = uv_texels.y * (Float(h) / Float(h0))
    # Nearest (exact checkerboard at level 0) or bilinear.
    xn, yn = Int32(dr.floor(x)), Int32(dr.floor(y))
    xb, yb = x - 0.5, y - 0.5
    x0, y0 = dr.floor(xb), dr.floor(yb)
    fx, fy = xb - x0, yb - y0
    xi, yi = Int32(x0), Int32(y0)
    c00 = _texel(tex, base, w, h, xi, yi, active)
    c10 = _texel(tex, base, w, h, xi + 1, yi, active)
    c01 = _texel(tex, base, w, h, xi, yi + 1, active)
    c11 = _texel(tex, base, w, h, xi + 1, yi + 1, active)
    bil = dr.lerp(dr.lerp(c00, c10, fx), dr.lerp(c01, c11, fx), fy)
    near = _texel(tex, base, w, h, xn, yn, active)
    return dr.select(nearest, near, bil)


def lookup(tex: Textures, t: UInt32, uv: Array2f, area_uv: Float, active: Bool) -> Array3f:
    """Filtered texture value at ``uv`` for a footprint of ``area_uv`` (uv units²).

    Args:
        tex: the pyramids.
        t: texture id per lane.
        uv: texture coordinates.
        area_uv: footprint area in uv space (the texture compression of a pixel
            or sample; 0 for an infinitesimal sample).
        active: lanes that look up.
    """
    if tex.point_sampled:
        area_uv = area_uv * 0.0
    su = dr.gather(Float, tex.texels_per_unit_u, t, active)
    sv = dr.gather(Float, tex.texels_per_unit_v, t, active)
    uv_texels = Array2f(uv.x * su, uv.y * sv)
    lam = 0.5 * dr.log2(dr.maximum(area_uv * su * sv, 1e-30))
    n_levels = dr.gather(UInt32, tex.n_levels, t, active)
    lam = dr.clip(lam, 0.0, Float(n_levels - 1))
    l0 = UInt32(dr.floor(lam))
    l1 = dr.minimum(l0 + 1, n_levels - 1)
    f = lam - Float(l0)
    nearest0 = dr.gather(Bool, tex.nearest_level0, t, active) & (l0 == 0)
    c0 = _level(tex, t, l0, uv_texels, nearest0, active)
    c1 = _level(tex, t, l1, uv_texels, Bool(False), active)
    return dr.select(f > 0, dr.lerp(c0, c1, f), c0)


#: Most probes along a footprint's major axis (before the two per axis of :func:`lookup_footprint`).
MAX_ANISOTROPY = 16


def _perspective(Xw: list[Array2f], w: list[Float], s, t) -> Array2f:
    """The point at pixel coordinates ``(s, t) ∈ [0, 1]²`` of a pixel whose corners (0,0), (1,0), (1,1), (0,1)
    map to ``Xw / w``: ``X·w`` and ``w`` (inverse depth) are affine in screen space, so this is exact."""
    b = [(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t]
    num = Xw[0] * b[0] + Xw[1] * b[1] + Xw[2] * b[2] + Xw[3] * b[3]
    den = w[0] * b[0] + w[1] * b[1] + w[2] * b[2] + w[3] * b[3]
    return num / den


def lookup_footprint(tex: Textures, t: UInt32, uv: list[Array2f], w: list[Float], active: Bool) -> Array3f:
    """The texture filtered over a whole pixel: its quad ABCD in texture space, box-weighted in screen space.

    A pixel of a uniform region sees one plane, so the texture coordinates of
    any point of it follow from its corners' ``uv`` (A, B, C, D: screen corners
    (0,0), (1,0), (1,1), (0,1)) and their inverse depths ``w`` (perspective-
    correct interpolation, exact). The footprint's Jacobian ``J`` (texels per
    pixel, by central differences over the pixel) gives the singular values
    ``σ1 ≥ σ2`` and the major direction ``v1`` in screen space. The filter is
    anisotropic (as in hardware anisotropic filtering): ``N = 2^⌈log2(σ1/σ2)⌉``
    (at most :data:`MAX_ANISOTROPY`) trilinear probes along ``v1`` — twice
    that, by two across, so that the sum of the probes' mip kernels (each
    about twice its mip texel wide) is close to the pixel's box — each probe at
    the mip level of its share of the footprint, ``max(σ1 / 2N, σ2 / 2)``
    texels. One wavefront per value of ``N`` (a Python loop over the five
    buckets, never over pixels or probes).

    Args:
        tex: the pyramids.
        t: texture id per lane.
        uv: the four corners' texture coordinates.
        w: the four corners' inverse depths (any positive common scale).
        active: lanes that look up.

    Returns:
        ``Array3f``: the mean of the probes (0 on inactive lanes).
    """
    n = dr.width(active)
    out = ExactSum(Array3f, n)     # a lane's probes add in any order: same bytes
    sel_all = dr.compress(Bool(active) | dr.zeros(Bool, n))
    if dr.width(sel_all) == 0:
        return out.value()
    su = dr.gather(Float, tex.texels_per_unit_u, t, active)
    sv = dr.gather(Float, tex.texels_per_unit_v, t, active)
    Xw = [Array2f(c.x * su, c.y * sv) * wc for c, wc in zip(uv, w)]
    ex = _perspective(Xw, w, 1.0, 0.5) - _perspective(Xw, w, 0.0, 0.5)
    ey = _perspective(Xw, w, 0.5, 1.0) - _perspective(Xw, w, 0.5, 0.0)
    a, b, c = dr.dot(ex, ex), dr.dot(ex, ey), dr.dot(ey, ey)
    half = 0.5 * (a + c)
    disc = dr.safe_sqrt(dr.maximum(half * half - (a * c - b * b), 0.0))
    s1 = dr.safe_sqrt(half + disc)
    s2 = dr.safe_sqrt(dr.maximum(half - disc, 0.0))
    # Major direction (screen space): eigenvector of JᵀJ for σ1².
    shear = dr.abs(b) > 1e-6 * dr.maximum(half, 1e-30)
    v1 = dr.select(shear, Array2f(b, half + disc - a), dr.select(a >= c, Array2f(1.0, 0.0), Array2f(0.0, 1.0)))
    v1 = v1 / dr.maximum(dr.norm(v1), 1e-30)
    ratio = s1 / dr.maximum(s2, 1e-6 * s1 + 1e-30)
    N = dr.minimum(dr.exp2(dr.ceil(dr.log2(dr.maximum(ratio, 1.0)))), float(MAX_ANISOTROPY))
    N = UInt32(dr.select(dr.isfinite(N), N, float(MAX_ANISOTROPY)))
    t = dr.zeros(UInt32, n) + t
    dr.eval(Xw, list(w), t, v1, s1, s2, N, su, sv)   # one kernel: the probes' gathers read them all
    k = 1
    while k <= MAX_ANISOTROPY:
        sel = dr.compress(Bool(active) & (N == k))
        m = dr.width(sel)
        k_cur, k = k, 2 * k
        if m == 0:
            continue
        P = 4 * k_cur                              # 2N along v1, 2 across
        lanes = expand(m, P)                   # (pixel, probe) lanes
        r = dr.gather(UInt32, sel, lanes.r)
        i = lanes.q
        ia, ib = i >> 1, i & 1
        g = lambda x: dr.gather(type(x), x, r)     # noqa: E731 - per-probe view of a lane value
        d1 = g(v1)
        d2 = Array2f(-d1.y, d1.x)
        # The probe count's numbers opaque (exact: powers of two): one kernel for every N.
        two_k, inv_p = f32(2.0 * k_cur), f32(1.0 / P)
        fa = (Float(ia) + 0.5) / two_k - 0.5
        fb = Float(ib) * 0.5 - 0.25
        s = 0.5 + fa * d1.x + fb * d2.x
        tt = 0.5 + fa * d1.y + fb * d2.y
        X = _perspective([g(x) for x in Xw], [g(x) for x in w], s, tt)
        h = dr.maximum(g(s1) / two_k, g(s2) * 0.5)
        su_r, sv_r = g(su), g(sv)
        val = lookup(tex, g(t), Array2f(X.x / su_r, X.y / sv_r), h * h / (su_r * sv_r), Bool(True))
        out.add(val * inv_p, r)
    out.eval()
    return out.value()
