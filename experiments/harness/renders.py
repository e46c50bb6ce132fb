"""Renders by spec, the cache, ground truths and what they show, metrics rows (DESIGN §8)."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beamtracer import film
from beamtracer.common import atomic_write_text
from beamtracer.paths import REFERENCES, ROOT
from beamtracer.scene import Scene

from .. import metrics, tally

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
    """Scene ``name`` at ``width`` pixels wide (aspect kept): a scene of ``scenes/``, or any scene
    a command takes (a JSON file, a Mitsuba XML: :func:`beamtracer.importer.load`), so an
    experiment's or a benchmark's scene may be the user's own."""
    from beamtracer import importer
    from beamtracer.paths import scene_path
    return importer.load(scene_path(name), validate_geometry=False).with_width(width)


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
    m, settings = sp["method"], dict(sp["settings"])
    if m == "direct":
        return warm_renderer(scene, sp)()
    if m == "mitsuba":
        from reference import render as ref
        q = ref.render(scene, ref.Request(settings.get("mode", "ss8x8"), spp=settings.get("spp"), seed=settings.get("seed", 0)),
                       cache=cache, force=force, progress=progress)
        tally.count("references reused" if q.cached else "references rendered")
        layers = {("object" if k == "object_id" else k): v for k, v in q.aovs.items()}
        return Result(sp["label"], q.image, layers, q.stats, cached=q.cached)
    if m == "rt":
        from beamtracer import raytracer
        run = lambda: raytracer.render(scene, raytracer.RTSettings(**settings), progress=progress, grid=grid)  # noqa: E731
    elif m == "bt":
        from beamtracer import bt
        run = lambda: bt.render(scene, bt.BTSettings(**settings), progress=progress, grid=grid)  # noqa: E731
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
        tally.count("reused")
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
        tally.count("computed")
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
    tally.count("ground truths reused" if q.cached else "ground truths rendered")
    return q


#: Suffix of a metric measured against the analytic reference (DESIGN §7.1) in a metrics row,
#: beside the same metric against the Monte Carlo ground truth: ``psnr_vs_analytic``.
VS_ANALYTIC = "_vs_analytic"
#: The metrics of a row that are errors against a truth (:func:`metrics_row`): each is measured
#: against the ground truth (its own name) and against the analytic reference (+ :data:`VS_ANALYTIC`).
ERROR_METRICS = ("psnr", "ssim", "ciede2000", "flip", "relmse", "rmse",
                 "psnr_edges", "ssim_edges", "ciede2000_edges", "flip_edges", "relmse_edges", "rmse_edges")
#: What the analytic reference renders (DESIGN §7.1): every material, texture and light of the
#: scene model (DESIGN §2), computed or, inside their pieces, sampled.
ANALYTIC_MATERIALS = ("diffuse", "mirror", "dielectric")
ANALYTIC_TEXTURES = ("checkerboard", "image")
ANALYTIC_LIGHTS = ("point", "sphere", "polygon")


#: A figure renders the analytic reference of a scene with a sphere light itself only up to this
#: many pixels: its bounded penumbrae cost about 6 min at 512² on 2 cores (``pillars``,
#: ``room_soft``), so some 25 min at 1024². Larger, a figure reads it where it is cached
#: (``beamtracer reference SCENE --mode analytic --width W`` renders it once).
ANALYTIC_SPHERE_PIXELS = 256 * 256


def analytic_covers(scene: Scene) -> str | None:
    """None when the analytic reference (DESIGN §7.1) covers ``scene``; else why not, one line.

    It covers every scene it can render: all of whose materials, textures and lights are of the
    kinds it takes (:data:`ANALYTIC_MATERIALS`, :data:`ANALYTIC_TEXTURES`, :data:`ANALYTIC_LIGHTS`),
    today every scene of the scene model. Diffuse faces, checkerboards, point and polygon lights
    and mirrors are computed, sphere lights' penumbrae with a bounded error; glass, image textures
    and pieces past the bounded path's limits are sampled inside their pieces, so a figure records
    the share of its exact pixels (:func:`analytic_record`) beside its errors against it. A scene
    with a sphere light above :data:`ANALYTIC_SPHERE_PIXELS` is covered where its reference is
    cached.
    """
    kinds = [(m.type, ANALYTIC_MATERIALS, "material") for m in scene.materials]
    kinds += [(m.texture.type, ANALYTIC_TEXTURES, "texture") for m in scene.materials
              if getattr(m, "texture", None) is not None]
    kinds += [(li.type, ANALYTIC_LIGHTS, "light") for li in scene.lights]
    other = sorted({f"{what} {t!r}" for t, known, what in kinds if t not in known})
    if other:
        return f"{scene.name}: the analytic reference does not render {', '.join(other)}"
    W, H = scene.camera.width, scene.camera.height
    if any(li.type == "sphere" for li in scene.lights) and W * H > ANALYTIC_SPHERE_PIXELS:
        from reference import render as ref
        if not ref.is_cached(ref.cache_dir(scene, ref.Request("analytic").settings(scene))):
            return (f"{scene.name}: at {W}x{H} its sphere light's bounded penumbrae take tens of minutes; "
                    f"`beamtracer reference {scene.name} --mode analytic --width {W}` renders it once, then "
                    f"figures read it")
    return None


def analytic_truth(scene: Scene, quick: bool, force: bool = False):
    """The analytic reference of ``scene`` at its resolution (the figure's: ``--quick`` runs are at
    their small sizes, 128² or less), cached by :mod:`reference.render` under
    ``results/references/`` like every reference; None where it does not cover the scene
    (:func:`analytic_covers`)."""
    if analytic_covers(scene) is not None:
        return None
    from reference import render as ref
    q = ref.render(scene, ref.Request("analytic"), force=force, progress=not quick)
    tally.count("analytic references reused" if q.cached else "analytic references rendered")
    return q


def analytic_record(scene: Scene, analytic, gt=None) -> dict:
    """What a figure records of its analytic reference (``analytic``: :func:`analytic_truth`, None
    where it does not cover ``scene``): ``covered``; its time, exact pixels and their share
    (``exact_share``), sampled pieces and mean error estimate; with the ground truth ``gt``, the
    ground truth's own errors against it (``psnr_vs_analytic``, ``rmse_vs_analytic``, ...:
    :func:`vs_analytic`), the noise floor of every error against the ground truth."""
    if analytic is None:
        return {"covered": False, "why": analytic_covers(scene)}
    a = analytic.stats["analytic"]
    rec = {"covered": True, "width": int(analytic.image.shape[1]), "height": int(analytic.image.shape[0]),
           "render_s": analytic.stats["time"]["render_s"], "exact_pixels": a["exact_pixels"], "pixels": a["pixels"],
           "exact_share": exact_share(analytic), "sampled_pieces": a.get("sampled_pieces", 0),
           "mean_se": analytic.stats["standard_error"].get("mean")}
    if gt is not None:
        rec.update(round_floats(vs_analytic(gt.image, analytic, edge_layers(gt), "ground truth")))
        del rec["analytic_exact_share"]
    return rec


def exact_share(analytic) -> float:
    """The share of the analytic reference's pixels where nothing was sampled (its ``exact`` layer)."""
    a = analytic.stats["analytic"]
    return a["exact_pixels"] / a["pixels"] if a["pixels"] else 1.0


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

def metrics_row(r: Result, gt, seen: dict | None = None, small: list[int] | None = None,
                analytic=None) -> dict:
    """Every metric of ``r`` against the ground truth ``gt`` (:func:`experiments.metrics.compare`),
    edge pixels from the ground truth's ``object`` and ``face`` AOVs,
    and detection rates of ``small`` objects and of their shadows against ``seen``
    (:func:`reference_seen`). With ``analytic`` (:func:`analytic_truth`), every error metric again
    against it (:func:`vs_analytic`: ``psnr_vs_analytic``, ... on the same edge pixels) and the
    share of its exact pixels (``analytic_exact_share``)."""
    edges = edge_layers(gt)
    m = metrics.compare(r.image, gt.image, None, edges, names=(r.label, "ground truth"))
    for k in [k for k in m if k.startswith(("objects_", "shadows_"))]:
        del m[k]
    if analytic is not None:
        m.update(vs_analytic(r.image, analytic, edges, r.label))
    if seen is not None and r.seen_objects | r.seen_blockers:
        m.update(detection(r.seen_objects, r.seen_blockers, seen, small))
    return m


def edge_layers(gt) -> dict:
    """The id layers whose boundaries are a row's edge pixels: the ground truth's ``object`` and
    ``face`` (the same pixels for the errors against the analytic reference)."""
    return {"object": gt.aovs["object_id"], **({"face": gt.aovs["face"]} if "face" in gt.aovs else {})}


def vs_analytic(image: np.ndarray, analytic, edges: dict, name: str = "test") -> dict:
    """The error metrics (:data:`ERROR_METRICS`) of ``image`` against the analytic reference
    ``analytic``, named ``<metric>_vs_analytic``, edge pixels from ``edges`` (:func:`edge_layers`),
    and ``analytic_exact_share`` (:func:`exact_share`)."""
    c = metrics.compare(image, analytic.image, None, edges, names=(name, "analytic reference"))
    return {**{k + VS_ANALYTIC: c[k] for k in ERROR_METRICS}, "analytic_exact_share": exact_share(analytic)}


def detection(objects, blockers, seen: dict, small: list[int] | None) -> dict:
    """The detection columns of a metrics row: of the ``small`` objects (None: all) that the
    reference shows (``seen``, :func:`reference_seen`), the share the render's samples saw
    (``objects``) and whose shadows they saw (``blockers``; None: not recorded, no column)."""
    out = {}
    for kind, key, ours in (("objects", "objects", objects), ("shadows", "blockers", blockers)):
        if ours is None:
            continue
        d = metrics.detection_rate(ours, seen[key], small)
        out.update({f"{kind}_rate": d["rate"], f"{kind}_seen_by_ref": d["seen_by_ref"],
                    f"{kind}_seen_by_both": d["seen_by_both"], f"{kind}_missed": d["missed"]})
    return out


def round_floats(row: dict, digits: int = 6) -> dict:
    """Floats to ``digits`` significant digits (small relMSEs keep theirs)."""
    return {k: (float(f"{v:.{digits}g}") if isinstance(v, float) and np.isfinite(v) else v) for k, v in row.items()}

def write_json(path: Path, data) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, default=film._json_default) + "\n")
