"""``results/REPORT.md``: the paper's numbers and ours side by side, figure by figure (issue 7, point 3).

Reads what the figure scripts wrote (``results/<name>/summary.json`` or
``<name>.json``; ``results/quick/`` for ``--quick``) and writes one section
per figure: a table of the paper's figures beside ours (best grid resolution,
bt/rt ratios at 1×1 and 8×8, detection rates, soft-shadow cost, texture
error), the plots and panels embedded by relative links, and one paragraph
saying where we agree with the paper and where not. Every sentence of that
paragraph is a template filled with the measured values; which template is
used is decided by comparing the numbers, never written by hand. A figure
whose results are missing gets a line saying so.

Run last by ``beamtracer reproduce`` (also ``beamtracer reproduce report``).
"""

from __future__ import annotations

import json
from pathlib import Path

from beamtracer import provenance
from beamtracer.common import atomic_write_text

from .paths import RESULTS

NAME = "report"


def _load(d: Path, name: str):
    for f in (d / name / "summary.json", d / name / f"{name}.json"):
        if f.exists():
            return json.loads(f.read_text())
    return None


def _f(x, fmt: str = ".2f") -> str:
    return "–" if x is None else format(x, fmt)


def _img(rel: str, alt: str) -> str:
    return f"![{alt}]({rel})"


def _within(x, lo, hi) -> str:
    if x is None:
        return "not measured"
    return "within" if lo <= x <= hi else ("below" if x < lo else "above")


# ----------------------------------------------------------------------------
#  Sections
# ----------------------------------------------------------------------------

def fig13(d: Path) -> list[str]:
    s = _load(d, "fig13")
    out = ["## Figure 13: time against grid resolution (no antialiasing)", ""]
    if s is None:
        return out + ["Not run (`beamtracer reproduce fig13`).", ""]
    p, ours, st = s["paper"], s["ours"], s["settings"]
    lo, hi = p["bt_over_rt_at_best"]
    out += [f"{st['width']}², subdivision 1×1, grids {', '.join(map(str, st['grids']))}, "
            f"median of {st['repeats']} interleaved runs after a warm-up (render phase only).", "",
            "| scene | best grid rt (paper) | best grid bt (paper) | bt/rt at best (paper) | bt/rt at 70 | "
            "rt at best [s] | bt at best [s] | Mitsuba 1 spp [s] | grid 70 build [s] |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, v in ours.items():
        out.append(f"| {name} | {v['best_grid_rt']} ({p['best_grid']}) | {v['best_grid_bt']} ({p['best_grid']}) | "
                   f"{_f(v['bt_over_rt_best'])} ({lo}–{hi}) | {_f(v['bt_over_rt_at_70'])} | {_f(v['rt_best_s'], '.3f')} | "
                   f"{_f(v['bt_best_s'], '.3f')} | {_f(v['mitsuba_s'], '.3f')} | {_f(v['build_s_at_70'], '.3f')} |")
    out += ["", _img("fig13/fig13.png", "Fig. 13"), "", _img("fig13/fig13_ratio.png", "Fig. 13 ratio"), ""]
    sent = []
    for name, v in ours.items():
        same = v["best_grid_rt"] == p["best_grid"] and v["best_grid_bt"] == p["best_grid"]
        sent.append(f"On `{name}` the fastest grid is {v['best_grid_rt']}³ for ray tracing and {v['best_grid_bt']}³ "
                    f"for beam tracing ({'as' if same else 'the paper found 70³ for both; not as'} in the paper).")
        r = v["bt_over_rt_best"]
        if r is not None:
            where = _within(r, lo, hi)
            verdict = ("so, as in the paper, the beam tracer costs more than the ray tracer without antialiasing"
                       if r > 1 else "so, unlike the paper, the beam tracer is not slower than the ray tracer "
                       "without antialiasing")
            sent.append(f"There bt/rt is {r:.2f}, {where} the paper's {lo}–{hi}, {verdict}.")
        if v.get("rt_over_mitsuba_at_70") is not None:
            sent.append(f"Our ray tracer takes {v['rt_over_mitsuba_at_70']:.2f}× Mitsuba's time for the same "
                        f"1-spp image at grid 70.")
    if st["width"] != p["width"]:
        sent.append(f"These are {st['width']}² renders (the paper's are {p['width']}²): at this size fixed costs "
                    f"(kernel launches, tile bookkeeping) weigh more, and the ratios are not comparable.")
    return out + [" ".join(sent), ""]


def fig14(d: Path) -> list[str]:
    s = _load(d, "fig14")
    out = ["## Figure 14: time against pixel subdivision (grid 70³)", ""]
    if s is None:
        return out + ["Not run (`beamtracer reproduce fig14`).", ""]
    p, ours, st = s["paper"], s["ours"], s["settings"]
    lo, hi = p["bt_over_rt_8x8"]
    keys = [f"{n}x{n}" for n in st["subdivs"]]
    out += [f"{st['width']}², grid {st['grid']}³, median of {st['repeats']} interleaved runs after a warm-up.", "",
            "| scene | " + " | ".join(f"bt/rt {k}" for k in keys) + " | paper bt/rt 8x8 | "
            + " | ".join(f"rays/px rt, bt {k}" for k in keys) + " |",
            "| --- | " + " | ".join("---" for _ in keys) + " | --- | " + " | ".join("---" for _ in keys) + " |"]
    for name, v in ours.items():
        out.append(f"| {name} | " + " | ".join(_f(v["bt_over_rt"][k]) for k in keys)
                   + f" | {lo:.2f}–{hi:.2f} (1.76–2.46× faster) | "
                   + " | ".join(f"{_f(v['rays_per_pixel']['rt'][k], '.1f')}, {_f(v['rays_per_pixel']['bt'][k], '.2f')}"
                                for k in keys) + " |")
    out += ["", _img("fig14/fig14.png", "Fig. 14"), "", _img("fig14/fig14_rays.png", "Fig. 14 rays"), ""]
    sent = []
    for name, v in ours.items():
        r8 = v["bt_over_rt"].get("8x8")
        r1 = v["bt_over_rt"].get("1x1")
        if r8 is not None:
            speed = f"{1 / r8:.2f}× faster" if r8 < 1 else f"{r8:.2f}× slower"
            sent.append(f"On `{name}` at 8×8 bt/rt is {r8:.2f} (beam tracing {speed}), "
                        f"{_within(r8, lo, hi)} the paper's {lo:.2f}–{hi:.2f}"
                        + (", and better than it." if r8 < lo else "."))
        if r1 is not None and r8 is not None:
            sent.append(f"The ratio goes from {r1:.2f} at 1×1 to {r8:.2f} at 8×8: "
                        + ("the beam tracer gains with the subdivision, as in the paper." if r8 < r1
                           else "the beam tracer does not gain with the subdivision, unlike the paper."))
        rb, rr = v["rays_per_pixel"]["bt"].get("8x8"), v["rays_per_pixel"]["rt"].get("8x8")
        if rb and rr:
            sent.append(f"It traces {rb:.2f} camera rays per pixel against the ray tracer's {rr:.0f}.")
    if st["width"] != p["width"]:
        sent.append(f"These are {st['width']}² renders (the paper's are {p['width']}²): not comparable.")
    return out + [" ".join(sent), ""]


def _image_table(rows: list[dict], detection: bool) -> list[str]:
    cols = ["render_s", "rays_per_pixel", "psnr", "ssim", "ciede2000", "flip", "relmse", "psnr_edges"]
    head = ["render [s]", "camera rays/px", "PSNR", "SSIM", "ΔE00", "FLIP", "relMSE", "PSNR edges"]
    if detection:
        cols += ["objects_rate", "shadows_rate"]
        head += ["small objects seen", "small shadows seen"]
    out = ["| render | " + " | ".join(head) + " |", "| --- |" + " --- |" * len(head)]
    fmt = {"render_s": ".2f", "rays_per_pixel": ".2f", "psnr": ".2f", "ssim": ".4f", "ciede2000": ".3f",
           "flip": ".4f", "relmse": ".2e", "psnr_edges": ".2f", "objects_rate": ".3f", "shadows_rate": ".3f"}
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            if c in ("objects_rate", "shadows_rate") and v is not None:
                k = c.split("_")[0]
                cells.append(f"{v:.3f} ({r[k + '_seen_by_both']}/{r[k + '_seen_by_ref']})")
            else:
                cells.append(_f(v, fmt[c]) if isinstance(v, (int, float)) or v is None else str(v))
        out.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    return out


def _by(rows, label):
    return next((r for r in rows if r["label"] == label), None)


def _psnr_sentence(rows, a, b) -> str:
    ra, rb = _by(rows, a), _by(rows, b)
    if not ra or not rb:
        return ""
    d = ra["psnr"] - rb["psnr"]
    how = "the same to 0.01 dB" if abs(d) < 0.005 else ("better" if d > 0 else "worse")
    return (f"{a} has a PSNR of {ra['psnr']:.2f} dB against {b}'s {rb['psnr']:.2f} dB "
            f"({how}), mean ΔE00 {ra['ciede2000']:.3f} against {rb['ciede2000']:.3f}.")


def image(d: Path, name: str, heading: str, paper_text: str) -> list[str]:
    s = _load(d, name)
    out = [f"## {heading}", "", f"The paper: {paper_text}", ""]
    if s is None:
        return out + [f"Not run (`beamtracer reproduce {name}`).", ""]
    rows, gt, st = s["rows"], s["ground_truth"], s["settings"]
    detection = any(r.get("objects_rate") is not None for r in rows)
    out += [f"`{st['scene']}` at {st['width']}×{st['height']}, against a Mitsuba ground truth of {gt['spp']} spp "
            f"(mean relative standard error {gt['mean_rel_se']:.2e}); times are of one render each, kernel "
            f"compilation included (not interleaved; Figs. 13 and 14 hold the careful timings).", ""]
    out += _image_table(rows, detection) + ["", _img(f"{name}/{name}_panel.png", heading), ""]
    sent = []
    if name == "image1":
        bt8, rt8 = _by(rows, "bt 8x8"), _by(rows, "rt adaptive 8x8")
        if bt8 and rt8 and bt8.get("objects_rate") is not None:
            full = bt8["objects_rate"] == 1.0 and (bt8["shadows_rate"] in (None, 1.0))
            sent.append(f"The beam tracer at most 8×8 shows {bt8['objects_seen_by_both']} of the "
                        f"{bt8['objects_seen_by_ref']} small objects and {bt8['shadows_seen_by_both']} of the "
                        f"{bt8['shadows_seen_by_ref']} small shadows that the reference shows; adaptive ray tracing "
                        f"up to 8×8 shows {rt8['objects_seen_by_both']} and {rt8['shadows_seen_by_both']}.")
            sent.append("As in the paper, the beam tracer finds all of them." if full else
                        "Unlike the paper's claim, the beam tracer does not find all of them here.")
            sent.append("As in the paper, adaptive ray tracing misses some." if rt8["objects_rate"] < 1.0
                        or (rt8["shadows_rate"] or 1.0) < 1.0 else "Unlike the paper, adaptive ray tracing misses none.")
            sent.append(f"bt 8×8 took {bt8['render_s']:.2f} s, adaptive rt {rt8['render_s']:.2f} s.")
        sent.append(_psnr_sentence(rows, "bt 8x8", "rt adaptive 8x8"))
    elif name == "image2":
        bt8, rt8 = _by(rows, "bt 8x8"), _by(rows, "rt 8x8")
        if bt8 and rt8:
            sent.append(f"The beam tracer renders reflection, refraction and the soft shadow at "
                        f"{bt8['psnr']:.2f} dB PSNR against the ground truth (rt 8×8: {rt8['psnr']:.2f} dB) in "
                        f"{bt8['render_s']:.2f} s (rt 8×8: {rt8['render_s']:.2f} s, bt/rt "
                        f"{bt8['render_s'] / rt8['render_s']:.2f}).")
    elif name == "image3":
        bt8, rt8 = _by(rows, "bt 8x8"), _by(rows, "rt 8x8")
        if bt8 and rt8:
            sent.append(f"bt at most 8×8 took {bt8['render_s']:.2f} s with {bt8['rays_per_pixel']:.2f} camera rays "
                        f"per pixel, rt 8×8 {rt8['render_s']:.2f} s (bt/rt {bt8['render_s'] / rt8['render_s']:.2f}).")
            sent.append(_psnr_sentence(rows, "bt 8x8", "rt 8x8"))
    elif name == "image4":
        st8, bt8 = _by(rows, "rt 8x8, 8x8 light samples"), _by(rows, "bt 8x8")
        if st8 and bt8:
            cheaper = bt8["render_s"] < st8["render_s"]
            sent.append(f"Soft-shadow cost: stochastic ray tracing with 8×8 light samples took {st8['render_s']:.2f} s, "
                        f"the beam tracer {bt8['render_s']:.2f} s (bt/rt {bt8['render_s'] / st8['render_s']:.2f}); "
                        + ("as in the paper, the beam tracer is cheaper" if cheaper
                           else "unlike the paper, the beam tracer is not cheaper") + ".")
            sent.append(_psnr_sentence(rows, "bt 8x8", "rt 8x8, 8x8 light samples"))
            one = _by(rows, "rt 8x8, 1 light sample")
            if one:
                sent.append(f"At the same one shadow sample per sample, rt 8×8 took {one['render_s']:.2f} s "
                            f"(bt/rt {bt8['render_s'] / one['render_s']:.2f}).")
                sent.append(_psnr_sentence(rows, "bt 8x8", "rt 8x8, 1 light sample"))
            if "light_subdiv" not in (bt8.get("settings") or {}):
                sent.append("This beam tracer ran without sphere-light beams (no `light_subdiv`): it samples "
                            "soft shadows as the ray tracer with one light sample does, not as the paper's §3.")
    elif name == "textures":
        v = s.get("verdict") or {}
        if v:
            both = v["bt1_beats_rt8_psnr"] and v["bt1_beats_rt8_ciede2000"]
            sent.append(f"bt 1×1 (prefiltered lookups) reaches {v['bt1_psnr']:.2f} dB and ΔE00 {v['bt1_ciede2000']:.3f}; "
                        f"rt 8×8 (over-sampling) {v['rt8_psnr']:.2f} dB and {v['rt8_ciede2000']:.3f}.")
            sent.append("So prefiltering without over-sampling beats 8×8 over-sampling here, as the paper claims."
                        if both else
                        "So here prefiltering without over-sampling does not beat 8×8 over-sampling "
                        "against the box-filtered ground truth, contrary to the paper's claim.")
            sent.append(_psnr_sentence(rows, "bt 1x1", "rt 1x1"))
            sent.append(_psnr_sentence(rows, "bt 8x8", "bt 1x1"))
    if st["width"] < 1024 and name in ("image1", "image2", "image3"):
        sent.append(f"At {st['width']}² (not the paper's 1024²) the paper's small objects are far below a pixel; "
                    "these figures check the pipeline, not the paper.")
    return out + [" ".join(x for x in sent if x), ""]


def sweep_section(d: Path) -> list[str]:
    out = ["## Sweep: grid resolution × pixel subdivision", ""]
    folder = d / "sweep"
    parts = sorted(p for p in folder.glob("*/sweep.json")) if folder.exists() else []
    if not parts:
        return out + ["Not run (`beamtracer reproduce sweep`, or `beamtracer sweep SCENE`).", ""]
    for p in parts:
        rows = json.loads(p.read_text())
        rel = p.parent.relative_to(d).as_posix()
        name = rows[0]["scene"]
        out += [f"`{name}` at {rows[0]['width']}²: `{rel}/sweep.csv`.", ""]
        for stem in ("time_vs_grid", "time_vs_subdiv", "rays_vs_subdiv", "error_vs_subdiv"):
            if (p.parent / f"{stem}.png").exists():
                out.append(_img(f"{rel}/{stem}.png", stem))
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
            out.append(f"At {top}×{top} the best PSNR against the ground truth is {err['bt']['psnr']:.2f} dB for bt "
                       f"and {err['rt']['psnr']:.2f} dB for rt" + (
                           f": the beam tracer's PSNR is {gap:.1f} dB below the ray tracer's at the same limit."
                           if gap > 1 else "."))
        out.append("")
    return out


PAPER_IMAGE = {
    "image1": ("Image 1: the room, small objects and small shadows",
               "\"the problem of small objects and small shadows is entirely solved by our beam tracing\"; ray "
               "tracing with adaptive over-sampling up to 8×8 \"cannot solve the problem ... some small objects and "
               "small shadows are missed\" (§4.1)."),
    "image2": ("Image 2: reflection, refraction, soft shadows", "effects produced by the beam tracer, refraction "
               "\"as precise as the ray tracing algorithm\" (§4.1); no numbers."),
    "image3": ("Image 3: the town, bt at most 8×8", "the town rendered by the beam tracer with at most 8×8 "
               "sub-beams and point lights (§4.2); its times are those of Figs. 13 a, 14 a."),
    "image4": ("Image 4: soft shadows of a large light", "\"with large volumic light sources, the stochastic ray "
               "tracing uses a lot of rays ... too expensive ... our beam tracing can produce good quality soft "
               "shadows with a more reasonable cost\"; with small lights the beam tracer is \"more time "
               "consuming\" (§4.3); no numbers."),
    "textures": ("Textures: prefiltering against over-sampling", "the method \"is well adapted to texture "
                 "antialiasing with no over-sampling\" (§5); no numbers."),
}


def build(quick: bool = False) -> str:
    d = RESULTS / "quick" if quick else RESULTS
    lines = ["# Report: Ghazanfarpour & Hasenfratz 1998 reproduced", "",
             "Generated by `beamtracer reproduce" + (" --quick" if quick else "") + "` (`experiments/report.py`) "
             "from the results beside this file; every number and every agree/disagree sentence below is "
             "computed from them. Timings depend on the machine's load (2 shared cores here).", "",
             f"Commit `{provenance.commit()}`, CPU {provenance.cpu()}.", ""]
    lines += fig13(d) + fig14(d)
    for name, (heading, text) in PAPER_IMAGE.items():
        lines += image(d, name, heading, text)
    lines += sweep_section(d)
    return "\n".join(lines) + "\n"


def main(quick: bool = False, force: bool = False) -> Path:
    d = RESULTS / "quick" if quick else RESULTS
    d.mkdir(parents=True, exist_ok=True)
    path = d / "REPORT.md"
    atomic_write_text(path, build(quick))
    print(f"  wrote {path}")
    return path
