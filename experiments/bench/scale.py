"""Benchmark: how loading and rendering grow with the number of polyhedra (``crowd``).

The ``crowd`` scene (N small cubes on a floor, generated on demand, not
committed) at N = 2,000, 20,000 and 200,000 (``--counts``), ``--size``² pixels
(default 1024), grid ``--grid`` (default 70). For each N, each of these runs in
a process of its own, so that the peak resident memory measured (``VmHWM``
of that process, scene loading included) is its own:

- ``load``: ``scene.load`` of the file: JSON parsing and every validation
  (polyhedra, placement, overlaps); the median of :data:`LOAD_REPEATS` loads;
- ``grid``: ``grid.build`` of the loaded scene;
- ``rt 1x1``, ``rt 8x8``, ``bt 1x1``, ``bt 8x8``: the ray tracer and the beam
  tracer at ``--subdiv 1`` and ``8``, on a grid built once; the median render
  phase (``render_s``) of ``--repeats`` renders after a warm-up render;
  ``bt 8x8 every level`` is the paper's recursion, without the beam payoff
  (``bt/payoff.py``: levels whose tests would not pay go to the limit);
- ``mitsuba direct 8x8``: Mitsuba 3's stock ``direct`` integrator (one
  emitter sample, no BSDF sample) under the regular 8×8 sampler (``stratified``
  without jitter, 64 spp; ``reference.export``), the median of ``--repeats``
  ``mi.render`` calls after a warm-up; the export and ``mi.load_dict`` apart
  (``details.scene_s``).

Each row also has ``growth``: the exponent ``k`` of ``time ∝ N^k`` from the
previous count (1 is linear). Writes ``results/bench_scale/bench_scale.{csv,json}``,
``meta.json`` and ``bench_scale.png`` (time and peak memory against N);
measurements are kept in ``points/`` and reused unless ``--force``. Runs with
other counts or sizes go to ``results/quick/bench_scale/`` (not committed).

Targets: 200,000 polyhedra loaded and validated in ≤ 10 s, 20,000 in ≤ 2 s.

Run: ``python -m experiments.bench.scale [--counts 2000,20000,200000] [--size 1024]
[--grid 70] [--repeats 1] [--stages load,grid,...] [--force]``; small:
``--counts 200,2000 --size 256``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from beamtracer import memory
from beamtracer.common import atomic_write_text
from beamtracer.paths import ROOT, result_dir

from .. import harness
from ..tables import write_rows

NAME = "bench_scale"
COUNTS = (2000, 20000, 200000)
SIZE = 1024
STAGES = ("load", "grid", "rt 1x1", "rt 8x8", "bt 1x1", "bt 8x8", "bt 8x8 every level", "mitsuba direct 8x8")
#: Loads timed in the load stage's process (the median is reported): one load of 200,000 cubes
#: took 8.8 to 13.9 s on this machine as its neighbours came and went.
LOAD_REPEATS = 3


# ------------------------------------------------------------ one stage
def measure(stage: str, path: str, size: int, grid_res: int, repeats: int) -> dict:
    """Run one stage on one scene file (in this process) and time it."""
    import statistics

    from beamtracer import grid as grid_mod
    from beamtracer import scene

    t0, c0 = time.perf_counter(), time.process_time()
    s = scene.load(path)
    load = {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    if stage == "load":
        loads = [load["time_s"]]
        for _ in range(LOAD_REPEATS - 1):
            t0 = time.perf_counter()
            scene.load(path)
            loads.append(time.perf_counter() - t0)
        return {**load, "time_s": statistics.median(loads), "details": {"times_s": loads}}
    s = s.with_resolution(size, size)
    g = grid_mod.build(s, grid_res)
    if stage == "grid":
        return {"time_s": g.build_s, "details": {"load_s": load["time_s"], "grid": g.stats}}
    if stage.startswith(("rt", "bt")):
        import drjit as dr

        from beamtracer import bt
        from beamtracer import raytracer
        method, n = stage.split()[0], int(stage.split()[1].split("x")[0])
        if method == "rt":
            def render():
                return raytracer.render(s, raytracer.RTSettings(grid=grid_res, subdiv=n), progress=False, grid=g)
        else:
            # "every level": the paper's recursion, without the beam payoff (bt/payoff.py).
            payoff = not stage.endswith("every level")

            def render():
                return bt.render(s, bt.BTSettings(grid=grid_res, subdiv=n, beam_payoff=payoff), progress=False, grid=g)
        r = render()  # warm-up: kernels compiled and cached
        times = []
        for _ in range(repeats):
            dr.sync_thread()
            r = render()
            times.append(r.stats["render_s"])
        return {"time_s": statistics.median(times),
                "details": {"times_s": times, "load_s": load["time_s"], "build_s": g.build_s,
                            "rays": r.stats["rays"], "rays_per_pixel": r.stats["rays_per_pixel"],
                            "estimate_mb": r.stats["memory_estimate_mb"],
                            "render_peak_mb": r.stats["peak_rss_mb"], "render_start_mb": r.stats["start_rss_mb"]}}
    if stage == "mitsuba direct 8x8":
        import drjit as dr

        from reference import export
        mi = export.mitsuba()
        t0 = time.perf_counter()
        mscene = mi.load_dict(export.to_mitsuba_dict(s, spp=64, sampler="stratified", jitter=False))
        scene_s = time.perf_counter() - t0

        def render():
            img = mi.render(mscene, spp=64)
            dr.eval(img)
            dr.sync_thread()
        render()  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            render()
            times.append(time.perf_counter() - t0)
        return {"time_s": statistics.median(times),
                "details": {"times_s": times, "load_s": load["time_s"], "scene_s": scene_s,
                            "integrator": "direct (emitter_samples 1, bsdf_samples 0)",
                            "sampler": "stratified, jitter off, 64 spp"}}
    raise ValueError(f"unknown stage {stage!r}")


def _child(spec: str) -> None:
    """``--child``: one stage in this process; prints its result as one JSON line."""
    a = json.loads(spec)
    out = measure(a["stage"], a["path"], a["size"], a["grid"], a["repeats"])
    out["peak_rss_mb"] = memory.process_peak_kib()[0] / 1024
    print(json.dumps(out))


def run_stage(stage: str, path: Path, size: int, grid_res: int, repeats: int) -> dict:
    """:func:`measure` in a child process; its result and its peak memory."""
    spec = json.dumps({"stage": stage, "path": str(path), "size": size, "grid": grid_res, "repeats": repeats})
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "experiments.bench.scale", "--child", spec],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    if r.returncode != 0:
        raise RuntimeError(f"{stage} on {path.name} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------ the sweep
def _source_hash() -> str:
    """Hash of the package sources: a cached measurement is stale when they change."""
    h = hashlib.sha256()
    for d in ("beamtracer", "reference"):
        for p in sorted((ROOT / d).rglob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:12]


def main(counts=COUNTS, size: int = SIZE, grid_res: int = 70, repeats: int = 1, stages=STAGES,
         force: bool = False) -> list[dict]:
    from beamtracer import catalog

    quick = tuple(counts) != COUNTS or size != SIZE
    out = result_dir(NAME, quick)
    scenes, points = out / "scenes", out / "points"
    points.mkdir(parents=True, exist_ok=True)
    src = _source_hash()
    rows = []
    for count in counts:
        path = scenes / f"crowd_{count}.json"
        if force or not path.exists():
            t0 = time.perf_counter()
            catalog.crowd_file(scenes, count)
            print(f"crowd {count:>7}: generated in {time.perf_counter() - t0:.1f} s", flush=True)
        info = {"count": count, "polyhedra": count + 1, "faces": 6 * (count + 1),
                "file_mb": round(path.stat().st_size / 2 ** 20, 2)}
        for stage in stages:
            key = points / f"{stage.replace(' ', '_')}_{count}_{size}_{grid_res}_{repeats}_{src}.json"
            if key.exists() and not force:
                res = json.loads(key.read_text())
            else:
                res = run_stage(stage, path, size, grid_res, repeats)
                atomic_write_text(key, json.dumps(res, indent=2) + "\n")
            row = {**info, "stage": stage, "width": size, "grid": grid_res, "time_s": round(res["time_s"], 4),
                   "cpu_s": round(res["cpu_s"], 4) if "cpu_s" in res else None,
                   "peak_rss_mb": round(res["peak_rss_mb"], 1),
                   # The render's own estimate (memory.estimate) beside what the process held at its peak.
                   "estimate_mb": res["details"].get("estimate_mb", {}).get("total"),
                   "growth": None, "details": res["details"]}
            rows.append(row)
            est = "" if row["estimate_mb"] is None else f"  (estimate {row['estimate_mb']:8.1f} MiB over the loaded scene)"
            print(f"crowd {count:>7} {size}²  {stage:20s} {row['time_s']:9.3f} s  peak {row['peak_rss_mb']:8.1f} MiB{est}",
                  flush=True)
    # Growth exponent k of time ∝ N^k from the previous count, per stage.
    for stage in stages:
        mine = [r for r in rows if r["stage"] == stage]
        for a, b in zip(mine, mine[1:]):
            if a["time_s"] > 0 and b["time_s"] > 0:
                b["growth"] = round(math.log(b["time_s"] / a["time_s"]) / math.log(b["count"] / a["count"]), 3)
    write_rows(out, NAME, rows, {"counts": list(counts), "width": size, "height": size, "grid": grid_res,
                                 "repeats": repeats, "stages": list(stages), "scene": "crowd (catalog.crowd, seed 1998)",
                                 "timing": "each stage in its own process; renders: median render_s of the repeats "
                                           "after a warm-up, grid built once; load: median scene.load wall time of "
                                           f"{LOAD_REPEATS} in one process (JSON and validation); peak memory: VmHWM of "
                                           "the stage's process; 'bt 8x8 every level': without the beam payoff"})
    plot(rows, out / f"{NAME}.png", f"crowd, {size}², grid {grid_res}")
    return rows


def plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.2))
    for stage in dict.fromkeys(r["stage"] for r in rows):
        mine = [r for r in rows if r["stage"] == stage]
        n = [r["count"] for r in mine]
        ax_t.plot(n, [r["time_s"] for r in mine], "o-", label=stage)
        ax_m.plot(n, [r["peak_rss_mb"] for r in mine], "o-", label=stage)
    for ax, label in ((ax_t, "time (s)"), (ax_m, "peak resident memory (MiB)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("cubes")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.set_dpi(110)
    harness.save_plot(fig, path)


# ------------------------------------------------------------ the report
TITLE = "Scaling: crowds of 2,000 to 200,000 cubes"
#: Targets: load and validation seconds by count; at 20,000 cubes bt 8×8 no slower than rt 8×8 and its
#: peak memory at most twice rt's; the largest scene rendered by both at 8×8 within the machine's memory.
TARGETS = {"load_s": {200000: 10.0, 20000: 2.0}, "bt8_over_rt8_time": 1.0, "bt8_over_rt8_peak": 2.0,
           "machine_gib": 24.0}


def run(quick: bool = False, force: bool = False):
    """``beamtracer reproduce bench_scale``: the benchmark (``--quick``: 200 and 2,000 cubes at 256²)."""
    return main(counts=(200, 2000), size=256, force=force) if quick else main(force=force)


def report(results: Path) -> list[str]:
    """The table of every stage and count, the targets beside the figures, the plot."""
    folder = results / NAME
    if not (folder / f"{NAME}.json").exists():
        raise harness.NotRun(NAME)
    rows = json.loads((folder / f"{NAME}.json").read_text())
    rows = rows["rows"] if isinstance(rows, dict) else rows
    at = {(r["count"], r["stage"]): r for r in rows}
    size = rows[0]["width"]
    out = [f"`crowd` scenes (N cubes on a floor, seeded), {size}², grid {rows[0]['grid']}; each stage in a process of "
           "its own, renders the median render phase after a warm-up on a grid built once; peak: the process's "
           "peak resident memory (scene loading included), estimate: the render's own estimate of what it adds "
           "over the loaded scene (`beamtracer/memory.py`). Shared machine, 2 cores.", "",
           "| cubes | stage | time [s] | peak memory [MiB] | estimate [MiB] | time ∝ N^k: k |",
           "| --- | --- | --- | --- | --- | --- |"]
    out += [f"| {r['count']:,} | {r['stage']} | {r['time_s']:.3f} | {r['peak_rss_mb']:.0f} | "
            f"{harness.fmt(r.get('estimate_mb'), '.0f')} | {harness.fmt(r.get('growth'), '.2f')} |" for r in rows]
    v, sent = harness.verdict, []
    for n, limit in TARGETS["load_s"].items():
        r = at.get((n, "load"))
        if r:
            sent.append(f"{n:,} cubes load and validate in {r['time_s']:.2f} s (target ≤ {limit} s: "
                        f"{v(r['time_s'], (0.0, limit), words=('', 'met', 'missed'))}).")
    bt8, rt8 = at.get((20000, "bt 8x8")), at.get((20000, "rt 8x8"))
    if bt8 and rt8:
        t, m = bt8["time_s"] / rt8["time_s"], bt8["peak_rss_mb"] / rt8["peak_rss_mb"]
        sent.append(f"At 20,000 cubes bt 8×8 takes {t:.2f}× rt 8×8's time (target ≤ {TARGETS['bt8_over_rt8_time']}: "
                    f"{v(t, (0.0, TARGETS['bt8_over_rt8_time']), words=('', 'met', 'missed'))}) and {m:.2f}× its "
                    f"peak memory (target ≤ {TARGETS['bt8_over_rt8_peak']}: "
                    f"{v(m, (0.0, TARGETS['bt8_over_rt8_peak']), words=('', 'met', 'missed'))}).")
    every = at.get((20000, "bt 8x8 every level"))
    if every and rt8:
        sent.append(f"Without the beam payoff (every level beam-tested, the paper's recursion) bt 8×8 takes "
                    f"{every['time_s'] / rt8['time_s']:.2f}× rt 8×8's time there.")
    top = max(r["count"] for r in rows)
    peaks = [at[(top, k)]["peak_rss_mb"] for k in ("rt 8x8", "bt 8x8") if (top, k) in at]
    if peaks:
        sent.append(f"At {top:,} cubes both render at 8×8 with a peak of at most {max(peaks) / 1024:.2f} GiB "
                    f"(the machine has {TARGETS['machine_gib']:.0f} GiB).")
    return out + ["", harness.image_link(f"{NAME}/{NAME}.png", "time and peak memory against the number of cubes"),
                  "", harness.sentences(*sent)]


EXPERIMENT = harness.Experiment(
    NAME, run, TITLE, None, report, by_default=False,
    not_run="`python -m experiments.bench.scale` or `beamtracer reproduce bench_scale`; not part of "
            "`beamtracer reproduce` by default (about 15 minutes; the 200,000-cube scene is 80 MB, generated)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default=",".join(map(str, COUNTS)), help="cube counts (default: %(default)s)")
    ap.add_argument("--size", type=int, default=SIZE, help="image side in pixels (default: %(default)s)")
    ap.add_argument("--grid", type=int, default=70, help="grid resolution (default: %(default)s)")
    ap.add_argument("--repeats", type=int, default=1, help="timed renders after the warm-up (default: %(default)s)")
    ap.add_argument("--stages", default=",".join(STAGES), help="comma-separated subset of: " + ", ".join(STAGES))
    ap.add_argument("--force", action="store_true", help="measure again what is on disk")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.child)
        sys.exit(0)
    try:
        counts = tuple(int(c) for c in a.counts.split(",") if c.strip())
    except ValueError:
        ap.error(f"--counts must be comma-separated integers, got {a.counts!r}")
    stages = tuple(s.strip() for s in a.stages.split(",") if s.strip())
    bad = [s for s in stages if s not in STAGES]
    if bad or not counts or min(counts) < 1 or a.size < 1 or a.repeats < 1:
        ap.error(f"bad --stages {bad}" if bad else "--counts, --size and --repeats must be positive")
    main(counts, a.size, a.grid, a.repeats, stages, a.force)
