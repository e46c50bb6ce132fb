"""Textures: prefiltering against over-sampling for moiré (the paper's §5 claim).

The paper (§5): "this method is well adapted to texture antialiasing with no
over-sampling": a uniform region is shaded by known-object rays whose
texture lookups are prefiltered (mip-mapped over the region's footprint), so
the beam tracer without subdivision should not need 8×8 rays per pixel to
remove the moiré of a fine texture. Scene ``checker_grazing`` (a 10 cm
checkerboard plane to the horizon, one point light): bt 1×1, bt 8×8, rt 1×1,
rt 8×8 and Mitsuba ``ss8x8`` (point-sampled checkerboard, regular 8×8)
against the Mitsuba ground truth (1024 spp). Writes ``results/textures/``:
``textures.csv``/``.json`` (PSNR, mean CIEDE2000 and the rest),
``textures_panel.png`` (zooms at the moiré band), PNGs and ``meta.json``;
``summary.json`` says whether bt 1×1 beats rt 8×8.
"""

from __future__ import annotations

from . import figures

NAME = "textures"
SCENE = "checker_grazing"
SPECS = [figures.spec("bt 1x1", "bt", grid=8, subdiv=1),
         figures.spec("bt 8x8", "bt", grid=8, subdiv=8),
         figures.spec("rt 1x1", "rt", grid=8, subdiv=1),
         figures.spec("rt 8x8", "rt", grid=8, subdiv=8),
         figures.spec("Mitsuba ss8x8", "mitsuba", mode="ss8x8", spp=64,
                       seed=figures.MITSUBA_SEED)]
#: Crop centres as fractions of the image (x, y): the moiré band below the horizon, and nearer.
ZOOMS = ((0.5, 0.41), (0.25, 0.5), (0.5, 0.62))


def _zooms(scene, seen, gt, size):
    W, H = scene.camera.width, scene.camera.height
    return figures.crops_at([(int(fx * W), int(fy * H), f"at ({fx:g}, {fy:g})") for fx, fy in ZOOMS],
                            (H, W), size, len(ZOOMS))


def main(quick: bool = False, force: bool = False) -> dict:
    res = figures.run_images(NAME, SCENE, SPECS, quick, force, full_width=512, crops=_zooms, detection=False,
                             title="Textures: checkerboard at a grazing angle — prefiltering vs over-sampling")
    by = {r["label"]: r for r in res["rows"]}
    verdict = {"bt1_psnr": by["bt 1x1"]["psnr"], "rt8_psnr": by["rt 8x8"]["psnr"],
               "bt1_ciede2000": by["bt 1x1"]["ciede2000"], "rt8_ciede2000": by["rt 8x8"]["ciede2000"],
               "bt1_beats_rt8_psnr": by["bt 1x1"]["psnr"] > by["rt 8x8"]["psnr"],
               "bt1_beats_rt8_ciede2000": by["bt 1x1"]["ciede2000"] < by["rt 8x8"]["ciede2000"]}
    from .paths import result_dir
    figures.write_json(result_dir(NAME, quick) / "summary.json", {**res, "verdict": verdict})
    print(f"  bt 1x1 beats rt 8x8: PSNR {verdict['bt1_beats_rt8_psnr']}, CIEDE2000 {verdict['bt1_beats_rt8_ciede2000']}")
    return {**res, "verdict": verdict}
