"""Solid-angle weights of the cells of a sphere light's plane ``P′`` (paper §3.3, Fig. 12; DESIGN §5.6).

The received fraction (:mod:`.fraction`) splits ``P′`` into ``2^ℓ × 2^ℓ``
cells; a lit cell adds the solid angle of the sphere's cone inside the cell's
pyramid, over the cone's: a table over ``sin α = ρ/|C − p|`` per level.
"""

from __future__ import annotations

import math
from functools import lru_cache

import drjit as dr
import numpy as np

from ..backend import Bool, Float, UInt32

#: Rows of the cell-weight table, uniform in ``sin α`` over [0, SIN_MAX].
WEIGHT_ROWS = 129
SIN_MAX = 0.995


@lru_cache(maxsize=8)
def cell_weights(K: int, fine: int = 0) -> list[np.ndarray]:
    """Solid-angle weights of the cells of ``P′`` split into ``2^ℓ × 2^ℓ``, for every level ℓ ≤ log2 K.

    ``P′`` is the square ``[−1, 1]²`` in units of the radius ``R`` of the circle
    the cone of half-angle α cuts from ``P``; a point ``(a, b)`` of ``P`` is the
    direction at angle ``atan(tan α · |(a, b)|)`` from the axis, and the solid
    angle per unit area of ``P`` is ``∝ (1 + tan²α |(a, b)|²)^(−3/2)``. Each
    weight is that density integrated over the cell ∩ the circle (midpoint rule
    on a ``fine × fine`` grid, 16 points per finest cell a side by default),
    normalised to sum 1.

    Returns:
        Per level ℓ, an array ``(WEIGHT_ROWS, 4^ℓ)`` float32; row ``i`` is for
        ``sin α = i / (WEIGHT_ROWS − 1) · SIN_MAX``; cell ``(i, j)`` (column ``i``
        along the frame's first axis) at index ``i + 2^ℓ j``.
    """
    L = int(round(math.log2(K)))
    fine = fine or max(16 * K, 256)
    q = (np.arange(fine) + 0.5) / fine * 2.0 - 1.0
    a, b = np.meshgrid(q, q, indexing="xy")       # a along columns (first axis), b along rows
    r2 = (a * a + b * b).ravel()
    inside = r2 <= 1.0
    s = np.linspace(0.0, SIN_MAX, WEIGHT_ROWS)
    tan2 = (s / np.sqrt(1.0 - s * s)) ** 2
    # Finest cells: index of each fine point.
    f = fine // K
    ci = (np.arange(fine) // f)
    cell = (ci[None, :] + K * ci[:, None]).ravel()
    finest = np.zeros((WEIGHT_ROWS, K * K))
    for row, t2 in enumerate(tan2):
        dens = np.where(inside, (1.0 + t2 * r2) ** -1.5, 0.0)
        finest[row] = np.bincount(cell, dens, K * K)
    finest /= finest.sum(axis=1, keepdims=True)
    out = []
    grid = finest.reshape(WEIGHT_ROWS, K, K)      # [row, j, i]
    for lvl in range(L + 1):
        m = 2 ** lvl
        g = grid.reshape(WEIGHT_ROWS, m, K // m, m, K // m).sum(axis=(2, 4))
        out.append(g.reshape(WEIGHT_ROWS, m * m).astype(np.float32))
    return out


def weight(table: Float, cells: int, sin_a: Float, cell: UInt32, active: Bool) -> Float:
    """Cell weight at ``sin α``, linear between table rows."""
    x = dr.clip(sin_a, 0.0, SIN_MAX) * ((WEIGHT_ROWS - 1) / SIN_MAX)
    i0 = UInt32(dr.minimum(dr.floor(x), WEIGHT_ROWS - 2))
    f = x - Float(i0)
    w0 = dr.gather(Float, table, i0 * cells + cell, active)
    w1 = dr.gather(Float, table, (i0 + 1) * cells + cell, active)
    return dr.fma(f, w1 - w0, w0)
