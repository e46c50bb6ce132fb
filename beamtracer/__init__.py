"""A beam tracer with precise antialiasing for polyhedral scenes.

Ghazanfarpour & Hasenfratz, "A beam tracing method with precise antialiasing
for polyhedral scenes", Computers & Graphics 22(1), 1998. The package follows
the pipeline a reader follows: ``scene`` → ``grid`` → the sampling decision
(rays or beams) → ``shading`` → ``film``.
"""

__version__ = "0.1.0"
