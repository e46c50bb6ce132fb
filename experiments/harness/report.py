"""The experiment registry's entry and the report's pieces: verdicts, rows by label, sections
(DESIGN §8)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path



from .renders import REFERENCE_INTEGRATOR, VS_ANALYTIC
# ----------------------------------------------------------------------------
#  The registry's entry
# ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Experiment:
    """One experiment of ``beamtracer reproduce``; each module of ``experiments/`` that runs
    under it defines one as ``EXPERIMENT``, and :data:`experiments.runner.EXPERIMENTS` lists
    them in run order.

    Attributes:
        name: its name on the command line and its folder, ``results/<name>/``.
        run: ``run(quick=False, force=False)``: measure and write ``results/<name>/``, reusing
            what is on disk unless ``force``.
        title: the heading of its section in ``REPORT.md``.
        claim: the paper's claim it checks, in the paper's words, with its section (None: none).
        report: ``report(results) -> lines``: the body of its section, from the results folder
            (``results/`` or ``results/quick/``); raises :class:`NotRun` when its results are not
            there, :class:`MissingRow` when a row it needs is not (see :func:`section`). None: no
            section.
        not_run: what to run when its results are missing, as Markdown (default:
            ```beamtracer reproduce <name>```).
        points: its ``run`` also takes ``engine=`` (:mod:`experiments.cluster`): its timing points
            go to a Dask cluster under ``reproduce --scheduler``/``--workers``; the others run in
            the client's process.
        by_default: whether ``beamtracer reproduce`` without names runs it (False: a long
            benchmark, run when named; its report section is written all the same).
    """

    name: str
    run: Callable[..., object]
    title: str = ""
    claim: str | None = None
    report: Callable[[Path], list[str]] | None = None
    not_run: str | None = None
    points: bool = False
    by_default: bool = True


# ----------------------------------------------------------------------------
#  The report's pieces
# ----------------------------------------------------------------------------

class NotRun(LookupError):
    """An experiment's results are not on disk."""


class MissingRow(LookupError):
    """A row that a report paragraph needs is not in the results (a label renamed since they were
    written, or results of an older run)."""

    def __init__(self, label: str):
        super().__init__(label)
        self.label = label


def summary(results: Path, name: str, file: str | None = None) -> dict:
    """``results/<name>/summary.json`` (else ``<name>.json``), or ``results/<name>/<file>``;
    :class:`NotRun` when it is not there."""
    files = (file,) if file else ("summary.json", f"{name}.json")
    for f in (results / name / n for n in files):
        if f.exists():
            return json.loads(f.read_text())
    raise NotRun(name)


def row(rows: list[dict], label: str) -> dict:
    """The row of ``rows`` whose ``label`` is ``label``; :class:`MissingRow` when there is none.

    Report paragraphs name rows by the constants that their experiment's specs are built
    from, so a renamed label renames both; results written before the rename lack the row,
    and the report says so (:func:`section`) instead of dropping the paragraph.
    """
    r = next((r for r in rows if r.get("label") == label), None)
    if r is None:
        raise MissingRow(label)
    return r


def verdict(x, ref, *, lower_is_better: bool = True, noise: float = 0.0,
            words: tuple[str, str, str] = ("better", "the same", "worse")) -> str:
    """How a measured ``x`` compares with ``ref``: the one comparison behind every agree/disagree
    sentence of the report.

    Args:
        x: the measured value (None: ``"not measured"``).
        ref: a value (``x`` is the same when within ``noise`` of it) or a range ``(lo, hi)``
            (the same when inside it, ends included).
        lower_is_better: which side of ``ref`` is better (times, ratios of times, errors: lower;
            PSNR: higher).
        noise: the difference below which two values are the same (e.g. timing noise, 0.005 dB).
        words: what to say when better, the same, worse (e.g. ``("below", "within", "above")``).
    """
    if x is None or ref is None:
        return "not measured"
    lo, hi = ref if isinstance(ref, (tuple, list)) else (ref - noise, ref + noise)
    if lo <= x <= hi:
        return words[1]
    below = x < lo
    return words[0] if below == lower_is_better else words[2]


def fmt(x, spec: str = ".2f") -> str:
    """A number for a table cell; ``–`` when missing."""
    return "–" if x is None else format(x, spec)


def image_link(rel: str, alt: str) -> str:
    return f"![{alt}]({rel})"


def sentences(*parts: str) -> str:
    """One paragraph from its sentences, empty ones left out."""
    return " ".join(p for p in parts if p)


def section(e: Experiment, results: Path) -> list[str]:
    """The section of ``REPORT.md`` of experiment ``e``: its heading, the paper's claim, and
    the body from ``e.report``; "Not run" when its results are missing, and a bold line naming
    the row when a row that its paragraph needs is missing (also printed)."""
    out = [f"## {e.title}", ""]
    if e.claim:
        out += [f"The paper: {e.claim}", ""]
    try:
        body = e.report(results)
    except NotRun:
        body = [f"Not run ({e.not_run or f'`beamtracer reproduce {e.name}`'})."]
    except MissingRow as m:
        body = [missing_row(e.name, m.label)]
    while body and body[-1] == "":
        body = body[:-1]
    return out + body + [""]


def missing_row(name: str, label: str) -> str:
    """The line that replaces a paragraph whose row ``label`` is missing from ``name``'s results."""
    print(f"  warning: REPORT.md: {name}: missing row {label!r} (rerun `beamtracer reproduce {name}`)",
          file=sys.stderr)
    return (f"**Missing row `{label}` in the results of `{name}`: its paragraph cannot be written "
            f"(rerun `beamtracer reproduce {name}`).**")


def paragraph(name: str, write: Callable[[], str]) -> str:
    """``write()``, or the :func:`missing_row` line when a row it needs is missing."""
    try:
        return write()
    except MissingRow as m:
        return missing_row(name, m.label)


def image_report(name: str, title: str, results: Path,
                 write: Callable[[list[dict], dict], str]) -> list[str]:
    """The body of an image experiment's section (:func:`run_images`' ``summary.json``): its
    settings, the analytic reference's line (:func:`analytic_line`), a table of every row, the
    panel, and the paragraph ``write(rows, summary)``."""
    s = summary(results, name)
    rows, gt, settings = s["rows"], s["ground_truth"], s["settings"]
    detection = any(r.get("objects_rate") is not None for r in rows)
    out = [f"`{settings['scene']}` at {settings['width']}×{settings['height']}, against a Mitsuba ground truth of {gt['spp']} spp "
           f"(mean relative standard error {gt['mean_rel_se']:.2e}); times are of one render each, kernel "
           f"compilation included (not interleaved; Figs. 13 and 14 hold the careful timings). Rows named Mitsuba, "
           f"and the ground truth, are rendered by the {REFERENCE_INTEGRATOR}: our shading model on Mitsuba's ray "
           f"casting, whose times are not Mitsuba's own speed (for that, see its stock `direct` integrator in "
           f"Figs. 13 and 14).", ""]
    out += [analytic_line(s.get("analytic"), rows), ""]
    out += image_table(rows, detection, s.get("analytic"), gt)
    out += ["", image_link(f"{name}/{name}_panel.png", title), ""]
    return out + [paragraph(name, lambda: write(rows, s))]


#: The columns of :func:`image_table` against the analytic reference, shown when the rows have them.
ANALYTIC_COLUMNS = {"psnr" + VS_ANALYTIC: ("PSNR vs analytic", ".2f"),
                    "psnr_edges" + VS_ANALYTIC: ("PSNR edges vs analytic", ".2f"),
                    "ciede2000" + VS_ANALYTIC: ("ΔE00 vs analytic", ".3f"),
                    "rmse" + VS_ANALYTIC: ("RMSE vs analytic", ".2e")}


def analytic_line(a: dict | None, rows: list[dict]) -> str:
    """What the section says of the analytic reference (DESIGN §7.1): where it covers the scene,
    its share of exact pixels, the ground truth's own PSNR and RMSE against it (the floor of every
    PSNR against the ground truth) and the rows whose PSNR against the ground truth is within 3 dB of
    that floor; why not where it does not; that the results predate it where they have no record."""
    if a is None:
        return ("These results have no errors against the analytic reference (DESIGN §7.1): they were written "
                "before the figures read it; rerun the experiment for its columns.")
    if not a.get("covered"):
        return f"No errors against the analytic reference (DESIGN §7.1): {a.get('why')}."
    floor = a["psnr" + VS_ANALYTIC]
    near = [r["label"] for r in rows if r.get("psnr") is not None and floor is not None and r["psnr"] >= floor - 3.0]
    return sentences(
        f"Columns \"vs analytic\" are against the analytic reference at the same size (DESIGN §7.1; computed in "
        f"{a['render_s']:.1f} s, exact in {100 * a['exact_share']:.1f} % of the pixels, "
        + ("the rest sampled inside their pieces: glass, image textures, checkerboards near their horizon, "
            "sphere-light pieces past the bounded path's limits)."
           if a["exact_share"] < 1.0 else "nothing sampled).")
        + f" The ground truth itself is at {fmt(floor)} dB PSNR against it "
          f"(RMSE {fmt(a['rmse' + VS_ANALYTIC], '.2e')}).",
        (f"Within 3 dB of that, the PSNR against the ground truth of {', '.join(near)} measures the ground "
         "truth's noise as much as the render's error: read it against the analytic reference."
         if near else "Every render's PSNR against the ground truth is more than 3 dB below it."))


def image_table(rows: list[dict], detection: bool, analytic: dict | None = None, gt: dict | None = None) -> list[str]:
    """A Markdown table of :func:`run_images`' rows: time, rays, metrics, detection rates, and where
    the rows have them the errors against the analytic reference (:data:`ANALYTIC_COLUMNS`), with
    the ground truth's own as a last row (``analytic``: :func:`analytic_record`; ``gt``: its spp)."""
    cols = ["render_s", "rays_per_pixel", "psnr", "ssim", "ciede2000", "flip", "relmse", "psnr_edges"]
    head = ["render [s]", "camera rays/px", "PSNR", "SSIM", "ΔE00", "FLIP", "relMSE", "PSNR edges"]
    spec_of = {"render_s": ".2f", "rays_per_pixel": ".2f", "psnr": ".2f", "ssim": ".4f", "ciede2000": ".3f",
               "flip": ".4f", "relmse": ".2e", "psnr_edges": ".2f", "objects_rate": ".3f", "shadows_rate": ".3f"}
    if any("psnr" + VS_ANALYTIC in r for r in rows):
        cols += list(ANALYTIC_COLUMNS)
        head += [h for h, _ in ANALYTIC_COLUMNS.values()]
        spec_of.update({k: f for k, (_, f) in ANALYTIC_COLUMNS.items()})
    if detection:
        cols += ["objects_rate", "shadows_rate"]
        head += ["small objects seen", "small shadows seen"]
    out = ["| render | " + " | ".join(head) + " |", "| --- |" + " --- |" * len(head)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c)
            if c in ("objects_rate", "shadows_rate") and v is not None:
                k = c.split("_")[0]
                cells.append(f"{v:.3f} ({r[k + '_seen_by_both']}/{r[k + '_seen_by_ref']})")
            else:
                cells.append(fmt(v, spec_of[c]) if isinstance(v, (int, float)) or v is None else str(v))
        out.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    if analytic and analytic.get("covered") and "psnr" + VS_ANALYTIC in cols:
        cells = [fmt(analytic.get(c), spec_of[c]) if c in ANALYTIC_COLUMNS else "–" for c in cols]
        spp = f" ({gt['spp']} spp)" if gt and gt.get("spp") else ""
        out.append(f"| ground truth{spp} | " + " | ".join(cells) + " |")
    return out


def psnr_sentence(rows: list[dict], a: str, b: str) -> str:
    """"<a> has a PSNR of … against <b>'s … (better / worse / the same to 0.01 dB), mean ΔE00 …", and
    where the rows have them the same two PSNRs against the analytic reference."""
    ra, rb = row(rows, a), row(rows, b)
    how = verdict(ra["psnr"], rb["psnr"], lower_is_better=False, noise=0.005,
                  words=("better", "the same to 0.01 dB", "worse"))
    text = (f"{a} has a PSNR of {ra['psnr']:.2f} dB against {b}'s {rb['psnr']:.2f} dB "
            f"({how}), mean ΔE00 {ra['ciede2000']:.3f} against {rb['ciede2000']:.3f}.")
    k = "psnr" + VS_ANALYTIC
    if ra.get(k) is None or rb.get(k) is None:
        return text
    again = verdict(ra[k], rb[k], lower_is_better=False, noise=0.005, words=("better", "the same to 0.01 dB", "worse"))
    return text + (f" Against the analytic reference: {ra[k]:.2f} dB against {rb[k]:.2f} dB ({again}"
                   + ("" if again == how else f", not {how} as against the ground truth") + ").")


def model_sentence(rows: list[dict], pairs: list[tuple[str, str]]) -> str:
    """"Under the paper's model of sphere lights … <a>: … dB (exact model: … dB)": per
    ``(exact label, paper label)`` pair, the PSNR of both against the ground truth, and whether the
    exact model is better (the ground truth estimates the exact irradiance, DESIGN §2)."""
    parts, better = [], []
    for exact, paper in pairs:
        re_, rp = row(rows, exact), row(rows, paper)
        parts.append(f"{exact}: {rp['psnr']:.2f} dB (exact model: {re_['psnr']:.2f} dB)")
        better.append(verdict(re_["psnr"], rp["psnr"], lower_is_better=False, noise=0.005))
    how = ("the exact model is better in every pair" if all(b == "better" for b in better) else
           "the exact model is not better in every pair (" + ", ".join(better) + ")")
    return (f"Under the paper's model of sphere lights (the centre's I cos θ / r² times the visible solid-angle "
            f"fraction, paper §3.2) the PSNR against the ground truth is: " + "; ".join(parts) + f": {how}.")


def below_paper_size(settings: dict) -> str:
    """The caveat of an image of the paper's scenes rendered below its 1024²."""
    if settings["width"] >= 1024:
        return ""
    return (f"At {settings['width']}² (not the paper's 1024²) the paper's small objects are far below a pixel; "
            "these figures check the pipeline, not the paper.")
