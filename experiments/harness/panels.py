"""Panels and plots, and one image experiment (Images 1–4, textures; DESIGN §8)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from beamtracer import film
from beamtracer.scene import Scene

from .renders import (REFERENCE_INTEGRATOR, SEEN_SPP, SMALL_MATERIALS, VS_ANALYTIC, Cache, Result, analytic_record,
                      analytic_truth, cached_render, ground_truth, load, metrics_row, reference_seen, round_floats,
                      slug, small_objects, tiny, write_json)

# ----------------------------------------------------------------------------
#  Panels
# ----------------------------------------------------------------------------

def crops_at(points: list[tuple[int, int, str]], shape: tuple[int, int], size: int, n: int) -> list[tuple]:
    """Up to ``n`` square crops ``(x0, y0, size, label)`` centred on ``points`` ``(x, y, label)``,
    greedily, each centre at least ``size`` from the chosen ones, clamped to the image."""
    H, W = shape
    size = max(4, min(size, H, W))
    chosen: list[tuple] = []
    for x, y, label in points:
        if len(chosen) >= n:
            break
        if all(max(abs(x - cx), abs(y - cy)) >= size for cx, cy, _ in chosen):
            chosen.append((x, y, label))
    return [(int(np.clip(x - size // 2, 0, W - size)), int(np.clip(y - size // 2, 0, H - size)), size, label)
            for x, y, label in chosen]


def small_crops(scene: Scene, seen: dict, size: int, n_objects: int = 2, n_shadows: int = 2) -> list[tuple]:
    """Crops around small objects and small shadows that the reference shows (:func:`reference_seen`)."""
    small = small_objects(scene)
    shape = (scene.camera.height, scene.camera.width)
    objs = [(*seen["objects"][i], f"small object {i}") for i in small if i in seen["objects"]]
    shads = [(*seen["blockers"][i], f"shadow of {i}") for i in small if i in seen["blockers"]]
    a = crops_at(objs, shape, size, n_objects)
    taken = [(x0 + size // 2, y0 + size // 2) for x0, y0, _, _ in a]
    apart = [p for p in shads if all(max(abs(p[0] - x), abs(p[1] - y)) >= size for x, y in taken)]
    return a + crops_at(apart, shape, size, n_shadows)


def panel(path: Path, columns: list[tuple[str, np.ndarray]], crops: list[tuple], title: str = "",
          reference: np.ndarray | None = None) -> Path:
    """A PNG: the full images in the top row (crops outlined), each crop below, enlarged, nearest.
    With ``reference`` (the first column's image), an error row under the images: each other
    column's FLIP map against it (magma, on one scale for the row, from 0 to the largest 99.9th
    percentile of the maps, its mean in the corner; :mod:`experiments.metrics`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    err = 1 if reference is not None else 0
    rows = 1 + err + len(crops)
    ncol = len(columns)
    fig, axs = plt.subplots(rows, ncol, figsize=(2.9 * ncol, 2.9 * rows + 0.4), dpi=110, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    if err:
        from .. import metrics
        maps = [metrics.flip_map(img, reference) for _, img in columns[1:]]
        top = max([float(np.percentile(m, 99.9)) for m in maps] + [1e-3])
        for j, (name, img) in enumerate(columns):
            ax = axs[1, j]
            if j == 0:
                ax.text(0.5, 0.5, f"FLIP against\nthe ground truth\n(magma: 0 black, {top:.2f} white)",
                        ha="center", va="center", fontsize=8, transform=ax.transAxes)
                ax.set_axis_off()
                continue
            fm = maps[j - 1]
            ax.imshow(fm, cmap="magma", vmin=0.0, vmax=top, interpolation="nearest")
            ax.text(0.02, 0.98, f"mean {fm.mean():.4f}", color="white", fontsize=7, va="top",
                    transform=ax.transAxes)
    for j, (name, img) in enumerate(columns):
        srgb = np.clip(film.linear_to_srgb(np.asarray(img, np.float64)), 0, 1)
        ax = axs[0, j]
        ax.imshow(srgb, interpolation="nearest")
        ax.set_title(name, fontsize=8)
        for k, (x0, y0, s, _) in enumerate(crops):
            ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), s, s, fill=False, lw=0.8, ec=colours[k % len(colours)]))
        for k, (x0, y0, s, label) in enumerate(crops):
            a = axs[1 + err + k, j]
            a.imshow(srgb[y0:y0 + s, x0:x0 + s], interpolation="nearest")
            for sp in a.spines.values():
                sp.set_edgecolor(colours[k % len(colours)])
                sp.set_linewidth(2)
            if j == 0:
                a.set_ylabel(label, fontsize=7)
    for ax in axs.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_plot(fig, path)


def save_plot(fig, path: Path) -> Path:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path



# ----------------------------------------------------------------------------
#  One image experiment (Images 1–4, textures)
# ----------------------------------------------------------------------------

def run_images(name: str, scene_name: str, specs: list[dict], quick: bool, force: bool, *,
               full_width: int = 1024, crops=None, detection: bool = True, title: str = "") -> dict:
    """Render ``specs`` of ``scene_name``, compare each with the ground truth and with the analytic
    reference, write ``results/<name>/``.

    Writes ``<name>.csv`` and ``<name>.json`` (one row per spec: time, rays,
    every metric of :func:`metrics_row`, against the Monte Carlo ground truth and, where
    :func:`analytic_truth` covers the scene, against the analytic reference at the same size:
    ``psnr_vs_analytic``, ...), ``ground_truth.png``, ``analytic_reference.png`` and one PNG per
    spec, ``<name>_panel.png`` (all side by side with the crops enlarged below) and ``meta.json``.

    Args:
        crops: ``crops(scene, seen, gt) -> [(x0, y0, size, label)]``; default
            :func:`small_crops` (small objects and small shadows).
        detection: compute what the reference shows (:func:`reference_seen`) and the rates.

    Returns:
        ``{"rows": [...], "ground_truth": {...}, "analytic": {...}, "settings": {...}}``; ``analytic``
        is :func:`analytic_record` (the ground truth's own errors against it among them).
    """
    from beamtracer.paths import result_dir
    from ..tables import write_rows
    width = 48 if tiny() else 128 if quick else full_width
    s = load(scene_name, width)
    out = result_dir(name, quick)
    gt = ground_truth(s, quick, force)
    analytic = analytic_truth(s, quick, force)
    seen = reference_seen(s, force) if detection else None
    small = small_objects(s) or None
    film.write_png(out / "ground_truth.png", gt.image)
    if analytic is not None:
        film.write_png(out / "analytic_reference.png", analytic.image)
    gt_s = gt.stats["time"]["render_s"]
    cache = Cache(out / "renders", force)
    columns = [(f"ground truth ({gt.stats['settings']['spp']} spp)\n{gt_s:.1f} s, {REFERENCE_INTEGRATOR}", gt.image)]
    rows = []
    for sp in specs:
        if detection and sp["method"] in ("rt", "bt"):   # the rates need every shadow ray's blocker
            sp = {**sp, "settings": {**sp["settings"], "record_blockers": True}}
        r = cached_render(s, sp, cache, progress=not quick)
        film.write_png(out / f"{slug(sp['label'])}.png", r.image)
        m = metrics_row(r, gt, seen, small, analytic)
        rows.append(_image_row(sp, r, m))
        columns.append((_column_title(sp["label"], r, m), r.image))
        print(f"  {sp['label']:24s} {r.render_s:8.2f} s  PSNR {m['psnr']:6.2f}"
              + (f" (analytic {m['psnr' + VS_ANALYTIC]:6.2f})" if analytic is not None else "")
              + f"  ΔE00 {m['ciede2000']:.3f}  FLIP {m['flip']:.4f}  objects {m.get('objects_rate')}  "
                f"shadows {m.get('shadows_rate')}")
    size = max(8, width // 24)  # about 40 pixels at 1024²: a few small objects' worth of context
    boxes = crops(s, seen, gt, size) if crops is not None else (small_crops(s, seen, size) if seen else [])
    panel(out / f"{name}_panel.png", columns, boxes, title or f"{scene_name}, {width}x{s.camera.height}",
          reference=gt.image)
    gt_info = {"spp": gt.stats["settings"]["spp"], "render_s": gt_s,
               "mean_rel_se": gt.stats["standard_error"]["mean_rel"],
               "objects_shown": len(seen["objects"]) if seen else None,
               "small_objects_shown": len([i for i in (small or []) if seen and i in seen["objects"]]),
               "small_shadows_shown": len([i for i in (small or []) if seen and i in seen["blockers"]])}
    a_info = analytic_record(s, analytic, gt)
    if analytic is not None:
        print(f"  ground truth against the analytic reference: PSNR {a_info['psnr' + VS_ANALYTIC]:.2f} dB, "
              f"RMSE {a_info['rmse' + VS_ANALYTIC]:.2e}; analytic exact in {100 * a_info['exact_share']:.1f} % "
              f"of the pixels")
    settings = {"scene": scene_name, "width": width, "height": s.camera.height, "specs": specs,
                "ground_truth": gt_info, "analytic": a_info, "crops": boxes,
                "times": "render_s of one render (not interleaved); cached renders keep the time they were "
                         "rendered in",
                "errors": "every error metric against the Monte Carlo ground truth (psnr, ...) and, where it "
                          "covers the scene, against the analytic reference at the same size (psnr_vs_analytic, "
                          "...; DESIGN §7.1), on the same edge pixels",
                "detection": f"objects and blockers shown by a {SEEN_SPP}-spp jittered Mitsuba render "
                             f"(per-sample ids) against those seen by the renderer's samples; candidates: "
                             f"materials {', '.join(SMALL_MATERIALS)}"}
    write_rows(out, name, rows, settings)
    write_json(out / "summary.json", {"rows": rows, "ground_truth": gt_info, "analytic": a_info, "settings": settings})
    return {"rows": rows, "ground_truth": gt_info, "analytic": a_info, "settings": settings}


def _image_row(sp: dict, r: Result, m: dict) -> dict:
    """One row of :func:`run_images`: the spec, time, rays and every metric of ``m``."""
    stats = r.stats
    return {"label": sp["label"], "method": sp["method"], "settings": sp["settings"],
            "render_s": round(r.render_s, 4), "build_s": round(float(stats.get("build_s", 0.0)), 4),
            "rays_per_pixel": stats.get("rays_per_pixel", sp["settings"].get("spp")),
            "traversals_per_pixel": stats.get("traversals_per_pixel"),
            "shadow_rays": (stats.get("rays") or {}).get("shadow") if isinstance(stats.get("rays"), dict) else None,
            "cached": r.cached, **round_floats(m)}


def _column_title(label: str, r: Result, m: dict) -> str:
    """A panel column's title: label, time, PSNR against the ground truth (and the analytic
    reference), small objects shown."""
    det = f", objects {m['objects_seen_by_both']}/{m['objects_seen_by_ref']}" if m.get("objects_seen_by_ref") else ""
    va = m.get("psnr" + VS_ANALYTIC)
    return (f"{label}\n{r.render_s:.1f} s, PSNR {m['psnr']:.1f} dB"
            + (f" (analytic {va:.1f})" if va is not None else "") + det)


def object_crops(ids_fn, label: str, n: int = 2):
    """Crop function: around each object ``ids_fn(scene)`` that the reference shows, centred on
    the middle of its pixels in the ground truth's ``object`` AOV (else on a pixel that shows it)."""
    def crops(scene: Scene, seen: dict, gt, size: int) -> list[tuple]:
        obj = gt.aovs["object_id"]
        pts = []
        for i in ids_fn(scene):
            ys, xs = np.nonzero(obj == i)
            if len(xs):
                k = np.argmin((xs - xs.mean()) ** 2 + (ys - ys.mean()) ** 2)   # a pixel of it, near its middle
                pts.append((int(xs[k]), int(ys[k]), f"{label(scene, i) if callable(label) else label} {i}"))
            elif i in seen["objects"]:
                pts.append((*seen["objects"][i], f"{label(scene, i) if callable(label) else label} {i}"))
        return crops_at(pts, (scene.camera.height, scene.camera.width), size, n)
    return crops


def gradient_crops(n: int = 3, objects=None):
    """Crop function: around the strongest gradients of the ground truth (e.g. penumbrae),
    on the pixels showing ``objects`` (default: all)."""
    def crops(scene: Scene, seen, gt, size: int) -> list[tuple]:
        from skimage.filters import sobel
        lum = film.linear_to_srgb(gt.image.astype(np.float64)).mean(-1)
        g = sobel(lum)
        if objects is not None:
            g = np.where(np.isin(gt.aovs["object_id"], list(objects)), g, 0.0)
        order = np.argsort(g.ravel())[::-1][: 50 * n * size]
        H, W = g.shape
        pts = [(int(k % W), int(k // W), "strongest gradient") for k in order]
        return crops_at(pts, (H, W), size, n)
    return crops
