"""Benchmark: our renderers against Mitsuba 3's stock ``direct`` integrator, error against time (DESIGN §7, §8).

What a user weighs is the time to reach an error, against what they would
otherwise run: Mitsuba 3 on Embree. On ``cubes``, ``town`` and a scene of
20,000 small cubes (``crowd_20000``, :func:`crowd`), at 1024² (``--width``), grid 70:

- **ours**: rt and bt at 1×1, 2×2, 4×4 and 8×8 (``subdiv``), on every
  accelerator the renderer's settings offer: ``accel="embree"`` and ``"grid"``
  when ``RTSettings`` / ``BTSettings`` have an ``accel`` field, else the grid
  (no field to set);
- **Mitsuba**: stock ``direct`` (:mod:`reference.stock`: same geometry, lights
  and camera, lights hidden) at regular 8×8 (the sub-pixel centres, as rt 8×8)
  and stratified with jitter at 4, 16, 64 and 256 spp.

**Time**: one process, warm (a render of each first), every renderer of a
scene interleaved, the median of ``--repeats`` render phases
(:func:`experiments.timing.interleaved`; our grid build and Mitsuba's scene
load apart). Beside it, the wall time of a fresh ``beamtracer render``
process per scene at 256² (rt and bt at 1×1 and 8×8) and the warm render time
of the same image in this process. Each command runs twice and the second is
the one measured: the first fills Dr.Jit's kernel cache (``~/.drjit``), which a
user's machine holds after its first render (on an empty cache the first
``bt 8×8`` process of ``cubes`` paid 1.7 s of compilation); its ``render_s`` is
kept as ``first_render_s``.

First contact is measured apart: ``bench_kernels`` (:mod:`experiments.bench.kernels`) renders on
an empty kernel cache (a fresh machine), at a resolution never rendered, a scene never rendered
and warm, beside Mitsuba plain and inside ``dr.freeze``; ``interleaved_ratios``
(:mod:`experiments.bench.interleaved_ratios`) times the warm ratios against the faster of plain
and frozen Mitsuba. Both are in the REPORT.

**Error**: against the Mitsuba ground truth (:func:`experiments.harness.ground_truth`,
cached in ``results/references/``): PSNR and mean CIEDE2000
(:mod:`experiments.metrics`). Stock ``direct`` has no ambient term (and a black
background), so its image is not our model's: a Mitsuba point's *error* is that
of the project's reference integrator (:mod:`reference.render`, modes ``ss8x8``
and ``stochastic``) with the same sampler, spp and seed, hence the same camera
samples; its *time* is stock ``direct``'s.

**Equal error** (:func:`equal_error_time`): the time Mitsuba's stratified curve
needs for bt 8×8's error, interpolated linearly in log time against log error
(MSE = 10^(−PSNR/10) of the sRGB images, or ΔE00) between the two spp points
that bracket it, extrapolated from the end segment (and flagged) outside them.
The ratio is bt 8×8's time over that time.

**Targets** (1024², warm; :data:`TARGETS`): bt 8×8 / Mitsuba regular 8×8 at
most 0.5 on ``cubes`` and ``town`` and 1.0 on the 20,000-cube scene, at an
error no higher than Mitsuba's; at equal error at most 0.5× Mitsuba's time on
``cubes`` and ``town``; bt 1×1 / rt 1×1 at most 1.2 and bt 8×8 / rt 8×8 at most
0.3 on the same accelerator; a fresh process's ``render_s`` within 0.5 s of a
warm render of the same image.

Writes ``results/bench_vs_mitsuba/``, or, for a run at another width, number of
repeats or set of scenes, ``results/bench_vs_mitsuba_<W>px[_r<R>][_<scenes>]/``
(:func:`out_dir`: a reduced run is never taken for the benchmark), or
``results/quick/bench_vs_mitsuba/`` for ``--quick``: ``bench_vs_mitsuba.csv`` and
``.json`` (one row per scene and renderer), ``fresh.csv`` and ``.json`` (the
fresh processes), ``summary.json`` (the ratios and the targets per scene),
``bench_vs_mitsuba.png`` (error against time, log-log, a column per scene) and
``meta.json``.

Not part of ``beamtracer reproduce`` by default (hours at 1024² on two cores):
``python -m experiments.bench.vs_mitsuba [--scenes NAME ...] [--width W]
[--repeats R] [--quick]`` (:func:`experiments.harness.bench_command`) or
``beamtracer reproduce bench_vs_mitsuba``.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from beamtracer import scene as scene_mod
from beamtracer.errors import BeamtracerError
from beamtracer.paths import ROOT, result_dir, scene_file
from beamtracer.scene import Scene
from reference.stock import CAVEAT

from .. import harness, metrics
from ..tables import write_rows
from ..timing import interleaved

NAME = "bench_vs_mitsuba"
TITLE = "Against Mitsuba 3: error against time"
SCENES = ("cubes", "town", "crowd_20000")
SUBDIVS = (1, 2, 4, 8)
#: Mitsuba's regular N×N (stock direct at the sub-pixel centres, as rt N×N).
REGULAR = 8
#: Mitsuba's stratified (jittered) curve.
STRATIFIED_SPP = (4, 16, 64, 256)
GRID = 70
WIDTH = 1024
REPEATS = 3
FRESH_WIDTH = 256
#: The fresh processes: (method, subdiv).
FRESH = (("rt", 1), ("bt", 1), ("rt", 8), ("bt", 8))
#: The sampler seed of every Mitsuba render (:data:`experiments.harness.MITSUBA_SEED`: not a
#: ground-truth pass's).
SEED = harness.MITSUBA_SEED
#: The accelerators of our renderers when their settings have an ``accel`` field.
ACCELS = ("embree", "grid")
#: The targets (see the module's docstring); ``bt8_over_mitsuba8`` by scene, ``crowd`` for any
#: ``crowd_<N>``.
TARGETS = {"bt8_over_mitsuba8": {"cubes": 0.5, "town": 0.5, "crowd": 1.0}, "equal_error": 0.5,
           "bt1_over_rt1": 1.2, "bt8_over_rt8": 0.3, "fresh_minus_warm_s": 0.5}
_CROWD = re.compile(r"crowd_([1-9][0-9]*)")
#: The sphere-light scenes of Images 2 and 4, run apart (``--scenes room_soft pillars --width 512``:
#: their analytic references are cached at 512²) and reported apart: bt 8×8 against stock ``direct``
#: with the sphere light (stratified) at equal error, at most :data:`SPHERE_TARGET` × its time.
SPHERE_SCENES = ("room_soft", "pillars")
SPHERE_TARGET = 0.1
SPHERE_COMMAND = "python -m experiments.bench.vs_mitsuba --scenes room_soft pillars --width 512"


# ----------------------------------------------------------------------------
#  Scenes
# ----------------------------------------------------------------------------

def check_scene(name: str) -> str | None:
    """None when ``name`` is a scene of ``scenes/``, ``crowd_<count>`` or a scene file (our JSON, a
    Mitsuba XML); else why not (one line)."""
    if _CROWD.fullmatch(name) or scene_file(name).exists() or \
            (Path(name).suffix.lower() in (".json", ".xml") and Path(name).is_file()):
        return None
    return f"unknown scene {name!r} (a scene of scenes/, crowd_<count>, or a .json or Mitsuba .xml file)"


def load_scene(name: str, width: int) -> Scene:
    """Scene ``name`` at ``width`` pixels wide: from ``scenes/``, or :func:`crowd` for ``crowd_<count>``."""
    m = _CROWD.fullmatch(name)
    return crowd(int(m.group(1)), width) if m else harness.load(name, width)


#: A box's faces over its corners ``(x, y, z)`` in ``{−1, 1}³`` (``z`` fastest), counter-clockwise
#: from outside.
BOX_FACES = ((0, 1, 3, 2), (0, 2, 6, 4), (0, 4, 5, 1), (1, 5, 7, 3), (2, 3, 7, 6), (4, 6, 7, 5))


def crowd(count: int, width: int, seed: int | None = None) -> Scene:
    """``count`` small cubes standing on a floor, seeded: the catalog's ``crowd`` scene when the
    catalog has one, else :func:`lattice_of_cubes` (the same layout)."""
    from beamtracer import catalog
    seed = catalog.DEFAULT_SEED if seed is None else seed
    make = getattr(catalog, "crowd", None)
    if make is not None:
        return make(seed=seed, count=count, width=width, height=width)
    return lattice_of_cubes(count, seed, width)


def lattice_of_cubes(count: int, seed: int, width: int) -> Scene:
    """``count`` cubes on a floor, one per cell of a square lattice of 1 m cells (row by row).

    Each cube has a random edge (0.25 to 0.6 m), a random turn about the vertical
    and a random offset that keeps it inside its cell, so no two overlap; two
    point lights and the camera scale with the lattice. Deterministic from
    ``seed``; named ``crowd_<count>``.
    """
    from beamtracer import polyhedra as ph
    from beamtracer.scene import Camera, Light, Material, Object
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(count))        # cells per row
    rows = math.ceil(count / side)
    palette = [(0.75, 0.25, 0.2), (0.25, 0.6, 0.3), (0.25, 0.35, 0.75), (0.8, 0.7, 0.3)]
    materials = (Material("floor", "diffuse", albedo=(0.6, 0.6, 0.6)),
                 *(Material(f"cube{k}", "diffuse", albedo=c) for k, c in enumerate(palette)))
    edge = rng.uniform(0.25, 0.6, count)
    turn = rng.uniform(0.0, np.pi / 2, count)
    room = 0.48 - edge / np.sqrt(2)           # the turned cube's bounding circle stays in its cell
    offset = rng.uniform(-1.0, 1.0, (count, 2)) * room[:, None]
    material = 1 + rng.integers(len(palette), size=count)
    cell = np.arange(count)
    cx = cell % side + 0.5 + offset[:, 0]
    cz = cell // side + 0.5 + offset[:, 1]
    corner = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    local = corner[None] * (edge / 2)[:, None, None]                              # (count, 8, 3)
    c, s = np.cos(turn)[:, None], np.sin(turn)[:, None]
    verts = np.stack([cx[:, None] + c * local[..., 0] + s * local[..., 2],
                      local[..., 1] + (edge / 2)[:, None],
                      cz[:, None] - s * local[..., 0] + c * local[..., 2]], axis=-1)
    objects = [Object(ph.box([-0.5, -0.2, -0.5], [side + 0.5, 0.0, rows + 0.5]), 0)]
    objects += [Object(ph.Polyhedron.from_faces(v, BOX_FACES), int(m)) for v, m in zip(verts, material)]
    M = max(side, rows)
    lights = (Light("point", (-0.3 * M, 1.4 * M, -0.4 * M), (3.0 * M * M,) * 3),
              Light("point", (1.2 * M, 0.9 * M, 0.2 * M), (1.2 * M * M, 1.15 * M * M, 1.1 * M * M)))
    cam = Camera((side / 2, 0.75 * M, -0.45 * M), (side / 2, 0.0, 0.42 * rows), (0.0, 1.0, 0.0), 50.0,
                 width, width)
    return Scene(f"crowd_{count}", cam, materials, lights, tuple(objects), (0.03, 0.03, 0.03), (0.05, 0.05, 0.08))


# ----------------------------------------------------------------------------
#  Specs
# ----------------------------------------------------------------------------

def accels(method: str) -> tuple[str | None, ...]:
    """What ``method``'s settings offer: :data:`ACCELS` with an ``accel`` field, else ``(None,)``
    (the grid, nothing to set)."""
    return ACCELS if "accel" in harness.settings_fields(method) else (None,)


def ours_label(method: str, n: int, accel: str | None) -> str:
    return f"{method} {n}x{n}, {accel or 'grid'}"


def mitsuba_label(sampler: str, spp: int) -> str:
    return f"Mitsuba direct regular {math.isqrt(spp)}x{math.isqrt(spp)}" if sampler == "regular" else \
        f"Mitsuba direct stratified {spp} spp"


def ours_specs() -> list[dict]:
    """rt and bt at every subdivision of :data:`SUBDIVS` on each accelerator (:func:`accels`)."""
    return [harness.spec(ours_label(m, n, a), m, grid=GRID, subdiv=n, **({"accel": a} if a else {}))
            for m in ("rt", "bt") for a in accels(m) for n in SUBDIVS]


def mitsuba_specs() -> list[dict]:
    """Stock ``direct`` at regular :data:`REGULAR`² and stratified at :data:`STRATIFIED_SPP`."""
    return [harness.spec(mitsuba_label("regular", REGULAR * REGULAR), "direct", spp=REGULAR * REGULAR,
                         sampler="regular", seed=SEED)] + \
        [harness.spec(mitsuba_label("stratified", k), "direct", spp=k, sampler="stratified", seed=SEED)
         for k in STRATIFIED_SPP]


def reference_spec(sp: dict) -> dict:
    """The reference-integrator render with the same sampler, spp and seed as stock ``direct``'s
    spec ``sp``: its error stands for the Mitsuba point's."""
    st = sp["settings"]
    mode = "ss8x8" if st["sampler"] == "regular" else "stochastic"
    return harness.spec(f"reference integrator (ours, Python), {mode} {st['spp']} spp", "mitsuba", mode=mode,
                        spp=st["spp"], seed=st["seed"])


# ----------------------------------------------------------------------------
#  Equal error
# ----------------------------------------------------------------------------

def mse_from_psnr(psnr: float) -> float:
    """The mean squared error of a PSNR with ``data_range=1`` (:func:`experiments.metrics.psnr`)."""
    return 10.0 ** (-psnr / 10.0)


def equal_error_time(points: list[tuple[float, float]], error: float) -> dict:
    """The time at which a curve of (time, error) points reaches ``error``.

    Linear in (log error, log time) between the first two consecutive points
    (in the order given: increasing spp) whose errors bracket ``error``; outside
    every point's error, extrapolated from the end segment on that side (the
    last for a lower error, the first for a higher one). An end segment whose
    error does not fall as time grows gives no time.

    Args:
        points: (time, error) in order of spp; times and errors positive.
        error: the error to reach (positive), e.g. bt 8×8's MSE.

    Returns:
        ``{"time_s": seconds or None, "extrapolated": bool}``.
    """
    if len(points) < 2:
        raise ValueError("equal_error_time needs at least two points")
    if not error > 0:                          # an exact image (PSNR ∞): no time on the curve
        return {"time_s": None, "extrapolated": False}
    t, e = np.log(np.array(points, dtype=np.float64)).T
    x = math.log(error)
    for k in range(len(points) - 1):
        if min(e[k], e[k + 1]) <= x <= max(e[k], e[k + 1]):
            if e[k] == e[k + 1]:
                return {"time_s": float(math.exp(t[k])), "extrapolated": False}
            w = (x - e[k]) / (e[k + 1] - e[k])
            return {"time_s": float(math.exp(t[k] + w * (t[k + 1] - t[k]))), "extrapolated": False}
    k = len(points) - 2 if x < e.min() else 0
    if not (e[k + 1] < e[k] and t[k + 1] > t[k]):
        return {"time_s": None, "extrapolated": True}
    w = (x - e[k]) / (e[k + 1] - e[k])
    return {"time_s": float(math.exp(t[k] + w * (t[k + 1] - t[k]))), "extrapolated": True}


# ----------------------------------------------------------------------------
#  Measuring
# ----------------------------------------------------------------------------

def bench_scene(s: Scene, repeats: int, quick: bool, force: bool, truth: np.ndarray | None = None,
                analytic: np.ndarray | None = None) -> list[dict]:
    """One row per renderer of :func:`ours_specs` and :func:`mitsuba_specs` on ``s``: median warm
    render time (all interleaved), error against the ground truth (or against ``truth``, an image
    of ``s``: the analytic reference, :mod:`experiments.bench.analytic`) and, with ``analytic``
    (the analytic reference's image), against it beside (:func:`errors`: ``psnr_vs_analytic``, ...)."""
    from beamtracer import grid as grid_mod
    truth = harness.ground_truth(s, quick, force).image if truth is None else truth
    t0 = time.perf_counter()
    g = grid_mod.build(s, GRID)
    build_s = time.perf_counter() - t0
    specs = ours_specs() + mitsuba_specs()
    fns = {sp["label"]: harness.warm_renderer(s, sp, grid=g) for sp in specs}
    med, last, times = interleaved(fns, repeats, seconds=lambda r: r.render_s)
    rows = []
    for sp in specs:
        r, st = last[sp["label"]], sp["settings"]
        row = {"scene": s.name, "width": s.camera.width, "height": s.camera.height, "label": sp["label"],
               "renderer": sp["method"] if sp["method"] != "direct" else "mitsuba"}
        if sp["method"] == "direct":
            ref = harness.render(s, reference_spec(sp), cache=True, force=force)
            image = ref.image
            row.update(accel="embree (Mitsuba)", sampler=st["sampler"], subdiv=None, spp=st["spp"],
                       load_s=round(r.stats["load_s"], 4), camera_rays_per_pixel=st["spp"],
                       error_from="reference integrator (ours, Python), same sampler, spp and seed",
                       reference_integrator_s=round(ref.render_s, 4))
        else:
            image = r.image
            row.update(accel=st.get("accel", "grid"), sampler="regular", subdiv=st["subdiv"],
                       spp=st["subdiv"] ** 2, load_s=round(build_s, 4),
                       camera_rays_per_pixel=round(float(r.stats["rays_per_pixel"]), 4),
                       error_from="this render", reference_integrator_s=None)
        row.update(time_s=round(med[sp["label"]], 4), times_s=[round(x, 4) for x in times[sp["label"]]],
                   **errors(image, truth))
        if analytic is not None:
            row.update(errors(image, analytic, harness.VS_ANALYTIC))
        rows.append(row)
        print(f"  {s.name:12s} {sp['label']:36s} {row['time_s']:9.3f} s  PSNR {row['psnr']:6.2f} dB  "
              f"ΔE00 {row['ciede2000']:.4f}" + (f"  (analytic: PSNR {row['psnr' + harness.VS_ANALYTIC]:6.2f} dB)"
                                                if analytic is not None else ""), flush=True)
    return rows


def errors(image: np.ndarray, truth: np.ndarray, suffix: str = "") -> dict:
    """PSNR, MSE (:func:`mse_from_psnr`), mean ΔE00 and linear RMSE of ``image`` against ``truth``,
    each named with ``suffix`` (``""``: the ground truth; ``_vs_analytic``: the analytic reference)."""
    psnr = metrics.psnr(image, truth)
    return {"psnr" + suffix: round(psnr, 4), "mse" + suffix: mse_from_psnr(psnr),
            "ciede2000" + suffix: round(metrics.ciede2000(image, truth), 5),
            "rmse" + suffix: float(f"{metrics.rmse(image, truth):.6g}")}


#: Why the analytic reference is not computed for ``crowd_<N>`` (:func:`analytic_truth`).
CROWD_ANALYTIC = ("not computed for crowd_<N>: every cube shadows the one floor face, and the analytic "
                  "reference of crowd_2000 at 32² took 98 s and 6 GB on this machine (crowd_20000 at 1024² is "
                  "out of its reach)")


def analytic_truth(s: Scene, quick: bool, force: bool):
    """The analytic reference of ``s`` (:func:`experiments.harness.analytic_truth`) and its record
    (:func:`experiments.harness.analytic_record`, the ground truth's own errors against it among
    them), or None and a record saying why not (not covered; :data:`CROWD_ANALYTIC`)."""
    if _CROWD.fullmatch(s.name):
        return None, {"covered": False, "why": CROWD_ANALYTIC}
    a = harness.analytic_truth(s, quick, force)
    return a, harness.analytic_record(s, a, harness.ground_truth(s, quick, force) if a is not None else None)


def fresh_processes(name: str, s: Scene, width: int, repeats: int, workdir: Path) -> list[dict]:
    """Wall time and ``render_s`` of a fresh ``beamtracer render`` per :data:`FRESH` at ``width``²,
    beside the median warm ``render_s`` of the same image in this process (interleaved)."""
    from beamtracer import grid as grid_mod
    s = s.with_width(width)
    W, H = s.camera.width, s.camera.height
    path = scene_file(name)
    if not path.exists():                     # a generated scene: the process reads it from a file
        path = workdir / f"{name}.json"
        scene_mod.save(s, path)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    rows = []
    for m, n in FRESH:
        out = workdir / f"{name}_{m}{n}.exr"
        cmd = [sys.executable, "-m", "beamtracer", "render", str(path), "--method", m, "--subdiv", str(n),
               "--grid", str(GRID), "--width", str(W), "--height", str(H), "--no-progress", "-o", str(out)]
        runs = []
        for _ in range(2):      # the first fills the kernel cache; the second is measured
            t0 = time.perf_counter()
            p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            wall = time.perf_counter() - t0
            if p.returncode != 0:
                tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
                raise BeamtracerError(f"fresh process `beamtracer render {path.name} --method {m} --subdiv {n}` "
                                      f"exited {p.returncode}: {tail}")
            runs.append((wall, json.loads(out.with_suffix(".json").read_text())))
        (_, first), (wall, st) = runs
        rows.append({"scene": name, "width": W, "height": H, "method": m, "subdiv": n,
                     "accel": st["settings"].get("accel", "grid"), "wall_s": round(wall, 3),
                     "render_s": round(st["render_s"], 4), "build_s": round(st["build_s"], 4),
                     "first_render_s": round(first["render_s"], 4)})
    g = grid_mod.build(s, GRID)
    specs = {(r["method"], r["subdiv"]): harness.spec(f"{r['method']} {r['subdiv']}x{r['subdiv']}", r["method"],
                                                      grid=GRID, subdiv=r["subdiv"],
                                                      **({"accel": r["accel"]} if "accel" in
                                                         harness.settings_fields(r["method"]) else {}))
             for r in rows}
    med, _, _ = interleaved({k: harness.warm_renderer(s, sp, grid=g) for k, sp in specs.items()}, repeats,
                            seconds=lambda r: r.render_s)
    for r in rows:
        r["warm_render_s"] = round(med[(r["method"], r["subdiv"])], 4)
        r["fresh_minus_warm_s"] = round(r["render_s"] - r["warm_render_s"], 4)
        print(f"  {name:12s} fresh {r['method']} {r['subdiv']}x{r['subdiv']} {W}²: wall {r['wall_s']:.2f} s, "
              f"render {r['render_s']:.3f} s (warm {r['warm_render_s']:.3f} s)", flush=True)
    return rows


# ----------------------------------------------------------------------------
#  Summary
# ----------------------------------------------------------------------------

def scene_target(name: str) -> float | None:
    """The target of bt 8×8 / Mitsuba regular 8×8 on scene ``name`` (None: none set)."""
    return TARGETS["bt8_over_mitsuba8"].get("crowd" if _CROWD.fullmatch(name) else name)


def summarise(rows: list[dict], fresh: list[dict]) -> dict:
    """Per scene and accelerator: bt 8×8 against Mitsuba regular 8×8, the equal-error times and
    ratios, bt/rt at 1×1 and 8×8; per scene the fresh processes' excess over a warm render."""
    out = {}
    for name in dict.fromkeys(r["scene"] for r in rows):
        by = {r["label"]: r for r in rows if r["scene"] == name}
        m8 = by[mitsuba_label("regular", REGULAR * REGULAR)]
        curve = [by[mitsuba_label("stratified", k)] for k in STRATIFIED_SPP]
        per = {}
        for a in dict.fromkeys(r["accel"] for r in rows if r["scene"] == name and r["renderer"] != "mitsuba"):
            bt8, rt8 = by[ours_label("bt", 8, a)], by[ours_label("rt", 8, a)]
            bt1, rt1 = by[ours_label("bt", 1, a)], by[ours_label("rt", 1, a)]
            eq = {}
            for key in ("mse", "ciede2000"):
                e = equal_error_time([(r["time_s"], r[key]) for r in curve], bt8[key])
                e["ratio"] = bt8["time_s"] / e["time_s"] if e["time_s"] else None
                eq[key] = e
            per[a] = {"bt8_s": bt8["time_s"], "rt8_s": rt8["time_s"], "bt1_s": bt1["time_s"], "rt1_s": rt1["time_s"],
                      "mitsuba8_s": m8["time_s"], "bt8_over_mitsuba8": bt8["time_s"] / m8["time_s"],
                      "bt8_psnr": bt8["psnr"], "mitsuba8_psnr": m8["psnr"],
                      "bt8_ciede2000": bt8["ciede2000"], "mitsuba8_ciede2000": m8["ciede2000"],
                      "error_no_higher": bool(bt8["psnr"] >= m8["psnr"] and bt8["ciede2000"] <= m8["ciede2000"]),
                      "equal_error": eq, "bt1_over_rt1": bt1["time_s"] / rt1["time_s"],
                      "bt8_over_rt8": bt8["time_s"] / rt8["time_s"], **_vs_analytic(bt8, m8, curve)}
        fr = [r for r in fresh if r["scene"] == name]
        out[name] = {"accels": per, "target_bt8_over_mitsuba8": scene_target(name),
                     "fresh_max_minus_warm_s": max((r["fresh_minus_warm_s"] for r in fr), default=None)}
    return out


def _vs_analytic(bt8: dict, m8: dict, curve: list[dict]) -> dict:
    """bt 8×8 and Mitsuba regular 8×8 against the analytic reference and the equal-error time (MSE)
    against it, named ``<field>_vs_analytic``; {} where the rows have no errors against it."""
    va = harness.VS_ANALYTIC
    if any(r.get("psnr" + va) is None for r in (bt8, m8, *curve)):
        return {}
    e = equal_error_time([(r["time_s"], r["mse" + va]) for r in curve], bt8["mse" + va])
    e["ratio"] = bt8["time_s"] / e["time_s"] if e["time_s"] else None
    return {"bt8_psnr" + va: bt8["psnr" + va], "mitsuba8_psnr" + va: m8["psnr" + va],
            "bt8_ciede2000" + va: bt8["ciede2000" + va], "mitsuba8_ciede2000" + va: m8["ciede2000" + va],
            "error_no_higher" + va: bool(bt8["psnr" + va] >= m8["psnr" + va]
                                         and bt8["ciede2000" + va] <= m8["ciede2000" + va]),
            "equal_error" + va: {"mse": e}}


# ----------------------------------------------------------------------------
#  Plot
# ----------------------------------------------------------------------------

def plot(rows: list[dict], summary: dict, path: Path, against: str = "the ground truth") -> Path:
    """Error (against ``against``) against time, log-log: MSE (top) and mean ΔE00 (bottom), a
    column per scene."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scenes = list(summary)
    fig, axs = plt.subplots(2, len(scenes), figsize=(5.2 * len(scenes), 8.0), dpi=100, squeeze=False)
    colour = {"rt": "tab:blue", "bt": "tab:red"}
    for j, name in enumerate(scenes):
        sr = [r for r in rows if r["scene"] == name]
        for i, (key, ylabel) in enumerate((("mse", "MSE of the sRGB image, 10^(−PSNR/10)"),
                                           ("ciede2000", "mean CIEDE2000"))):
            ax = axs[i, j]
            for m in ("rt", "bt"):
                for a in dict.fromkeys(r["accel"] for r in sr if r["renderer"] == m):
                    pts = sorted((r["subdiv"], r["time_s"], r[key]) for r in sr if r["renderer"] == m and r["accel"] == a)
                    ax.plot([p[1] for p in pts], [p[2] for p in pts], color=colour[m], marker="o" if m == "rt" else "s",
                            ls="-" if a != "grid" else "--", label=f"{m} 1x1…8x8, {a}")
                    for n, t, e in pts:
                        ax.annotate(f"{n}x{n}", (t, e), fontsize=6, xytext=(3, 3), textcoords="offset points")
            curve = sorted((r["spp"], r["time_s"], r[key]) for r in sr
                           if r["renderer"] == "mitsuba" and r["sampler"] == "stratified")
            ax.plot([p[1] for p in curve], [p[2] for p in curve], color="grey", marker="^",
                    label=f"Mitsuba stock direct, stratified {curve[0][0]}…{curve[-1][0]} spp")
            for k, t, e in curve:
                ax.annotate(f"{k}", (t, e), fontsize=6, color="grey", xytext=(3, -8), textcoords="offset points")
            reg = next(r for r in sr if r["renderer"] == "mitsuba" and r["sampler"] == "regular")
            ax.plot([reg["time_s"]], [reg[key]], color="k", marker="*", ms=10, ls="none",
                    label=f"Mitsuba stock direct, regular {REGULAR}x{REGULAR}")
            for a, v in summary[name]["accels"].items():
                eq = v["equal_error"][key]
                bt8 = next(r for r in sr if r["renderer"] == "bt" and r["subdiv"] == 8 and r["accel"] == a)
                if eq["time_s"]:
                    ax.plot([bt8["time_s"], eq["time_s"]], [bt8[key]] * 2, color="tab:red", ls=":", lw=1)
                    ax.annotate(f"equal error: bt 8x8 / Mitsuba {eq['ratio']:.2f}"
                                + (" (extrapolated)" if eq["extrapolated"] else ""),
                                (eq["time_s"], bt8[key]), fontsize=7, color="tab:red", xytext=(0, -4),
                                textcoords="offset points", va="top")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("render time [s] (warm, median, interleaved)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{name}, {sr[0]['width']}x{sr[0]['height']}", fontsize=9)
            ax.grid(alpha=0.3, which="both")
    import textwrap
    fig.suptitle(textwrap.fill(f"Error against {against}, against time. Mitsuba: stock direct's time "
                               f"(stock direct: {CAVEAT}), the error of the reference integrator (ours) with the "
                               "same sampler, spp and seed", 80 * len(scenes)), fontsize=8)
    handles, labels = axs[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=7)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return harness.save_plot(fig, path)


# ----------------------------------------------------------------------------
#  Main
# ----------------------------------------------------------------------------

def out_dir(quick: bool, width: int, repeats: int, scenes: tuple[str, ...]) -> Path:
    """``results/bench_vs_mitsuba/`` for the benchmark as specified; a name that says the size,
    repeats and scenes of any other run (``results/quick/...`` for ``--quick``)."""
    if quick:
        return result_dir(NAME, quick=True)
    if (width, repeats, tuple(scenes)) == (WIDTH, REPEATS, SCENES):
        return result_dir(NAME)
    tag = f"{width}px" + (f"_r{repeats}" if repeats != REPEATS else "") + \
        ("_" + "+".join(scenes) if tuple(scenes) != SCENES else "")
    return result_dir(f"{NAME}_{tag}")


def main(quick: bool = False, force: bool = False, width: int | None = None, repeats: int | None = None,
         scenes: tuple[str, ...] | None = None) -> dict:
    width = width or (64 if quick else WIDTH)
    repeats = repeats or (1 if quick else REPEATS)
    scenes = tuple(scenes or (("cubes",) if quick else SCENES))
    fresh_width = min(FRESH_WIDTH, width)
    out = out_dir(quick, width, repeats, scenes)
    rows, fresh = [], []
    with tempfile.TemporaryDirectory(prefix="bench_vs_mitsuba.") as tmp:
        analytic = {}
        for name in scenes:
            s = load_scene(name, width)
            a, analytic[name] = analytic_truth(s, quick, force)
            rows += bench_scene(s, repeats, quick, force, analytic=a.image if a is not None else None)
            fresh += fresh_processes(name, s, fresh_width, repeats, Path(tmp))
    summary = summarise(rows, fresh)
    settings = {"scenes": list(scenes), "width": width, "repeats": repeats, "grid": GRID, "subdivs": list(SUBDIVS),
                "accels": {m: [a or "grid" for a in accels(m)] for m in ("rt", "bt")},
                "mitsuba": {"integrator": "stock direct (reference.stock)", "caveat": CAVEAT,
                            "regular": REGULAR, "stratified_spp": list(STRATIFIED_SPP), "seed": SEED},
                "error": "PSNR, mean CIEDE2000, RMSE against the Mitsuba ground truth and (_vs_analytic) against "
                         "the analytic reference where it covers the scene (DESIGN §7.1; the ground truth's own in "
                         "summary.json's analytic); Mitsuba points: the reference integrator (ours, Python) with the "
                         "same sampler, spp and seed",
                "timing": "one process, warm-up of each, all renderers of a scene interleaved, median render_s",
                "fresh": {"width": fresh_width, "runs": [f"{m} {n}x{n}" for m, n in FRESH]},
                "full_benchmark": (width, repeats, scenes) == (WIDTH, REPEATS, SCENES) and not quick,
                "quick": quick, "targets": TARGETS}
    write_rows(out, "fresh", fresh, settings)
    write_rows(out, NAME, rows, settings)
    harness.write_json(out / "summary.json", {"ours": summary, "settings": settings, "rows": rows, "fresh": fresh,
                                              "analytic": analytic})
    plot(rows, summary, out / f"{NAME}.png")
    for name, v in summary.items():
        for a, x in v["accels"].items():
            print(f"  {name} ({a}): bt 8x8 / Mitsuba regular 8x8 {x['bt8_over_mitsuba8']:.2f}, equal error (MSE) "
                  f"{harness.fmt(x['equal_error']['mse']['ratio'])}, bt/rt 1x1 {x['bt1_over_rt1']:.2f}, "
                  f"8x8 {x['bt8_over_rt8']:.2f}")
    print(f"  wrote {out}")
    return summary


# ----------------------------------------------------------------------------
#  Report
# ----------------------------------------------------------------------------

def results_folder(results: Path) -> tuple[Path, bool]:
    """The folder the report reads: the benchmark's, else the widest reduced run's (and whether
    it is reduced); :class:`experiments.harness.NotRun` when there is neither."""
    if (results / NAME / "summary.json").exists():
        return results / NAME, False
    reduced = [p for p in _runs(results) if not _sphere_run(p)]
    if not reduced:
        raise harness.NotRun(NAME)
    return max(reduced, key=_width), True


def _runs(results: Path) -> list[Path]:
    return sorted(p.parent for p in results.glob(f"{NAME}_*/summary.json"))


def _settings(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())["settings"]


def _width(folder: Path) -> int:
    return _settings(folder)["width"]


def _sphere_run(folder: Path) -> bool:
    """Whether a run's scenes are all sphere-light scenes (:data:`SPHERE_SCENES`)."""
    return set(_settings(folder)["scenes"]) <= set(SPHERE_SCENES)


def sphere_lines(results: Path) -> list[str]:
    """The widest run of the sphere-light scenes: bt 8×8 against Mitsuba's stratified stock ``direct``
    at equal error, against the ground truth and the analytic reference, beside the target."""
    runs = [p for p in _runs(results) if _sphere_run(p)]
    head = (f"**Sphere lights (Images 2 and 4)**: bt 8×8 against Mitsuba's stock `direct` with the sphere light "
            f"(stratified, {', '.join(map(str, STRATIFIED_SPP))} spp) at equal error; target at most "
            f"{SPHERE_TARGET}× its time.")
    if not runs:
        return ["", head + f" Not run (`{SPHERE_COMMAND}`)."]
    folder = max(runs, key=_width)
    s = json.loads((folder / "summary.json").read_text())
    st, va, f = s["settings"], harness.VS_ANALYTIC, harness.fmt
    out = ["", head + f" {st['width']}², median of {st['repeats']} interleaved render phases "
           f"(`{SPHERE_COMMAND}`; `{folder.name}/`):", "",
           "| scene | accel | bt 8x8 [s] | PSNR bt 8x8 vs ground truth, analytic [dB] | Mitsuba at bt's error [s] | "
           "bt / it (target) | the same against the analytic reference |", "| --- |" + " --- |" * 6]
    sent = []
    for name, sc in s["ours"].items():
        for a, x in sc["accels"].items():
            eq, eqa = x["equal_error"]["mse"], x.get("equal_error" + va, {}).get("mse", {})
            ext = lambda e: " (extrapolated)" if e.get("extrapolated") else ""  # noqa: E731
            out.append(f"| {name} | {a} | {x['bt8_s']:.3f} | {x['bt8_psnr']:.2f}, {f(x.get('bt8_psnr' + va))} | "
                       f"{f(eq['time_s'], '.3f')}{ext(eq)} | {f(eq['ratio'])} (≤ {SPHERE_TARGET}) | "
                       f"{f(eqa.get('time_s'), '.3f')} s{ext(eqa)}, {f(eqa.get('ratio'))} |")
            if eq["ratio"] is not None:
                how = harness.verdict(round(eq["ratio"], 2), (0.0, SPHERE_TARGET), words=("", "meets", "misses"))
                sent.append(f"On `{name}` ({a}) Mitsuba's stratified sampling needs {eq['time_s']:.3f} s{ext(eq)} "
                            f"to reach bt 8×8's error: bt takes {eq['ratio']:.2f}× that ({how} the target of "
                            f"{SPHERE_TARGET}).")
    return out + ["", harness.sentences(*sent)]


def report(results: Path) -> list[str]:
    """The targets beside the measured ratios, per scene and accelerator, the fresh processes, the plot."""
    folder, reduced = results_folder(results)
    s = json.loads((folder / "summary.json").read_text())
    ours, st = s["ours"], s["settings"]
    f, v = harness.fmt, harness.verdict
    rel = folder.relative_to(results).as_posix()
    out = []
    if reduced or not st.get("full_benchmark", False):
        out += [f"**A reduced run ({st['width']}², {st['repeats']} repeat(s), scenes {', '.join(st['scenes'])}), "
                f"not the benchmark ({WIDTH}², {REPEATS} repeats, {', '.join(SCENES)}): its ratios do not test the "
                f"targets.**", ""]
    out += [f"{st['width']}², grid {st['grid']}, one process, every renderer of a scene interleaved after a warm-up, "
            f"median of {st['repeats']} render phases. Mitsuba: its stock `direct` integrator on the same geometry, "
            f"lights and sample positions ({CAVEAT}; one light sampled per camera sample), timed; its errors are "
            "those of the reference integrator (ours, Python) with the same sampler, spp and seed. Timings on a "
            "shared machine (2 cores).", "",
            "| scene | accel | bt 8x8 [s] | Mitsuba regular 8x8 [s] | bt / Mitsuba 8x8 (target) | PSNR bt, Mitsuba "
            "8x8 | ΔE00 bt, Mitsuba 8x8 | equal error (MSE): Mitsuba [s], bt / it (target) | bt/rt 1x1 (target) | "
            "bt/rt 8x8 (target) |", "| --- |" + " --- |" * 9]
    sent = []
    for name, sc in ours.items():
        for a, x in sc["accels"].items():
            eq = x["equal_error"]["mse"]
            ext = " (extrapolated)" if eq["extrapolated"] else ""
            out.append(f"| {name} | {a} | {x['bt8_s']:.3f} | {x['mitsuba8_s']:.3f} | {x['bt8_over_mitsuba8']:.2f} "
                       f"(≤ {f(sc['target_bt8_over_mitsuba8'], '')}) | {x['bt8_psnr']:.2f}, {x['mitsuba8_psnr']:.2f} | "
                       f"{x['bt8_ciede2000']:.3f}, {x['mitsuba8_ciede2000']:.3f} | {f(eq['time_s'], '.3f')}{ext}, "
                       f"{f(eq['ratio'])} (≤ {TARGETS['equal_error']}) | {x['bt1_over_rt1']:.2f} "
                       f"(≤ {TARGETS['bt1_over_rt1']}) | {x['bt8_over_rt8']:.2f} (≤ {TARGETS['bt8_over_rt8']}) |")
            target = sc["target_bt8_over_mitsuba8"]
            met = v(round(x["bt8_over_mitsuba8"], 2), (0.0, target), words=("", "meets", "misses"))  # as shown
            err = "at an error no higher than Mitsuba's" if x["error_no_higher"] else "but at a higher error than Mitsuba's"
            sent.append(f"On `{name}` ({a}) bt 8×8 takes {x['bt8_over_mitsuba8']:.2f}× the time of Mitsuba's "
                        f"regular 8×8, {err}" + (f": it {met} the target of {target}." if target else "."))
            if eq["ratio"] is not None:
                how = v(round(eq["ratio"], 2), (0.0, TARGETS["equal_error"]), words=("", "meets", "misses"))
                sent.append(f"To reach bt 8×8's error Mitsuba's stratified sampling needs {eq['time_s']:.3f} s"
                            f"{ext}: bt takes {eq['ratio']:.2f}× that ({how} the target of {TARGETS['equal_error']}).")
            r1, r8 = round(x["bt1_over_rt1"], 2), round(x["bt8_over_rt8"], 2)
            sent.append(f"Against our ray tracer on the same accelerator ({a}) bt/rt is {r1:.2f} at 1×1 and {r8:.2f} "
                        f"at 8×8 (targets {TARGETS['bt1_over_rt1']}: "
                        f"{v(r1, (0.0, TARGETS['bt1_over_rt1']), words=('', 'met', 'missed'))}; "
                        f"{TARGETS['bt8_over_rt8']}: {v(r8, (0.0, TARGETS['bt8_over_rt8']), words=('', 'met', 'missed'))}).")
    out += ["", harness.image_link(f"{rel}/{NAME}.png", "error against time"), "",
            "Every renderer (time: warm median; error: of the render itself, or for Mitsuba of the reference "
            "integrator with the same samples):", "",
            ] + renderer_table(s.get("rows", []))
    out += analytic_lines(s, sent)
    out.append("")
    fr = s.get("fresh") or []
    if fr:
        out += [f"Fresh `beamtracer render` processes at {fr[0]['width']}², beside a warm render of the same image in "
                f"one process (target: `render_s` within {TARGETS['fresh_minus_warm_s']} s of it). Each command ran "
                "twice; the second is shown, the first having filled Dr.Jit's kernel cache:", "",
                "| scene | render | accel | wall [s] | render_s fresh [s] | render_s warm [s] | fresh − warm [s] |",
                "| --- | --- | --- | --- | --- | --- | --- |"]
        out += [f"| {r['scene']} | {r['method']} {r['subdiv']}x{r['subdiv']} | {r['accel']} | {r['wall_s']:.2f} | "
                f"{r['render_s']:.3f} | {r['warm_render_s']:.3f} | {r['fresh_minus_warm_s']:.3f} |" for r in fr]
        worst = max(fr, key=lambda r: r["fresh_minus_warm_s"])
        how = v(round(worst["fresh_minus_warm_s"], 2), (-math.inf, TARGETS["fresh_minus_warm_s"]),
                words=("", "meets", "misses"))
        sent.append(f"A fresh process costs at most {worst['fresh_minus_warm_s']:.2f} s more render time than a warm "
                    f"one ({worst['scene']}, {worst['method']} {worst['subdiv']}x{worst['subdiv']}): it {how} the "
                    f"target of {TARGETS['fresh_minus_warm_s']} s.")
        out.append("")
    return out + [harness.sentences(*sent)] + sphere_lines(results)


def renderer_table(rows: list[dict]) -> list[str]:
    """The table of every renderer: time, rays, PSNR and ΔE00 against the ground truth and, where the
    rows have them, against the analytic reference."""
    va = harness.VS_ANALYTIC
    f, analytic = harness.fmt, any(r.get("psnr" + va) is not None for r in rows)
    extra = " PSNR vs analytic [dB] | ΔE00 vs analytic |" if analytic else ""
    out = [f"| scene | renderer | time [s] | camera rays/px | PSNR [dB] | ΔE00 |{extra}",
           "| --- | --- | --- | --- | --- | --- |" + " --- | --- |" * analytic]
    return out + [f"| {r['scene']} | {r['label']} | {r['time_s']:.3f} | {f(r.get('camera_rays_per_pixel'), '.2f')} | "
                  f"{r['psnr']:.2f} | {r['ciede2000']:.4f} |"
                  + (f" {f(r.get('psnr' + va))} | {f(r.get('ciede2000' + va), '.4f')} |" if analytic else "")
                  for r in rows]


def analytic_lines(s: dict, sent: list[str]) -> list[str]:
    """Per scene, the ground truth's own PSNR against the analytic reference (its noise floor) or why
    there is none, as a list of lines; into ``sent``, bt 8×8 against Mitsuba 8×8 against it and
    the equal-error ratio against it."""
    va, recs = harness.VS_ANALYTIC, s.get("analytic")
    if not recs:
        return ["", "No errors against the analytic reference in these results (written before the benchmark "
                "read it, DESIGN §7.1)."]
    parts = []
    for name, a in recs.items():
        if not a.get("covered"):
            parts.append(f"`{name}`: none ({a.get('why')})")
            continue
        parts.append(f"`{name}`: the ground truth at {harness.fmt(a.get('psnr' + va))} dB against it, the "
                     f"analytic reference exact in {100 * a['exact_share']:.1f} % of the pixels")
        for acc, x in s["ours"].get(name, {}).get("accels", {}).items():
            if "bt8_psnr" + va in x:
                eq = x["equal_error" + va]["mse"]
                sent.append(f"Against the analytic reference on `{name}` ({acc}) bt 8×8 is at {x['bt8_psnr' + va]:.2f} "
                            f"dB and Mitsuba regular 8×8 at {x['mitsuba8_psnr' + va]:.2f} dB"
                            + (f"; at equal error bt takes {eq['ratio']:.2f}× Mitsuba stratified's time"
                               + (" (extrapolated)" if eq["extrapolated"] else "") if eq["ratio"] is not None else "")
                            + ".")
    return ["", "Against the analytic reference (DESIGN §7.1): " + "; ".join(parts) + "."]


EXPERIMENT = harness.Experiment(
    NAME, main, TITLE, None, report, by_default=False,
    not_run="`python -m experiments.bench.vs_mitsuba` or `beamtracer reproduce bench_vs_mitsuba`; not part of "
            "`beamtracer reproduce` by default (hours at 1024²)")


if __name__ == "__main__":
    harness.bench_command(main, __doc__, scenes=check_scene)
