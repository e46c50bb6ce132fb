"""Sweeps: render time, rays and error against grid resolution and pixel subdivision (Figs. 13, 14).

``beamtracer sweep SCENE --method bt,rt --grid 10,30,50,70,90 --subdiv 1,2,4,8
[--width W] [--repeats R] [--no-error] [--no-analytic] [--mitsuba] [-o DIR] [--force]
[--scheduler tcp://HOST:PORT | --workers N]``
renders ``SCENE`` by each method at each (grid, subdiv) point and writes
``sweep.csv``, ``sweep.json``, ``meta.json`` and plots of time, rays per pixel,
bt/rt and error (PSNR and mean CIEDE2000 against the Mitsuba ground truth and,
where it covers the scene, against the analytic reference, DESIGN §7.1: columns
``psnr_vs_analytic``, ``ciede2000_vs_analytic``, ``rmse_vs_analytic``, and the
ground truth's own in ``meta.json``; none with ``--no-error``, none against the
analytic reference with ``--no-analytic``) against each setting into ``DIR``
(default ``results/sweep/<scene>/``).

A point (:func:`point`) is the unit of work (DESIGN §8): its grid is built
once (its build time reported apart, in ``build_s``); the methods run
interleaved after a warm-up of each (:func:`experiments.timing.interleaved`),
render phase only, the median of ``repeats``, all in one process on one
machine, so the ratio at a point is measured under one load. ``--mitsuba``
adds Mitsuba's own speed to one point per subdivision (the one nearest grid
70: Mitsuba has no grid of ours): its stock ``direct`` integrator on the same
geometry, lights and sample positions (regular N×N, N² spp; 1 spp at N = 1;
:mod:`reference.stock`: no ambient term, black background), loaded once where
the point runs and timed in the same interleaved group as bt and rt, so bt and
rt over Mitsuba are ratios on one machine too; it is the reference line of
Figs. 13 and 14. Its rows have method ``direct`` and no grid; rows of method
``mitsuba`` (results written before) timed our Python reference integrator
instead, and are labelled so. Every row records where it was measured (host,
CPU, backend, Dr.Jit threads, Dask worker); no ratio is taken across two hosts
(:func:`time_ratio`).

Points run in this process one after the other, or on a Dask cluster
(:mod:`experiments.cluster`): ``--scheduler`` sends them to an existing one,
``--workers N`` starts N worker processes on this machine. Either way this
process writes each point's rows into ``DIR/points/`` as it comes back
(:class:`experiments.harness.Cache`: keyed by the scene hash, the point, the
methods, repeats and the source of ``beamtracer/``), so an interrupted sweep
resumes where it stopped, serially or distributed alike; a point that fails
twice is listed (stderr, ``meta.json``; exit status 1) and the others are kept.
``--force`` measures again.

``beamtracer reproduce sweep`` sweeps ``room`` (error matters there: small
objects), 256² (``--quick``: 64², grids 10, 70, subdiv 1, 8).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from beamtracer.errors import BeamtracerError
from beamtracer.paths import result_dir
from reference.stock import CAVEAT

from . import harness

NAME = "sweep"
TITLE = "Sweep: grid resolution × pixel subdivision"
METHODS = ("rt", "bt")
#: Mitsuba's line: ``direct`` (its stock integrator) in new results, ``mitsuba`` (our reference
#: integrator) in results written before. Its rows have no grid.
MITSUBA_METHODS = ("direct", "mitsuba")
#: The layout of a point's rows (part of its cache key): 2 added where each was measured.
ROWS = 2


# ----------------------------------------------------------------------------
#  Measuring
# ----------------------------------------------------------------------------

class PointsFailed(BeamtracerError):
    """Points of a sweep failed twice each; the others are measured and cached (a rerun retries these)."""


def measure(scene, grids, subdivs, methods=METHODS, repeats: int = 3, gt=None, mitsuba: bool = False,
            cache: harness.Cache | None = None, progress: bool = True, engine=None,
            failed: list | None = None, analytic=None) -> list[dict]:
    """One row per (grid, subdiv, method): median render time, build time, rays, error, where measured.

    Each (grid, subdiv) is a point (:func:`point`), run whole by ``engine``
    (:mod:`experiments.cluster`: in this process, or on a Dask worker); the rows of each are stored in
    ``cache`` by this process as they come back, in whatever order the points end; the rows returned
    are in the order of ``grids``, then ``subdivs``.

    Args:
        scene: the scene at its rendering resolution.
        grids: grid resolutions N (N³ voxels).
        subdivs: pixel subdivisions (the ray tracer's N×N; the beam tracer's limit).
        methods: ``rt`` and/or ``bt``.
        repeats: timed runs per method and point (after one warm-up).
        gt: the ground truth (:func:`experiments.harness.ground_truth`) for the error, or None.
        analytic: the analytic reference (:func:`experiments.harness.analytic_truth`) for the error
            against it beside (``psnr_vs_analytic``, ...), or None.
        mitsuba: add Mitsuba's stock ``direct`` at regular N×N (method ``direct``) to the point at
            the grid nearest 70, timed there interleaved with the methods.
        cache: where measured points are kept (resume; its ``force`` measures them again); None: no cache.
        progress: a tqdm bar over points (done, running, failed).
        engine: where points run (:func:`experiments.cluster.engine`); None: in this process.
        failed: a list that gets ``{"grid", "subdiv", "error"}`` of each point that failed twice; None:
            raise :class:`PointsFailed` after the others are done.
    """
    from .cluster import Progress, Serial, Task
    engine = engine or Serial()
    mitsuba_grid = min(grids, key=lambda g: abs(g - 70))
    gt_image = gt.image if gt is not None else None
    analytic_image = analytic.image if analytic is not None else None
    done, tasks = {}, []
    for N in grids:
        for n in subdivs:
            mi = mitsuba and N == mitsuba_grid
            what = {"grid": N, "subdiv": n, "methods": list(methods), "repeats": repeats, "error": gt is not None,
                    "mitsuba": "direct" if mi else False, "rows": ROWS}
            if analytic is not None:     # the errors against it too (points without them keep their keys)
                what["analytic"] = True
            key = cache.key(scene, "point", what) if cache else None
            rec = cache.load(key) if cache else None
            if rec is not None:
                done[N, n] = rec["rows"]
                continue
            tasks.append(Task(f"{scene.name} g{N} {n}x{n}", point,
                              {"scene": scene, "N": N, "n": n, "methods": tuple(methods), "repeats": repeats,
                               "gt_image": gt_image, "mitsuba": mi, "analytic_image": analytic_image}, (N, n, key)))
    bar = Progress(len(grids) * len(subdivs), f"sweep {scene.name}", progress)
    for _ in done:
        bar.step()
    errors = []
    for o in engine.results(tasks, bar):
        N, n, key = o.task.tag
        if o.error is not None:
            errors.append({"grid": N, "subdiv": n, "error": o.error})
            bar.step(failed=True)
            bar.write(f"  point g{N} {n}x{n} failed: {o.error}")
            continue
        if cache is not None:
            cache.store(key, {"rows": o.value})
        done[N, n] = o.value
        bar.step()
        if progress:
            at = o.value[0]["host"] + ("" if o.value[0]["worker"] is None else f", worker {o.value[0]['worker']}")
            bar.write("  " + "  ".join(f"{r['method']} g{N} {n}x{n}: {r['time_s']:.3f} s" for r in o.value)
                      + f"  ({at})")
    bar.close()
    if errors and failed is None:
        raise PointsFailed(f"{scene.name}: {len(errors)} of {len(tasks)} points failed, e.g. grid "
                           f"{errors[0]['grid']} {errors[0]['subdiv']}x{errors[0]['subdiv']}: {errors[0]['error']} "
                           f"(the others are cached: rerun to retry these)")
    if failed is not None:
        failed += errors
    return [r for N in grids for n in subdivs for r in done.get((N, n), [])]


def point(scene, N: int, n: int, methods=METHODS, repeats: int = 3, gt_image=None, mitsuba: bool = False,
          analytic_image=None) -> list[dict]:
    """One point of a sweep, measured whole where it runs: grid ``N``, subdivision ``n``.

    The grid is built once (its time in ``build_s``); with ``mitsuba``, Mitsuba's stock ``direct``
    scene is loaded once too (:func:`experiments.harness.warm_renderer`: its load outside the render
    phase, as a grid build is). The methods and stock ``direct`` at regular ``n×n`` (method
    ``direct``, no grid) then run interleaved after a warm-up of each
    (:func:`experiments.timing.interleaved`), so their ratios are taken on one machine under one
    load. The error is against ``gt_image`` and against ``analytic_image`` (:func:`errors`), for our
    methods only (stock ``direct``'s image is not our shading model's: no ambient term). Every row
    records where it was measured (:func:`experiments.cluster.where`).
    """
    from beamtracer import grid as grid_mod

    from .cluster import where
    from .timing import interleaved
    t0 = time.perf_counter()
    g = grid_mod.build(scene, N)
    build_s = time.perf_counter() - t0
    specs = {m: harness.spec(f"{m} {n}x{n}", m, grid=N, subdiv=n, accel="grid") for m in methods}
    if mitsuba:
        specs["direct"] = harness.spec(f"Mitsuba direct {n}x{n}", "direct", spp=n * n, sampler="regular")
    fns = {m: harness.warm_renderer(scene, sp, grid=g) for m, sp in specs.items()}
    med, last, times = interleaved(fns, repeats, seconds=lambda r: r.render_s)
    machine = where()
    rows = []
    for m, r in last.items():
        ours = m in METHODS
        st = r.stats
        row = {"scene": scene.name, "width": scene.camera.width, "height": scene.camera.height,
               "method": m, "grid": N if ours else None, "subdiv": n,
               "time_s": round(med[m], 4), "times_s": [round(t, 4) for t in times[m]],
               "build_s": round(build_s, 4) if ours else None,
               "rays_per_pixel": round(float(st.get("rays_per_pixel", n * n)), 4),
               "traversals_per_pixel": round(float(st.get("traversals_per_pixel",
                                                          st.get("rays_per_pixel", n * n))), 4)}
        if ours:
            row.update(errors(r.image, gt_image, analytic_image))
        rows.append({**row, **machine})
    return rows


def errors(image, gt_image=None, analytic_image=None) -> dict:
    """A sweep row's error columns: PSNR, mean CIEDE2000 and linear RMSE of ``image`` against the
    ground truth (``psnr``, ...) and against the analytic reference (``psnr_vs_analytic``, ...),
    each where given."""
    from .metrics import ciede2000, psnr, rmse
    out = {}
    for truth, suffix in ((gt_image, ""), (analytic_image, harness.VS_ANALYTIC)):
        if truth is not None:
            out.update({"psnr" + suffix: round(psnr(image, truth), 4),
                        "ciede2000" + suffix: round(ciede2000(image, truth), 5),
                        "rmse" + suffix: float(f"{rmse(image, truth):.6g}")})
    return out


def ratio(rows: list[dict], scene: str, grid, subdiv: int, a: str = "bt", b: str = "rt") -> float | None:
    """``time(a) / time(b)`` at one point, or None when either is missing or they were measured on two
    machines (:func:`experiments.cluster.same_machine`; a point's rows never are). Mitsuba's rows have
    no grid: they count at every grid (measured at the point nearest 70)."""
    t = {r["method"]: r for r in rows
         if r["scene"] == scene and r["subdiv"] == subdiv and (r["grid"] == grid or r["grid"] is None)}
    return time_ratio(t.get(a), t.get(b))


def time_ratio(ra: dict | None, rb: dict | None) -> float | None:
    """``ra``'s time over ``rb``'s, or None when either is missing, ``rb``'s time is 0, or they were
    measured on two hosts (or backends): no ratio is taken across machines."""
    from .cluster import same_machine
    if ra is None or rb is None or rb["time_s"] <= 0 or not same_machine(ra, rb):
        return None
    return ra["time_s"] / rb["time_s"]


def hosts(rows: list[dict]) -> dict[str, int]:
    """Points per host (a point's rows share one), in order of first appearance."""
    points = {}
    for r in rows:
        if r["method"] not in MITSUBA_METHODS:
            points.setdefault(r.get("host") or "unknown", set()).add((r["scene"], r["grid"], r["subdiv"]))
    return {h: len(p) for h, p in points.items()}


def best_grid(rows: list[dict], scene: str, method: str, subdiv: int = 1) -> int | None:
    """The grid resolution of the fastest render of ``method`` at ``subdiv``."""
    c = [r for r in rows if r["scene"] == scene and r["method"] == method and r["subdiv"] == subdiv]
    return min(c, key=lambda r: r["time_s"])["grid"] if c else None


# ----------------------------------------------------------------------------
#  Plots
# ----------------------------------------------------------------------------

STYLE = {"rt": dict(color="tab:blue", marker="o", label="ray tracing"),
         "bt": dict(color="tab:red", marker="s", label="beam tracing"),
         "direct": dict(color="grey", ls="--", label=f"Mitsuba 3 stock direct ({CAVEAT})"),
         "mitsuba": dict(color="grey", ls=":", label="reference integrator (ours, Python)")}


def mitsuba_method(rows: list[dict]) -> str | None:
    """Which Mitsuba line ``rows`` hold (:data:`MITSUBA_METHODS`), or None."""
    return next((m for m in MITSUBA_METHODS if any(r["method"] == m for r in rows)), None)


def mitsuba_name(method: str | None) -> str:
    """How a report names the Mitsuba line of ``method`` (:func:`mitsuba_method`)."""
    return {"direct": f"Mitsuba's stock `direct` ({CAVEAT})",
            "mitsuba": "our reference integrator (ours, Python, on Mitsuba's ray casting; not Mitsuba's own "
                       "speed)"}.get(method, "Mitsuba")


def plot(rows: list[dict], out: Path, title: str) -> list[Path]:
    """``time_vs_grid.png``, ``time_vs_subdiv.png``, ``rays_vs_subdiv.png``, ``ratio_vs_subdiv.png``
    (bt over rt, each point on its own machine) and (with error) ``error_vs_subdiv.png``,
    ``ciede2000_vs_subdiv.png`` and, against the analytic reference, ``error_vs_analytic_vs_subdiv.png``: one line per
    method and other setting. Rows from several hosts say so in the title: their times compare
    within a host only."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    written = []
    if len(hosts(rows)) > 1:
        title += f" ({len(hosts(rows))} hosts: times compare within a host, ratios are per point)"
    rows = [{**r, "bt_over_rt": ratio(rows, r["scene"], r["grid"], r["subdiv"])} if r["method"] == "bt" else r
            for r in rows]
    grids = sorted({r["grid"] for r in rows if r["grid"] is not None})
    subdivs = sorted({r["subdiv"] for r in rows})
    methods = [m for m in ("rt", "bt") if any(r["method"] == m for r in rows)]
    panels = [("time_vs_grid", "grid", grids, subdivs, "time_s", "render time [s]"),
              ("time_vs_subdiv", "subdiv", subdivs, grids, "time_s", "render time [s]"),
              ("rays_vs_subdiv", "subdiv", subdivs, grids, "rays_per_pixel", "camera rays per pixel"),
              ("ratio_vs_subdiv", "subdiv", subdivs, grids, "bt_over_rt", "bt / rt render time (same point)")]
    if any("psnr" in r for r in rows):
        panels.append(("error_vs_subdiv", "subdiv", subdivs, grids, "psnr", "PSNR against the ground truth [dB]"))
        panels.append(("ciede2000_vs_subdiv", "subdiv", subdivs, grids, "ciede2000", "mean CIEDE2000"))
    if any("psnr" + harness.VS_ANALYTIC in r for r in rows):
        panels.append(("error_vs_analytic_vs_subdiv", "subdiv", subdivs, grids, "psnr" + harness.VS_ANALYTIC,
                       "PSNR against the analytic reference [dB]"))
    for stem, x, xs, others, key, ylabel in panels:
        if len(xs) < 2:
            continue
        fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=100)
        for m in methods:
            for k, o in enumerate(others):
                pts = [(r[x], r[key]) for r in rows if r["method"] == m
                       and r["grid" if x == "subdiv" else "subdiv"] == o and r.get(key) is not None]
                if not pts:
                    continue
                pts.sort()
                other = f"grid {o}" if x == "subdiv" else f"{o}x{o}"
                st = dict(STYLE[m])
                st["label"] = f"{'bt / rt' if key == 'bt_over_rt' else st['label']}, {other}"
                st["alpha"] = 1.0 if len(others) == 1 else 0.35 + 0.65 * (k + 1) / len(others)
                ax.plot([p[0] for p in pts], [p[1] for p in pts], **st)
        if key == "bt_over_rt":
            ax.axhline(1.0, color="grey", lw=0.8)
        mm = mitsuba_method(rows)
        ms = [r for r in rows if r["method"] == mm and r.get(key) is not None]
        if ms and x == "grid":
            for r in ms:
                ax.axhline(r[key], color="grey", ls="--", lw=1)
                ax.annotate(f"{STYLE[mm]['label']} {r['subdiv']}x{r['subdiv']}", (xs[0], r[key]), fontsize=7,
                            va="bottom", color="grey")
        elif ms:
            pts = sorted((r["subdiv"], r[key]) for r in ms)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], **STYLE[mm])
        ax.set_xlabel("grid resolution N (N³ voxels)" if x == "grid" else "pixel subdivision N×N (limit for bt)")
        if x == "subdiv":
            ax.set_xscale("log", base=2)
            ax.set_xticks(xs, [f"{s}x{s}" for s in xs])
        else:
            ax.set_xticks(xs, [f"{g}³" for g in xs])
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        written.append(harness.save_plot(fig, out / f"{stem}.png"))
    return written


def sweep(s, grids, subdivs, methods, repeats: int, out: Path, error: bool = True, mitsuba: bool = False,
          force: bool = False, quick: bool = False, engine=None, failed: list | None = None,
          analytic: bool = True) -> list[dict]:
    """Measure (:func:`measure`, its points run by ``engine``) and write ``out/sweep.{csv,json}``,
    ``meta.json`` (with the points that failed, and under ``settings.analytic`` the analytic
    reference's record: :func:`experiments.harness.analytic_record`, the ground truth's own errors
    against it among them) and the plots.

    ``error``: against the ground truth; ``analytic`` (with ``error``): against the analytic
    reference too, where it covers the scene. ``failed``: see :func:`measure`; the points measured
    are written either way (nothing when none is).
    """
    from .tables import write_rows
    out.mkdir(parents=True, exist_ok=True)
    gt = harness.ground_truth(s, quick, force) if error else None
    a = harness.analytic_truth(s, quick, force) if error and analytic else None
    errors = []
    rows = measure(s, grids, subdivs, methods, repeats, gt, mitsuba, cache=harness.Cache(out / "points", force),
                   progress=True, engine=engine, failed=errors, analytic=a)
    if rows:
        write_rows(out, "sweep", rows, {"scene": s.name, "width": s.camera.width, "height": s.camera.height,
                                       "grids": grids, "subdivs": subdivs, "methods": methods, "repeats": repeats,
                                       "error": ("PSNR, mean CIEDE2000, RMSE against the Mitsuba ground truth"
                                                 + (" and (_vs_analytic) against the analytic reference"
                                                    if a is not None else "")) if error else None,
                                       "analytic": (harness.analytic_record(s, a, gt) if error and analytic
                                                    else {"covered": False, "why": "not asked for"}),
                                       "mitsuba": (f"Mitsuba 3 stock direct, regular NxN, N² spp, in the point at "
                                                   f"the grid nearest 70 (reference.stock; {CAVEAT})"
                                                   if mitsuba else None),
                                       "timing": "median render_s after one warm-up, interleaved, on one worker "
                                                 "per point (host, cpu, backend, threads, worker in each row)",
                                       "engine": getattr(engine, "name", "in-process"),
                                       "points_per_host": hosts(rows), "failed": errors})
        plot(rows, out, f"{s.name}, {s.camera.width}x{s.camera.height}")
    if failed is not None:
        failed += errors
    elif errors:
        raise PointsFailed(f"{s.name}: {len(errors)} points failed, e.g. grid {errors[0]['grid']} "
                           f"{errors[0]['subdiv']}x{errors[0]['subdiv']}: {errors[0]['error']} "
                           f"(the others are cached: rerun to retry these)")
    return rows


def main(quick: bool = False, force: bool = False, engine=None) -> list[dict]:
    """``beamtracer reproduce sweep``: ``room`` at 256², its points run by ``engine`` (None: in this process)."""
    tiny = harness.tiny()
    width = 32 if tiny else 64 if quick else 256
    grids = [10, 70] if quick else [10, 30, 50, 70, 90]
    subdivs = [1, 8] if quick else [1, 2, 4, 8]
    s = harness.load("room", width)
    out = result_dir(NAME, quick) / s.name
    rows = sweep(s, grids, subdivs, list(METHODS), 1 if quick else 2, out, error=True, force=force, quick=quick,
                 engine=engine)
    for n in subdivs:
        r = ratio(rows, s.name, 70, n)
        print(f"  room grid 70 {n}x{n}: bt/rt {r:.2f}" if r else f"  room {n}x{n}: no ratio")
    return rows


def report(results: Path) -> list[str]:
    """Per swept scene: the plots, the fastest point of each method, the best PSNR at the top subdivision."""
    folder = results / NAME
    parts = sorted(p for p in folder.glob("*/sweep.json")) if folder.exists() else []
    if not parts:
        raise harness.NotRun(NAME)
    out = []
    for p in parts:
        rows = json.loads(p.read_text())
        rel = p.parent.relative_to(results).as_posix()
        name = rows[0]["scene"]
        per_host = hosts(rows)
        out += [f"`{name}` at {rows[0]['width']}²: `{rel}/sweep.csv`." + (
            f" Its points were measured on {len(per_host)} hosts ("
            + ", ".join(f"{h}: {n}" for h, n in per_host.items())
            + "): times compare within a host, ratios within a point." if len(per_host) > 1 else ""), ""]
        for stem in ("time_vs_grid", "time_vs_subdiv", "rays_vs_subdiv", "ratio_vs_subdiv", "error_vs_subdiv",
                     "error_vs_analytic_vs_subdiv"):
            if (p.parent / f"{stem}.png").exists():
                out.append(harness.image_link(f"{rel}/{stem}.png", stem))
        out.append("")
        best = min((r for r in rows if r["method"] == "bt"), key=lambda r: r["time_s"])
        bestr = min((r for r in rows if r["method"] == "rt"), key=lambda r: r["time_s"])
        out.append(f"Fastest bt point: grid {best['grid']}, {best['subdiv']}×{best['subdiv']}, {best['time_s']:.3f} s; "
                   f"fastest rt point: grid {bestr['grid']}, {bestr['subdiv']}×{bestr['subdiv']}, "
                   f"{bestr['time_s']:.3f} s.")
        errors = harness.sentences(*(best_psnr_sentence(rows, k) for k in ("psnr", "psnr" + harness.VS_ANALYTIC)),
                                   _analytic_sentence(p.parent))
        out += ([errors] if errors else []) + [""]
    return out


def best_psnr_sentence(rows: list[dict], key: str = "psnr") -> str:
    """At the top subdivision, the best ``key`` (``psnr``: against the ground truth;
    ``psnr_vs_analytic``: against the analytic reference) of bt and of rt, and whether bt's is more
    than 1 dB below; "" where the rows have no such column."""
    top = max(r["subdiv"] for r in rows)
    err = {m: max((r for r in rows if r["method"] == m and r["subdiv"] == top and r.get(key) is not None),
                  key=lambda r: r[key], default=None) for m in ("bt", "rt")}
    if not (err["bt"] and err["rt"]):
        return ""
    gap = err["rt"][key] - err["bt"][key]
    worse = harness.verdict(err["bt"][key], err["rt"][key], lower_is_better=False, noise=1.0) == "worse"
    truth = "the analytic reference" if key.endswith(harness.VS_ANALYTIC) else "the ground truth"
    return (f"At {top}×{top} the best PSNR against {truth} is {err['bt'][key]:.2f} dB for bt "
            f"and {err['rt'][key]:.2f} dB for rt" + (
                f": the beam tracer's PSNR is {gap:.1f} dB below the ray tracer's at the same limit."
                if worse else "."))


def _analytic_sentence(folder: Path) -> str:
    """The ground truth's own PSNR against the analytic reference, from ``meta.json`` ("" where the
    sweep was written without it)."""
    meta = folder / "meta.json"
    a = (json.loads(meta.read_text()).get("settings") or {}).get("analytic") if meta.exists() else None
    if not a or not a.get("covered") or a.get("psnr" + harness.VS_ANALYTIC) is None:
        return ""
    return (f"The ground truth itself is at {a['psnr' + harness.VS_ANALYTIC]:.2f} dB PSNR against the analytic "
            f"reference (RMSE {a['rmse' + harness.VS_ANALYTIC]:.2e}; exact in {100 * a['exact_share']:.1f} % of "
            "the pixels, DESIGN §7.1).")


EXPERIMENT = harness.Experiment(NAME, main, TITLE, None, report,
                                not_run="`beamtracer reproduce sweep`, or `beamtracer sweep SCENE`", points=True)
