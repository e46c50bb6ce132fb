"""Sweeps: render time, rays and error against grid resolution and pixel subdivision (Figs. 13, 14).

``beamtracer sweep SCENE --method bt,rt --grid 10,30,50,70,90 --subdiv 1,2,4,8
[--width W] [--repeats R] [--no-error] [--mitsuba] [-o DIR] [--force]``
renders ``SCENE`` by each method at each (grid, subdiv) point and writes
``sweep.csv``, ``sweep.json``, ``meta.json`` and plots of time, rays per pixel
and error (PSNR and mean CIEDE2000 against the Mitsuba ground truth; none with
``--no-error``) against each setting into ``DIR`` (default
``results/sweep/<scene>/``).

Timing (DESIGN §8): per grid resolution the grid is built once (its build
time reported apart, in ``build_s``); per point the methods run interleaved
after a warm-up of each (:func:`experiments.timing.interleaved`), render
phase only, the median of ``repeats``. ``--mitsuba`` adds Mitsuba's regular
N×N render of the same image (mode ``ss8x8`` with N² spp, the same shading
model; 1 spp at N = 1) at one grid point per subdivision (the one nearest 70:
it has no grid of ours), as the reference line of Figs. 13 and 14.

Each point's rows are cached in ``DIR/points/`` (:class:`experiments.harness.Cache`:
keyed by the scene hash, the point, the methods, repeats and the source of
``beamtracer/``): an interrupted sweep resumes where it stopped; ``--force``
measures again.

``beamtracer reproduce sweep`` sweeps ``room`` (error matters there: small
objects), 256² (``--quick``: 64², grids 10, 70, subdiv 1, 8).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from beamtracer.errors import SettingsError

from . import harness
from .paths import result_dir

NAME = "sweep"
TITLE = "Sweep: grid resolution × pixel subdivision"
METHODS = ("rt", "bt")


# ----------------------------------------------------------------------------
#  Measuring
# ----------------------------------------------------------------------------

def measure(scene, grids, subdivs, methods=METHODS, repeats: int = 3, gt=None, mitsuba: bool = False,
            cache: harness.Cache | None = None, progress: bool = True) -> list[dict]:
    """One row per (grid, subdiv, method): median render time, build time, rays, error.

    Args:
        scene: the scene at its rendering resolution.
        grids: grid resolutions N (N³ voxels).
        subdivs: pixel subdivisions (the ray tracer's N×N; the beam tracer's limit).
        methods: ``rt`` and/or ``bt``.
        repeats: timed runs per method and point (after one warm-up).
        gt: the ground truth (:func:`experiments.harness.ground_truth`) for the error, or None.
        mitsuba: add Mitsuba's regular render at the grid nearest 70.
        cache: where measured points are kept (resume; its ``force`` measures them again); None: no cache.
        progress: a tqdm bar over points.
    """
    from tqdm import tqdm

    from beamtracer import grid as grid_mod

    from .metrics import ciede2000, psnr
    from .timing import interleaved
    rows = []
    mitsuba_grid = min(grids, key=lambda g: abs(g - 70))
    bar = tqdm(total=len(grids) * len(subdivs), desc=f"sweep {scene.name}", unit="point",
               disable=not progress, leave=False)
    for N in grids:
        g = None
        build_s = None
        for n in subdivs:
            mi = mitsuba and N == mitsuba_grid
            key = cache.key(scene, "point", {"grid": N, "subdiv": n, "methods": list(methods), "repeats": repeats,
                                             "error": gt is not None, "mitsuba": mi}) if cache else None
            done = cache.load(key) if cache else None
            if done is not None:
                rows += done["rows"]
                bar.update()
                continue
            if g is None:
                t0 = time.perf_counter()
                g = grid_mod.build(scene, N)
                build_s = time.perf_counter() - t0
            specs = {m: harness.spec(f"{m} {n}x{n}", m, grid=N, subdiv=n, accel="grid") for m in methods}
            if mi:
                specs["mitsuba"] = harness.spec(f"mitsuba {n}x{n}", "mitsuba", mode="ss8x8", spp=n * n)
            fns = {m: (lambda sp=sp: harness.render(scene, sp, grid=g)) for m, sp in specs.items()}
            med, last, times = interleaved(fns, repeats, seconds=lambda r: r.render_s)
            point = []
            for m, r in last.items():
                st = r.stats
                row = {"scene": scene.name, "width": scene.camera.width, "height": scene.camera.height,
                       "method": m, "grid": N if m != "mitsuba" else None, "subdiv": n,
                       "time_s": round(med[m], 4), "times_s": [round(t, 4) for t in times[m]],
                       "build_s": round(build_s, 4) if m != "mitsuba" else None,
                       "rays_per_pixel": round(float(st.get("rays_per_pixel", n * n)), 4),
                       "traversals_per_pixel": round(float(st.get("traversals_per_pixel",
                                                                  st.get("rays_per_pixel", n * n))), 4)}
                if gt is not None:
                    row["psnr"] = round(psnr(r.image, gt.image), 4)
                    row["ciede2000"] = round(ciede2000(r.image, gt.image), 5)
                point.append(row)
            if cache is not None:
                cache.store(key, {"rows": point})
            rows += point
            bar.update()
            if progress:
                bar.write("  " + "  ".join(f"{r['method']} g{N} {n}x{n}: {r['time_s']:.3f} s" for r in point))
    bar.close()
    return rows


def ratio(rows: list[dict], scene: str, grid, subdiv: int, a: str = "bt", b: str = "rt") -> float | None:
    """``time(a) / time(b)`` at one point, or None when either is missing."""
    t = {r["method"]: r["time_s"] for r in rows
         if r["scene"] == scene and r["subdiv"] == subdiv and (r["grid"] == grid or r["method"] == "mitsuba")}
    return t[a] / t[b] if a in t and b in t and t[b] > 0 else None


def best_grid(rows: list[dict], scene: str, method: str, subdiv: int = 1) -> int | None:
    """The grid resolution of the fastest render of ``method`` at ``subdiv``."""
    c = [r for r in rows if r["scene"] == scene and r["method"] == method and r["subdiv"] == subdiv]
    return min(c, key=lambda r: r["time_s"])["grid"] if c else None


# ----------------------------------------------------------------------------
#  Plots
# ----------------------------------------------------------------------------

STYLE = {"rt": dict(color="tab:blue", marker="o", label="ray tracing"),
         "bt": dict(color="tab:red", marker="s", label="beam tracing"),
         "mitsuba": dict(color="grey", ls="--", label="Mitsuba 3 (same image)")}


def plot(rows: list[dict], out: Path, title: str) -> list[Path]:
    """``time_vs_grid.png``, ``time_vs_subdiv.png``, ``rays_vs_subdiv.png`` and (with error)
    ``error_vs_subdiv.png``: one line per method and other setting."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    written = []
    grids = sorted({r["grid"] for r in rows if r["grid"] is not None})
    subdivs = sorted({r["subdiv"] for r in rows})
    methods = [m for m in ("rt", "bt") if any(r["method"] == m for r in rows)]
    panels = [("time_vs_grid", "grid", grids, subdivs, "time_s", "render time [s]"),
              ("time_vs_subdiv", "subdiv", subdivs, grids, "time_s", "render time [s]"),
              ("rays_vs_subdiv", "subdiv", subdivs, grids, "rays_per_pixel", "camera rays per pixel")]
    if any("psnr" in r for r in rows):
        panels.append(("error_vs_subdiv", "subdiv", subdivs, grids, "psnr", "PSNR against the ground truth [dB]"))
        panels.append(("ciede2000_vs_subdiv", "subdiv", subdivs, grids, "ciede2000", "mean CIEDE2000"))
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
                st["label"] = f"{st['label']}, {other}"
                st["alpha"] = 1.0 if len(others) == 1 else 0.35 + 0.65 * (k + 1) / len(others)
                ax.plot([p[0] for p in pts], [p[1] for p in pts], **st)
        ms = [r for r in rows if r["method"] == "mitsuba" and r.get(key) is not None]
        if ms and x == "grid":
            for r in ms:
                ax.axhline(r[key], color="grey", ls="--", lw=1)
                ax.annotate(f"Mitsuba {r['subdiv']}x{r['subdiv']}", (xs[0], r[key]), fontsize=7,
                            va="bottom", color="grey")
        elif ms:
            pts = sorted((r["subdiv"], r[key]) for r in ms)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], **STYLE["mitsuba"])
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


# ----------------------------------------------------------------------------
#  Command line and reproduce
# ----------------------------------------------------------------------------

def _ints(text: str, what: str, allowed=None) -> list[int]:
    try:
        v = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SettingsError(f"--{what} must be comma-separated integers, got {text!r}") from None
    if not v:
        raise SettingsError(f"--{what} is empty")
    for x in v:
        if allowed is not None and x not in allowed:
            raise SettingsError(f"--{what}: {x} is not one of {', '.join(map(str, allowed))}")
        if x < 1:
            raise SettingsError(f"--{what} values must be positive, got {x}")
    return sorted(set(v))


def add_parser(sub) -> None:
    p = sub.add_parser(NAME, help="render time, rays and error against grid resolution and pixel subdivision")
    p.add_argument("scene", help="scene file or name in scenes/")
    p.add_argument("--method", default="bt,rt", help="comma-separated: rt, bt (default: %(default)s)")
    p.add_argument("--grid", default="10,30,50,70,90", help="grid resolutions (default: %(default)s)")
    p.add_argument("--subdiv", default="1,2,4,8", help="pixel subdivisions (default: %(default)s)")
    p.add_argument("--width", type=int, default=None, help="image width (default: the scene's)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per point after a warm-up (default: 3)")
    p.add_argument("--no-error", action="store_true", help="no ground truth, no error columns")
    p.add_argument("--mitsuba", action="store_true", help="add Mitsuba's regular NxN render time")
    p.add_argument("-o", "--output", default=None, help="output folder (default: results/sweep/<scene>)")
    p.add_argument("--force", action="store_true", help="measure points already cached")


def run(args) -> int:
    from beamtracer import backend, scene as scene_mod
    methods = [m.strip() for m in args.method.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise SettingsError(f"--method must be a comma-separated list of rt, bt; got {args.method!r}")
    grids = _ints(args.grid, "grid")
    subdivs = _ints(args.subdiv, "subdiv", (1, 2, 4, 8, 16))
    if args.repeats < 1:
        raise SettingsError(f"--repeats must be >= 1, got {args.repeats}")
    if args.width is not None and args.width < 1:
        raise SettingsError(f"--width must be positive, got {args.width}")
    path = Path(args.scene)
    if not path.exists() and not path.suffix:
        from .paths import scene_file
        path = scene_file(args.scene)
    backend.check()
    s = scene_mod.load(path, validate_geometry=False)
    if args.width is not None:
        s = s.with_resolution(args.width, max(1, round(args.width * s.camera.height / s.camera.width)))
    out = Path(args.output) if args.output else result_dir(NAME) / s.name
    sweep(s, grids, subdivs, methods, args.repeats, out, error=not args.no_error, mitsuba=args.mitsuba,
          force=args.force, quick=False)
    print(f"wrote {out / 'sweep.csv'} and plots in {out}")
    return 0


def sweep(s, grids, subdivs, methods, repeats: int, out: Path, error: bool = True, mitsuba: bool = False,
          force: bool = False, quick: bool = False) -> list[dict]:
    """Measure (:func:`measure`) and write ``out/sweep.{csv,json}``, ``meta.json`` and the plots."""
    from .tables import write_rows
    out.mkdir(parents=True, exist_ok=True)
    gt = harness.ground_truth(s, quick, force) if error else None
    rows = measure(s, grids, subdivs, methods, repeats, gt, mitsuba, cache=harness.Cache(out / "points", force),
                   progress=True)
    write_rows(out, "sweep", rows, {"scene": s.name, "width": s.camera.width, "height": s.camera.height,
                                   "grids": grids, "subdivs": subdivs, "methods": methods, "repeats": repeats,
                                   "error": "PSNR, mean CIEDE2000 against the Mitsuba ground truth" if error
                                   else None, "mitsuba": mitsuba,
                                   "timing": "median render_s after one warm-up, interleaved, same grid"})
    plot(rows, out, f"{s.name}, {s.camera.width}x{s.camera.height}")
    return rows


def main(quick: bool = False, force: bool = False) -> list[dict]:
    tiny = harness.tiny()
    width = 32 if tiny else 64 if quick else 256
    grids = [10, 70] if quick else [10, 30, 50, 70, 90]
    subdivs = [1, 8] if quick else [1, 2, 4, 8]
    s = harness.load("room", width)
    out = result_dir(NAME, quick) / s.name
    rows = sweep(s, grids, subdivs, list(METHODS), 1 if quick else 2, out, error=True, force=force, quick=quick)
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
        out += [f"`{name}` at {rows[0]['width']}²: `{rel}/sweep.csv`.", ""]
        for stem in ("time_vs_grid", "time_vs_subdiv", "rays_vs_subdiv", "error_vs_subdiv"):
            if (p.parent / f"{stem}.png").exists():
                out.append(harness.image_link(f"{rel}/{stem}.png", stem))
        out.append("")
        best = min((r for r in rows if r["method"] == "bt"), key=lambda r: r["time_s"])
        bestr = min((r for r in rows if r["method"] == "rt"), key=lambda r: r["time_s"])
        out.append(f"Fastest bt point: grid {best['grid']}, {best['subdiv']}×{best['subdiv']}, {best['time_s']:.3f} s; "
                   f"fastest rt point: grid {bestr['grid']}, {bestr['subdiv']}×{bestr['subdiv']}, "
                   f"{bestr['time_s']:.3f} s.")
        top = max(r["subdiv"] for r in rows)
        err = {m: max((r for r in rows if r["method"] == m and r["subdiv"] == top and r.get("psnr") is not None),
                      key=lambda r: r["psnr"], default=None) for m in ("bt", "rt")}
        if err["bt"] and err["rt"]:
            gap = err["rt"]["psnr"] - err["bt"]["psnr"]
            worse = harness.verdict(err["bt"]["psnr"], err["rt"]["psnr"], lower_is_better=False, noise=1.0) == "worse"
            out.append(f"At {top}×{top} the best PSNR against the ground truth is {err['bt']['psnr']:.2f} dB for bt "
                       f"and {err['rt']['psnr']:.2f} dB for rt" + (
                           f": the beam tracer's PSNR is {gap:.1f} dB below the ray tracer's at the same limit."
                           if worse else "."))
        out.append("")
    return out


EXPERIMENT = harness.Experiment(NAME, main, TITLE, None, report,
                                not_run="`beamtracer reproduce sweep`, or `beamtracer sweep SCENE`")
