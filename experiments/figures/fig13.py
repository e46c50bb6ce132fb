"""Figure 13: render time against the grid resolution, ray tracing and beam tracing, no antialiasing.

The paper (§4.2, Fig. 13 a, b): ``town`` (1519 polyhedra) and ``cubes``
(2060), 1024², no pixel subdivision, regular grids 10³ to 90³; "the best
computational time for ray tracing as well as beam tracing is obtained for
the regular spatial subdivision of 70x70x70 in which the first algorithm
[ray tracing] is between 1.5 and 2 times faster than the second one".

Here: rt ``--subdiv 1`` and bt ``--subdiv 1`` on the same grid per point,
interleaved after a warm-up, median of :data:`REPEATS` (render phase only;
grid build time apart, in ``build_s``), grids 10, 20, …, 90
(:func:`experiments.sweep.measure`). The reference line is Mitsuba 3's own
speed: its stock ``direct`` integrator at 1 spp through each pixel centre on the
same geometry and lights (:mod:`reference.stock`: Embree, no grid of ours; no
ambient term, black background), timed in the same interleaved group at grid
70. Results written before timed our Python reference integrator there
(rows of method ``mitsuba``); the plot and the report label them so.

Writes ``results/fig13/``: ``fig13.csv``, ``fig13.json`` (one row per scene,
grid, method), ``summary.json`` (best grid, bt/rt at the best grid and at
70), ``fig13.png`` (panels a and b as in the paper), ``fig13_ratio.png``
(bt/rt against the grid) and ``meta.json``. Points are cached in
``results/fig13/points/`` (an interrupted run resumes).
"""

from __future__ import annotations

from pathlib import Path

from beamtracer.paths import result_dir
from reference.stock import CAVEAT

from .. import harness, sweep
from ..tables import write_rows

NAME = "fig13"
TITLE = "Figure 13: time against grid resolution (no antialiasing)"
CLAIM = ("\"the best computational time for ray tracing as well as beam tracing is obtained for the regular "
         "spatial subdivision of 70x70x70 in which the first algorithm [ray tracing] is between 1.5 and 2 "
         "times faster than the second one\" (§4.2, Fig. 13; `town` and `cubes` at 1024², no pixel "
         "subdivision).")
SCENES = ("town", "cubes")
GRIDS = (10, 20, 30, 40, 50, 60, 70, 80, 90)
WIDTH = 1024
REPEATS = 3
#: The paper's figures (§4.2).
PAPER = {"best_grid": 70, "bt_over_rt_at_best": (1.5, 2.0), "width": 1024,
         "axis_max_s": {"town": 2000, "cubes": 1400}}


def settings(quick: bool) -> dict:
    tiny = harness.tiny()
    return {"scenes": ("cubes",) if tiny else SCENES, "width": 32 if tiny else 64 if quick else WIDTH,
            "grids": (10, 70) if tiny else (10, 40, 70) if quick else GRIDS,
            "repeats": 1 if quick else REPEATS, "subdiv": 1}


def summarise(rows: list[dict], scenes) -> dict:
    out = {}
    for name in scenes:
        b_rt, b_bt = sweep.best_grid(rows, name, "rt"), sweep.best_grid(rows, name, "bt")
        at = {(r["method"], r["grid"]): r for r in rows if r["scene"] == name}
        t = {k: r["time_s"] for k, r in at.items()}
        mm = sweep.mitsuba_method([r for r in rows if r["scene"] == name])
        mi = [r["time_s"] for r in rows if r["scene"] == name and r["method"] == mm]
        out[name] = {"mitsuba_method": mm, "best_grid_rt": b_rt, "best_grid_bt": b_bt,
                     "rt_best_s": t.get(("rt", b_rt)), "bt_best_s": t.get(("bt", b_bt)),
                     # two points: a ratio only when one machine measured both
                     "bt_over_rt_best": sweep.time_ratio(at.get(("bt", b_bt)), at.get(("rt", b_rt))),
                     "bt_over_rt_at_70": sweep.ratio(rows, name, 70, 1),
                     "mitsuba_s": mi[0] if mi else None,
                     "rt_over_mitsuba_at_70": sweep.ratio(rows, name, 70, 1, "rt", mm) if mm else None,
                     "bt_over_mitsuba_at_70": sweep.ratio(rows, name, 70, 1, "bt", mm) if mm else None,
                     "build_s_at_70": next((r["build_s"] for r in rows if r["scene"] == name and r["grid"] == 70
                                            and r["build_s"] is not None), None)}
    return out


def plot(rows: list[dict], scenes, out, width: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, len(scenes), figsize=(6.0 * len(scenes), 4.2), dpi=100, squeeze=False)
    for ax, name, tag in zip(axs[0], scenes, "ab"):
        for m in ("rt", "bt"):
            pts = sorted((r["grid"], r["time_s"]) for r in rows if r["scene"] == name and r["method"] == m)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], **sweep.STYLE[m])
        mm = sweep.mitsuba_method([r for r in rows if r["scene"] == name])
        for r in rows:
            if r["scene"] == name and r["method"] == mm:
                ax.axhline(r["time_s"], **sweep.STYLE[mm])
        grids = sorted({r["grid"] for r in rows if r["grid"]})
        ax.set_xticks(grids, [f"{g}³" for g in grids])
        ax.set_xlabel("regular spatial subdivision")
        ax.set_ylabel("render time [s]")
        ax.set_ylim(bottom=0)
        ax.set_title(f"{tag}: {name}, {width}², no pixel subdivision", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    harness.save_plot(fig, out / "fig13.png")

    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=100)
    for name in scenes:
        grids = sorted({r["grid"] for r in rows if r["scene"] == name and r["grid"]})
        ax.plot(grids, [sweep.ratio(rows, name, g, 1) for g in grids], marker="o", label=name)
    ax.axhspan(*PAPER["bt_over_rt_at_best"], color="orange", alpha=0.2, label="paper at 70³: 1.5–2")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("grid resolution N")
    ax.set_ylabel("bt / rt render time")
    ax.set_title(f"Fig. 13: beam tracing over ray tracing, 1x1, {width}²", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    harness.save_plot(fig, out / "fig13_ratio.png")


def main(quick: bool = False, force: bool = False, engine=None) -> dict:
    """Measure and write the figure; its points run by ``engine`` (:mod:`experiments.cluster`; None: here)."""
    st = settings(quick)
    out = result_dir(NAME, quick)
    rows = []
    for name in st["scenes"]:
        s = harness.load(name, st["width"])
        rows += sweep.measure(s, st["grids"], [1], ("rt", "bt"), st["repeats"], mitsuba=True,
                              cache=harness.Cache(out / "points", force), progress=not quick, engine=engine)
    summary = summarise(rows, st["scenes"])
    write_rows(out, NAME, rows, {**st, "timing": "median render_s after one warm-up, interleaved, on one worker "
                                                   "per point (host, cpu, backend, threads, worker in each row)",
                                 "mitsuba": f"Mitsuba 3 stock direct, 1 spp at the pixel centres "
                                            f"(reference.stock; {CAVEAT}), in the point at grid 70"})
    harness.write_json(out / "summary.json", {"paper": PAPER, "ours": summary, "settings": st})
    plot(rows, st["scenes"], out, st["width"])
    for name, v in summary.items():
        print(f"  {name}: best grid rt {v['best_grid_rt']} bt {v['best_grid_bt']}, bt/rt at best "
              f"{harness.fmt(v['bt_over_rt_best'])}, at 70 {harness.fmt(v['bt_over_rt_at_70'])}")
    return summary


def report(results: Path) -> list[str]:
    """The paper's best grid and bt/rt beside ours, per scene, and where they agree."""
    s = harness.summary(results, NAME)
    p, ours, st = s["paper"], s["ours"], s["settings"]
    lo, hi = p["bt_over_rt_at_best"]
    f = harness.fmt
    mm = next((v.get("mitsuba_method", "mitsuba") for v in ours.values() if v.get("mitsuba_s") is not None), None)
    head = {"direct": "Mitsuba stock direct 1 spp [s]",
            "mitsuba": "reference integrator (ours, Python) 1 spp [s]"}.get(mm, "Mitsuba 1 spp [s]")
    out = [f"{st['width']}², subdivision 1×1, grids {', '.join(map(str, st['grids']))}, "
           f"median of {st['repeats']} interleaved runs after a warm-up (render phase only).", "",
           "| scene | best grid rt (paper) | best grid bt (paper) | bt/rt at best (paper) | bt/rt at 70 | "
           f"rt at best [s] | bt at best [s] | {head} | grid 70 build [s] |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, v in ours.items():
        out.append(f"| {name} | {v['best_grid_rt']} ({p['best_grid']}) | {v['best_grid_bt']} ({p['best_grid']}) | "
                   f"{f(v['bt_over_rt_best'])} ({lo}–{hi}) | {f(v['bt_over_rt_at_70'])} | {f(v['rt_best_s'], '.3f')} | "
                   f"{f(v['bt_best_s'], '.3f')} | {f(v['mitsuba_s'], '.3f')} | {f(v['build_s_at_70'], '.3f')} |")
    out += ["", harness.image_link("fig13/fig13.png", "Fig. 13"), "",
            harness.image_link("fig13/fig13_ratio.png", "Fig. 13 ratio"), ""]
    sent = []
    for name, v in ours.items():
        same = v["best_grid_rt"] == p["best_grid"] and v["best_grid_bt"] == p["best_grid"]
        sent.append(f"On `{name}` the fastest grid is {v['best_grid_rt']}³ for ray tracing and {v['best_grid_bt']}³ "
                    f"for beam tracing ({'as' if same else 'the paper found 70³ for both; not as'} in the paper).")
        r = v["bt_over_rt_best"]
        if r is not None:
            where = harness.verdict(r, (lo, hi), words=("below", "within", "above"))
            dearer = harness.verdict(r, 1.0) == "worse"
            sent.append(f"There bt/rt is {r:.2f}, {where} the paper's {lo}–{hi}, " + (
                "so, as in the paper, the beam tracer costs more than the ray tracer without antialiasing"
                if dearer else "so, unlike the paper, the beam tracer is not slower than the ray tracer "
                "without antialiasing") + ".")
        if v.get("rt_over_mitsuba_at_70") is not None:
            who = sweep.mitsuba_name(v.get("mitsuba_method", "mitsuba"))
            bt_part = (f", the beam tracer {v['bt_over_mitsuba_at_70']:.2f}×"
                       if v.get("bt_over_mitsuba_at_70") is not None else "")
            sent.append(f"At grid 70 our ray tracer takes {v['rt_over_mitsuba_at_70']:.2f}× the time of {who} "
                        f"for a 1-spp image on the same sample positions{bt_part}.")
    if mm == "mitsuba":
        sent.append("These results were measured before Mitsuba's own speed was: rerun `beamtracer reproduce fig13` "
                    "for its stock `direct` integrator.")
    if st["width"] != p["width"]:
        sent.append(f"These are {st['width']}² renders (the paper's are {p['width']}²): at this size fixed costs "
                    f"(kernel launches, tile bookkeeping) weigh more, and the ratios are not comparable.")
    return out + [harness.sentences(*sent)]


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report, points=True)
