"""Reference renders: Mitsuba's regular 8×8, stochastic soft shadows and ground truth, and the
analytic reference (DESIGN §7, §7.1).

Three sampled modes, all with the integrator of :mod:`reference.integrator` (the
shared shading model, DESIGN §2) and Mitsuba's ``stratified`` sampler, and one
computed:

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
    independent passes of :data:`GROUND_TRUTH_PASS_SPP` jittered stratified
    samples, one seed per pass (Mitsuba's Python path has no multi-pass of
    its own), with a progress bar: by default until the image's mean
    relative standard error (:func:`relative_error`) is below
    :data:`GROUND_TRUTH_TARGET`, after at least
    :data:`GROUND_TRUTH_MIN_PASSES` passes and at most
    :data:`GROUND_TRUTH_MAX_SPP` samples; with ``spp``, exactly
    ``spp / pass_spp`` passes.

``analytic``
    no sampling: the box-filtered pixel integral computed by polygon clipping
    (:mod:`reference.analytic`, DESIGN §7.1); its standard-error image is the
    per-pixel error estimate (the quadrature's, plus the standard error of the
    pieces it samples: glass, image textures, sphere lights past its limits; plus the
    bound of the occluded sphere lights), its AOVs the pieces per pixel, the small
    ones, the ``exact`` mask and the ``coverage`` (the pixel's area where camera
    rays meet something, a float layer).

Every mode returns a standard-error image beside the image. For
``ground-truth`` it comes from the spread of the pass means (``P`` independent
estimates, ``SE² = Σ(m_p − m̄)² / (P (P − 1))``), which is unbiased for the
stratified passes; for the single-pass modes it is the per-sample standard
deviation over √spp, an upper bound under stratification (for ``ss8x8`` it
measures the spread of the 64 fixed samples, not a random error).

Results are cached under ``results/references/<scene>_<hash>_<mode>_<spp>_<W>x<H>_<seed>/``
(``image.exr`` with the AOV layers and the standard error as layer ``se``, ``image.png``,
``image.json``; older entries keep ``image_se.exr``) and reused unless ``force``. ``<hash>`` is the content hash of
the scene at the rendered resolution; ``<spp>`` is ``se<target>-max<spp>`` for
a ground truth run to a target.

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

MODES = ("ss8x8", "stochastic", "ground-truth", "analytic")
#: Target of ``ground-truth``: the mean relative standard error
#: (:func:`relative_error`) below which the passes stop, the same for every
#: scene. At 0.5 % every one of the paper's four scenes at 512² (and
#: ``pillars``, ``room_soft`` at 1024²) was below it after 8 passes
#: (0.06–0.29 %), so the count would decide, not the target; at 0.25 % the
#: noisiest (``cubes``, ``pillars``) take 8–12 passes, about the precision of
#: the 1024-spp ground truths of before (0.18 % estimated on ``cubes``), the
#: others stop at :data:`GROUND_TRUTH_MIN_PASSES`. The passes, the error and
#: the time of each are in ``results/references_summary.json``.
GROUND_TRUTH_TARGET = 0.0025
#: Fewest passes of a ground truth run to a target: every pixel's SE estimate
#: has at least 3 degrees of freedom. The mean of such estimates
#: underestimates the true SE by c₄(P) (0.92 at 4 passes, 0.965 at 8, for
#: Gaussian pass means): ground truths that stop here are far below the
#: target, those that stop at it have taken more passes.
GROUND_TRUTH_MIN_PASSES = 4
#: Most spp of a ground truth run to a target (64 passes).
GROUND_TRUTH_MAX_SPP = 4096
#: Samples per ``ground-truth`` pass (a jittered 8×8 stratification).
GROUND_TRUTH_PASS_SPP = 64
#: Pixels that count in :func:`relative_error`: a mean over the channels
#: above this fraction of the image mean (background, full shadow without
#: ambient, where the ratio means nothing, are left out).
RELATIVE_ERROR_FLOOR = 0.01
DEFAULT_SPP = {"ss8x8": 64, "stochastic": 64, "analytic": 1}
#: Bumped when the integrator or the file layout changes: older caches are re-rendered.
#: 2: ray origins offset by ``integrator.RAY_OFFSET``, not Mitsuba's ``RayEpsilon``; ss8x8 shading
#: samples jittered.
#: 3: the JSON records the relative error (:func:`relative_error`) and the passes' stopping rule.
#: 4: every reference has a ``face`` layer, the analytic one ``blocker_<k>`` layers too.
CACHE_VERSION = 4
#: Bumped when the analytic reference's results change (its entries alone are re-rendered).
#: 2: occluded sphere lights computed with a bounded error, not sampled.
#: 3: the ``coverage`` layer.
#: 4: the unoccluded sphere in closed form across the horizon too (no polygon bounds there).
ANALYTIC_VERSION = 4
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
    target: float = 0.0        # ground truth: relative error to stop at (spp is then the cap); 0: spp passes

    @property
    def jitter(self) -> bool:
        return self.mode != "ss8x8"

    @property
    def passes(self) -> int:
        """The passes (the most passes, for a ground truth run to a target)."""
        return self.spp // self.pass_spp

    @property
    def min_passes(self) -> int:
        """The fewest passes: all of them but for a ground truth run to a target."""
        return min(GROUND_TRUTH_MIN_PASSES, self.passes) if self.target > 0 else self.passes

    def pass_seed(self, p: int) -> int:
        return self.seed if self.mode != "ground-truth" else self.seed * _MAX_PASSES + p

    def key(self, scene_hash: str, scene_name: str) -> str:
        spp = f"se{self.target:g}-max{self.spp}" if self.target > 0 else f"{self.spp}"
        key = f"{scene_name}_{scene_hash}_{self.mode}_{spp}_{self.width}x{self.height}_{self.seed}"
        if self.mode == "ground-truth" and self.pass_spp != GROUND_TRUTH_PASS_SPP:
            key += f"_pass{self.pass_spp}"
        return key


def _is_square(n: int) -> bool:
    return n >= 1 and math.isqrt(n) ** 2 == n


def _positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise SettingsError(f"--{name} must be a positive integer, got {v!r}")
    return int(v)


@dataclass(frozen=True)
class Request:
    """What a reference render is asked for (DESIGN §7): checked when made, resolved against the
    scene by :meth:`settings` (its size, the ground truth's defaults).

    Attributes:
        mode: ``ss8x8``, ``stochastic``, ``ground-truth`` or ``analytic`` (no ``spp``).
        spp: samples per pixel (default :data:`DEFAULT_SPP`); a perfect square for ``ss8x8``
            and ``stochastic`` (Mitsuba's stratified sampler); for ``ground-truth``, a fixed
            count: a multiple of ``pass_spp`` giving at least two passes (default: run to
            ``target``).
        width, height: the image (default: the scene's; with one given, the other keeps the
            aspect ratio, :meth:`beamtracer.scene.Scene.with_width`).
        seed: sampler seed, 0 ≤ seed < 65536.
        pass_spp: ``ground-truth`` samples per pass (a perfect square; default
            :data:`GROUND_TRUTH_PASS_SPP`).
        target: ``ground-truth`` without ``spp``: the relative error to stop at (default
            :data:`GROUND_TRUTH_TARGET`).
        max_spp: ``ground-truth`` without ``spp``: the cap (default :data:`GROUND_TRUTH_MAX_SPP`;
            a multiple of ``pass_spp``, at least two passes).

    Raises:
        SettingsError: one line naming the bad setting.
    """

    mode: str = "ss8x8"
    spp: int | None = None
    width: int | None = None
    height: int | None = None
    seed: int = 0
    pass_spp: int | None = None
    target: float | None = None
    max_spp: int | None = None

    def __post_init__(self):
        mode, target, max_spp = self.mode, self.target, self.max_spp
        if mode not in MODES:
            raise SettingsError(f"unknown reference mode {mode!r} (expected one of: {', '.join(MODES)})")
        if mode != "ground-truth" and (target is not None or max_spp is not None):
            raise SettingsError(f"--target and --max-spp are for ground-truth only, not {mode}")
        if mode == "analytic" and self.spp is not None:
            raise SettingsError("--spp has no meaning for analytic (the pixel integral is computed, not sampled)")
        if self.spp is not None and (target is not None or max_spp is not None):
            raise SettingsError("--spp (a fixed count) excludes --target and --max-spp")
        if self.to_target and target is not None and (
                isinstance(target, bool) or not isinstance(target, (int, float)) or not 0 < target < math.inf):
            raise SettingsError(f"--target must be a positive number, got {target!r}")
        for name, v in (("width", self.width), ("height", self.height)):
            if v is not None:
                limits.check_side(f"--{name}", _positive_int(name, v))
        spp = _positive_int("max-spp" if self.to_target else "spp", self.total_spp)
        limits.check_at_most("--spp", spp, limits.MAX_SPP, " samples per pixel")
        if not 0 <= self.seed < _MAX_SEED:
            raise SettingsError(f"--seed must be in [0, {_MAX_SEED}), got {self.seed}")
        self._check_passes(spp)

    @property
    def to_target(self) -> bool:
        """A ground truth run until its error is below the target (no fixed ``spp``)."""
        return self.mode == "ground-truth" and self.spp is None

    @property
    def total_spp(self):
        """The samples per pixel (the cap, for a ground truth run to a target)."""
        if self.to_target:
            return GROUND_TRUTH_MAX_SPP if self.max_spp is None else self.max_spp
        return DEFAULT_SPP[self.mode] if self.spp is None else self.spp

    @property
    def samples_per_pass(self) -> int:
        if self.mode != "ground-truth":
            return self.total_spp
        return GROUND_TRUTH_PASS_SPP if self.pass_spp is None else self.pass_spp

    def _check_passes(self, spp: int) -> None:
        pass_spp = self.samples_per_pass
        if self.mode == "ground-truth":
            if not _is_square(pass_spp):
                raise SettingsError(f"ground-truth pass_spp must be a perfect square, got {pass_spp}")
            if spp % pass_spp or spp // pass_spp < 2 or spp // pass_spp > _MAX_PASSES:
                raise SettingsError(f"--{'max-spp' if self.to_target else 'spp'} for ground-truth must be a "
                                    f"multiple of {pass_spp} (samples per pass) "
                                    f"with 2 to {_MAX_PASSES} passes, got {spp}")
        elif not _is_square(spp):
            raise SettingsError(f"--spp for {self.mode} must be a perfect square (N×N stratified samples), "
                                f"got {spp}")

    def settings(self, scene: Scene) -> "Settings":
        """The settings of rendering ``scene`` so (its size resolved and checked at the image)."""
        c = scene.with_width(self.width, self.height).camera
        width, height, pass_spp = c.width, c.height, self.samples_per_pass
        if width * height > limits.MAX_IMAGE_PIXELS:
            raise SettingsError(f"--width/--height {width}x{height} is {width * height:,} pixels, more than the "
                                f"limit of {limits.MAX_IMAGE_PIXELS:,}")
        if width * height * pass_spp >= 1 << 32:
            raise SettingsError(f"{width}x{height} at {pass_spp} spp per pass exceeds 2^32 samples per launch")
        target = (GROUND_TRUTH_TARGET if self.target is None else self.target) if self.to_target else 0.0
        return Settings(self.mode, int(self.total_spp), int(width), int(height), int(self.seed), int(pass_spp),
                        float(target))


# ------------------------------------------------------------------ results
@dataclass
class Samples:
    """Per-sample records of one pass (the first pass of a ground truth).

    Attributes:
        position: ``(H, W, spp, 2)`` raster positions of the camera samples.
        radiance: ``(H, W, spp, 3)`` their radiance.
        aovs: name → ``(H, W, spp)`` int32 (``object_id``, ``face``, ``blocker_<k>``).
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
            nearest the pixel centre (the analytic reference's: computed per pixel; its
            :data:`FLOAT_LAYERS` float32).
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


def relative_error(image: np.ndarray, se: np.ndarray) -> tuple[float, int]:
    """The mean relative standard error of ``image``, and the pixels it is taken over.

    Per pixel, the standard error over the value (each the mean over the
    channels), averaged over the pixels whose value exceeds
    :data:`RELATIVE_ERROR_FLOOR` times the image mean; ``nan`` if none does.
    """
    value = np.mean(image, axis=-1, dtype=np.float64)
    error = np.mean(se, axis=-1, dtype=np.float64)
    counted = value > RELATIVE_ERROR_FLOOR * np.mean(value)
    n = int(np.count_nonzero(counted))
    return (float(np.mean(error[counted] / value[counted])) if n else float("nan")), n


def se_summary(image: np.ndarray, se: np.ndarray) -> dict:
    """Standard-error figures: the mean relative error of :func:`relative_error`
    (``mean_pixel_rel``), the mean SE over the image mean (``mean_rel``), and more."""
    mean = float(np.mean(image))
    rel, counted = relative_error(image, se)
    return {"image_mean": mean, "mean": float(np.mean(se)), "median": float(np.median(se)),
            "max": float(np.max(se)), "mean_rel": float(np.mean(se)) / mean if mean > 0 else float("nan"),
            "mean_pixel_rel": rel, "mean_pixel_rel_pixels": counted, "mean_pixel_rel_floor": RELATIVE_ERROR_FLOOR}


# ------------------------------------------------------------------ passes
#: Seed offset of the jittered sampler that feeds the integrator in ``ss8x8``.
SHADING_SEED_OFFSET = 1 << 31


def _seeded(mi, sensor, spp: int, seed: int, n: int):
    """A clone of the sensor's sampler, ``spp`` samples per pixel, seeded for ``n`` samples."""
    import drjit as dr
    sampler = sensor.sampler().clone()
    sampler.set_sample_count(spp)
    sampler.set_samples_per_wavefront(spp)
    sampler.seed(dr.opaque(mi.UInt32, seed), n)
    return sampler


@dataclass
class _CameraSamples:
    """The camera samples of a pass, pixel-major (Dr.Jit arrays)."""

    sampler: object            # The seeded sampler, past the raster position's dimensions
    pixel: object              # UInt32: pixel index y·W + x
    j: object                  # UInt32: sample index within the pixel
    x: object                  # UInt32: pixel column
    y: object                  # UInt32: pixel row
    raster: object             # Point2f: raster position


def _camera_samples(mi, sensor, spp: int, seed: int) -> _CameraSamples:
    """The camera samples of a pass; a fresh sampler each call, so two calls give the same positions."""
    import drjit as dr
    W, H = (int(v) for v in sensor.film().crop_size())
    n = W * H * spp
    sampler = _seeded(mi, sensor, spp, seed, n)
    lane = dr.arange(mi.UInt32, n)
    pixel = lane // dr.opaque(mi.UInt32, spp)
    j = lane - pixel * dr.opaque(mi.UInt32, spp)
    y = pixel // W
    x = pixel - y * W
    raster = mi.Point2f(mi.Float(x), mi.Float(y)) + sampler.next_2d()
    return _CameraSamples(sampler, pixel, j, x, y, raster)


def _index_bits(spp: int) -> int:
    """Bits that hold a sample's index within its pixel (at least 1)."""
    return max(1, (spp - 1).bit_length())


def _nearest_samples(mi, sensor, spp: int, seed: int):
    """Per pixel, the index of its sample nearest the pixel centre (``UInt32``, ``W·H``).

    One launch of the sampler alone (no rays): the minimum over each pixel's
    samples of the key of :func:`pixel_aovs`.
    """
    import drjit as dr
    cs = _camera_samples(mi, sensor, spp, seed)
    dx = mi.Float64(cs.raster.x) - (mi.Float64(cs.x) + 0.5)
    dy = mi.Float64(cs.raster.y) - (mi.Float64(cs.y) + 0.5)
    b = _index_bits(spp)
    key = ((dr.reinterpret_array(mi.UInt64, dx * dx + dy * dy) >> b) << b) | mi.UInt64(cs.j)
    first = dr.block_reduce(dr.ReduceOp.Min, key, spp, mode="symbolic")
    nearest = mi.UInt32(first & ((1 << b) - 1))
    dr.eval(nearest)
    return nearest


def _trace_pass(mi, mscene, integrator, spp: int, seed: int, *, jitter: bool = True, moments: bool = True,
                aovs: bool = True, keep: bool = False):
    """One pass of ``spp`` samples per pixel: per-pixel sums, per-pixel AOVs (and per-sample records).

    One kernel traces the pass, sums it per pixel and scatters the AOVs
    (after, for the AOVs, one of the sampler alone).

    Args:
        jitter: whether the scene's (stratified) sampler jitters.
        moments: also sum the squared radiance (for a single pass's standard error).
        aovs: also the per-pixel AOVs.
        keep: also the per-sample records (every sample's AOVs traced).

    Returns:
        ``(s1, s2, px, rec)``: ``(H, W, 3)`` float64 sums of ``L`` and of
        ``L²`` (``None`` without ``moments``), the per-pixel AOVs (name →
        ``(H, W)`` int32, the sample nearest the pixel centre as in
        :func:`pixel_aovs`; ``None`` without ``aovs``), and the
        :class:`Samples` (``None`` without ``keep``).
    """
    import drjit as dr
    sensor = mscene.sensors()[0]
    W, H = (int(v) for v in sensor.film().crop_size())
    n = W * H * spp

    # ---------------- Which sample of each pixel gives its AOVs ----------------
    aovs = aovs or keep
    nearest = _nearest_samples(mi, sensor, spp, seed) if aovs else None

    # --------------------------- Prepare the samplers --------------------------
    cs = _camera_samples(mi, sensor, spp, seed)
    sampler, pixel, raster = cs.sampler, cs.pixel, cs.raster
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
    ray, weight = sensor.sample_ray(time=0.0, sample1=0.0, sample2=raster * mi.ScalarVector2f(1.0 / W, 1.0 / H),
                                    sample3=mi.Point2f(0.5))

    # ----------------------------- Sample radiance -----------------------------
    centre = dr.gather(mi.UInt32, nearest, pixel) == cs.j if aovs else mi.Bool(False)  # Gives its pixel's AOVs
    record = mi.Bool(True) if keep else centre
    L, sample_aovs = integrator.shade(mscene, shading_sampler, ray, record)
    L = L * weight

    # --------------------------------- Develop ---------------------------------
    # The block sums and the AOV scatters are side effects of the same kernel;
    # nothing per sample is stored unless ``keep``.
    total = dr.block_sum(L, spp, mode="symbolic")
    total2 = dr.block_sum(L * L, spp, mode="symbolic") if moments else None
    pixel_aov = [dr.full(mi.Int32, -1, W * H) for _ in sample_aovs] if aovs else []
    for target, a in zip(pixel_aov, sample_aovs):
        dr.scatter(target, a, pixel, active=centre)
    dr.eval(total, total2, pixel_aov, (L, raster, sample_aovs) if keep else None)
    dr.sync_thread()
    s1 = np.asarray(total, dtype=np.float64).T.reshape(H, W, 3)
    s2 = np.asarray(total2, dtype=np.float64).T.reshape(H, W, 3) if moments else None
    names = integrator.aov_names()
    px = {k: np.asarray(a, dtype=np.int32).reshape(H, W) for k, a in zip(names, pixel_aov)} if aovs else None
    rec = None
    if keep:
        rec = Samples(np.asarray(raster).T.reshape(H, W, spp, 2).astype(np.float32),
                      np.asarray(L).T.reshape(H, W, spp, 3).astype(np.float32),
                      {k: np.asarray(a, dtype=np.int32).reshape(H, W, spp) for k, a in zip(names, sample_aovs)})
    return s1, s2, px, rec


def pixel_aovs(samples: Samples) -> dict[str, np.ndarray]:
    """Per pixel, the AOVs of the sample nearest the pixel centre (``(H, W)`` int32).

    Nearest by the float64 squared distance, its lowest bits (as many as a
    sample index needs) replaced by the sample's index: equal distances go
    to the lower index, and so do distances within about 2⁻⁴⁶ of each other
    (64 spp). :func:`_trace_pass` picks the same sample on the device.
    """
    H, W, spp = samples.position.shape[:3]
    centre = np.stack(np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5), axis=-1)
    d2 = ((samples.position - centre[:, :, None, :]) ** 2).sum(-1)
    b = np.uint64(_index_bits(spp))
    key = ((d2.view(np.uint64) >> b) << b) | np.arange(spp, dtype=np.uint64)
    nearest = np.argmin(key, axis=-1)[..., None]
    return {k: np.take_along_axis(a, nearest, axis=-1)[..., 0] for k, a in samples.aovs.items()}


# ------------------------------------------------------------------- cache
def cache_dir(scene: Scene, s: Settings, root: Path | None = None) -> Path:
    if root is None:
        from beamtracer.paths import REFERENCES as root
    return Path(root) / s.key(scene.with_resolution(s.width, s.height).content_hash(), scene.name)


#: The id layers' names in memory (the integrator's AOVs) and in the files written, which use
#: the layer names of every EXR the project writes (DESIGN §5.7): ``object``, ``face``, ``blocker_<k>``.
FILE_LAYERS = {"object_id": "object"}
#: Layers of real values, read back as float32 (the others are ids and counts, rounded to int32):
#: the analytic reference's ``coverage``.
FLOAT_LAYERS = ("coverage",)


def write(ref: Reference, out_exr: str | Path) -> dict[str, Path]:
    """Write ``OUT.exr`` (image, id layers, the standard error as layer ``se``), ``OUT.png`` and
    ``OUT.json``.

    The JSON goes last: its presence marks a complete result.
    """
    from beamtracer import film
    layers = {FILE_LAYERS.get(k, k): v.astype(np.float32) for k, v in ref.aovs.items()}
    return film.write_render(out_exr, ref.image, ref.stats, {**layers, "se": ref.se})


def _current(stats: dict) -> bool:
    """Whether a cache entry's JSON is of this code's versions (:data:`CACHE_VERSION`, and for the
    analytic reference :data:`ANALYTIC_VERSION`)."""
    return stats.get("cache_version") == CACHE_VERSION and (
        stats.get("renderer") != "analytic-reference" or stats.get("analytic_version") == ANALYTIC_VERSION)


def is_cached(path: str | Path) -> bool:
    """Whether the cache folder holds a current entry, from its JSON alone (no image read; the JSON
    is written last, so its presence marks a complete result)."""
    try:
        return _current(json.loads((Path(path) / "image.json").read_text()))
    except (OSError, ValueError):
        return False


def read(path: str | Path) -> Reference | None:
    """A cached reference from its folder, or ``None`` if absent, incomplete or stale."""
    from beamtracer import film
    from beamtracer.errors import BeamtracerError
    d = Path(path)
    try:
        stats = json.loads((d / "image.json").read_text())
        if not _current(stats):
            return None
        image, layers = film.read_exr(d / "image.exr")
        # An older entry keeps its standard error in a file of its own.
        se = layers.pop("se") if "se" in layers else film.read_exr(d / "image_se.exr")[0]
    except (OSError, ValueError, BeamtracerError):
        return None
    memory = {v: k for k, v in FILE_LAYERS.items()}
    aovs = {memory.get(k, k): v.astype(np.float32) if k in FLOAT_LAYERS else np.rint(v).astype(np.int32)
            for k, v in layers.items()}
    return Reference(image, se, aovs, stats, d, cached=True)


# ------------------------------------------------------------------ render
def render(scene: Scene, request: Request | Settings = Request(), *, force: bool = False, cache: bool = True,
           cache_root: Path | None = None, keep_samples: bool = False, progress: bool = True) -> Reference:
    """Render (or reuse) a Mitsuba reference of ``scene`` (DESIGN §7).

    Args:
        scene: the project's scene.
        request: what to render (:class:`Request`, resolved against the scene), or resolved
            :class:`Settings`; a ground truth without ``spp`` runs until its relative error is
            below its target.
        force: render even if the cache holds the result.
        cache: read and write the cache (off: render and return only).
        cache_root: cache folder (default ``results/references/``).
        keep_samples: return the per-sample records of the (first) pass;
            forces a render when the cache lacks them.
        progress: show a progress bar over ground-truth passes.

    Returns:
        The :class:`Reference`; a ground truth's JSON records its passes, the
        error reached and what stopped it (``stats["ground_truth"]``).

    Raises:
        SettingsError: impossible settings.
    """
    s = request.settings(scene) if isinstance(request, Request) else request
    folder = cache_dir(scene, s, cache_root) if cache else None
    if folder is not None and not force and not keep_samples:
        hit = read(folder)
        if hit is not None:
            return hit
    if s.mode == "analytic":
        return _render_analytic(scene, s, folder, progress)
    t_start = time.perf_counter()
    loaded = _load(scene, s)
    t_loaded = time.perf_counter()
    run = _run_passes(loaded, s, f"{scene.name} {s.mode}", keep_samples, progress)
    t_done = time.perf_counter()
    image, se, estimator = run.develop(s)
    settings = {**asdict(s), "spp": run.passes * s.pass_spp, "sampler": "stratified", "jitter": s.jitter,
                "passes": run.passes, "filter": "box", "integrator": "beamtracer_shading",
                "max_depth": scene.max_depth}
    pass_times = run.pass_times
    stats = {
        "renderer": "mitsuba-reference", "cache_version": CACHE_VERSION,
        "scene": {"name": scene.name, "source": scene.source,
                  "content_hash": loaded.scene.content_hash()},
        "settings": settings,
        "time": {"scene_load_s": t_loaded - t_start, "render_s": t_done - t_loaded,
                 "first_pass_s": pass_times[0],
                 "median_pass_s": float(np.median(pass_times)), "total_s": time.perf_counter() - t_start},
        "standard_error": {"estimator": estimator, **se_summary(image, se)},
        "aovs": {"names": list(run.aovs), "per_pixel": "value of the sample nearest the pixel centre"},
        **loaded.versions(settings),
    }
    if s.mode == "ground-truth":
        stats["ground_truth"] = _stopping_record(s, run.passes, run.errors)
    ref = Reference(image, se, run.aovs, stats, folder, run.samples if keep_samples else None)
    if folder is not None:
        write(ref, folder / "image.exr")
    return ref


def _render_analytic(scene: Scene, s: Settings, folder: Path | None, progress: bool) -> Reference:
    """The analytic reference (:mod:`reference.analytic`, DESIGN §7.1) as a :class:`Reference`: its
    ``se`` is the per-pixel error estimate (the quadrature's, plus the standard error of the
    sampled pieces), its AOVs the pieces per pixel, the small ones, whether the pixel is exact and
    its coverage."""
    from beamtracer import provenance

    from .analytic import driver
    scene_r = scene.with_resolution(s.width, s.height)
    t0 = time.perf_counter()
    a = driver.render(scene_r, seed=s.seed, progress=progress)
    t1 = time.perf_counter()
    image, err = a.image.astype(np.float32), a.error.astype(np.float32)
    blockers = {f"blocker_{k}": b for k, b in a.blockers.items()}
    settings = {**asdict(s), "filter": "box", "integrator": "analytic", "max_depth": scene.max_depth}
    stats = {
        "renderer": "analytic-reference", "cache_version": CACHE_VERSION, "analytic_version": ANALYTIC_VERSION,
        "scene": {"name": scene.name, "source": scene.source, "content_hash": scene_r.content_hash()},
        "settings": settings,
        "time": {"render_s": t1 - t0, "total_s": t1 - t0},
        "standard_error": {"estimator": "quadrature error estimate (exact pieces) plus the standard error of "
                                        "the sampled pieces", **se_summary(image, err)},
        "sampled_standard_error": se_summary(image, a.sampled_se.astype(np.float32)),
        "analytic": a.stats,
        "aovs": {"names": ["object_id", "face", *blockers, "pieces", "small_pieces", "exact", "coverage"],
                 "per_pixel": "the object, the face covering most of the pixel (-1: the background); per point "
                              "light k the polyhedron whose shadow covers most of it (-1: more of it outside every "
                              "shadow); visible pieces; of those, the ones under analytic.driver.SMALL_PIECE "
                              "pixels²; 1 where nothing was sampled; the area (pixels², float) where camera rays "
                              "meet something: visible pieces and polygon lights seen over the background"},
        "meta": provenance.meta(settings),
    }
    ref = Reference(image, err, {"object_id": a.object, "face": a.face, **blockers, "pieces": a.pieces,
                                 "small_pieces": a.small, "exact": a.exact,
                                 "coverage": a.coverage.astype(np.float32)}, stats, folder)
    if folder is not None:
        write(ref, folder / "image.exr")
    return ref


@dataclass
class _Loaded:
    """The scene loaded into Mitsuba with the reference integrator (the prepare phase)."""

    mi: object              # The mitsuba module, its variant set
    mscene: object          # The Mitsuba scene
    integrator: object      # Its ShadingModelIntegrator
    scene: Scene            # The project's scene at the rendered resolution

    def versions(self, settings: dict) -> dict:
        """The JSON's versions and provenance."""
        import drjit as dr

        from beamtracer import provenance
        return {"mitsuba": self.mi.__version__, "drjit": dr.__version__, "meta": provenance.meta(settings)}


def _load(scene: Scene, s: Settings) -> _Loaded:
    from beamtracer import backend
    backend.check()

    from . import export
    from .integrator import ShadingModelIntegrator
    mi = export.mitsuba()
    scene_r = scene.with_resolution(s.width, s.height)
    integrator = ShadingModelIntegrator.for_scene(scene_r)
    mscene = mi.load_dict(export.to_mitsuba_dict(scene_r, spp=s.pass_spp, sampler="stratified",
                                                 jitter=s.jitter, seed=s.seed, integrator=integrator))
    return _Loaded(mi, mscene, integrator, scene_r)


@dataclass
class _Passes:
    """The passes of a reference render, as they accumulate (Welford's running mean of the pass
    means and its sum of squared deviations)."""

    mean: np.ndarray                     # (H, W, 3) running mean of the pass means
    m2: np.ndarray                       # (H, W, 3) sum of squared deviations of the pass means
    within: np.ndarray                   # (H, W, 3) per-sample variance (single-pass modes)
    errors: list = field(default_factory=list)      # relative error after each pass (from the second)
    pass_times: list = field(default_factory=list)  # seconds of each pass
    samples: Samples | None = None       # the first pass's per-sample records (keep_samples)
    aovs: dict | None = None             # the first pass's per-pixel AOVs

    @property
    def passes(self) -> int:
        return len(self.pass_times)

    def develop(self, s: Settings) -> tuple[np.ndarray, np.ndarray, str]:
        """The image, its standard error (float32) and how the error was estimated."""
        if self.passes > 1:
            se = _pass_se(self.m2, self.passes)
            estimator = "spread of the pass means (independent stratified passes)"
        else:
            se = np.sqrt(self.within / s.pass_spp)
            estimator = "per-sample standard deviation / sqrt(spp) (upper bound under stratification)"
        return self.mean.astype(np.float32), se.astype(np.float32), estimator


def _run_passes(loaded: _Loaded, s: Settings, desc: str, keep_samples: bool, progress: bool) -> _Passes:
    """The passes of ``s``, until the count or (a ground truth run to a target) the error stops them."""
    from tqdm import tqdm
    H, W = s.height, s.width
    run = _Passes(np.zeros((H, W, 3)), np.zeros((H, W, 3)), np.zeros((H, W, 3)))
    bar = tqdm(total=s.passes, desc=desc, unit="pass", disable=not progress or s.passes == 1, leave=False)
    for p in range(s.passes):
        t0 = time.perf_counter()
        s1, s2, px, rec = _trace_pass(loaded.mi, loaded.mscene, loaded.integrator, s.pass_spp, s.pass_seed(p),
                                      jitter=s.jitter, moments=s.passes == 1, aovs=p == 0,
                                      keep=keep_samples and p == 0)
        run.pass_times.append(time.perf_counter() - t0)
        if p == 0:
            run.samples, run.aovs = rec, px
        m = s1 / s.pass_spp
        delta = m - run.mean
        run.mean += delta / (p + 1)
        run.m2 += delta * (m - run.mean)
        if s.passes == 1 and s.pass_spp > 1:
            run.within = np.maximum(s2 - s.pass_spp * m * m, 0.0) / (s.pass_spp - 1)
        bar.update()
        if p >= 1:
            # The error of the image as it would be written (float32).
            run.errors.append(relative_error(run.mean.astype(np.float32),
                                             _pass_se(run.m2, p + 1).astype(np.float32))[0])
            bar.set_postfix_str(f"rel. SE {100 * run.errors[-1]:.3f}%")
            if s.target > 0 and p + 1 >= s.min_passes and run.errors[-1] < s.target:
                break
    bar.close()
    return run


def _pass_se(m2: np.ndarray, passes: int) -> np.ndarray:
    """Standard error of the mean of ``passes`` pass means, from their sum of squared deviations."""
    return np.sqrt(m2 / (passes * (passes - 1)))


def _stopping_record(s: Settings, passes: int, errors: list[float]) -> dict:
    """How a ground truth's passes ended: the rule, the target, the error reached (the JSON's record)."""
    rec = {"passes": passes, "spp": passes * s.pass_spp, "achieved": errors[-1],
           "error": "mean relative standard error (reference.render.relative_error)",
           "errors_from_pass_2": errors}
    if s.target <= 0:
        return {**rec, "rule": "fixed count", "target": None, "stopped_by": "count"}
    return {**rec, "rule": f"passes until the error is below the target, at least {s.min_passes} "
                           f"passes, at most {s.passes} ({s.spp} spp)",
            "target": s.target, "min_passes": s.min_passes, "max_spp": s.spp,
            "stopped_by": "target" if errors[-1] < s.target else "cap"}
