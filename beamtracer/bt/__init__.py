"""The beam tracer: adaptive image subdivision with vision, shadow, reflection, refraction and
soft-shadow beams (paper §2–3; DESIGN §5).

Read in pipeline order: :mod:`.driver` (the image quadtree over chunks and
levels), :mod:`.lattice` (corner records), :mod:`.classify` (vision and
point-shadow beams, the class of each region; :mod:`.regions` names the
classes and the data between phases), :mod:`.shadows` (point lights),
:mod:`.raytree` and :mod:`.reflection` (the ray trees of mirrors and glass),
:mod:`.softbeam` (a region's soft-shadow beam, §3.2), :mod:`.fraction`,
:mod:`.weights` and :mod:`.silhouettes` (the received light fraction at a point, §3.3),
:mod:`.develop` (the pixels of classified regions).
"""

from .driver import render
from .regions import (AMBIGUOUS_PENUMBRA, AMBIGUOUS_REFLECTION, AMBIGUOUS_REFRACTION, AMBIGUOUS_SHADOW,
                      AMBIGUOUS_SPECULAR, AMBIGUOUS_VISION, CLASS_NAMES, LIT, SHADOW, UNIFORM, UNKNOWN)
from .settings import MAX_LIGHT_SUBDIV, TEXTURE_FILTERS, BTSettings, validate_light_subdiv

__all__ = ["render", "BTSettings", "TEXTURE_FILTERS", "MAX_LIGHT_SUBDIV", "validate_light_subdiv", "CLASS_NAMES",
           "UNIFORM", "AMBIGUOUS_VISION", "AMBIGUOUS_SHADOW", "AMBIGUOUS_SPECULAR", "AMBIGUOUS_REFLECTION",
           "AMBIGUOUS_REFRACTION", "AMBIGUOUS_PENUMBRA", "LIT", "SHADOW", "UNKNOWN"]
