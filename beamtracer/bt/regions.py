"""Region classes, light states and the named data between the beam tracer's phases (DESIGN §5.1, §5.7).

A region is a square of the image quadtree whose corners lie on the chunk's
lattice (:mod:`.lattice`). The classification (:mod:`.classify`) gives each
region a class (the ``class`` AOV): uniform, or which beam made it
ambiguous. When several beams fail, the class says the first that failed in
the order of :data:`PRIORITY` (DESIGN §5.2: the table there).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import drjit as dr

from ..backend import UInt32
from ..common import NONE, n_true

# ------------------------------------------------------------ region classes
#: Uniform: every beam of the region is uniform; its pixels are shaded by known-object rays.
UNIFORM = 0
#: Case 1 or 2 of Fig. 2 (different objects or faces at the corners), or an object in the vision beam.
AMBIGUOUS_VISION = 1
#: A point light's shadow beam is neither lit nor in shadow (§2.1.1, Fig. 6).
AMBIGUOUS_SHADOW = 2
#: On a mirror or glass where no beams are built (``--no-specular-beams``, a ray tree deeper than
#: :data:`.raytree.MAX_TREE_DEPTH`, corners with and without a tree record).
AMBIGUOUS_SPECULAR = 3
#: A reflection beam, or a refraction beam, of the region's ray tree is not uniform (§2.1.2, Figs. 7–8).
AMBIGUOUS_REFLECTION, AMBIGUOUS_REFRACTION = 4, 5
#: A sphere light's soft-shadow beam found a penumbra (§3.2), on the region's face or at a diffuse
#: node of its ray tree.
AMBIGUOUS_PENUMBRA = 6
CLASS_NAMES = ("uniform", "ambiguous-vision", "ambiguous-shadow", "ambiguous-specular", "ambiguous-reflection",
               "ambiguous-refraction", "ambiguous-penumbra")

#: The order in which the classification names a region's class (first rule that holds wins;
#: :func:`first_match`). The conditions are those of :func:`.classify.classify`:
#: ``uniform``; a penumbra at a node of the ray tree (``tree_penumbra``); the ray tree's own failure
#: (``tree_failed``: reflection, refraction or shadow at a node); a mirror or glass without beams
#: (``no_beams``); a point light's shadow beam (``shadow``); a sphere light's penumbra
#: (``penumbra``); else the vision beam.
PRIORITY = ("uniform", "tree_penumbra", "tree_failed", "no_beams", "shadow", "penumbra")


def first_match(rules: list, default) -> UInt32:
    """``UInt32`` per lane: the value of the first ``(condition, value)`` rule that holds, else ``default``.

    The nested ``dr.select`` of a priority table, built from the last rule to the first.
    """
    out = UInt32(default)
    for cond, value in reversed(rules):
        out = dr.select(cond, value, out)
    return UInt32(out)


# -------------------------------------------------------------- light states
#: Light state of a region or a record, per light: in shadow (point lights: blocked or attached;
#: sphere lights: umbra), lit, or still to be computed (a sphere light's penumbra at the limit:
#: the received fraction of :func:`.fraction.point_fraction` at the sample).
SHADOW, LIT, UNKNOWN = 0, 1, 2


# ---------------------------------------------------------------- named data
@dataclass
class KnownHit:
    """What an ambiguous region's beams did prove, handed down to its sub-regions and leaves.

    Where the region's vision beam was uniform (case 3 of Fig. 2, the pyramid
    eye–ABCD holding no other object) but a shadow beam was not (class
    ambiguous-shadow, or a penumbra above the pixel), every ray through the
    region hits its face first, and a light whose shadow beam was uniform has
    the same state at every point of it. A sub-region's beams lie inside its
    parent's (§2.1), so its leaves shade the known face by ray–plane
    intersections and trace shadow rays only to the lights still ``UNKNOWN``
    (DESIGN §5.5).
    """

    obj: UInt32       # The face's object; NONE where the vision beam was not uniform (samples traced)
    face: UInt32
    states: list      # Per light (point, then sphere): LIT, SHADOW, or UNKNOWN (shadow ray, or the fraction)

    @staticmethod
    def nothing(n: int, n_lights: int) -> "KnownHit":
        """``n`` regions whose ancestors proved nothing (the tiles of level 0). The same verdicts as
        no ``KnownHit`` at all, and the same kernels as the levels below, which carry one."""
        return KnownHit(dr.full(UInt32, NONE, n), dr.zeros(UInt32, n),
                        [dr.full(UInt32, UNKNOWN, n) for _ in range(n_lights)])

    def gather(self, idx: UInt32) -> "KnownHit":
        return KnownHit(dr.gather(UInt32, self.obj, idx), dr.gather(UInt32, self.face, idx),
                        [dr.gather(UInt32, state, idx) for state in self.states])


@dataclass
class Regions:
    """Regions of one level of a chunk's quadtree, one lane each (lattice units, chunk-relative).

    Uniform regions know their object, face and light states (their samples are
    shaded by known-object rays); leaves (ambiguous at the limit, or too small
    for beams) do not (``obj is None``: their samples are traced).
    """

    X0: UInt32                  # Lattice column of corner A
    Y0: UInt32                  # Lattice row of corner A
    S: int                      # Side in lattice units (one per level)
    level: int                  # Quadtree level (0: the tiles)
    cls: UInt32 | int           # Region class (the ``class`` AOV)
    rows: list                  # Per sphere light: row of candidate blockers in the chunk's lists (NONE: none)
    obj: UInt32 | None = None   # Uniform: the object all four corners hit (NONE: background)
    face: UInt32 | None = None  # Uniform: its face
    states: list | None = None  # Uniform: per light (point lights, then sphere lights) its state
    hit: KnownHit | None = None  # Ambiguous: what its (or its ancestor's) vision beam proved (None: nothing)

    @property
    def known(self) -> bool:
        """Whether the first hit of every sample is known (a uniform region)."""
        return self.obj is not None

    @property
    def n(self) -> int:
        return dr.width(self.X0)

    def settle(self) -> None:
        """Evaluate the per-lane fields into arrays of their own (literals too), so that the
        kernels reading them have one text whatever computed them: level 0's tiles (an index
        arithmetic and constants) and a level's children (gathers from their parents) were each
        compiled apart, the same code with another prologue (DESIGN §9)."""
        known = () if self.hit is None else (self.hit.obj, self.hit.face, *self.hit.states)
        fields = [v for v in (self.X0, self.Y0, self.cls, *self.rows, *known) if not isinstance(v, int)]
        dr.make_opaque(*fields)

    def gather(self, idx: UInt32) -> "Regions":
        """The regions ``idx`` of this list (every per-lane field gathered)."""
        g = lambda v: v if v is None or isinstance(v, int) else dr.gather(UInt32, v, idx)  # noqa: E731
        return Regions(g(self.X0), g(self.Y0), self.S, self.level, g(self.cls), [g(rw) for rw in self.rows],
                       g(self.obj), g(self.face), None if self.states is None else [g(state) for state in self.states],
                       None if self.hit is None else self.hit.gather(idx))

    def split_by_hit(self) -> list:
        """``[(regions, knows_its_face)]``: the regions with a :class:`KnownHit` face first, then the
        others (their ``hit`` dropped); a part with no region is left out, one that is all of them
        is this list itself (no gathers)."""
        if self.hit is None:
            return [(self, False)]
        on = self.hit.obj != NONE
        n_on = n_true(on)
        if n_on == self.n:
            return [(self, True)]
        rest = dataclasses.replace(self, hit=None)
        if n_on == 0:
            return [(rest, False)]
        return [(self.gather(dr.compress(on)), True), (rest.gather(dr.compress(~on)), False)]


@dataclass
class Stats:
    """Counters of a beam-traced render (the ``OUT.json`` statistics)."""

    levels: list = field(default_factory=list)
    traced_points: int = 0
    shadow_rays: int = 0
    known_rays: int = 0
    full_rays: int = 0
    known_leaves: int = 0           # sub-pixel leaves shaded on an inherited known face (KnownHit)
    tree_rays: int = 0              # secondary rays of the corner ray trees (mirrors and glass)
    steep_pixels: int = 0           # uniform pixels re-shaded by sub-samples (develop.steep_pixels)
    object_tests: int = 0
    beams: dict = field(default_factory=lambda: {"vision": 0, "background": 0, "shadow": 0, "reflection": 0,
                                                 "refraction": 0, "soft_shadow": 0})
    soft: dict = field(default_factory=lambda: {"beams": 0, "object_tests": 0, "umbra_segments": 0})
    inherited: dict = field(default_factory=lambda: {"vision": 0, "shadow": 0})  # verdicts a parent proved (KnownHit)
    time: dict = field(default_factory=lambda: {"trace_corners": 0.0, "classify": 0.0, "render": 0.0})
    fp: dict = field(default_factory=lambda: {"checked": 0, "false_positives": 0})  # sampled beam verdicts

    def level(self, level: int, size_px: float) -> dict:
        """The counters of quadtree level ``level`` (created on first use)."""
        while len(self.levels) <= level:
            self.levels.append({"size_px": size_px, "regions": 0, "unclassified": 0, "unpaid": 0,
                                **{c: 0 for c in CLASS_NAMES}})
        return self.levels[level]
