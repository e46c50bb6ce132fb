"""Mitsuba reference renders: regular 8×8, stochastic soft shadows, ground truth (DESIGN §7).

Three modes, all with the integrator of :mod:`reference.integrator` (the shared
shading model, DESIGN §2) and Mitsuba's ``stratified`` sampler:

``ss8x8``
    ``jitter`` off, 64 spp by default: the sample positions are the centres of
    the 8×8 sub-pixels, box-filtered (the paper's "pixel subdivisions",
    DESIGN §6). The integrator's own random numbers (the Fresnel branch
    choice; one sphere-light sample per camera sample) come from a second,
    *jittered* stratified sampler: jitter-free they would be stratum centres
    (k + ½)/64, a fixed quadrature rather than random choices, biased
    whatever the seed.
``stochastic``
    jittered 8×8 (64 spp), one area-light sample per camera sample: the
    paper's stochastic ray tracing of soft shadows (Image 4).
``ground-truth``
    many spp (:data:`GROUND_TRUTH_SPP`) in independent passes of
    :data:`GROUND_TRUTH_PASS_SPP` jittered stratified samples, one seed per
    pass (Mitsuba's Python path has no multi-pass of its own), with a
    progress bar.

Every mode returns a standard-error image beside the image. For
``ground-truth`` it comes from the spread of the pass means (``P`` independent
estimates, ``SE² = Σ(m_p − m̄)² / (P (P − 1))``), which is unbiased for the
stratified passes; for the single-pass modes it is the per-sample standard
deviation over √spp, an upper bound under stratification (for ``ss8x8`` it
measures the spread of the 64 fixed samples, not a random error).

Results are cached under ``results/references/<scene>_<hash>_<mode>_<spp>_<W>x<H>_<seed>/``
(``image.exr`` with the AOV layers, ``image.png``, ``image.json``,
``image_se.exr``) and reused unless ``force``. ``<hash>`` is the content hash of
the scene at the rendered resolution.

.. note::
   Images are ``(H, W, 3)`` float32 numpy arrays, row 0 at the top; samples
   are ordered pixel-major (``(y, x, sample)``), raster positions in
   ``[0, W] × [0, H]`` as in :mod:`beamtracer.camera`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from beamtracer import limits
from beamtracer.errors import SettingsError
from beamtracer.scene import Scene

MODES = ("ss8x8", "stochastic", "ground-truth")
#: Default total spp of ``ground-truth`` (16 passes). The target is a mean
#: per-pixel standard error below 0.5 % of the image mean on the paper's four
#: scenes at 512². Measured at 512 spp (8 passes): 0.19 % (cubes), 0.13 %
#: (pillars), 0.04 % (room), 0.02 % (town), so 128 spp would just meet it
#: (0.37 % predicted on cubes); 1024 leaves a 4× margin and gives every
#: pixel's SE estimate 15 degrees of freedom. The figures of the 1024-spp
#: renders are in ``results/references_summary.json``.
GROUND_TRUTH_SPP = 1024
#: Samples per ``ground-truth`` pass (a jittered 8×8 stratification).
GROUND_TRUTH_PASS_SPP = 64
DEFAULT_SPP = {"ss8x8": 64, "stochastic": 64, "ground-truth": GROUND_TRUTH_SPP}
#: Bumped when the integrator or the file layout changes: older caches are re-rendered.
#: 2: ray origins offset by ``integrator.RAY_OFFSET``, not Mitsuba's ``RayEpsilon``; ss8x8 shading
#: samples jittered.
CACHE_VERSION = 2
#: Seeds of ground-truth passes: ``seed · 2¹⁶ + pass``.
_MAX_SEED = _MAX_PASSES = 1 << 16


# ----------------------------------------------------------------- settings
@dataclass(frozen=True)
class Settings:
    """What a reference render depends on (saved beside it)."""

    mode: str
    spp: int
    width: int
    height: int
    seed: int = 0
    pass_spp: int = 0          # samples per pass; == spp for the single-pass modes

    @property
    def jitter(self) -> bool:
        return self.mode != "ss8x8"

    @property
    def passes(self) -> int:
        return self.spp // self.pass_spp

    def pass_seed(self, p: int) -> int:
        return self.seed if self.mode != "ground-truth" else self.seed * _MAX_PASSES + p

    def key(self, scene_hash: str, scene_name: str) -> str:
        key = f"{scene_name}_{scene_hash}_{self.mode}_{self.spp}_{self.width}x{self.height}_{self.seed}"
        if self.mode == "ground-truth" and self.pass_spp != GROUND_TRUTH_PASS_SPP:
            key += f"_pass{self.pass_spp}"
        return key


def _is_square(n: int) -> bool:
    return n >= 1 and math.isqrt(n) ** 2 == n


def make_settings(scene: Scene, mode: str = "ss8x8", spp: int | None = None, width: int | None = None,
                  height: int | None = None, seed: int = 0, pass_spp: int | None = None) -> Settings:
    """Validate the settings of a reference render (DESIGN §7).

    Args:
        scene: the scene (its camera gives the default resolution; with only
            ``width`` or ``height`` given, the other keeps the aspect ratio).
        mode: ``ss8x8``, ``stochastic`` or ``ground-truth``.
        spp: samples per pixel (default :data:`DEFAULT_SPP`); a perfect square
            for ``ss8x8`` and ``stochastic`` (Mitsuba's stratified sampler);
            a multiple of ``pass_spp`` giving at least two passes for
            ``ground-truth``.
        seed: sampler seed, 0 ≤ seed < 65536.
        pass_spp: ``ground-truth`` samples per pass (a perfect square;
            default :data:`GROUND_TRUTH_PASS_SPP`).

    Raises:
        SettingsError: one line naming the bad setting.
    """
    if mode not in MODES:
        raise SettingsError(f"unknown reference mode {mode!r} (expected one of: {', '.join(MODES)})")
    spp = DEFAULT_SPP[mode] if spp is None else spp
    W0, H0 = scene.camera.width, scene.camera.height
    if width is None and height is None:
        width, height = W0, H0
    elif height is None:
        height = max(1, round(width * H0 / W0)) if width > 0 else width
    elif width is None:
        width = max(1, round(height * W0 / H0)) if height > 0 else height
    for name, v in (("width", width), ("height", height), ("spp", spp)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise SettingsError(f"--{name} must be a positive integer, got {v!r}")
    for name, v in (("--width", width), ("--height", height)):
        limits.check_at_most(name, int(v), limits.MAX_IMAGE_SIDE, " pixels per side")
    limits.check_at_most("--spp", int(spp), limits.MAX_SPP, " samples per pixel")
    if width * height > limits.MAX_IMAGE_PIXELS:
        raise SettingsError(f"--width/--height {width}x{height} is {width * height:,} pixels, more than the "
                            f"limit of {limits.MAX_IMAGE_PIXELS:,}")
    if not 0 <= seed < _MAX_SEED:
        raise SettingsError(f"--seed must be in [0, {_MAX_SEED}), got {seed}")
    if mode == "ground-truth":
        pass_spp = GROUND_TRUTH_PASS_SPP if pass_spp is None else pass_spp
        if not _is_square(pass_spp):
            raise SettingsError(f"ground-truth pass_spp must be a perfect square, got {pass_spp}")
        if spp % pass_spp or spp // pass_spp < 2 or spp // pass_spp > _MAX_PASSES:
            raise SettingsError(f"--spp for ground-truth must be a multiple of {pass_spp} (samples per pass) "
                                f"with 2 to {_MAX_PASSES} passes, got {spp}")
    else:
        if not _is_square(spp):
            raise SettingsError(f"--spp for {mode} must be a perfect square (N×N stratified samples), got {spp}")
        pass_spp = spp
    if width * height * pass_spp >= 1 << 32:
        raise SettingsError(f"{width}x{height} at {pass_spp} spp per pass exceeds 2^32 samples per launch")
    return Settings(mode, int(spp), int(width), int(height), int(seed), int(pass_spp))


# ------------------------------------------------------------------ results
@dataclass
class Samples:
    """Per-sample records of one pass (the first pass of a ground truth).

    Attributes:
        position: ``(H, W, spp, 2)`` raster positions of the camera samples.
        radiance: ``(H, W, spp, 3)`` their radiance.
        aovs: name → ``(H, W, spp)`` int32 (``object_id``, ``blocker_<k>``).
    """

    position: np.ndarray
    radiance: np.ndarray
    aovs: dict[str, np.ndarray]


@dataclass
class Reference:
    """A reference render.

    Attributes:
        image: ``(H, W, 3)`` float32 linear RGB (box-filtered mean).
        se: ``(H, W, 3)`` float32 standard error of ``image``.
        aovs: name → ``(H, W)`` int32: per pixel, the value of the sample
            nearest the pixel centre.
        stats: settings, times, standard-error summary, versions (the JSON).
        path: the cache folder it was read from or written to (``None`` if uncached).
        samples: per-sample records when asked for and freshly rendered.
        cached: read from the cache rather than rendered.
    """

    image: np.ndarray
    se: np.ndarray
    aovs: dict[str, np.ndarray]
    stats: dict
    path: Path | None = None
    samples: Samples | None = field(default=None, repr=False)
    cached: bool = False


def se_summary(image: np.ndarray, se: np.ndarray) -> dict:
    """Standard-error figures: mean SE over the image mean (``mean_rel``), and more."""
    mean = float(np.mean(image))
    return {"image_mean": mean, "mean": float(np.mean(se)), "median": float(np.median(se)),
            "max": float(np.max(se)), "mean_rel": float(np.mean(se)) / mean if mean > 0 else float("nan")}


# ------------------------------------------------------------------ passes
#: Seed offset of the jittered sampler that feeds the integrator in ``ss8x8``.
SHADING_SEED_OFFSET = 1 << 31


def _trace_pass(mi, mscene, integrator, spp: int, seed: int, keep: bool, jitter: bool = True):
    """One launch of ``spp`` samples per pixel: per-pixel sums (and per-sample records).

    ``jitter``: whether the scene's (stratified) sampler jitters.
    """
    import drjit as dr
    sensor = mscene.sensors()[0]
    W, H = (int(v) for v in sensor.film().crop_size())
    n = W * H * spp

    # --------------------------- Prepare the samplers --------------------------
    sampler = sensor.sampler().clone()
    sampler.set_sample_count(spp)
    sampler.set_samples_per_wavefront(spp)
    sampler.seed(dr.opaque(mi.UInt32, seed), n)
    # Without jitter every dimension of the stratified sampler gives stratum
    # centres (k + ½)/spp, permuted: right for the camera positions of ss8x8,
    # but the integrator's own numbers (Fresnel branch, sphere-light sample)
    # would be a fixed quadrature, not random: a pixel of constant F would
    # reflect round(spp·F) of its samples whatever the seed. They come from a
    # jittered stratified sampler of another seed instead (unbiased, still
    # stratified per pixel).
    if not jitter:
        shading_sampler = mi.load_dict({"type": "stratified", "sample_count": spp, "jitter": True})
        shading_sampler.set_samples_per_wavefront(spp)
        shading_sampler.seed(dr.opaque(mi.UInt32, (seed + SHADING_SEED_OFFSET) & 0xFFFFFFFF), n)
    else:
        shading_sampler = sampler

    # --------------------------- Sample camera rays ----------------------------
    idx = dr.arange(mi.UInt32, n) // dr.opaque(mi.UInt32, spp)   # Pixel of each sample
    y = idx // W
    x = idx - y * W
    raster = mi.Point2f(mi.Float(x), mi.Float(y)) + sampler.next_2d()
    ray, weight = sensor.sample_ray(time=0.0, sample1=0.0, sample2=raster * mi.ScalarVector2f(1.0 / W, 1.0 / H),
                                    sample3=mi.Point2f(0.5))

    # ----------------------------- Sample radiance -----------------------------
    L, _, aovs = integrator.sample(mscene, shading_sampler, ray)
    L = L * weight

    # --------------------------------- Develop ---------------------------------
    total = dr.block_sum(L, spp, mode="symbolic")
    total2 = dr.block_sum(L * L, spp, mode="symbolic")
    if keep:
        dr.eval(total, total2, L, raster, aovs)
    else:
        dr.eval(total, total2)
    dr.sync_thread()
    s1 = np.asarray(total, dtype=np.float64).T.reshape(H, W, 3)
    s2 = np.asarray(total2, dtype=np.float64).T.reshape(H, W, 3)
    rec = None
    if keep:
        names = integrator.aov_names()
        rec = Samples(np.asarray(raster).T.reshape(H, W, spp, 2).astype(np.float32),
                      np.asarray(L).T.reshape(H, W, spp, 3).astype(np.float32),
                      {k: np.rint(np.asarray(a)).astype(np.int32).reshape(H, W, spp) for k, a in zip(names, aovs)})
    return s1, s2, rec


def pixel_aovs(samples: Samples) -> dict[str, np.ndarray]:
    """Per pixel, the AOVs of the sample nearest the pixel centre (``(H, W)`` int32)."""
    H, W = samples.position.shape[:2]
    centre = np.stack(np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5), axis=-1)
    d2 = ((samples.position - centre[:, :, None, :]) ** 2).sum(-1)
    nearest = np.argmin(d2, axis=-1)[..., None]
    return {k: np.take_along_axis(a, nearest, axis=-1)[..., 0] for k, a in samples.aovs.items()}


# ------------------------------------------------------------------- cache
def cache_dir(scene: Scene, s: Settings, root: Path | None = None) -> Path:
    if root is None:
        from experiments.paths import REFERENCES as root
    return Path(root) / s.key(scene.with_resolution(s.width, s.height).content_hash(), scene.name)


def write(ref: Reference, out_exr: str | Path) -> dict[str, Path]:
    """Write ``OUT.exr`` (image + AOV layers), ``OUT.png``, ``OUT.json`` and ``OUT_se.exr``.

    The JSON goes last: its presence marks a complete result.
    """
    from beamtracer import film
    out = Path(out_exr)
    se_path = out.with_name(out.stem + "_se.exr")
    film.write_exr(se_path, ref.se)
    paths = film.write_render(out, ref.image, ref.stats, {k: v.astype(np.float32) for k, v in ref.aovs.items()})
    return {**paths, "se": se_path}


def read(path: str | Path) -> Reference | None:
    """A cached reference from its folder, or ``None`` if absent, incomplete or stale."""
    from beamtracer import film
    from beamtracer.errors import BeamtracerError
    d = Path(path)
    try:
        stats = json.loads((d / "image.json").read_text())
        if stats.get("cache_version") != CACHE_VERSION:
            return None
        image, layers = film.read_exr(d / "image.exr")
        se, _ = film.read_exr(d / "image_se.exr")
    except (OSError, ValueError, BeamtracerError):
        return None
    aovs = {k: np.rint(v).astype(np.int32) for k, v in layers.items()}
    return Reference(image, se, aovs, stats, d, cached=True)


# ------------------------------------------------------------------ render
def render(scene: Scene, mode: str = "ss8x8", spp: int | None = None, width: int | None = None,
           height: int | None = None, seed: int = 0, *, pass_spp: int | None = None, force: bool = False,
           cache: bool = True, cache_root: Path | None = None, keep_samples: bool = False,
           progress: bool = True) -> Reference:
    """Render (or reuse) a Mitsuba reference of ``scene`` (DESIGN §7).

    Args:
        scene: the project's scene.
        mode: ``ss8x8``, ``stochastic`` or ``ground-truth``.
        spp, width, height, seed, pass_spp: see :func:`make_settings`.
        force: render even if the cache holds the result.
        cache: read and write the cache (off: render and return only).
        cache_root: cache folder (default ``results/references/``).
        keep_samples: return the per-sample records of the (first) pass;
            forces a render when the cache lacks them.
        progress: show a progress bar over ground-truth passes.

    Returns:
        The :class:`Reference`.

    Raises:
        SettingsError: impossible settings.
    """
    s = make_settings(scene, mode, spp, width, height, seed, pass_spp)
    folder = cache_dir(scene, s, cache_root) if cache else None
    if folder is not None and not force and not keep_samples:
        hit = read(folder)
        if hit is not None:
            return hit

    # ------------------------------ Prepare the scene -----------------------------
    t_start = time.perf_counter()
    from beamtracer import backend, provenance
    backend.check()
    import drjit as dr

    from . import export
    from .integrator import ShadingModelIntegrator
    mi = export.mitsuba()
    scene_r = scene.with_resolution(s.width, s.height)
    integrator = ShadingModelIntegrator.for_scene(scene_r)
    mscene = mi.load_dict(export.to_mitsuba_dict(scene_r, spp=s.pass_spp, sampler="stratified",
                                                 jitter=s.jitter, seed=s.seed, integrator=integrator))
    t_loaded = time.perf_counter()

    # ---------------------------------- Passes ------------------------------------
    from tqdm import tqdm
    H, W = s.height, s.width
    mean = np.zeros((H, W, 3))                    # Running mean of the pass means
    m2 = np.zeros((H, W, 3))                      # Sum of squared deviations of pass means
    within = np.zeros((H, W, 3))                  # Per-sample variance (single-pass modes)
    samples = None
    pass_times = []
    bar = tqdm(range(s.passes), desc=f"{scene.name} {s.mode}", unit="pass",
               disable=not progress or s.passes == 1, leave=False)
    for p in bar:
        t0 = time.perf_counter()
        keep = p == 0
        s1, s2, rec = _trace_pass(mi, mscene, integrator, s.pass_spp, s.pass_seed(p), keep, s.jitter)
        pass_times.append(time.perf_counter() - t0)
        if keep:
            samples = rec
        m = s1 / s.pass_spp
        delta = m - mean
        mean += delta / (p + 1)
        m2 += delta * (m - mean)
        if s.passes == 1 and s.pass_spp > 1:
            within = np.maximum(s2 - s.pass_spp * m * m, 0.0) / (s.pass_spp - 1)
    bar.close()
    t_done = time.perf_counter()

    # ---------------------------------- Develop -----------------------------------
    if s.passes > 1:
        se = np.sqrt(m2 / (s.passes * (s.passes - 1)))
        estimator = "spread of the pass means (independent stratified passes)"
    else:
        se = np.sqrt(within / s.pass_spp)
        estimator = "per-sample standard deviation / sqrt(spp) (upper bound under stratification)"
    image = mean.astype(np.float32)
    se = se.astype(np.float32)
    aovs = pixel_aovs(samples)
    settings = {**asdict(s), "sampler": "stratified", "jitter": s.jitter, "passes": s.passes,
                "filter": "box", "integrator": "beamtracer_shading", "max_depth": scene.max_depth}
    stats = {
        "renderer": "mitsuba-reference", "cache_version": CACHE_VERSION,
        "scene": {"name": scene.name, "source": scene.source,
                  "content_hash": scene_r.content_hash()},
        "settings": settings,
        "time": {"scene_load_s": t_loaded - t_start, "render_s": t_done - t_loaded,
                 "first_pass_s": pass_times[0],
                 "median_pass_s": float(np.median(pass_times)), "total_s": time.perf_counter() - t_start},
        "standard_error": {"estimator": estimator, **se_summary(image, se)},
        "aovs": {"names": list(aovs), "per_pixel": "value of the sample nearest the pixel centre"},
        "mitsuba": mi.__version__, "drjit": dr.__version__,
        "meta": provenance.meta(settings),
    }
    ref = Reference(image, se, aovs, stats, folder, samples if keep_samples else None)
    if folder is not None:
        write(ref, folder / "image.exr")
    return ref
