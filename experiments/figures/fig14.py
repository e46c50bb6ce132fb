"""Figure 14: render time against pixel subdivision 1×1 … 8×8, grid 70³, ray and beam tracing.

The paper (§4.2, Fig. 14 a, b): ``town`` and ``cubes`` at 1024², grid 70³,
the beam tracer's adaptive subdivision limited to the ray tracer's overall
subdivision; "to obtain a similar image quality, especially for small objects
... at least 8x8 pixel subdivisions should be used in the case of ray tracing.
For such pixel subdivisions our beam tracing is between 1.76 and 2.46 times
faster than ray tracing" (bt/rt 0.41–0.57 at 8×8).

Here: rt ``--subdiv N`` (N×N rays per pixel) and bt ``--subdiv N`` (at most
N×N sub-beams), N = 1, 2, 4, 8, same grid, interleaved after a warm-up,
median of :data:`REPEATS`, render phase only (:func:`experiments.sweep.measure`);
Mitsuba 3's own speed in the same group as the reference line: its stock
``direct`` integrator at regular N×N (N² spp on the same sample positions, same
geometry and lights; :mod:`reference.stock`: no ambient term, black
background); camera rays per pixel of each. Results written before timed our
Python reference integrator there (rows of method ``mitsuba``); the plot and
the report label them so.

Writes ``results/fig14/``: ``fig14.csv``, ``fig14.json``, ``summary.json``
(bt/rt at 1×1 and 8×8, rays per pixel), ``fig14.png`` (time, panels a and
b), ``fig14_rays.png`` (rays per pixel) and ``meta.json``; points cached in
``results/fig14/points/``.
"""

from __future__ import annotations

from pathlib import Path

from beamtracer.paths import result_dir
from reference.stock import CAVEAT

from .. import harness, sweep
from ..tables import write_rows

NAME = "fig14"
TITLE = "Figure 14: time against pixel subdivision (grid 70³)"
CLAIM = ("\"to obtain a similar image quality, especially for small objects ... at least 8x8 pixel "
         "subdivisions should be used in the case of ray tracing. For such pixel subdivisions our beam "
         "tracing is between 1.76 and 2.46 times faster than ray tracing\" (§4.2, Fig. 14; `town` and "
         "`cubes` at 1024², grid 70³, the beam tracer's subdivision limited to the ray tracer's).")
SCENES = ("town", "cubes")
SUBDIVS = (1, 2, 4, 8)
GRID = 70
WIDTH = 1024
REPEATS = 3
#: The paper's figures (§4.2): bt is 1.76–2.46× faster at 8×8.
PAPER = {"grid": 70, "bt_over_rt_8x8": (1 / 2.46, 1 / 1.76), "speedup_8x8": (1.76, 2.46), "width": 1024,
         "axis_max_s": 10000}


def settings(quick: bool) -> dict:
    tiny = harness.tiny()
    return {"scenes": ("cubes",) if tiny else SCENES, "width": 32 if tiny else 64 if quick else WIDTH,
            "subdivs": (1, 8) if tiny else SUBDIVS, "grid": GRID, "repeats": 1 if quick else REPEATS}


def summarise(rows: list[dict], scenes, subdivs) -> dict:
    out = {}
    for name in scenes:
        rp = {(r["method"], r["subdiv"]): r["rays_per_pixel"] for r in rows if r["scene"] == name}
        t = {(r["method"], r["subdiv"]): r["time_s"] for r in rows if r["scene"] == name}
        mm = sweep.mitsuba_method([r for r in rows if r["scene"] == name])
        out[name] = {"bt_over_rt": {f"{n}x{n}": sweep.ratio(rows, name, GRID, n) for n in subdivs},
                     "mitsuba_method": mm,
                     "rt_over_mitsuba": {f"{n}x{n}": sweep.ratio(rows, name, GRID, n, "rt", mm) if mm else None
                                         for n in subdivs},
                     "bt_over_mitsuba": {f"{n}x{n}": sweep.ratio(rows, name, GRID, n, "bt", mm) if mm else None
                                         for n in subdivs},
                     "time_s": {m: {f"{n}x{n}": t.get((m, n)) for n in subdivs}
                                for m in ("rt", "bt", *([mm] if mm else []))},
                     "rays_per_pixel": {m: {f"{n}x{n}": rp.get((m, n)) for n in subdivs} for m in ("rt", "bt")}}
    return out


def plot(rows: list[dict], scenes, out, width: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for stem, key, ylabel in (("fig14", "time_s", "render time [s]"),
                              ("fig14_rays", "rays_per_pixel", "camera rays per pixel")):
        fig, axs = plt.subplots(1, len(scenes), figsize=(6.0 * len(scenes), 4.2), dpi=100, squeeze=False)
        for ax, name, tag in zip(axs[0], scenes, "ab"):
            for m in ("rt", "bt", *sweep.MITSUBA_METHODS):
                pts = sorted((r["subdiv"], r[key]) for r in rows if r["scene"] == name and r["method"] == m)
                if pts and not (m in sweep.MITSUBA_METHODS and key == "rays_per_pixel"):
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], **sweep.STYLE[m])
            subdivs = sorted({r["subdiv"] for r in rows})
            ax.set_xscale("log", base=2)
            ax.set_xticks(subdivs, [f"{n}x{n}" for n in subdivs])
            ax.set_xlabel("pixel subdivisions (the limit for beam tracing)")
            ax.set_ylabel(ylabel)
            if key == "rays_per_pixel":
                ax.set_yscale("log")
            else:
                ax.set_ylim(bottom=0)
            ax.set_title(f"{tag}: {name}, {width}², grid {GRID}³", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        harness.save_plot(fig, out / f"{stem}.png")


def main(quick: bool = False, force: bool = False, engine=None) -> dict:
    """Measure and write the figure; its points run by ``engine`` (:mod:`experiments.cluster`; None: here)."""
    cfg = settings(quick)
    out = result_dir(NAME, quick)
    rows = []
    for name in cfg["scenes"]:
        s = harness.load(name, cfg["width"])
        rows += sweep.measure(s, [GRID], cfg["subdivs"], ("rt", "bt"), cfg["repeats"], mitsuba=True,
                              cache=harness.Cache(out / "points", force), progress=not quick, engine=engine)
    summary = summarise(rows, cfg["scenes"], cfg["subdivs"])
    write_rows(out, NAME, rows, {**cfg, "timing": "median render_s after one warm-up, interleaved, on one worker "
                                                   "per point (host, cpu, backend, threads, worker in each row)",
                                 "mitsuba": f"Mitsuba 3 stock direct, regular NxN, N² spp, in each point "
                                            f"(reference.stock; {CAVEAT})"})
    harness.write_json(out / "summary.json", {"paper": PAPER, "ours": summary, "settings": cfg})
    plot(rows, cfg["scenes"], out, cfg["width"])
    for name, v in summary.items():
        print(f"  {name}: bt/rt " + ", ".join(f"{k} {x:.2f}" for k, x in v["bt_over_rt"].items() if x))
    return summary


def report(results: Path) -> list[str]:
    """bt/rt per subdivision and rays per pixel, per scene, beside the paper's 8×8 range."""
    s = harness.summary(results, NAME)
    p, ours, cfg = s["paper"], s["ours"], s["settings"]
    lo, hi = p["bt_over_rt_8x8"]
    f = harness.fmt
    keys = [f"{n}x{n}" for n in cfg["subdivs"]]
    out = [f"{cfg['width']}², grid {cfg['grid']}³, median of {cfg['repeats']} interleaved runs after a warm-up.", "",
           "| scene | " + " | ".join(f"bt/rt {k}" for k in keys) + " | paper bt/rt 8x8 | "
           + " | ".join(f"rays/px rt, bt {k}" for k in keys) + " |",
           "| --- | " + " | ".join("---" for _ in keys) + " | --- | " + " | ".join("---" for _ in keys) + " |"]
    for name, v in ours.items():
        out.append(f"| {name} | " + " | ".join(f(v["bt_over_rt"][k]) for k in keys)
                   + f" | {lo:.2f}–{hi:.2f} (1.76–2.46× faster) | "
                   + " | ".join(f"{f(v['rays_per_pixel']['rt'][k], '.1f')}, {f(v['rays_per_pixel']['bt'][k], '.2f')}"
                                for k in keys) + " |")
    out += [""] + mitsuba_table(ours, keys)
    out += ["", harness.image_link("fig14/fig14.png", "Fig. 14"), "",
            harness.image_link("fig14/fig14_rays.png", "Fig. 14 rays"), ""]
    sent = []
    for name, v in ours.items():
        mm = v.get("mitsuba_method", "mitsuba")
        bm = bt_over_mitsuba(v, "8x8")
        if bm is not None:
            how = "faster" if harness.verdict(bm, 1.0) == "better" else "slower"
            sent.append(f"On `{name}` at 8×8 the beam tracer takes {bm:.2f}× the time of {sweep.mitsuba_name(mm)} "
                        f"at regular 8×8 on the same sample positions ({how}).")
        r8 = v["bt_over_rt"].get("8x8")
        r1 = v["bt_over_rt"].get("1x1")
        if r8 is not None:
            faster = harness.verdict(r8, 1.0) == "better"
            speed = f"{1 / r8:.2f}× faster" if faster else f"{r8:.2f}× slower"
            where = harness.verdict(r8, (lo, hi), words=("below", "within", "above"))
            sent.append(f"On `{name}` at 8×8 bt/rt is {r8:.2f} (beam tracing {speed}), {where} the paper's "
                        f"{lo:.2f}–{hi:.2f}" + (", and better than it." if where == "below" else "."))
        if r1 is not None and r8 is not None:
            gains = harness.verdict(r8, r1) == "better"
            sent.append(f"The ratio goes from {r1:.2f} at 1×1 to {r8:.2f} at 8×8: "
                        + ("the beam tracer gains with the subdivision, as in the paper." if gains
                           else "the beam tracer does not gain with the subdivision, unlike the paper."))
        rb, rr = v["rays_per_pixel"]["bt"].get("8x8"), v["rays_per_pixel"]["rt"].get("8x8")
        if rb and rr:
            sent.append(f"It traces {rb:.2f} camera rays per pixel against the ray tracer's {rr:.0f}.")
    if cfg["width"] != p["width"]:
        sent.append(f"These are {cfg['width']}² renders (the paper's are {p['width']}²): not comparable.")
    return out + [harness.sentences(*sent)]


def mitsuba_table(ours: dict, keys: list[str]) -> list[str]:
    """Times of rt, bt and Mitsuba per subdivision and bt over Mitsuba, per scene (Markdown), with
    Mitsuba's line named for what it timed (:func:`experiments.sweep.mitsuba_name`)."""
    mm = next((v.get("mitsuba_method", "mitsuba") for v in ours.values()
               if v.get("mitsuba_method", "mitsuba") in v["time_s"]), None)
    if mm is None:
        return []
    head = {"direct": "Mitsuba stock direct [s]", "mitsuba": "reference integrator (ours, Python) [s]"}[mm]
    f = harness.fmt
    stale = (" These results were measured before Mitsuba's own speed was: rerun `beamtracer reproduce fig14` "
             "for its stock `direct` integrator." if mm == "mitsuba" else "")
    out = [f"Mitsuba's line: {sweep.mitsuba_name(mm)}, regular N×N (N² spp).{stale}", "",
           f"| scene | subdivision | rt [s] | bt [s] | {head} | bt / Mitsuba |", "| --- | --- | --- | --- | --- | --- |"]
    for name, v in ours.items():
        t = v["time_s"]
        for k in keys:
            out.append(f"| {name} | {k} | {f(t['rt'].get(k), '.3f')} | {f(t['bt'].get(k), '.3f')} | "
                       f"{f(t.get(mm, {}).get(k), '.3f')} | {f(bt_over_mitsuba(v, k))} |")
    return out


def bt_over_mitsuba(v: dict, k: str) -> float | None:
    """bt's time over Mitsuba's at subdivision ``k`` of a scene's summary ``v``: the ratio measured
    within the point (:func:`experiments.sweep.ratio`, None across machines) where the summary has
    it, else (results written before, measured in one process) the quotient of the two times."""
    if "bt_over_mitsuba" in v:
        return v["bt_over_mitsuba"].get(k)
    t = v["time_s"]
    a, m = t["bt"].get(k), t.get(v.get("mitsuba_method", "mitsuba"), {}).get(k)
    return a / m if a and m else None


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report, points=True)
