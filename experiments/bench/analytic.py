"""The analytic reference, verified three ways, and timed (DESIGN §7.1).

``python -m experiments.bench.analytic [--force] [--parts convergence,ztest,ss64,times]``
(``beamtracer reproduce analytic``) writes ``results/analytic/``:

- ``convergence``: on ``tiny_boxes`` at 32², the reference integrator at regular N×N
  (``ss8x8`` mode with N² spp: the sub-pixel centres), N = 1 … 64, against the analytic image:
  RMSE and maximum error against N on a log scale, the slope fitted over N ≥ 4
  (``convergence.png``);
- ``ztest``: the Monte Carlo ground truths (:data:`ZTEST_SPP` spp in independent passes) of
  ``cubes``, ``town`` and ``room`` at 256², ``specks`` at its own 64² and ``cornell_box`` (its
  polygon light) at 64², per pixel channel ``z = (gt − analytic) / √(SE_gt² + SE_sampled²)``
  (``SE_sampled``: the analytic image's own sampled pieces, ``room``'s mirror and glass), the
  share with ``|z| ≤ 3``; where the ground truth is the background with no spread (every sample
  missed), an exact test at the same level instead (:func:`z_decision`);
- ``ss64``: the reference integrator at regular 64×64 (4,096 spp) against the analytic image on
  ``cubes`` and ``town`` at 128², beside regular 32×32 against 64×64 (the aliasing error's scale);
- ``psnr``: bt 8×8, rt 8×8 and Mitsuba regular 8×8 (the reference integrator) on ``cubes``,
  ``town``, ``room``, ``room_soft`` and ``pillars`` at 512² (under sphere lights the settings of
  Images 2 and 4): sRGB PSNR against the analytic reference beside that against
  the Monte Carlo ground truth (``harness.ground_truth``), and the ground truth's own against the
  analytic reference;
- ``times``: the analytic reference's time at 256² and 1024² on ``cubes`` and ``town``;
- ``error_time``: error against time against the analytic reference, on ``cubes``, ``town`` and
  ``room`` at 512²: ``bench_vs_mitsuba``'s renderers and protocol (:mod:`.vs_mitsuba`: rt and bt
  1×1 … 8×8 on each accelerator, stock Mitsuba ``direct`` regular 8×8 and stratified 4 … 256 spp,
  one process, interleaved, warm medians; a Mitsuba point's error that of the reference
  integrator with the same samples) with the analytic image as the truth
  (``error_time.png``; the equal-error times as there).

Everything renders through :func:`reference.render.render` and its cache.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from .. import harness

NAME = "analytic"
PARTS = ("convergence", "ztest", "ss64", "psnr", "times", "error_time")
CONVERGENCE_SCENE, CONVERGENCE_SIZE, CONVERGENCE_N = "tiny_boxes", 32, (1, 2, 4, 8, 16, 32, 64)
ZTEST_SCENES = {"cubes": 256, "town": 256, "room": 256, "specks": 64, "cornell_box": 64, "pillars": 64,
                "room_soft": 64}
ZTEST_SPP = 2048
SMALL = "1e-3"
SS64_SCENES, SS64_SIZE = ("cubes", "town"), 128
TIME_SCENES, TIME_SIZES = ("cubes", "town"), (256, 1024)
PSNR_SCENES, PSNR_SIZE = ("cubes", "town", "room", "room_soft", "pillars"), 512
#: Under a sphere light, the settings of Images 2 and 4 (the exact model, 8×8 light cells or samples).
SPHERE_SCENES = {"room_soft": {"bt": {"light_subdiv": 8}, "rt": {}},
                 "pillars": {"bt": {"light_subdiv": 8}, "rt": {"light_samples": 8}}}
BT_8X8, RT_8X8, MITSUBA_8X8 = "bt 8x8", "rt 8x8", "Mitsuba regular 8x8"
ERROR_TIME_SCENES, ERROR_TIME_SIZE, ERROR_TIME_REPEATS = ("cubes", "town", "room"), 512, 3


def _load(name: str, width: int):
    from beamtracer.paths import scene_file
    from beamtracer.scene import load
    return load(scene_file(name)).with_width(width)


def _render(scene, mode: str, force: bool = False, **kw):
    from reference import render
    return render.render(scene, render.Request(mode, **kw), force=force and mode == "analytic")


def convergence(force: bool = False) -> dict:
    scene = _load(CONVERGENCE_SCENE, CONVERGENCE_SIZE)
    a = _render(scene, "analytic", force).image.astype(np.float64)
    rows = []
    for N in CONVERGENCE_N:
        ss = _render(scene, "ss8x8", spp=N * N).image.astype(np.float64)
        d = ss - a
        rows.append({"N": N, "rmse": float(np.sqrt(np.mean(d ** 2))), "max": float(np.abs(d).max()),
                     "mean_abs": float(np.abs(d).mean())})
    Ns = np.array([r["N"] for r in rows])
    fit = Ns >= 4
    slope = {k: float(np.polyfit(np.log(Ns[fit]), np.log([r[k] for r, f in zip(rows, fit) if f]), 1)[0])
             for k in ("rmse", "max", "mean_abs")}
    return {"scene": CONVERGENCE_SCENE, "size": CONVERGENCE_SIZE, "rows": rows, "slope_N_ge_4": slope}


def _plot_convergence(conv: dict, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    Ns = [r["N"] for r in conv["rows"]]
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for k, label in (("rmse", "RMSE"), ("max", "max |error|"), ("mean_abs", "mean |error|")):
        ax.loglog(Ns, [r[k] for r in conv["rows"]], "o-", label=f"{label} (slope {conv['slope_N_ge_4'][k]:.2f})")
    ax.set_xlabel("N (regular N×N samples a pixel)")
    ax.set_ylabel("error against the analytic reference")
    ax.set_title(f"{conv['scene']} {conv['size']}²: regular supersampling → analytic")
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = str(path) + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def ztest(force: bool = False, scenes=None) -> dict:
    from beamtracer import provenance
    rows, commit = {}, provenance.meta()["commit"]
    for name, width in ZTEST_SCENES.items():
        if scenes and name not in scenes:
            continue
        scene = _load(name, width)
        a = _render(scene, "analytic", force)
        gt = _render(scene, "ground-truth", spp=ZTEST_SPP)
        se_a = _sampled_se(a)
        se = np.sqrt(gt.se.astype(np.float64) ** 2 + se_a ** 2)
        d = gt.image.astype(np.float64) - a.image.astype(np.float64)
        st = gt.stats["settings"]
        z, ok, exact = z_decision(d, se, gt.image, scene.background, a.aovs["coverage"], st["spp"],
                                  st["pass_spp"])
        zero, ok_z = se <= 0, np.abs(z) <= 3
        rare = np.broadcast_to((a.aovs["small_pieces"] > 0)[..., None], z.shape)
        rows[name] = {
            "size": [int(a.image.shape[1]), int(a.image.shape[0])], "spp": st["spp"],
            "passes": st["passes"], "channels": int(z.size),
            "accepted_3sigma": float(np.mean(ok)), "accepted_2sigma": float(np.mean(np.abs(z) <= 2)),
            "accepted_3sigma_z_only": float(np.mean(ok_z)),
            "exact_tested": int(np.count_nonzero(exact)), "exact_accepted": int(np.count_nonzero(ok & exact)),
            "exact_test": EXACT_TEST,
            "unresolved_accepted": int(np.count_nonzero(ok & ~ok_z & ~exact)),
            "accepted_3sigma_without_small_pieces": float(np.mean(ok[~rare])),
            "channels_with_small_pieces": int(np.count_nonzero(rare)),
            "rejected_with_small_pieces": int(np.count_nonzero(~ok & rare)),
            "rejected_zero_se": int(np.count_nonzero(~ok & zero)),
            "mean_z_clipped_10": float(np.mean(np.clip(z, -10, 10))),
            "exact_pixels": a.stats["analytic"]["exact_pixels"], "pixels": a.stats["analytic"]["pixels"],
            "rmse": float(np.sqrt(np.mean(d ** 2))), "psnr_gt_vs_analytic_db": _psnr(gt.image, a.image),
            "commit": commit}
        r = rows[name]
        print(f"z-test {name:7s} {100 * r['accepted_3sigma']:.2f}% of channels accepted at 3σ "
              f"({r['spp']} spp ground truth; {r['exact_accepted']} of {r['exact_tested']} by the exact test of "
              f"the all-background channels, {r['unresolved_accepted']} below its float32 resolution; "
              f"{100 * r['accepted_3sigma_z_only']:.2f}% by |z| ≤ 3 alone); "
              f"{100 * r['accepted_3sigma_without_small_pieces']:.2f}% in pixels without pieces under {SMALL} "
              f"pixel² ({r['channels_with_small_pieces']} channels left out)")
    return rows


#: The two-sided level of |z| ≤ 3 for a normal z: 2 (1 − Φ(3)) = 0.0027.
LEVEL_3SIGMA = math.erfc(3 / math.sqrt(2))
EXACT_TEST = ("pixels whose ground truth is the background exactly with no spread (every sample missed): "
              "accepted where the analytic reference's least probability of that, "
              "(1 − pass_spp · coverage)^passes, is at least 0.0027")


def p_all_missed(coverage, spp: int, pass_spp: int):
    """Under the analytic reference, the least probability that none of a ground truth's ``spp``
    samples lands on the pixel's ``coverage`` (its area where camera rays meet something).

    The ground truth is ``spp / pass_spp`` independent passes, each one jittered sample in each of
    ``pass_spp`` equal strata of the pixel. A pass misses area ``a_s`` of stratum ``s`` with
    probability ``∏ (1 − pass_spp · a_s)``, which over the arrangements of ``Σ a_s = coverage`` is
    least with the area packed into as few strata as it fills: ``1 − pass_spp · coverage`` (0 once
    it fills a stratum). Uniform independent samples are ``pass_spp = 1``: ``(1 − coverage)^spp``,
    the most (the area spread evenly over the strata).
    """
    miss = np.clip(1.0 - pass_spp * np.asarray(coverage, np.float64), 0.0, 1.0)
    return miss ** (spp // pass_spp)


def z_decision(d, se, gt, background, coverage, spp: int, pass_spp: int, sigmas: float = 3.0):
    """The z-test per pixel channel: ``(z, accepted, exact)``.

    ``d`` the ground truth less the analytic image, ``se`` the standard error of ``d``, ``gt`` the
    ground truth (all ``(H, W, 3)``), ``background`` the scene's, ``coverage`` ``(H, W)`` (the
    analytic reference's layer), ``spp`` and ``pass_spp`` the ground truth's. Where ``se > 0``,
    ``|z| = |d| / se ≤ sigmas``. Where ``se = 0`` the statistic is undefined: ``|d| ≤ 1e-6`` is
    accepted (``z = 0``), any other is ``z = inf`` and rejected, but for the channels of a pixel
    whose every channel has ``se = 0`` and equals the background (to the rounding of a pass's
    float32 sum of ``pass_spp`` samples: ``pass_spp · 2⁻²⁴`` relative): every sample missed what
    the pixel covers, or met only points shaded as the background, at least as likely. Those are
    accepted (``exact``) where :func:`p_all_missed` is at least the two-sided level of ``sigmas``.
    A difference below the ground truth's own float32 resolution (:func:`unresolved`) is accepted
    whatever the spread: a spread of float32 round-off (a pixel every sample of which has the
    same radiance) is no standard error of the mean.
    """
    d, se = np.asarray(d, np.float64), np.asarray(se, np.float64)
    zero = se <= 0
    tiny = np.abs(d) <= 1e-6
    z = np.where(zero, np.where(tiny, 0.0, np.inf), d / np.where(zero, 1.0, se))
    bg = np.asarray(background, np.float64)
    missed = np.all(zero & (np.abs(np.asarray(gt, np.float64) - bg) <= pass_spp * 2.0 ** -24 * bg), axis=-1)
    exact = zero & ~tiny & missed[..., None]
    level = math.erfc(sigmas / math.sqrt(2))
    likely = (p_all_missed(coverage, spp, pass_spp) >= level)[..., None]
    return z, (np.abs(z) <= sigmas) | (exact & likely) | unresolved(d, gt, pass_spp), exact


def unresolved(d, gt, pass_spp: int) -> np.ndarray:
    """Where ``|d|`` is within the rounding of the ground truth ``gt``: a pass's float32 sum of
    ``pass_spp`` samples rounds to ``pass_spp · 2⁻²⁴`` of its value (as for the background above)."""
    return np.abs(np.asarray(d, np.float64)) <= pass_spp * 2.0 ** -24 * np.abs(np.asarray(gt, np.float64))


def _sampled_se(ref) -> np.ndarray:
    """The analytic image's sampled pieces' standard error (the JSON's share of its error estimate)."""
    sampled = ref.stats.get("analytic", {}).get("sampled_pieces", 0)
    return ref.se.astype(np.float64) if sampled else np.zeros_like(ref.se, dtype=np.float64)


def _psnr(a, b) -> float:
    """PSNR (dB) of ``a`` against ``b`` in sRGB, as the experiments report it."""
    from experiments import metrics
    return float(metrics.psnr(np.asarray(a, np.float32), np.asarray(b, np.float32)))


def ss64(force: bool = False) -> dict:
    rows = {}
    for name in SS64_SCENES:
        scene = _load(name, SS64_SIZE)
        a = _render(scene, "analytic", force).image.astype(np.float64)
        s64 = _render(scene, "ss8x8", spp=4096).image.astype(np.float64)
        s32 = _render(scene, "ss8x8", spp=1024).image.astype(np.float64)
        rows[name] = {"size": SS64_SIZE, "rmse_ss64_vs_analytic": float(np.sqrt(np.mean((s64 - a) ** 2))),
                      "max_ss64_vs_analytic": float(np.abs(s64 - a).max()),
                      "rmse_ss32_vs_analytic": float(np.sqrt(np.mean((s32 - a) ** 2))),
                      "rmse_ss32_vs_ss64": float(np.sqrt(np.mean((s32 - s64) ** 2))),
                      "psnr_ss64_vs_analytic_db": _psnr(s64, a)}
        print(f"ss64 {name}: RMSE {rows[name]['rmse_ss64_vs_analytic']:.2e} against analytic, "
              f"ss32 {rows[name]['rmse_ss32_vs_analytic']:.2e}, ss32 vs ss64 {rows[name]['rmse_ss32_vs_ss64']:.2e}")
    return rows


def psnr(force: bool = False, scenes=None) -> dict:
    from .. import harness as h
    rows = []
    for name in PSNR_SCENES:
        if scenes and name not in scenes:
            continue
        extra = SPHERE_SCENES.get(name)
        soft = {"sphere_light": "exact"} if extra else {}
        specs = [h.spec(BT_8X8, "bt", grid=70, subdiv=8, **soft, **(extra or {}).get("bt", {})),
                 h.spec(RT_8X8, "rt", grid=70, subdiv=8, **soft, **(extra or {}).get("rt", {})),
                 h.spec(MITSUBA_8X8, "mitsuba", mode="ss8x8", seed=h.renders.MITSUBA_SEED)]
        scene = _load(name, PSNR_SIZE)
        a = _render(scene, "analytic", force)
        gt = h.ground_truth(scene, quick=False)
        rows.append({"scene": name, "label": "ground truth", "psnr_vs_analytic_db": _psnr(gt.image, a.image),
                     "spp": gt.stats["settings"]["spp"], "exact_pixels": a.stats["analytic"]["exact_pixels"],
                     "pixels": a.stats["analytic"]["pixels"], "analytic_render_s": a.stats["time"]["render_s"]})
        for sp in specs:
            r = h.renders.render(scene, sp, cache=True)
            rows.append({"scene": name, "label": sp["label"], "psnr_vs_analytic_db": _psnr(r.image, a.image),
                         "psnr_vs_ground_truth_db": _psnr(r.image, gt.image)})
            print(f"psnr {name} {sp['label']}: {rows[-1]['psnr_vs_analytic_db']:.2f} dB against analytic, "
                  f"{rows[-1]['psnr_vs_ground_truth_db']:.2f} dB against the ground truth")
    return {"size": PSNR_SIZE, "rows": rows}


def times(force: bool = False) -> dict:
    rows = {}
    for name in TIME_SCENES:
        for width in TIME_SIZES:
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            ref = _render(_load(name, width), "analytic", force)
            rows[f"{name}_{width}"] = {"render_s": ref.stats["time"]["render_s"], "cached": ref.cached,
                                      "wall_s": time.perf_counter() - t0, "load_avg_1min_before": load,
                                      "pieces": ref.stats["analytic"]["pieces"],
                                      "whole_pixel_pieces": ref.stats["analytic"]["whole_pixel_pieces"]}
            print(f"time {name} {width}²: {ref.stats['time']['render_s']:.1f} s" + (" (cached)" if ref.cached else ""))
    return rows


def error_time(force: bool = False) -> dict:
    """rt, bt and stock Mitsuba at every sampling of ``bench_vs_mitsuba``, timed as there, their
    error against the analytic reference (``error_time.png``)."""
    from beamtracer.paths import RESULTS
    from . import vs_mitsuba as vm
    from beamtracer import provenance
    rows, load, meta = [], os.getloadavg()[0], provenance.meta()     # the code that runs, before it runs
    for name in ERROR_TIME_SCENES:
        scene = vm.load_scene(name, ERROR_TIME_SIZE)
        truth = _render(scene, "analytic", force).image
        rows += vm.bench_scene(scene, ERROR_TIME_REPEATS, quick=False, force=False, truth=truth)
    summary = vm.summarise(rows, [])
    (RESULTS / NAME).mkdir(parents=True, exist_ok=True)
    vm.plot(rows, summary, RESULTS / NAME / "error_time.png", against="the analytic reference")
    return {"size": ERROR_TIME_SIZE, "repeats": ERROR_TIME_REPEATS, "rows": rows, "summary": summary,
            "meta": meta, "load_avg_1min_before": load}


def main(force: bool = False, parts=PARTS, scenes=None) -> dict:
    """Run ``parts`` (all scenes, or with ``scenes`` those only, merged into the results on disk)."""
    from beamtracer import provenance
    from beamtracer.common import atomic_write_text
    from beamtracer.paths import RESULTS
    out_dir = RESULTS / NAME
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "analytic.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    for part in parts:
        if scenes and part in ("ztest", "psnr") and part in results:
            new = {"ztest": ztest, "psnr": psnr}[part](force, scenes)
            if part == "ztest":
                results[part].update(new)
            else:
                rows = [r for r in results[part]["rows"] if r["scene"] not in scenes] + new["rows"]
                results[part]["rows"] = sorted(rows, key=lambda r: PSNR_SCENES.index(r["scene"]))
            continue
        results[part] = {"convergence": convergence, "ztest": ztest, "ss64": ss64, "psnr": psnr,
                         "times": times, "error_time": error_time}[part](force)
        if part == "convergence":
            _plot_convergence(results[part], out_dir / "convergence.png")
    if set(parts) == set(PARTS) or "meta" not in results:    # the folder's provenance: its full run
        results["meta"] = provenance.meta()
    results["note"] = ("times are wall-clock seconds on a shared, loaded 2-core machine (nice -n 19); "
                       "load_avg_1min_before is the load when each render started")
    atomic_write_text(path, json.dumps(results, indent=2) + "\n")
    return results


def _reproduce(quick: bool = False, force: bool = False):
    """``beamtracer reproduce analytic``: :func:`main` (no quick mode)."""
    return main(force=force)


def report(results) -> list[str]:
    """The verifications, the PSNR table and the times, from ``results/analytic/analytic.json``."""
    d = harness.summary(results, NAME, "analytic.json")
    out = []
    if "convergence" in d:
        c = d["convergence"]
        out += [f"**Regular N×N converges to it** (`{c['scene']}` {c['size']}², the reference integrator at the "
                f"sub-pixel centres): RMSE " + ", ".join(f"{r['N']}: {r['rmse']:.2e}" for r in c["rows"])
                + f"; log-log slope over N ≥ 4 {c['slope_N_ge_4']['rmse']:.2f} (RMSE), "
                f"{c['slope_N_ge_4']['max']:.2f} (max). ![convergence](analytic/convergence.png)", ""]
    if "ztest" in d:
        out += ["**The Monte Carlo ground truths agree with it** (per pixel channel, |z| ≤ 3 with the ground "
                "truth's standard error and that of the analytic image's sampled pieces; where the ground truth "
                "is the background with no spread, every sample having missed what the pixel covers, z is "
                "undefined and an exact test at the same level decides: accepted where the analytic reference "
                "gives that at least probability 0.0027, the least over how the covered area can fall among a "
                "pass's strata, (1 − pass_spp · coverage)^passes; a difference below the ground truth's float32 "
                "resolution, pass_spp · 2⁻²⁴ of its value, is accepted whatever the spread):", "",
                "| scene | size | spp | accepted | exact test: accepted / tested | below float32 resolution | "
                "by the z-score alone | without pixels of pieces < 1e-3 px² | channels left out | exact pixels |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for name, r in d["ztest"].items():
            at = f" (at `{r['commit'][:12]}`)" if r.get("commit") and r["commit"] != d["meta"]["commit"] else ""
            exact = (f"{r['exact_accepted']} / {r['exact_tested']} | {r.get('unresolved_accepted', '—')} | "
                     f"{100 * r['accepted_3sigma_z_only']:.2f} %" if "exact_tested" in r else "— | — | —")
            out.append(f"| `{name}`{at} | {r['size'][0]}² | {r['spp']} | {100 * r['accepted_3sigma']:.2f} % | "
                       f"{exact} | {100 * r['accepted_3sigma_without_small_pieces']:.2f} % | "
                       f"{r['channels_with_small_pieces']} | {r['exact_pixels']:,} / {r['pixels']:,} |")
        out.append("")
    if "ss64" in d:
        out += ["**Regular 64×64 agrees with it to its aliasing error**: " + "; ".join(
            f"`{k}` {r['size']}² RMSE {r['rmse_ss64_vs_analytic']:.2e} (32×32: {r['rmse_ss32_vs_analytic']:.2e}; "
            f"32×32 against 64×64 {r['rmse_ss32_vs_ss64']:.2e})" for k, r in d["ss64"].items()) + ".", ""]
    if "psnr" in d:
        p = d["psnr"]
        out += [f"**PSNR (sRGB, dB) at {p['size']}² against the analytic reference and the Monte Carlo "
                "ground truth**:",
                "", "| scene | method | vs analytic | vs ground truth |", "|---|---|---|---|"]
        for r in p["rows"]:
            vs_gt = f"{r['psnr_vs_ground_truth_db']:.2f}" if "psnr_vs_ground_truth_db" in r else "—"
            what = r["label"] + (f" ({r['spp']} spp; analytic exact in {100 * r['exact_pixels'] / r['pixels']:.1f} % "
                                 "of the pixels)" if "spp" in r else "")
            out.append(f"| `{r['scene']}` | {what} | {r['psnr_vs_analytic_db']:.2f} | {vs_gt} |")
        out.append("")
    if "error_time" in d:
        e = d["error_time"]
        out += [f"**Error against time, against the analytic reference** ({e['size']}², `bench_vs_mitsuba`'s "
                f"renderers and protocol: one process, interleaved, warm median of {e['repeats']}; Mitsuba's time "
                "stock `direct`'s (direct light only: no ambient, black background, mirrors and glass black, so a "
                "lower bound on `room`), its error the reference integrator's with the same samples; measured at "
                f"commit `{e['meta']['commit'][:12]}`, load {e['load_avg_1min_before']:.1f} on 2 cores):", "",
                "| scene | accel | rt 8x8 | bt 8x8 | Mitsuba regular 8x8 | bt 8x8 [s] | Mitsuba 8x8 [s] | "
                "equal error: bt / Mitsuba stratified |", "|---|---|---|---|---|---|---|---|"]
        by = {(r["scene"], r["label"]): r for r in e["rows"]}
        for name, sc in e["summary"].items():
            for a, x in sc["accels"].items():
                rt8 = by[(name, f"rt 8x8, {a}")]
                eq = x["equal_error"]["mse"]
                out.append(f"| `{name}` | {a} | {rt8['psnr']:.2f} dB | {x['bt8_psnr']:.2f} dB | "
                           f"{x['mitsuba8_psnr']:.2f} dB | {x['bt8_s']:.3f} | {x['mitsuba8_s']:.3f} | "
                           f"{harness.fmt(eq['ratio'])}{' (extrapolated)' if eq['extrapolated'] else ''} |")
        out += ["", harness.image_link("analytic/error_time.png", "error against time, against the analytic reference"),
                ""]
    if "times" in d:
        out += ["**Times** (" + d.get("note", "") + "): " + "; ".join(
            f"`{k.replace('_', '` ')}² {r['render_s']:.1f} s" for k, r in d["times"].items()) + ".", ""]
    return out


TITLE = "The analytic reference, verified three ways (DESIGN §7.1)"
EXPERIMENT = harness.Experiment(NAME, _reproduce, TITLE, None, report, by_default=False)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="re-render the analytic references even if cached")
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated: " + ", ".join(PARTS))
    ap.add_argument("--scenes", default="", help="ztest and psnr: only these scenes (comma-separated), merged")
    args = ap.parse_args()
    main(force=args.force, parts=[p for p in args.parts.split(",") if p],
         scenes=[s for s in args.scenes.split(",") if s] or None)
