"""What a render holds in memory: the estimate checked before anything is allocated, and the peak
measured (DESIGN §9).

**The estimate** (:func:`estimate`) adds what a render allocates beyond the
loaded scene, each part from the setting that sizes it:

- ``grid`` (``--grid``): per voxel its list offsets and ranges and the build's
  counts; per (voxel, object) pair of the bounding boxes its test and entry;
- ``embree`` (``--accel embree``): Mitsuba's mesh and Embree's BVH per triangle;
- ``film`` (``--width``/``--height``): the image as exact sums, the AOV
  layers, the numpy copies written out;
- ``lattice`` (beam tracer, ``--subdiv`` through the chunk size): a chunk's
  corner records, ``(C N + 1)²`` of them, and the regions, samples and
  penumbra points of its levels, proportional to them;
- ``wavefront`` (ray tracer): a chunk of camera rays with their shadow rays
  and ray-tree branches.

The constants are per element, calibrated against the peak resident memory of
renders on this project's machine (``experiments/bench/scale.py`` prints both
side by side); the estimate is meant to be within a factor of two, enough to
refuse what cannot fit. :func:`check` refuses a render whose estimate exceeds
the memory available (``MemAvailable`` of ``/proc/meminfo``, or
``BEAMTRACER_MAX_MEMORY``, e.g. ``8GiB``, when set: a share of a machine) with
one line naming the largest part's setting and the figures.

**The peak** (:class:`PeakMeter`): the process's peak resident memory
(``VmHWM``) over a render, and its resident memory when the render began.
The kernel's high-water mark is reset first (``/proc/self/clear_refs``), so
the figure is the render's in a warm process too (``peak_scope``:
``"render"``); where the reset is refused, it is the process's peak so far
(``"process"``).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

from . import grid as grid_mod
from .errors import SettingsError

MIB = 1 << 20
GIB = 1 << 30

# ---------------------------------------------------------------- per element, in bytes
# Calibrated on this project's machine against what a first render in a fresh process added to
# its resident memory (``peak_rss_mb − start_rss_mb``; 1024², grid 70 unless said): cubes bt 8×8
# 559 MiB, bt 1×1 277, rt 8×8 185, rt 1×1 148; town bt 8×8 545; room_soft 512² bt 8×8 689;
# crowd 20,000 bt 8×8 752, rt 8×8 229; cubes 256² rt 1×1 at grid 250 436.
#: What the first render of a process adds whatever its size: kernels, Embree and Mitsuba's state.
BASE = 100 * MIB
#: Grid: per voxel (offsets, ranges, the build's counts and sort) and per candidate pair.
GRID_PER_VOXEL = 16
GRID_PER_PAIR = 32
#: Embree: Mitsuba's mesh (positions, faces, ids) and the BVH, per triangle.
EMBREE_PER_TRIANGLE = 160
#: Film per pixel: the image, AOVs, the numpy images written out; the beam tracer's per-pixel
#: regions and corner table besides.
FILM_PER_PIXEL = {"rt": 48, "bt": 96}
#: Beam tracer per corner record of a chunk: the record (object, face, ray-tree row) and what the
#: levels of a chunk allocate in proportion (regions, samples, penumbra points); per point light
#: its first blocker.
LATTICE_PER_POINT = 32
LATTICE_PER_POINT_LIGHT = 4
#: Ray tracer per camera ray of a chunk (its state, shadow rays, ray-tree branches).
WAVEFRONT_PER_RAY = 32

#: The setting that sizes each part (the refusal names it).
SETTING = {"base": "nothing (the libraries' own)", "grid": "--grid", "embree": "--accel embree",
           "film": "--width/--height", "lattice": "--subdiv", "wavefront": "--subdiv"}


@dataclass(frozen=True)
class Estimate:
    """Bytes a render allocates beyond the loaded scene, per part (:data:`SETTING`)."""

    parts: dict

    @property
    def total(self) -> int:
        return sum(self.parts.values())

    def largest(self) -> str:
        return max(self.parts, key=self.parts.get)

    def as_mb(self) -> dict:
        return {"total": round(self.total / MIB, 1), **{k: round(v / MIB, 1) for k, v in self.parts.items()}}


def estimate(scene, settings, method: str) -> Estimate:
    """The memory estimate of rendering ``scene`` (its camera sets the size) with ``settings``:
    what every render holds here, and the renderer's own parts from ``settings.memory_parts``."""
    W, H = scene.camera.width, scene.camera.height
    res = grid_mod.parse_resolution(settings.grid)
    parts = {"base": BASE,
             "grid": GRID_PER_VOXEL * math.prod(res) + GRID_PER_PAIR * grid_mod.candidate_pairs(scene, res)}
    if settings.accel == "embree":
        ps = scene.polyhedra
        # Faces are fans: a face of k vertices is k − 2 triangles.
        parts["embree"] = EMBREE_PER_TRIANGLE * (len(ps.index) - 2 * (len(ps.first_index) - 1))
    parts["film"] = FILM_PER_PIXEL[method] * W * H
    # The renderer's own structures, from the settings that size them (RTSettings, BTSettings).
    parts.update(settings.memory_parts(scene))
    return Estimate(parts)


def available() -> tuple[int | None, str]:
    """Bytes a render may take, and where the figure comes from."""
    limit = os.environ.get("BEAMTRACER_MAX_MEMORY")
    if limit:
        return parse_size(limit, "BEAMTRACER_MAX_MEMORY"), "BEAMTRACER_MAX_MEMORY"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024, "available on this machine"
    except OSError:
        pass
    return None, "unknown"


def parse_size(text: str, what: str) -> int:
    """``"8GiB"``, ``"512MiB"``, ``"2G"`` or a number of bytes."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([KMGT]?)(i?B)?\s*", str(text), re.IGNORECASE)
    if not m:
        raise SettingsError(f"{what}={text!r}: expected a size such as 8GiB, 512MiB or a number of bytes")
    scale = {"": 1, "K": 1 << 10, "M": MIB, "G": GIB, "T": 1 << 40}[m.group(2).upper()]
    return int(float(m.group(1)) * scale)


def check(est: Estimate) -> None:
    """Refuse, with one line, a render whose estimate exceeds the memory available."""
    have, source = available()
    if have is None or est.total <= have:
        return
    part = est.largest()
    detail = ", ".join(f"{k} {v / GIB:.2f}" for k, v in sorted(est.parts.items(), key=lambda kv: -kv[1]))
    raise SettingsError(f"this render needs about {est.total / GIB:.1f} GiB ({detail} GiB), more than the "
                        f"{have / GIB:.1f} GiB {source}; most of it is the {part}: lower {SETTING[part]}")


# ---------------------------------------------------------------- the peak
def _status_kib(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def process_peak_kib() -> tuple[int, bool]:
    """This process's peak resident memory in KiB (``VmHWM``, else ``ru_maxrss``), and whether
    it came from ``VmHWM`` (the one :class:`PeakMeter` can reset)."""
    kib = _status_kib("VmHWM")
    if kib is not None:
        return kib, True
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, False


class PeakMeter:
    """The peak resident memory over a render (module docstring)."""

    def __init__(self):
        try:
            Path("/proc/self/clear_refs").write_text("5")
            self.scope = "render"
        except OSError:
            self.scope = "process"
        self.start_kib = _status_kib("VmRSS")

    def stats(self) -> dict:
        """``peak_rss_mb``: the process's peak resident memory over the render (Python, the
        libraries, the scene and Dr.Jit's cache of freed blocks included); ``start_rss_mb``: its
        resident memory when the render began (the difference is what the render added)."""
        kib, resettable = process_peak_kib()
        if not resettable:
            self.scope = "process"
        start = None if self.start_kib is None else round(self.start_kib / 1024, 1)
        return {"peak_rss_mb": round(kib / 1024, 1), "start_rss_mb": start, "peak_scope": self.scope}
