"""What the figure scripts share: renders by spec (cached), ground truths, metrics rows, panels.

A *spec* names one way of rendering an image: ``{"label": "bt 8x8", "method":
"bt", "settings": {"grid": 70, "subdiv": 8}}``; ``method`` is ``rt``
(:class:`beamtracer.raytracer.RTSettings`), ``bt``
(:class:`beamtracer.beamtracer.BTSettings`) or ``mitsuba`` (settings
``mode``, ``spp``, ``seed`` of :func:`reference.render.render`).

Renders by our two renderers are cached under ``<result dir>/renders/``
(EXR + JSON, not committed), keyed by the scene's content hash, the spec and
the source of ``beamtracer/`` (:func:`experiments.rt_vs_mitsuba._source_hash`),
so a rerun reuses them and an edit of the renderers renders again; Mitsuba
renders and ground truths are cached by :mod:`reference.render` under
``results/references/``. ``force`` renders again.

Detection (paper §4.1, Image 1): what the ground truth *shows* is taken from
the per-sample id AOVs of a 64-spp jittered Mitsuba render (:func:`reference_seen`;
the ground truth itself keeps only the sample nearest each pixel centre),
what a renderer shows from its ``Render.seen`` (objects hit by camera
samples, blockers of shadow rays).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beamtracer import film, scene as scene_mod
from beamtracer.common import atomic_write_text
from beamtracer.scene import Scene

from . import metrics
from .paths import REFERENCES, scene_file

#: Spp of the ground truths in ``--quick`` runs (two passes of 64).
QUICK_GT_SPP = 128
#: Spp of the Mitsuba render whose per-sample ids give what the ground truth shows.
SEEN_SPP = 64
#: Seed of the Mitsuba renders compared with a ground truth: the ground truth of seed 0 uses seeds
#: 0, 1, ... for its passes (``reference.render.Settings.pass_seed``), so a seed-0 render would be
#: its own first pass, correlated with it (an inflated PSNR).
MITSUBA_SEED = 1000
#: Materials of the paper's "small objects" (room: 2–4 mm cubes and thin rods; town: posts).
SMALL_MATERIALS = ("small", "rod", "post", "speck")


def tiny() -> bool:
    """``$BEAMTRACER_TINY=1``: the smallest useful run (one scene, few points; the test suite's smoke test)."""
    return os.environ.get("BEAMTRACER_TINY") == "1"


def load(name: str, width: int) -> Scene:
    """Scene ``name`` from ``scenes/`` at ``width`` pixels wide (aspect kept)."""
    s = scene_mod.load(scene_file(name), validate_geometry=False)
    c = s.camera
    return s.with_resolution(width, max(1, round(width * c.height / c.width)))


def spec(label: str, method: str, **settings) -> dict:
    return {"label": label, "method": method, "settings": settings}


def slug(label: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in label).strip("_")


def small_objects(scene: Scene) -> list[int]:
    """Ids of the scene's small objects (materials :data:`SMALL_MATERIALS`)."""
    return [i for i, o in enumerate(scene.objects) if scene.materials[o.material].name in SMALL_MATERIALS]


# ----------------------------------------------------------------------------
#  Renders
# ----------------------------------------------------------------------------

@dataclass
class Result:
    """One render of a spec: image, id layers, statistics, what its samples saw."""

    label: str
    image: np.ndarray                                   # (H, W, 3) linear RGB
    layers: dict = field(default_factory=dict)           # (H, W) AOVs
    stats: dict = field(default_factory=dict)
    seen_objects: set = field(default_factory=set)
    seen_blockers: set = field(default_factory=set)
    cached: bool = False

    @property
    def render_s(self) -> float:
        s = self.stats
        return float(s["render_s"] if "render_s" in s else s["time"]["render_s"])


def render(scene: Scene, sp: dict, grid=None, progress: bool = False, cache: bool = False,
           force: bool = False) -> Result:
    """Render ``scene`` by spec ``sp`` (uncached; ``grid``: a prebuilt grid of the right resolution).

    ``cache`` and ``force`` only matter for Mitsuba: use (and fill) the reference cache.
    """
    m, st = sp["method"], dict(sp["settings"])
    if m == "rt":
        from beamtracer import raytracer
        r = raytracer.render(scene, raytracer.RTSettings(**st), progress=progress, grid=grid)
    elif m == "bt":
        from beamtracer import bt
        r = bt.render(scene, bt.BTSettings(**st), progress=progress, grid=grid)
    elif m == "mitsuba":
        from reference import render as ref
        q = ref.render(scene, st.get("mode", "ss8x8"), spp=st.get("spp"), seed=st.get("seed", 0),
                       cache=cache, force=force, progress=progress)
        layers = {("object" if k == "object_id" else k): v for k, v in q.aovs.items()}
        return Result(sp["label"], q.image, layers, q.stats, cached=q.cached)
    else:
        raise ValueError(f"unknown method {m!r}")
    return Result(sp["label"], r.image, r.layers, r.stats,
                  {int(i) for i in r.seen["objects"]}, {int(i) for i in r.seen["blockers"]})


def _key(scene: Scene, sp: dict) -> str:
    from .rt_vs_mitsuba import _source_hash
    h = hashlib.sha256(json.dumps([sp["method"], sp["settings"]], sort_keys=True).encode()).hexdigest()[:10]
    return f"{scene.name}_{scene.content_hash()[:12]}_{scene.camera.width}x{scene.camera.height}_" \
           f"{sp['method']}_{h}_{_source_hash()}"


def cached_render(scene: Scene, sp: dict, folder: Path, force: bool = False, progress: bool = False) -> Result:
    """:func:`render`, reused from ``folder`` when the same scene, spec and source were rendered before."""
    if sp["method"] == "mitsuba":
        return render(scene, sp, cache=True, progress=progress, force=force)
    folder.mkdir(parents=True, exist_ok=True)
    exr = folder / f"{_key(scene, sp)}.exr"
    meta = exr.with_suffix(".seen.json")
    if not force and meta.exists():
        try:
            image, layers = film.read_exr(exr)
            stats = json.loads(exr.with_suffix(".json").read_text())
            seen = json.loads(meta.read_text())
            return Result(sp["label"], image, layers, stats, set(seen["objects"]), set(seen["blockers"]), True)
        except Exception:  # noqa: BLE001 - a broken cache entry is rendered again
            pass
    r = render(scene, sp, progress=progress)
    film.write_render(exr, r.image, r.stats, r.layers)
    atomic_write_text(meta, json.dumps({"objects": sorted(r.seen_objects), "blockers": sorted(r.seen_blockers)}))
    return r


def ground_truth(scene: Scene, quick: bool, force: bool = False):
    """The Mitsuba ground truth (:data:`reference.render.GROUND_TRUTH_SPP`, or :data:`QUICK_GT_SPP`)."""
    from reference import render as ref
    return ref.render(scene, "ground-truth", spp=QUICK_GT_SPP if quick else None, force=force,
                      progress=not quick)


def reference_seen(scene: Scene, force: bool = False) -> dict:
    """What the reference shows: objects hit by camera samples and blockers of shadow rays, each
    with one pixel ``(x, y)`` that shows it, from a :data:`SEEN_SPP`-spp jittered Mitsuba render's
    per-sample id AOVs (cached as JSON under ``results/references/``). A sample's own first-hit
    object does not count as its blocker (self-shadowing is no small shadow)."""
    path = REFERENCES / f"{scene.name}_{scene.content_hash()[:16]}_{scene.camera.width}x" \
                        f"{scene.camera.height}_seen{SEEN_SPP}_v2.json"
    if path.exists() and not force:
        return {k: {int(i): tuple(p) for i, p in v.items()} for k, v in json.loads(path.read_text()).items()}
    from reference import render as ref
    q = ref.render(scene, "stochastic", spp=SEEN_SPP, seed=1, cache=False, keep_samples=True, progress=False)

    def where(ids: np.ndarray) -> dict[int, tuple[int, int]]:
        flat = ids.reshape(ids.shape[0], ids.shape[1], -1)
        u, first = np.unique(flat.reshape(-1), return_index=True)
        per_pixel = flat.shape[2]
        out = {}
        for i, f in zip(u, first):
            if i >= 0:
                pix = f // per_pixel
                out[int(i)] = (int(pix % flat.shape[1]), int(pix // flat.shape[1]))
        return out

    a = q.samples.aovs
    # The reference reports a face turned away from the light as blocked by its own polyhedron;
    # our renderers exclude the shading object from its shadow rays: leave self-blocking out.
    blk = [np.where(a[k] == a["object_id"], -1, a[k]) for k in a if k.startswith("blocker_")]
    seen = {"objects": where(a["object_id"]),
            "blockers": where(np.concatenate(blk, axis=2)) if blk else {}}
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({k: {str(i): list(p) for i, p in v.items()} for k, v in seen.items()}))
    return seen


# ----------------------------------------------------------------------------
#  Metrics
# ----------------------------------------------------------------------------

def metrics_row(r: Result, gt, seen: dict | None = None, small: list[int] | None = None) -> dict:
    """Every metric of ``r`` against the ground truth ``gt`` (:func:`experiments.metrics.compare`),
    edge pixels from the ground truth's ``object`` AOV, and detection rates of ``small``
    objects and of their shadows against ``seen`` (:func:`reference_seen`)."""
    m = metrics.compare(r.image, gt.image, None, {"object": gt.aovs["object_id"]}, names=(r.label, "ground truth"))
    for k in [k for k in m if k.startswith(("objects_", "shadows_"))]:
        del m[k]
    if seen is not None and r.seen_objects | r.seen_blockers:
        for kind, key, ours in (("objects", "objects", r.seen_objects), ("shadows", "blockers", r.seen_blockers)):
            d = metrics.detection_rate(ours, seen[key], small)
            m[f"{kind}_rate"] = d["rate"]
            m[f"{kind}_seen_by_ref"] = d["seen_by_ref"]
            m[f"{kind}_seen_by_both"] = d["seen_by_both"]
            m[f"{kind}_missed"] = d["missed"]
    return m


def round_floats(row: dict, digits: int = 6) -> dict:
    """Floats to ``digits`` significant digits (small relMSEs keep theirs)."""
    return {k: (float(f"{v:.{digits}g}") if isinstance(v, float) and np.isfinite(v) else v) for k, v in row.items()}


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


def panel(path: Path, columns: list[tuple[str, np.ndarray]], crops: list[tuple], title: str = "") -> Path:
    """A PNG: the full images in the top row (crops outlined), each crop below, enlarged, nearest."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    rows = 1 + len(crops)
    ncol = len(columns)
    fig, axs = plt.subplots(rows, ncol, figsize=(2.9 * ncol, 2.9 * rows + 0.4), dpi=110, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (name, img) in enumerate(columns):
        srgb = np.clip(film.linear_to_srgb(np.asarray(img, np.float64)), 0, 1)
        ax = axs[0, j]
        ax.imshow(srgb, interpolation="nearest")
        ax.set_title(name, fontsize=8)
        for k, (x0, y0, s, _) in enumerate(crops):
            ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), s, s, fill=False, lw=0.8, ec=colours[k % len(colours)]))
        for k, (x0, y0, s, label) in enumerate(crops):
            a = axs[1 + k, j]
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
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def save_plot(fig, path: Path) -> Path:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def write_json(path: Path, data) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, default=film._json_default) + "\n")


# ----------------------------------------------------------------------------
#  One image experiment (Images 1–4, textures)
# ----------------------------------------------------------------------------

def run_images(name: str, scene_name: str, specs: list[dict], quick: bool, force: bool, *,
               full_width: int = 1024, crops=None, detection: bool = True, title: str = "") -> dict:
    """Render ``specs`` of ``scene_name``, compare each with the ground truth, write ``results/<name>/``.

    Writes ``<name>.csv`` and ``<name>.json`` (one row per spec: time, rays,
    every metric of :func:`metrics_row`), ``ground_truth.png`` and one PNG per
    spec, ``<name>_panel.png`` (all side by side with the crops enlarged below)
    and ``meta.json``.

    Args:
        crops: ``crops(scene, seen, gt) -> [(x0, y0, size, label)]``; default
            :func:`small_crops` (small objects and small shadows).
        detection: compute what the reference shows (:func:`reference_seen`) and the rates.

    Returns:
        ``{"rows": [...], "ground_truth": {...}, "settings": {...}}``.
    """
    from .paths import result_dir
    from .tables import write_rows
    width = 48 if tiny() else 128 if quick else full_width
    s = load(scene_name, width)
    out = result_dir(name, quick)
    gt = ground_truth(s, quick, force)
    seen = reference_seen(s, force) if detection else None
    small = small_objects(s) or None
    film.write_png(out / "ground_truth.png", gt.image)
    gt_s = gt.stats["time"]["render_s"]
    columns = [(f"ground truth (Mitsuba, {gt.stats['settings']['spp']} spp)\n{gt_s:.1f} s", gt.image)]
    rows = []
    for sp in specs:
        r = cached_render(s, sp, out / "renders", force, progress=not quick)
        film.write_png(out / f"{slug(sp['label'])}.png", r.image)
        m = metrics_row(r, gt, seen, small)
        st = r.stats
        row = {"label": sp["label"], "method": sp["method"], "settings": sp["settings"],
               "render_s": round(r.render_s, 4), "build_s": round(float(st.get("build_s", 0.0)), 4),
               "rays_per_pixel": st.get("rays_per_pixel", sp["settings"].get("spp")),
               "traversals_per_pixel": st.get("traversals_per_pixel"),
               "shadow_rays": (st.get("rays") or {}).get("shadow") if isinstance(st.get("rays"), dict) else None,
               "cached": r.cached, **round_floats(m)}
        rows.append(row)
        det = (f", objects {m['objects_seen_by_both']}/{m['objects_seen_by_ref']}"
               if m.get("objects_seen_by_ref") else "")
        columns.append((f"{sp['label']}\n{r.render_s:.1f} s, PSNR {m['psnr']:.1f} dB{det}", r.image))
        print(f"  {sp['label']:24s} {r.render_s:8.2f} s  PSNR {m['psnr']:6.2f}  ΔE00 {m['ciede2000']:.3f}  "
              f"FLIP {m['flip']:.4f}  objects {m.get('objects_rate')}  shadows {m.get('shadows_rate')}")
    size = max(8, width // 24)  # about 40 pixels at 1024²: a few small objects' worth of context
    boxes = crops(s, seen, gt, size) if crops is not None else (small_crops(s, seen, size) if seen else [])
    panel(out / f"{name}_panel.png", columns, boxes, title or f"{scene_name}, {width}x{s.camera.height}")
    gt_info = {"spp": gt.stats["settings"]["spp"], "render_s": gt_s,
               "mean_rel_se": gt.stats["standard_error"]["mean_rel"],
               "objects_shown": len(seen["objects"]) if seen else None,
               "small_objects_shown": len([i for i in (small or []) if seen and i in seen["objects"]]),
               "small_shadows_shown": len([i for i in (small or []) if seen and i in seen["blockers"]])}
    settings = {"scene": scene_name, "width": width, "height": s.camera.height, "specs": specs,
                "ground_truth": gt_info, "crops": boxes,
                "times": "render_s of one render (not interleaved); cached renders keep the time they were "
                         "rendered in",
                "detection": f"objects and blockers shown by a {SEEN_SPP}-spp jittered Mitsuba render "
                             f"(per-sample ids) against those seen by the renderer's samples; candidates: "
                             f"materials {', '.join(SMALL_MATERIALS)}"}
    write_rows(out, name, rows, settings)
    write_json(out / "summary.json", {"rows": rows, "ground_truth": gt_info, "settings": settings})
    return {"rows": rows, "ground_truth": gt_info, "settings": settings}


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
