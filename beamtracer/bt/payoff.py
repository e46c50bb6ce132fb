"""Whether the next level's beam tests will pay for themselves (DESIGN §5.1, "beam payoff").

The paper beam-tests every region down to the limit (§2, Fig. 1). A level's
tests pay when the regions they find uniform save more traced samples than the
tests cost: a uniform region of side ``S`` finest cells is shaded from its
known object instead of tracing its ``S²`` leaf samples, while every region
tested pays for its beams, their object tests and, when it is ambiguous, the
five new corners of its children. Where almost every region comes out
ambiguous (a crowd of small objects: at 512², 8×8, 1.1% of the 2-pixel
regions of ``crowd`` 20,000 were uniform, against 27% on ``cubes``), the tests
are pure cost: this module predicts a level's yield from the level above it in
the same chunk and sends the regions straight to the limit when the saving
would not cover the cost. Skipping a level changes the cost, never the
conservativeness: a region that is not tested is traced at every finest cell,
as an ambiguous one is (the image as with a larger ``min_beam_cells``, tested).

The costs are in units of one leaf sample (a traced camera ray, its shadow
rays and its shading), calibrated on Embree rays (this machine, LLVM, 512²,
bt 8×8, per level with the kernels synchronised; ``cubes``, ``town``,
``crowd`` 20,000): a classified region cost 1.4 µs plus 1.0 µs a beam plus
38 ns an object test, a leaf sample about 0.21 µs. On the paper's grid the
rule keeps the paper's recursion: a ray traced there cost 1.1× (``cubes``),
2.8× (``town``) and 28× (``crowd`` 20,000) an Embree ray (rt 8×8, 512²,
interleaved), too wide a spread for one constant, and the paper's figures
measure its recursion on the grid.
"""

from __future__ import annotations

from dataclasses import dataclass

from .regions import Stats

#: Per classified region: compress, gathers, the children's corners (leaf samples).
REGION_COST = 6.6
#: Per beam walked (vision, background, shadow, ray-tree, soft-shadow; leaf samples).
BEAM_COST = 4.8
#: Per object tested by separating planes (leaf samples).
TEST_COST = 0.18
#: What a uniform finest cell saves at ``--subdiv 1``, where it is a pixel whose corners are
#: traced anyway (a known-object ray instead of a traversal, and no shadow rays; leaf samples).
PIXEL_SAVING = 0.25


@dataclass(frozen=True)
class Tally:
    """The running counters a level's yield is the difference of."""

    uniform: int
    beams: int
    tests: int

    @classmethod
    def of(cls, stats: Stats, row: dict) -> "Tally":
        return cls(row["uniform"], sum(stats.beams.values()), stats.object_tests)


@dataclass(frozen=True)
class LevelYield:
    """What one classified level of a chunk cost and found."""

    regions: int
    uniform: int
    beams: int
    tests: int

    @classmethod
    def since(cls, before: Tally, regions: int, stats: Stats, row: dict) -> "LevelYield":
        now = Tally.of(stats, row)
        return cls(regions, now.uniform - before.uniform, now.beams - before.beams, now.tests - before.tests)

    def cost(self) -> float:
        """The tests' cost per region (leaf samples on Embree)."""
        n = max(self.regions, 1)
        return REGION_COST + BEAM_COST * self.beams / n + TEST_COST * self.tests / n

    def yield_(self) -> float:
        """The share of uniform regions, by Laplace's rule of succession ``(u + 1) / (n + 2)``: a
        level of a few regions none of which came out uniform (the 16 tiles of ``specks``; 26 of
        its 64 children did) does not prove the next one barren."""
        return (self.uniform + 1) / (self.regions + 2)

    def saving(self, S: int, N: int) -> float:
        """What the uniform regions of a level of side ``S`` would save per region, at this yield."""
        cell = 1.0 if N > 1 else PIXEL_SAVING
        return self.yield_() * S * S * cell


def beams_pay(s, N: int, previous: LevelYield | None, S: int, sphere_lights: bool = False,
              pixel_textures: bool = False) -> bool:
    """Whether to beam-test the next level (side ``S`` lattice units), from the level above it.

    Always true for the first level (nothing to predict from), with
    ``classify_limit`` or ``beam_payoff=False`` (the paper's recursion), with
    rays on the grid (the costs are calibrated on Embree rays), in scenes with
    ``sphere_lights``, where a penumbra region turns uniform only at the pixel
    (§3.3) and a leaf costs a light fraction, not a ray (the level above
    predicts neither), and at ``--subdiv 1`` in scenes whose textures a
    uniform pixel filters over its footprint (``pixel_textures``, the
    ``pixel`` texture filter): a pixel at the limit takes its corners' mean
    lookup instead, so skipping there would change the picture, not the cost.
    """
    if previous is None or s.classify_limit or not s.beam_payoff or s.accel != "embree" or sphere_lights:
        return True
    if N == 1 and pixel_textures:
        return True
    return previous.saving(S, N) >= previous.cost()
