"""Reruns give the same bytes: the same scene and settings, the same image, layers and counts.

Renders run on every thread of Dr.Jit's LLVM backend; before the sums were made
order-independent (``common.ExactSum``) and shared corners claimed by one writer
(``bt.develop``), two renders of ``pillars`` differed in the last bit of
thousands of pixels and ``room_soft`` counted 186,994 penumbra samples one run
and 186,993 the next (DESIGN §9). Each case renders twice in this process, and
the command line renders twice in two processes.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from beamtracer import bt, film, raytracer

#: Statistics that are measurements of the machine (times, resident memory): they differ by nature.
TIMES = ("render_s", "build_s", "time", "grid", "accel", "peak_rss_mb", "start_rss_mb")


def _counts(stats: dict) -> dict:
    return {k: v for k, v in stats.items() if k not in TIMES}


def _same(a, b) -> None:
    assert a.image.dtype == b.image.dtype
    assert a.image.tobytes() == b.image.tobytes(), \
        f"{int(np.sum(a.image != b.image))} values differ, by up to {np.abs(a.image - b.image).max():.3g}"
    assert a.layers.keys() == b.layers.keys()
    for k in a.layers:
        assert a.layers[k].tobytes() == b.layers[k].tobytes(), f"layer {k!r} differs"
    assert json.dumps(_counts(a.stats), sort_keys=True, default=str) == \
        json.dumps(_counts(b.stats), sort_keys=True, default=str)


CASES = [
    # Sphere light, mirror and glass: fractions, ray-tree branches, the film's sub-pixel sums.
    ("pillars", "bt", 8, 96),
    # Sphere lights on diffuse walls: the penumbra samples and the corners regions share.
    ("room_soft", "bt", 8, 64),
    ("pillars", "bt", 1, 96),
    # The ray tracer: a pixel's samples and a point's K×K shadow rays.
    ("room_soft", "rt", 4, 64),
]


@pytest.mark.slow
@pytest.mark.parametrize("name,method,n,size", CASES)
def test_a_second_render_gives_the_same_bytes(load_scene, name, method, n, size):
    s = load_scene(name).with_resolution(size, size)
    if method == "bt":
        run = lambda: bt.render(s, bt.BTSettings(subdiv=n, light_subdiv=4), progress=False)  # noqa: E731
    else:
        run = lambda: raytracer.render(s, raytracer.RTSettings(subdiv=n, light_samples=4), progress=False)  # noqa: E731
    _same(run(), run())


def test_two_processes_write_the_same_image(tmp_path, scenes_dir):
    outs = []
    for k in range(2):
        out = tmp_path / f"r{k}.exr"
        r = subprocess.run([sys.executable, "-m", "beamtracer.cli", "render", str(scenes_dir / "pillars.json"),
                            "--method", "bt", "--subdiv", "4", "--width", "96", "--height", "96",
                            "--no-progress", "-o", str(out)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        outs.append(out)
    (rgb_a, layers_a), (rgb_b, layers_b) = (film.read_exr(o) for o in outs)
    assert rgb_a.tobytes() == rgb_b.tobytes()
    assert layers_a.keys() == layers_b.keys()
    for k in layers_a:
        assert layers_a[k].tobytes() == layers_b[k].tobytes(), f"EXR layer {k!r} differs"
    sa, sb = (json.loads(o.with_suffix(".json").read_text()) for o in outs)
    assert json.dumps(_counts(sa), sort_keys=True) == json.dumps(_counts(sb), sort_keys=True)


def test_sub_pixel_blocks_do_not_change_the_bytes(load_scene, monkeypatch):
    """Leaves shaded in blocks of lanes (``develop.SUB_PIXEL_BLOCK``) give the image of one wavefront."""
    from beamtracer.bt import develop
    s = load_scene("cubes").with_resolution(48, 48)
    whole = bt.render(s, bt.BTSettings(subdiv=4), progress=False)
    monkeypatch.setattr(develop, "SUB_PIXEL_BLOCK", 1000)
    parts = bt.render(s, bt.BTSettings(subdiv=4), progress=False)
    assert whole.stats["rays"]["leaf_traversals"] > 3000      # several blocks
    _same(whole, parts)
