"""The analytic reference: the box-filtered pixel integral computed by polygon clipping (DESIGN §7.1).

One concept a module: :mod:`.polygons` (the convex clipper), :mod:`.screen` (world planes as raster
half-planes), :mod:`.faces` (front faces), :mod:`.visibility` (hidden-surface removal per pixel),
:mod:`.shadows` (shadow polygons of point lights), :mod:`.textures` (checker cells),
:mod:`.mirrors` (the virtual eye), :mod:`.spheres` (sphere lights: closed form where free, a bounded error elsewhere), :mod:`.polylights`
(polygon lights, received and seen),
:mod:`.quadrature` (the rule and its error), :mod:`.sampled` (what is sampled, by Mitsuba) and
:mod:`.driver` (``render``).
"""
