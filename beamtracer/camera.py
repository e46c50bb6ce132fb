"""Pinhole camera: raster position → world-space ray (DESIGN §2).

.. note::
   Raster coordinates: ``(x, y) ∈ [0, W] × [0, H]``, ``x`` to the right and
   ``y`` down the image; pixel ``(i, j)`` covers ``[i, i+1] × [j, j+1]``. This
   is Mitsuba's film convention too: the ``perspective`` sensor with
   ``fov_axis="y"`` and ``to_world = look_at(eye, target, up)`` maps the film
   sample ``(x / W, y / H)`` to the same ray (tested in ``tests/test_camera.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from .backend import Array2f, Array3f, Float, UInt32
from .scene import Camera


@dataclass(frozen=True)
class Frame:
    """The camera's orthonormal frame and image-plane scale.

    Attributes:
        eye: the centre of projection.
        forward, right, up: world-space unit axes of the camera.
        tan_half: tan(fov/2) (vertical); ``aspect`` = W / H.
    """

    eye: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    tan_half: float
    aspect: float
    width: int
    height: int

    @staticmethod
    def of(camera: Camera) -> "Frame":
        eye = np.asarray(camera.eye, dtype=np.float64)
        forward = np.asarray(camera.target, dtype=np.float64) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return Frame(eye, forward, right, up, float(np.tan(np.radians(camera.fov) / 2)),
                     camera.width / camera.height, camera.width, camera.height)

    def direction_np(self, x, y) -> np.ndarray:
        """Unnormalised world direction through raster (x, y), numpy (float64)."""
        sx = (2.0 * np.asarray(x, np.float64) / self.width - 1.0) * self.tan_half * self.aspect
        sy = (1.0 - 2.0 * np.asarray(y, np.float64) / self.height) * self.tan_half
        return self.forward + sx[..., None] * self.right + sy[..., None] * self.up

    def rays_np(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        d = self.direction_np(x, y)
        return np.broadcast_to(self.eye, d.shape).copy(), d / np.linalg.norm(d, axis=-1, keepdims=True)

    def image_plane(self) -> tuple[np.ndarray, float]:
        """The image plane at unit distance: (normal, offset) with n · x = d."""
        return self.forward, float(self.forward @ self.eye + 1.0)


def _vec3(v) -> Array3f:
    return Array3f(float(v[0]), float(v[1]), float(v[2]))


def generate_rays(frame: Frame, raster: Array2f) -> tuple[Array3f, Array3f]:
    """World rays through raster positions (a Dr.Jit wavefront).

    Args:
        frame: the camera frame.
        raster: raster positions ``(x, y)``.

    Returns:
        ``(o, d)``: the eye (broadcast) and unit directions.
    """
    sx = (raster.x * (2.0 / frame.width) - 1.0) * (frame.tan_half * frame.aspect)
    sy = (1.0 - raster.y * (2.0 / frame.height)) * frame.tan_half
    d = _vec3(frame.forward) + sx * _vec3(frame.right) + sy * _vec3(frame.up)
    o = dr.zeros(Array3f, dr.width(d)) + _vec3(frame.eye)
    return o, dr.normalize(d)


def raster_grid(width: int, height: int, offset: float = 0.5) -> Array2f:
    """Raster positions ``(i + offset, j + offset)`` for every pixel, row-major."""
    idx = dr.arange(UInt32, width * height)
    j = idx // width
    i = idx - j * width
    return Array2f(Float(i) + offset, Float(j) + offset)


def tile_order(q: UInt32, width: int, height: int, tile: int):
    """Pixel ``(i, j)`` of slot ``q`` when pixels are ordered in ``tile × tile`` packets, row-major
    packets (coherent rays trace faster); ``valid`` is false past the image's edge."""
    tiles_x = (width + tile - 1) // tile
    t = q // (tile * tile)
    k = q - t * (tile * tile)
    ty = t // tiles_x
    tx = t - ty * tiles_x
    ky = k // tile
    i = tx * tile + (k - ky * tile)
    j = ty * tile + ky
    return i, j, (i < width) & (j < height)


def raster_tiles(width: int, height: int, tile: int = 4, offset: float = 0.5) -> tuple[Array2f, UInt32]:
    """Pixel positions ordered in ``tile × tile`` packets (:func:`tile_order`).

    Returns:
        ``(raster, pixel)``: positions ``(i + offset, j + offset)`` and the
        row-major pixel index ``i + W j`` of each lane.
    """
    tiles_x = (width + tile - 1) // tile
    tiles_y = (height + tile - 1) // tile
    i, j, keep = tile_order(dr.arange(UInt32, tiles_x * tiles_y * tile * tile), width, height, tile)
    sel = dr.compress(keep)
    i = dr.gather(UInt32, i, sel)
    j = dr.gather(UInt32, j, sel)
    return Array2f(Float(i) + offset, Float(j) + offset), i + width * j
