"""The weights of the cells of a sphere light's plane ``P′``: solid angle, and cosine moments (paper §3.3,
Fig. 12; DESIGN §5.6).

The received fraction (:mod:`.fraction`) splits ``P′`` into ``2^ℓ × 2^ℓ``
cells; a lit cell adds its weight, a table over ``sin α = ρ/|C − p|`` per level.

``P′`` is the square ``[−1, 1]²`` (in units of the radius ``R`` of the circle
the sphere's cone of half-angle α cuts from the top plane ``P``, at distance
``far`` from the point along the axis ``u``); its cell ``(i, j)`` of a
``2^ℓ × 2^ℓ`` split has ``a`` (along the first axis ``s``) in
``[i, i + 1] · 2/2^ℓ − 1`` and ``b`` (along ``t``) likewise with ``j``. The
point ``(a, b)`` of ``P`` is the direction ``u + tan α (a s + b t)``
(normalised).

- :func:`cell_weights`: each cell's solid angle over the cone's, the
  weights of the paper's model (the visible *fraction* of the light).
- :func:`cell_moments`: each cell's vector moment ``∫ ω dω`` over the cell's
  part of the cone, in the frame ``(u, s, t)``, over the cone's moment along
  ``u`` (``π sin² α``). For a receiver of unit normal ``n`` (components
  ``n_l = (n·u, n·s, n·t)``), ``n_l · m̂`` is the cell's share of the
  projected solid angle ``∫ n·ω dω`` (exact for a cell wholly above the
  receiver's horizon: the cosine is linear in ω), so that
  ``L π sin²α Σ_lit n_l · m̂`` is the exact irradiance ``∫ V L cos θ dω`` of
  the lit cells (DESIGN §2, the ``exact`` model).
- :func:`horizon`: whether a cell's directions are all above the receiver's
  horizon, all below, or cross it.

The irradiance of the whole sphere, horizon clipped, is
:func:`.shading.cap_projected_solid_angle`; :func:`cell_cosine`,
:func:`leaf_cosine` and :func:`irradiance_share` are the exact model's steps of
the split.

Tables are per level, over ``sin α`` in :data:`WEIGHT_ROWS` rows; lookups
(:func:`weight`, :func:`cosine_weight`) interpolate linearly between rows. They are
kept on disk between processes (:func:`beamtracer.paths.cache_dir`).
"""

from __future__ import annotations

import functools
import hashlib
import io
import math
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import drjit as dr
import numpy as np

from ..backend import Array3f, Bool, Float, UInt32
from .. import paths
from ..common import atomic_write_bytes, f32, u32
from ..shading import cap_projected_solid_angle

#: Rows of the cell tables, uniform in ``sin α`` over [0, SIN_MAX].
WEIGHT_ROWS = 129
SIN_MAX = 0.995


def _fine_grid(K: int, fine: int):
    """The midpoint grid of the quadratures: per fine point ``(a, b)``, ``r²``, inside the circle, its
    finest cell; and ``tan²α`` per row."""
    q = (np.arange(fine) + 0.5) / fine * 2.0 - 1.0
    a, b = np.meshgrid(q, q, indexing="xy")       # a along columns (first axis), b along rows
    r2 = (a * a + b * b).ravel()
    inside = r2 <= 1.0
    s = np.linspace(0.0, SIN_MAX, WEIGHT_ROWS)
    tan2 = (s / np.sqrt(1.0 - s * s)) ** 2
    f = fine // K
    ci = (np.arange(fine) // f)
    cell = (ci[None, :] + K * ci[:, None]).ravel()
    return a.ravel(), b.ravel(), r2, inside, tan2, cell


def _levels(finest: np.ndarray, K: int, comps: int) -> list[np.ndarray]:
    """Per level ℓ ≤ log2 K, the sums of the finest cells' values over each ``2^ℓ × 2^ℓ`` cell (``K``
    not a power of two: the finest level alone)."""
    if K & (K - 1):
        return [finest.reshape(WEIGHT_ROWS, K * K * comps).astype(np.float32)]
    L = int(round(math.log2(K)))
    tail = (comps,) if comps > 1 else ()
    grid = finest.reshape(WEIGHT_ROWS, K, K, *tail)      # [row, j, i(, component)]
    out = []
    for lvl in range(L + 1):
        m = 2 ** lvl
        g = grid.reshape(WEIGHT_ROWS, m, K // m, m, K // m, *tail).sum(axis=(2, 4))
        out.append(g.reshape(WEIGHT_ROWS, m * m * comps).astype(np.float32))
    return out


@lru_cache(maxsize=1)
def _source_key() -> str:
    """What the tables depend on: this module's text and numpy's version."""
    return hashlib.sha256(Path(__file__).read_bytes() + np.__version__.encode()).hexdigest()[:16]


def _kept(name: str, K: int, fine: int, compute) -> list[np.ndarray]:
    """``compute(K, fine)``, kept on disk (:func:`beamtracer.paths.cache_dir`) so that a new process loads it.

    The quadratures take 0.2–1 s a table in numpy (their powers, 129 rows of ``fine²`` points),
    and every process with a sphere light paid for them in its first render (DESIGN §9). The
    file's name holds :func:`_source_key`, so a changed module computes anew; the same bytes as
    computing them. A file that cannot be read is computed again; a folder that cannot be
    written is not an error."""
    path = paths.cache_dir() / f"{name}-K{K}-fine{fine}-{_source_key()}.npz"
    try:
        with np.load(path) as z:
            return [z[f"level{i}"] for i in range(len(z.files))]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        pass
    tables = compute(K, fine)
    buf = io.BytesIO()
    np.savez(buf, **{f"level{i}": t for i, t in enumerate(tables)})
    try:
        atomic_write_bytes(path, buf.getvalue())
    except OSError:
        pass
    return tables


def _fine(K: int, fine: int) -> int:
    """The quadrature's points a side: a whole number per finest cell (default 16, at least 256)."""
    return -(-(fine or max(16 * K, 256)) // K) * K


@lru_cache(maxsize=8)
def cell_weights(K: int, fine: int = 0) -> list[np.ndarray]:
    """Solid-angle weights of the cells of ``P′`` split into ``2^ℓ × 2^ℓ``, for every level ℓ ≤ log2 K.

    A point ``(a, b)`` of ``P`` is the direction at angle ``atan(tan α · |(a, b)|)``
    from the axis, and the solid angle per unit area of ``P`` is
    ``∝ (1 + tan²α |(a, b)|²)^(−3/2)``. Each weight is that density integrated
    over the cell ∩ the circle (midpoint rule on a ``fine × fine`` grid, 16
    points per finest cell a side by default), normalised to sum 1.

    Returns:
        Per level ℓ, an array ``(WEIGHT_ROWS, 4^ℓ)`` float32 (``K`` not a power of two: the
        ``K × K`` cells alone, for the leaf rays' sub-cells); row ``i`` is for
        ``sin α = i / (WEIGHT_ROWS − 1) · SIN_MAX``; cell ``(i, j)`` (column ``i``
        along the frame's first axis) at index ``i + 2^ℓ j``.
    """
    return _kept("weights", K, _fine(K, fine), _cell_weights)


def _cell_weights(K: int, fine: int) -> list[np.ndarray]:
    _, _, r2, inside, tan2, cell = _fine_grid(K, fine)
    finest = np.zeros((WEIGHT_ROWS, K * K))
    for row, t2 in enumerate(tan2):
        dens = np.where(inside, (1.0 + t2 * r2) ** -1.5, 0.0)
        finest[row] = np.bincount(cell, dens, K * K)
    finest /= finest.sum(axis=1, keepdims=True)
    return _levels(finest, K, 1)


@lru_cache(maxsize=8)
def cell_moments(K: int, fine: int = 0) -> list[np.ndarray]:
    """Vector moments ``∫ ω dω`` of the cells of ``P′`` in the frame ``(u, s, t)``, per level ℓ ≤ log2 K,
    normalised so that the ``u`` components of a row sum to 1 (the cone's own moment is
    ``π sin²α · u``).

    With the solid-angle density of :func:`cell_weights` and ``ω ∝ (1, tan α a, tan α b)``
    of norm ``(1 + tan²α r²)^(1/2)``, the moment density is
    ``(1 + tan²α r²)^(−2) · (1, tan α a, tan α b)``; the same midpoint rule.

    Returns:
        Per level ℓ, an array ``(WEIGHT_ROWS, 4^ℓ · 3)`` float32: cell ``c``'s
        components ``(m_u, m_s, m_t)`` at ``3 c … 3 c + 2``.
    """
    return _kept("moments", K, _fine(K, fine), _cell_moments)


def _cell_moments(K: int, fine: int) -> list[np.ndarray]:
    a, b, r2, inside, tan2, cell = _fine_grid(K, fine)
    finest = np.zeros((WEIGHT_ROWS, K * K, 3))
    for row, t2 in enumerate(tan2):
        dens = np.where(inside, (1.0 + t2 * r2) ** -2.0, 0.0)
        ta = math.sqrt(t2)
        for c, f in enumerate((1.0, ta * a, ta * b)):
            finest[row, :, c] = np.bincount(cell, dens * f, K * K)
    finest /= finest[:, :, :1].sum(axis=1, keepdims=True)
    return _levels(finest, K, 3)


def _row(sin_a: Float) -> tuple[UInt32, Float]:
    """The table row below ``sin α`` and the fraction of the way to the next."""
    x = dr.clip(sin_a, 0.0, SIN_MAX) * ((WEIGHT_ROWS - 1) / SIN_MAX)
    i0 = UInt32(dr.minimum(dr.floor(x), WEIGHT_ROWS - 2))
    return i0, x - Float(i0)


def weight(table: Float, cells: int, sin_a: Float, cell: UInt32, active: Bool) -> Float:
    """Cell weight at ``sin α`` (a level of :func:`cell_weights`), linear between table rows."""
    i0, f = _row(sin_a)
    w0 = dr.gather(Float, table, i0 * cells + cell, active)
    w1 = dr.gather(Float, table, (i0 + 1) * cells + cell, active)
    return dr.fma(f, w1 - w0, w0)


def cosine_weight(table: Float, cells: int, sin_a: Float, cell: UInt32, n_l: Array3f, active: Bool) -> Float:
    """``n_l · m̂`` of a cell (a level of :func:`cell_moments`) at ``sin α``, linear between rows; not
    clamped (negative for a cell below the horizon)."""
    i0, f = _row(sin_a)
    m0 = dr.gather(Array3f, table, i0 * cells + cell, active)
    m1 = dr.gather(Array3f, table, (i0 + 1) * cells + cell, active)
    return dr.dot(n_l, dr.fma(f, m1 - m0, m0))


def horizon(n_l: Array3f, tan_a: Float, square) -> tuple[Bool, Bool]:
    """``(above, below)``: every direction through the square ``(a0, a1, b0, b1)`` of ``P`` is above
    the horizon of the receiver (``n_l``: its normal in the frame ``(u, s, t)``), or none is.

    ``n · (u + tan α (a s + b t))`` is linear over the square: its least and largest
    values are the centre's minus and plus ``tan α · half side · (|n_s| + |n_t|)``.
    """
    a0, a1, b0, b1 = square
    centre = n_l.x + tan_a * ((a0 + a1) * 0.5 * n_l.y + (b0 + b1) * 0.5 * n_l.z)
    reach = tan_a * (a1 - a0) * 0.5 * (dr.abs(n_l.y) + dr.abs(n_l.z))
    return centre - reach > 0, centre + reach <= 0


@dataclass(frozen=True)
class Level:
    """A level of the split of ``P′``: ``side × side`` cells, what its kernels read of it opaque
    (``n`` the side, ``cells`` their count, ``step`` a cell's width ``2 / side`` on ``P``), so that
    every level runs one compiled kernel: as literals each level compiled its own (``room_soft``
    256², bt 8×8, four copies of a 2,100-line kernel; DESIGN §9). The same values: ``2 / side``
    is exact in float32."""

    side: int

    @functools.cached_property
    def n(self) -> UInt32:
        return u32(self.side)

    @functools.cached_property
    def cells(self) -> UInt32:
        return u32(self.side * self.side)

    @functools.cached_property
    def step(self) -> Float:
        return f32(2.0 / self.side)

    def square(self, ci: UInt32, cj: UInt32) -> tuple:
        """``(a0, a1, b0, b1)``: cell ``(ci, cj)`` on ``P`` (the square ``[-1, 1]²``)."""
        a0 = Float(ci) * self.step - 1.0
        b0 = Float(cj) * self.step - 1.0
        return a0, a0 + self.step, b0, b0 + self.step

    def index(self, ci: UInt32, cj: UInt32) -> UInt32:
        """The cell's entry in a level's table."""
        return ci + self.n * cj


def cell_cosine(moments: Float, level: Level, sin_a: Float, tan_a: Float, n_l: Array3f, ci: UInt32, cj: UInt32):
    """Cells ``(ci, cj)`` of ``level`` (a level of :func:`cell_moments`), exact model:
    ``(n_l · m̂, above, below)`` (:func:`cosine_weight`, :func:`horizon`)."""
    above, below = horizon(n_l, tan_a, level.square(ci, cj))
    return cosine_weight(moments, level.cells, sin_a, level.index(ci, cj), n_l, Bool(True)), above, below


def leaf_cosine(moments: Float, cells: int, sin_a: Float, cell: UInt32, n_l: Array3f, w: Float) -> Float:
    """A leaf ray's weight in the exact model: its sub-cell's cosine moment clamped at zero (none below
    the horizon), none where its solid-angle weight ``w`` is none (outside the cone)."""
    return dr.select(w > 0, dr.maximum(cosine_weight(moments, cells, sin_a, cell, n_l, Bool(True)), 0.0), 0.0)


@dr.syntax
def free_weights(table: Float, moments, J: int, fs: int, sa: Float, n_l: Array3f, fi0: UInt32, fj0: UInt32,
                  bits: UInt32) -> Float:
    """The summed weights of a leaf cell's ``J×J`` sub-cell rays whose bit is clear, ray ``q = qi +
    J qj`` by ray, as a loop: unrolled in Python, the ``J²`` gathers made the light fraction's
    largest kernel (2,456 lines, 1.3–1.4 s of LLVM on a fresh machine, DESIGN §9). ``moments``:
    the exact model's (each ray by its sub-cell's cosine moment, none below the horizon), or None."""
    Jo = UInt32(J)
    lit = Float(0.0)
    q = UInt32(0)
    while q < J * J:
        qj = q // Jo
        cell = (fi0 + (q - qj * Jo)) + fs * (fj0 + qj)
        w = weight(table, fs * fs, sa, cell, Bool(True))
        if moments is not None:
            w = leaf_cosine(moments, fs * fs, sa, cell, n_l, w)
        lit += dr.select((bits & (UInt32(1) << q)) == 0, w, 0.0)
        q += 1
    return lit


def irradiance_share(frac: Float, cos_t: Float, sin_a: Float) -> Float:
    """The lit cells' ``Σ n_l · m̂`` (``∫_lit cos dω / (π sin²α)``) over the whole sphere's, horizon
    clipped (:func:`.shading.cap_projected_solid_angle`; ``cos_t = n_l · u``): the visible share of
    the irradiance."""
    full = cap_projected_solid_angle(cos_t, sin_a)
    return dr.select(full > 0, frac * (math.pi * sin_a * sin_a) / full, 0.0)
