"""Textures: prefiltering against over-sampling for moiré (the paper's §5 claim).

The paper (§5): "this method is well adapted to texture antialiasing with no
over-sampling": a uniform region is shaded by known-object rays whose
texture lookups are prefiltered (mip-mapped over the region's footprint), so
the beam tracer without subdivision should not need 8×8 rays per pixel to
remove the moiré of a fine texture. Scene ``checker_grazing`` (a 10 cm
checkerboard plane to the horizon, one point light): bt 1×1, bt 8×8, rt 1×1,
rt 8×8 and Mitsuba ``ss8x8`` (point-sampled checkerboard, regular 8×8)
against the Mitsuba ground truth (1024 spp) and against the analytic reference (DESIGN §7.1:
the checker cells clipped exactly but near the horizon,
where a piece spanning more than 4,096 cells is sampled). Writes ``results/textures/``:
``textures.csv``/``.json`` (PSNR, mean CIEDE2000 and the rest),
``textures_panel.png`` (zooms at the moiré band), PNGs and ``meta.json``;
``summary.json`` says whether bt 1×1 beats rt 8×8, against each.
"""

from __future__ import annotations

from pathlib import Path

from .. import harness

NAME = "textures"
TITLE = "Textures: prefiltering against over-sampling"
CLAIM = "the method \"is well adapted to texture antialiasing with no over-sampling\" (§5); no numbers."
SCENE = "checker_grazing"
#: Row labels: the specs are built from them and the report's paragraph reads them.
BT_1X1, BT_8X8, RT_1X1, RT_8X8, MITSUBA_SS8X8 = "bt 1x1", "bt 8x8", "rt 1x1", "rt 8x8", "Mitsuba ss8x8"
SPECS = [harness.spec(BT_1X1, "bt", grid=8, subdiv=1),
         harness.spec(BT_8X8, "bt", grid=8, subdiv=8),
         harness.spec(RT_1X1, "rt", grid=8, subdiv=1),
         harness.spec(RT_8X8, "rt", grid=8, subdiv=8),
         harness.spec(MITSUBA_SS8X8, "mitsuba", mode="ss8x8", spp=64, seed=harness.MITSUBA_SEED)]
#: Crop centres as fractions of the image (x, y): the moiré band below the horizon, and nearer.
ZOOMS = ((0.5, 0.41), (0.25, 0.5), (0.5, 0.62))


def _zooms(scene, seen, gt, size):
    W, H = scene.camera.width, scene.camera.height
    return harness.crops_at([(int(fx * W), int(fy * H), f"at ({fx:g}, {fy:g})") for fx, fy in ZOOMS],
                            (H, W), size, len(ZOOMS))


def verdict(rows: list[dict]) -> dict:
    """Does bt 1×1 (prefiltered lookups) beat rt 8×8 (over-sampling), in PSNR and in mean CIEDE2000,
    against the ground truth and, where the rows have them, against the analytic reference
    (``*_vs_analytic``: the checkerboard computed exactly, DESIGN §7.1)?"""
    bt1, rt8 = harness.row(rows, BT_1X1), harness.row(rows, RT_8X8)
    out = {}
    for suffix in ("", harness.VS_ANALYTIC):
        p, d = "psnr" + suffix, "ciede2000" + suffix
        if bt1.get(p) is None or rt8.get(p) is None:
            continue
        out.update({"bt1_" + p: bt1[p], "rt8_" + p: rt8[p], "bt1_" + d: bt1[d], "rt8_" + d: rt8[d],
                    "bt1_beats_rt8_" + p: harness.verdict(bt1[p], rt8[p], lower_is_better=False) == "better",
                    "bt1_beats_rt8_" + d: harness.verdict(bt1[d], rt8[d]) == "better"})
    return out


def main(quick: bool = False, force: bool = False) -> dict:
    res = harness.run_images(NAME, SCENE, SPECS, quick, force, full_width=512, crops=_zooms, detection=False,
                             title="Textures: checkerboard at a grazing angle — prefiltering vs over-sampling")
    v = verdict(res["rows"])
    from beamtracer.paths import result_dir
    harness.write_json(result_dir(NAME, quick) / "summary.json", {**res, "verdict": v})
    print(f"  bt 1x1 beats rt 8x8: PSNR {v['bt1_beats_rt8_psnr']}, CIEDE2000 {v['bt1_beats_rt8_ciede2000']}"
          + (f"; against the analytic reference: PSNR {v['bt1_beats_rt8_psnr' + harness.VS_ANALYTIC]}, CIEDE2000 "
             f"{v['bt1_beats_rt8_ciede2000' + harness.VS_ANALYTIC]}" if "bt1_beats_rt8_psnr" + harness.VS_ANALYTIC in v
             else ""))
    return {**res, "verdict": v}


def paragraph(rows: list[dict], s: dict) -> str:
    """The verdict of :func:`verdict`, and what subdivision adds to each renderer."""
    v = s.get("verdict") or {}
    if not v:
        return ""
    both = v["bt1_beats_rt8_psnr"] and v["bt1_beats_rt8_ciede2000"]
    a = harness.VS_ANALYTIC
    again = ""
    if "bt1_beats_rt8_psnr" + a in v:
        beats = v["bt1_beats_rt8_psnr" + a] and v["bt1_beats_rt8_ciede2000" + a]
        again = (f"Against the analytic reference (the checkerboard computed, not sampled) bt 1×1 reaches "
                 f"{v['bt1_psnr' + a]:.2f} dB and ΔE00 {v['bt1_ciede2000' + a]:.3f}, "
                 f"rt 8×8 {v['rt8_psnr' + a]:.2f} dB and {v['rt8_ciede2000' + a]:.3f}: there prefiltering "
                 + ("beats" if beats else "does not beat") + " 8×8 over-sampling"
                 + (", the same verdict." if beats == both else ", unlike against the ground truth."))
    return harness.sentences(
        f"bt 1×1 (prefiltered lookups) reaches {v['bt1_psnr']:.2f} dB and ΔE00 {v['bt1_ciede2000']:.3f}; "
        f"rt 8×8 (over-sampling) {v['rt8_psnr']:.2f} dB and {v['rt8_ciede2000']:.3f}.",
        "So prefiltering without over-sampling beats 8×8 over-sampling here, as the paper claims."
        if both else
        "So here prefiltering without over-sampling does not beat 8×8 over-sampling "
        "against the box-filtered ground truth, contrary to the paper's claim.",
        again,
        harness.psnr_sentence(rows, BT_1X1, RT_1X1),
        harness.psnr_sentence(rows, BT_8X8, BT_1X1))


def report(results: Path) -> list[str]:
    return harness.image_report(NAME, TITLE, results, paragraph)


EXPERIMENT = harness.Experiment(NAME, main, TITLE, CLAIM, report)
