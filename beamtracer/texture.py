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
nearest levels (trilinear; nearest texel at level 0 for ``λ ≤ 0``).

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
        texels=Float(np.concatenate(chunks)), level_offset=UInt32(np.array(offsets, np.uint32)),
        level_width=UInt32(np.array(widths, np.uint32)), level_height=UInt32(np.array(heights, np.uint32)),
        texels_per_unit_u=Float(np.array([u for u, _ in per_unit], np.float32)),
        texels_per_unit_v=Float(np.array([v for _, v in per_unit], np.float32)),
        n_levels=UInt32(np.array([len(p) for p in pyramids], np.uint32)), max_levels=L,
        count=len(tiles), nearest_level0=Bool(np.array(nearest)))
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
