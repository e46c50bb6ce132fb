"""The experiments' harness: what every experiment shares.

- **Renders by spec.** A *spec* names one way of rendering an image:
  ``{"label": "bt 8x8", "method": "bt", "settings": {"grid": 70, "subdiv": 8}}``;
  ``method`` is ``rt`` (the ray tracer's ``RTSettings``), ``bt`` (the beam
  tracer's ``BTSettings``), ``mitsuba`` (our shading model's reference
  integrator, ours, in Python on Mitsuba: settings ``mode``, ``spp``, ``seed``
  of :func:`reference.render.render`) or ``direct`` (Mitsuba's stock ``direct``
  integrator, Mitsuba's own speed: settings ``spp``, ``sampler``, ``seed`` of
  :class:`reference.stock.StockDirect`). :func:`render` renders one,
  :func:`warm_renderer` returns a function that renders it again and again
  (what interleaved timing calls);
  the renderers are imported here and nowhere else in ``experiments/``
  (except the ray-casting benchmark, which times the grid tracer itself).
- **One cache** (:class:`Cache`): every render and every timing point already
  on disk is reused unless ``force``, keyed by the scene's content hash, the
  settings and the source of ``beamtracer/`` (:func:`source_hash`), so a rerun
  resumes and an edit of the renderers measures again. Mitsuba renders and
  ground truths are cached by :mod:`reference.render` under ``results/references/``.
- **Ground truths, what they show, metrics rows** (:func:`ground_truth`,
  :func:`reference_seen`, :func:`metrics_row`) and **panels and plots**.
- **One image experiment** (:func:`run_images`: Images 1–4, textures).
- **The experiment registry's entry** (:class:`Experiment`) and **the report's
  pieces**: the one comparison behind every agree/disagree sentence
  (:func:`verdict`), rows looked up by label (:func:`row`, loud when missing),
  a section per experiment (:func:`section`).
- **The benchmarks' command line** (:func:`bench_command`).

Detection (paper §4.1, Image 1): what the ground truth *shows* is taken from
the per-sample id AOVs of a 64-spp jittered Mitsuba render (:func:`reference_seen`;
the ground truth itself keeps only the sample nearest each pixel centre),
what a renderer shows from its ``Render.seen`` (objects hit by camera
samples, blockers of shadow rays).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beamtracer import film, scene as scene_mod
from beamtracer.common import atomic_write_bytes, atomic_write_text  # noqa: F401 - shared by experiments/
from beamtracer.paths import REFERENCES, ROOT, scene_file
from beamtracer.scene import Scene

from . import metrics

#: Spp of the ground truths in ``--quick`` runs (two passes of 64).
QUICK_GT_SPP = 128
#: Spp of the Mitsuba render whose per-sample ids give what the ground truth shows.
SEEN_SPP = 64
#: Seed of the Mitsuba renders compared with a ground truth: the ground truth of seed 0 uses seeds
#: 0, 1, ... for its passes (``reference.render.Settings.pass_seed``), so a seed-0 render would be
#: its own first pass, correlated with it (an inflated PSNR).
MITSUBA_SEED = 1000
#: What times of the Mitsuba reference renders (``reference.render``) are called wherever shown.
REFERENCE_INTEGRATOR = "reference integrator (ours, Python)"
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
    """A spec (see the module's docstring): a label, a method and its settings."""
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
    if m == "direct":
        return warm_renderer(scene, sp)()
    if m == "mitsuba":
        from reference import render as ref
        q = ref.render(scene, ref.Request(st.get("mode", "ss8x8"), spp=st.get("spp"), seed=st.get("seed", 0)),
                       cache=cache, force=force, progress=progress)
        TALLY["references reused" if q.cached else "references rendered"] += 1
        layers = {("object" if k == "object_id" else k): v for k, v in q.aovs.items()}
        return Result(sp["label"], q.image, layers, q.stats, cached=q.cached)
    if m == "rt":
        from beamtracer import raytracer
        run = lambda: raytracer.render(scene, raytracer.RTSettings(**st), progress=progress, grid=grid)  # noqa: E731
    elif m == "bt":
        from beamtracer import bt
        run = lambda: bt.render(scene, bt.BTSettings(**st), progress=progress, grid=grid)  # noqa: E731
    else:
        raise ValueError(f"unknown method {m!r}")
    r = run()
    return Result(sp["label"], r.image, r.layers, r.stats,
                  {int(i) for i in r.seen["objects"]}, {int(i) for i in r.seen["blockers"]})


def settings_fields(method: str) -> set[str]:
    """The field names of the settings of ``method`` (``rt``: ``RTSettings``, ``bt``: ``BTSettings``),
    so that an experiment can pass a setting only where the renderer has it."""
    import dataclasses
    if method == "rt":
        from beamtracer.raytracer import RTSettings as cls
    elif method == "bt":
        from beamtracer.bt import BTSettings as cls
    else:
        raise ValueError(f"unknown method {method!r}")
    return {f.name for f in dataclasses.fields(cls)}


def warm_renderer(scene: Scene, sp: dict, grid=None) -> Callable[[], Result]:
    """A function that renders ``scene`` by spec ``sp`` each time it is called (uncached), for
    interleaved timing (:func:`experiments.timing.interleaved`).

    What can be prepared once is: the grid (``grid``, prebuilt by the caller) for ``rt`` and
    ``bt``; the Mitsuba scene for ``direct`` (loaded here, its load time outside the render
    phase, as a grid build is). Results keep the image and the statistics only.
    """
    if sp["method"] != "direct":
        def run() -> Result:
            r = render(scene, sp, grid=grid)
            return Result(r.label, r.image, {}, r.stats, r.seen_objects, r.seen_blockers)
        return run
    from reference import stock
    direct = stock.StockDirect(scene, **sp["settings"])

    def run_direct() -> Result:
        q = direct.render()
        return Result(sp["label"], q.image, {}, q.stats)
    return run_direct


# ----------------------------------------------------------------------------
#  The cache
# ----------------------------------------------------------------------------

def source_hash() -> str:
    """Hash of the renderers' source (every ``.py`` under ``beamtracer/``): a cached result is stale
    when it changes."""
    pkg = ROOT / "beamtracer"
    h = hashlib.sha256()
    for p in sorted(pkg.rglob("*.py")):
        h.update(p.relative_to(pkg).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


#: What this process took from caches and what it computed (renders and timing points of
#: :class:`Cache`, Mitsuba references and ground truths): ``beamtracer reproduce``'s summary.
TALLY: Counter = Counter()


@dataclass(frozen=True)
class Cache:
    """Results already computed, in one folder, reused unless ``force``: renders and timing points.

    An entry's key names what it depends on,
    ``<scene>_<content hash>_<W>x<H>_<kind>_<settings hash>_<source hash>``
    (:meth:`key`). Its record is ``<key>.json``, written last (an entry
    without it is not there); a render keeps its image and id layers beside
    it in ``<key>.exr``. Storing an entry removes those of the same scene,
    kind and settings left by an older source.
    """

    folder: Path
    force: bool = False

    def key(self, scene: Scene, kind: str, settings) -> str:
        h = hashlib.sha256(json.dumps([kind, settings], sort_keys=True).encode()).hexdigest()[:10]
        return (f"{scene.name}_{scene.content_hash()[:12]}_{scene.camera.width}x{scene.camera.height}_"
                f"{kind}_{h}_{source_hash()}")

    def load(self, key: str) -> dict | None:
        """The record of ``key``, or None (not there, unreadable, or ``force``)."""
        path = self.folder / f"{key}.json"
        if self.force or not path.exists():
            return None
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):   # a broken entry is computed again
            return None
        TALLY["reused"] += 1
        return record

    def store(self, key: str, record: dict, image: np.ndarray | None = None, layers: dict | None = None) -> None:
        """Write ``<key>.exr`` (when ``image``), then the record ``<key>.json``; drop stale entries."""
        self.folder.mkdir(parents=True, exist_ok=True)
        if image is not None:
            if not np.all(np.isfinite(image)):
                from beamtracer.errors import BeamtracerError
                raise BeamtracerError(f"{self.folder / key}: the render has NaN or infinite pixels; nothing cached")
            film.write_exr(self.folder / f"{key}.exr", image, layers)
        write_json(self.folder / f"{key}.json", record)
        TALLY["computed"] += 1
        stem, src = key.rsplit("_", 1)
        for old in self.folder.glob(f"{stem}_*"):
            other = old.name[len(stem) + 1:].split(".")[0]
            if other != src and len(other) == len(src) and all(c in "0123456789abcdef" for c in other):
                old.unlink()


def cached_render(scene: Scene, sp: dict, cache: Cache, progress: bool = False) -> Result:
    """:func:`render`, reused from ``cache`` when the same scene, spec and source were rendered before
    (Mitsuba specs: from the reference cache)."""
    if sp["method"] == "mitsuba":
        return render(scene, sp, cache=True, progress=progress, force=cache.force)
    key = cache.key(scene, sp["method"], {k: v for k, v in sp.items() if k not in ("label", "method")})
    rec = cache.load(key)
    if rec is not None:
        try:
            image, layers = film.read_exr(cache.folder / f"{key}.exr")
            return Result(sp["label"], image, layers, rec["stats"], set(rec["seen"]["objects"]),
                          set(rec["seen"]["blockers"]), True)
        except Exception:  # noqa: BLE001 - a broken cache entry is rendered again
            pass
    r = render(scene, sp, progress=progress)
    cache.store(key, {"stats": r.stats, "seen": {"objects": sorted(r.seen_objects),
                                                 "blockers": sorted(r.seen_blockers)}}, r.image, r.layers)
    return r


def ground_truth(scene: Scene, quick: bool, force: bool = False):
    """The Mitsuba ground truth: passes until its mean relative standard error is below
    :data:`reference.render.GROUND_TRUTH_TARGET` (capped), or :data:`QUICK_GT_SPP` samples with ``quick``."""
    from reference import render as ref
    q = ref.render(scene, ref.Request("ground-truth", spp=QUICK_GT_SPP if quick else None), force=force,
                   progress=not quick)
    TALLY["ground truths reused" if q.cached else "ground truths rendered"] += 1
    return q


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
    q = ref.render(scene, ref.Request("stochastic", spp=SEEN_SPP, seed=1), cache=False, keep_samples=True,
                   progress=False)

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
    return save_plot(fig, path)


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
    from beamtracer.paths import result_dir
    from .tables import write_rows
    width = 48 if tiny() else 128 if quick else full_width
    s = load(scene_name, width)
    out = result_dir(name, quick)
    gt = ground_truth(s, quick, force)
    seen = reference_seen(s, force) if detection else None
    small = small_objects(s) or None
    film.write_png(out / "ground_truth.png", gt.image)
    gt_s = gt.stats["time"]["render_s"]
    cache = Cache(out / "renders", force)
    columns = [(f"ground truth ({gt.stats['settings']['spp']} spp)\n{gt_s:.1f} s, {REFERENCE_INTEGRATOR}", gt.image)]
    rows = []
    for sp in specs:
        if detection and sp["method"] in ("rt", "bt"):   # the rates need every shadow ray's blocker
            sp = {**sp, "settings": {**sp["settings"], "record_blockers": True}}
        r = cached_render(s, sp, cache, progress=not quick)
        film.write_png(out / f"{slug(sp['label'])}.png", r.image)
        m = metrics_row(r, gt, seen, small)
        st = r.stats
        rec = {"label": sp["label"], "method": sp["method"], "settings": sp["settings"],
               "render_s": round(r.render_s, 4), "build_s": round(float(st.get("build_s", 0.0)), 4),
               "rays_per_pixel": st.get("rays_per_pixel", sp["settings"].get("spp")),
               "traversals_per_pixel": st.get("traversals_per_pixel"),
               "shadow_rays": (st.get("rays") or {}).get("shadow") if isinstance(st.get("rays"), dict) else None,
               "cached": r.cached, **round_floats(m)}
        rows.append(rec)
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


def summary(results: Path, name: str) -> dict:
    """``results/<name>/summary.json`` (else ``<name>.json``); :class:`NotRun` when neither is there."""
    for f in (results / name / "summary.json", results / name / f"{name}.json"):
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
    settings, a table of every row, the panel, and the paragraph ``write(rows, summary)``."""
    s = summary(results, name)
    rows, gt, st = s["rows"], s["ground_truth"], s["settings"]
    detection = any(r.get("objects_rate") is not None for r in rows)
    out = [f"`{st['scene']}` at {st['width']}×{st['height']}, against a Mitsuba ground truth of {gt['spp']} spp "
           f"(mean relative standard error {gt['mean_rel_se']:.2e}); times are of one render each, kernel "
           f"compilation included (not interleaved; Figs. 13 and 14 hold the careful timings). Rows named Mitsuba, "
           f"and the ground truth, are rendered by the {REFERENCE_INTEGRATOR}: our shading model on Mitsuba's ray "
           f"casting, whose times are not Mitsuba's own speed (for that, see its stock `direct` integrator in "
           f"Figs. 13 and 14).", ""]
    out += image_table(rows, detection) + ["", image_link(f"{name}/{name}_panel.png", title), ""]
    return out + [paragraph(name, lambda: write(rows, s))]


def image_table(rows: list[dict], detection: bool) -> list[str]:
    """A Markdown table of :func:`run_images`' rows: time, rays, metrics, detection rates."""
    cols = ["render_s", "rays_per_pixel", "psnr", "ssim", "ciede2000", "flip", "relmse", "psnr_edges"]
    head = ["render [s]", "camera rays/px", "PSNR", "SSIM", "ΔE00", "FLIP", "relMSE", "PSNR edges"]
    if detection:
        cols += ["objects_rate", "shadows_rate"]
        head += ["small objects seen", "small shadows seen"]
    out = ["| render | " + " | ".join(head) + " |", "| --- |" + " --- |" * len(head)]
    spec_of = {"render_s": ".2f", "rays_per_pixel": ".2f", "psnr": ".2f", "ssim": ".4f", "ciede2000": ".3f",
               "flip": ".4f", "relmse": ".2e", "psnr_edges": ".2f", "objects_rate": ".3f", "shadows_rate": ".3f"}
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
    return out


def psnr_sentence(rows: list[dict], a: str, b: str) -> str:
    """"<a> has a PSNR of … against <b>'s … (better / worse / the same to 0.01 dB), mean ΔE00 …"."""
    ra, rb = row(rows, a), row(rows, b)
    how = verdict(ra["psnr"], rb["psnr"], lower_is_better=False, noise=0.005,
                  words=("better", "the same to 0.01 dB", "worse"))
    return (f"{a} has a PSNR of {ra['psnr']:.2f} dB against {b}'s {rb['psnr']:.2f} dB "
            f"({how}), mean ΔE00 {ra['ciede2000']:.3f} against {rb['ciede2000']:.3f}.")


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


# ----------------------------------------------------------------------------
#  The benchmarks' command line
# ----------------------------------------------------------------------------

def bench_command(main: Callable[..., object], doc: str, argv: list[str] | None = None,
                  scenes: Callable[[str], str | None] | None = None):
    """``python -m experiments.bench_<x> [--width W] [--repeats R] [--quick] [--scenes NAME ...]``:
    the command line the benchmarks share; calls ``main(quick=, width=, repeats=)`` (and
    ``scenes=`` when the benchmark takes ``--scenes``), ``None`` for the defaults.

    Args:
        scenes: a benchmark that takes ``--scenes`` gives the check of one name: it returns
            None for a name it knows, else why not (one line).

    A non-positive ``--width`` or ``--repeats``, or a scene that ``scenes`` refuses, is refused
    (one line, exit status 2).
    """
    ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    ap.add_argument("--width", type=int, default=None, help="image width in pixels (default: the benchmark's)")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed runs of each renderer after a warm-up (default: the benchmark's)")
    ap.add_argument("--quick", action="store_true", help="a small, fast run into results/quick/")
    if scenes is not None:
        ap.add_argument("--scenes", nargs="+", default=None, metavar="NAME",
                        help="scenes to run (default: the benchmark's)")
    a = ap.parse_args(argv)
    for flag, v in (("--width", a.width), ("--repeats", a.repeats)):
        if v is not None and v < 1:
            ap.error(f"{flag} must be >= 1, got {v}")
    if scenes is None:
        return main(quick=a.quick, width=a.width, repeats=a.repeats)
    for name in a.scenes or ():
        why = scenes(name)
        if why is not None:
            ap.error(f"--scenes: {why}")
    return main(quick=a.quick, width=a.width, repeats=a.repeats, scenes=tuple(a.scenes) if a.scenes else None)
