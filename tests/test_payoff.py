"""The beam payoff: levels whose beam tests would not pay go straight to the limit (DESIGN §5.1)."""

import dataclasses

import numpy as np
import pytest

from beamtracer import bt, catalog, raytracer
from beamtracer.bt import payoff
from beamtracer.bt.payoff import LevelYield, beams_pay

DEFAULT = bt.BTSettings()


def test_the_rule_weighs_the_saving_against_the_cost():
    """A level whose yield saves more leaf samples than its tests cost is tested; one that does not is
    skipped; the first level, ``classify_limit``, ``beam_payoff=False``, rays on the grid, sphere
    lights and filtered textures at ``--subdiv 1`` always test."""
    rich = LevelYield(regions=100, uniform=40, beams=80, tests=300)   # cubes-like: 40% uniform
    poor = LevelYield(regions=100, uniform=1, beams=40, tests=10000)  # crowd-like: 1%, 100 tests a region
    assert rich.cost() == pytest.approx(payoff.REGION_COST + payoff.BEAM_COST * 0.8 + payoff.TEST_COST * 3)
    assert rich.saving(8, 8) == pytest.approx(41 / 102 * 64)
    assert rich.saving(8, 1) == pytest.approx(41 / 102 * 64 * payoff.PIXEL_SAVING)
    # A few regions none of which was uniform do not prove the next level barren; many do.
    assert beams_pay(DEFAULT, 8, LevelYield(regions=16, uniform=0, beams=10, tests=100), 64)
    assert not beams_pay(DEFAULT, 8, LevelYield(regions=10000, uniform=0, beams=10, tests=100), 64)
    assert beams_pay(DEFAULT, 8, rich, 8)
    assert not beams_pay(DEFAULT, 8, poor, 8)
    assert beams_pay(DEFAULT, 8, poor, 128)                 # a big region saves enough even at 1%
    assert beams_pay(DEFAULT, 8, None, 8)
    assert beams_pay(dataclasses.replace(DEFAULT, classify_limit=True), 8, poor, 8)
    assert beams_pay(dataclasses.replace(DEFAULT, beam_payoff=False), 8, poor, 8)
    assert beams_pay(DEFAULT, 8, poor, 8, sphere_lights=True)
    # Filtered textures at --subdiv 1: a limit pixel would take its corners' lookups instead.
    assert beams_pay(DEFAULT, 1, poor, 8, pixel_textures=True)
    assert not beams_pay(DEFAULT, 1, poor, 8) and not beams_pay(DEFAULT, 8, poor, 8, pixel_textures=True)
    assert beams_pay(dataclasses.replace(DEFAULT, accel="grid"), 8, poor, 8)


def _render(s, N, payoff_on, **kw):
    return bt.render(s, bt.BTSettings(grid=24, subdiv=N, tile=16, beam_payoff=payoff_on, **kw), progress=False)


def test_a_crowd_skips_its_fine_levels_and_keeps_its_picture():
    """On a crowd of small cubes few fine regions come out uniform: the payoff sends those levels to
    the limit (counted as ``unpaid``), with fewer beams, and the picture stays the paper's recursion's
    within the difference of a uniform region's shading from its traced samples."""
    s = catalog.crowd(count=500, width=96, height=96)
    on, off = _render(s, 4, True), _render(s, 4, False)
    unpaid = sum(lv["unpaid"] for lv in on.stats["regions_per_level"])
    assert unpaid > 0 and sum(lv["unpaid"] for lv in off.stats["regions_per_level"]) == 0
    assert on.stats["beams"]["vision"] < off.stats["beams"]["vision"]
    assert on.stats["object_tests"] < off.stats["object_tests"]
    # Same objects seen in every pixel, and the image within what the shortcut of small regions allows.
    assert (on.layers["object"] == off.layers["object"]).mean() > 0.999
    assert np.abs(on.image - off.image).mean() < 1e-4
    # The decision is made from counts: a rerun skips the same levels and gives the same bytes.
    again = _render(s, 4, True)
    assert again.image.tobytes() == on.image.tobytes()
    assert again.stats["regions_per_level"] == on.stats["regions_per_level"]
    # Against the ray tracer at the same finest samples (4×4), the skipped levels are no worse.
    rt = raytracer.render(s, raytracer.RTSettings(grid=24, subdiv=4), progress=False)
    assert np.abs(on.image - rt.image).mean() <= np.abs(off.image - rt.image).mean() + 1e-6


@pytest.mark.parametrize("N", [1, 4])
def test_skipping_every_level_is_the_limit(N, load_scene, monkeypatch):
    """With beams priced out, every level below the tiles goes to the limit: at ``--subdiv 1`` the
    image equals the paper's recursion (a pixel is the mean of its corners either way), at 4 it is
    within the one-centre-ray-per-uniform-region difference (as ``min_beam_cells``)."""
    s = load_scene("tiny_boxes").with_resolution(48, 48)
    base = _render(s, N, False, min_beam_cells=1)
    monkeypatch.setattr(payoff, "REGION_COST", 1e9)
    skip = _render(s, N, True, min_beam_cells=1)
    levels = skip.stats["regions_per_level"]
    assert levels[0]["unpaid"] == 0 and levels[1]["unpaid"] == levels[1]["regions"] > 0
    tol = 1e-6 if N == 1 else 1e-4
    assert np.abs(base.image - skip.image).mean() < tol


def test_filtered_textures_at_subdiv_1_keep_the_paper_recursion(load_scene):
    """A uniform pixel filters its texture over its footprint; a limit pixel takes its corners' mean
    lookup. At ``--subdiv 1`` on a textured scene the payoff therefore skips nothing: the same bytes."""
    s = load_scene("room").with_resolution(64, 64)
    on, off = _render(s, 1, True), _render(s, 1, False)
    assert sum(lv["unpaid"] for lv in on.stats["regions_per_level"]) == 0
    assert on.image.tobytes() == off.image.tobytes()
