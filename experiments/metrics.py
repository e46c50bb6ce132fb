"""Image metrics against the ground truth (DESIGN §8).

Every metric takes two images in the same form as the renders: ``(H, W, 3)``
linear RGB (the contents of ``OUT.exr``), the image under test first and the
reference second. What each metric sees:

=============  ===========================================================
``psnr``       sRGB-encoded, clipped to [0, 1], ``data_range=1`` (scikit-image)
``ssim``       sRGB-encoded, clipped to [0, 1], ``data_range=1``, per channel
               (``channel_axis``), Gaussian window σ = 1.5 as Wang et al. 2004
``ciede2000``  linear sRGB → CIE XYZ → CIE L*a*b* (D65), mean ΔE\\ :sub:`00`
               per pixel (colour-science), not clipped
``flip``       ꟻLIP in its LDR mode on the sRGB-encoded, clipped image
               (flip-evaluator, 67 pixels per degree), mean per pixel
``relmse``     linear, not clipped: mean of (t − r)² / (r² + 10⁻²)
=============  ===========================================================

Each also comes restricted to the *edge pixels* of the reference
(:func:`edge_mask`): object and face boundaries from its id layers, or strong
gradients of the image where it has none. Antialiasing errors live there, and
averaged over a whole 1024² image they vanish into the flat regions.

Detection rates (the paper's small objects and small shadows) come from the
id layers that renders and references carry in their EXRs:

- ``object``: the first-hit polyhedron id per pixel, ``-1`` for a miss;
- ``face`` (optional): the face seen, by its global index (``scene.polyhedra``), ``-1`` for a miss;
- ``blocker_<k>``: the first polyhedron that blocks point light ``k``,
  ``-1`` where lit (``-2``, in the beam tracer's: in a shadow whose blocker it did not name;
  DESIGN §5.7; Mitsuba's name a face's own polyhedron where the face is turned away from
  the light, ours ``-1``).

An object counts as *detected* when at least one pixel of the image under
test shows it; a small shadow (a pair light ``k``, blocker ``b``) when at
least one pixel of the test is in ``b``'s shadow from light ``k``. The rate
is over what the reference shows: ``|seen by both| / |seen by the reference|``.

.. note::
   Images are numpy arrays ``(H, W, 3)``, row 0 at the top; id layers are
   ``(H, W)`` (float32 in the EXR, whole numbers; an id layer may carry a
   trailing sample axis ``(H, W, S)`` in memory, for ids per sample). Bad
   input (wrong shape, different sizes, NaN or infinite values) raises
   :class:`~beamtracer.errors.BeamtracerError` naming the image.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

import numpy as np

from beamtracer.errors import BeamtracerError
from beamtracer.film import linear_to_srgb

#: ε of relMSE, in linear units: (t − r)² / (r² + ε). It keeps black pixels
#: of the reference from dominating the mean; 10⁻² is the usual choice
#: (e.g. the denoising literature after Rousselle et al. 2011).
RELMSE_EPSILON = 1e-2

#: Gradient fallback of :func:`edge_mask`: a pixel is an edge where the Sobel
#: magnitude (scikit-image's, of the sRGB-encoded reference, largest over the
#: channels) exceeds this. A step of height h between two flat regions gives
#: h/√2 on the two pixels beside it, so 0.05 marks steps of about 0.07.
GRADIENT_THRESHOLD = 0.05

#: ꟻLIP's assumed viewing condition, in pixels per degree (its default:
#: a 0.7 m wide 4K monitor seen from 0.7 m).
FLIP_PPD = 67.0

#: SSIM's smallest image side (its 7×7 window; σ = 1.5 truncated at 3.5σ).
SSIM_MIN_SIDE = 7

_BLOCKER = re.compile(r"blocker_(\d+)$")


# ----------------------------------------------------------------------------
#  Input checks and encodings
# ----------------------------------------------------------------------------

def check_image(img, name: str = "image") -> np.ndarray:
    """Return ``img`` as a float64 ``(H, W, 3)`` array, or raise naming it.

    Raises:
        BeamtracerError: not numeric, not ``(H, W, 3)``, empty, or with NaN or
            infinite values.
    """
    a = np.asarray(img)
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise BeamtracerError(f"{name}: expected a numeric image, got dtype {a.dtype}")
    if a.ndim != 3 or a.shape[2] != 3:
        raise BeamtracerError(f"{name}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise BeamtracerError(f"{name}: the image is empty ({a.shape[1]}x{a.shape[0]})")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        n_nan, n_inf = int(np.isnan(a).any(axis=2).sum()), int(np.isinf(a).any(axis=2).sum())
        y, x = np.argwhere(bad.any(axis=2))[0]
        raise BeamtracerError(f"{name}: {n_nan} NaN and {n_inf} infinite pixels "
                              f"(first at x={x}, y={y}); metrics need finite values")
    return a


def check_pair(test, ref, names: tuple[str, str] = ("test", "reference")) -> tuple[np.ndarray, np.ndarray]:
    """Check both images (:func:`check_image`) and that their sizes agree.

    Raises:
        BeamtracerError: as :func:`check_image`, or the sizes differ.
    """
    t, r = check_image(test, names[0]), check_image(ref, names[1])
    if t.shape != r.shape:
        raise BeamtracerError(f"{names[0]} is {t.shape[1]}x{t.shape[0]} but {names[1]} is "
                              f"{r.shape[1]}x{r.shape[0]}: images of different sizes cannot be compared")
    return t, r


def _check_mask(mask, shape: tuple[int, ...]) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask, dtype=bool)
    if m.shape != shape[:2]:
        raise BeamtracerError(f"mask: shape {m.shape} differs from the image {shape[:2]}")
    return m


def srgb_to_linear(x) -> np.ndarray:
    """Inverse of :func:`beamtracer.film.linear_to_srgb` (IEC 61966-2-1), on [0, 1]:
    colour-science's ``eotf_sRGB``."""
    import colour
    return np.asarray(colour.models.eotf_sRGB(np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)))


def linear_to_lab(rgb) -> np.ndarray:
    """Linear sRGB → CIE XYZ (Y = 1 for white) → CIE L*a*b* under D65.

    .. note::
       colour-science's sRGB matrix is the standard's 4-digit one, whose
       white is 0.008 ΔE off the exact D65 point; the same for both images
       of a pair, so differences are unaffected.
    """
    import colour
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    xyz = colour.RGB_to_XYZ(np.asarray(rgb, dtype=np.float64), "sRGB", apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, d65)


def _mean(values: np.ndarray, mask: np.ndarray | None) -> float | None:
    """Mean of a per-pixel map (``(H, W)`` or ``(H, W, C)``) over ``mask``; None if empty."""
    if mask is not None:
        values = values[mask]
    return float(values.mean()) if values.size else None


# ----------------------------------------------------------------------------
#  Metrics: per-pixel maps, and their means over the image or a mask
# ----------------------------------------------------------------------------

def psnr(test, ref, mask=None) -> float | None:
    """PSNR in dB of the sRGB-encoded images, ``data_range=1``.

    Args:
        test: image under test, linear RGB ``(H, W, 3)``.
        ref: reference, linear RGB ``(H, W, 3)``.
        mask: optional ``(H, W)`` booleans: only these pixels count.

    Returns:
        ``inf`` for identical images, None for an empty mask.
    """
    from skimage.metrics import peak_signal_noise_ratio
    t, r = check_pair(test, ref)
    m = _check_mask(mask, r.shape)
    t, r = linear_to_srgb(t), linear_to_srgb(r)
    if m is not None:
        t, r = t[m], r[m]
        if not r.size:
            return None
    if np.array_equal(t, r):
        return float("inf")  # scikit-image divides by zero
    return float(peak_signal_noise_ratio(r, t, data_range=1.0))


def rmse(test, ref, mask=None) -> float | None:
    """Root mean squared error of the linear RGB images (no encoding, no clipping); None for an
    empty mask."""
    t, r = check_pair(test, ref)
    m = _check_mask(mask, r.shape)
    d = t.astype(np.float64) - r.astype(np.float64)
    if m is not None:
        d = d[m]
        if not d.size:
            return None
    return float(np.sqrt(np.mean(d ** 2)))


def ssim_map(test, ref) -> np.ndarray:
    """Per-pixel SSIM ``(H, W)`` of the sRGB-encoded images, mean over channels.

    scikit-image with ``data_range=1``, ``channel_axis=-1``, and Wang et al.'s
    settings (Gaussian window σ = 1.5, population covariance). Pixels within
    3 of the border are computed with reflected padding; :func:`ssim` leaves
    them out, as scikit-image does.

    Raises:
        BeamtracerError: an image side under 7 pixels (the window).
    """
    from skimage.metrics import structural_similarity
    t, r = check_pair(test, ref)
    if min(r.shape[:2]) < SSIM_MIN_SIDE:
        raise BeamtracerError(f"SSIM needs images of at least {SSIM_MIN_SIDE}x{SSIM_MIN_SIDE} pixels, "
                              f"got {r.shape[1]}x{r.shape[0]}")
    _, s = structural_similarity(linear_to_srgb(r), linear_to_srgb(t), data_range=1.0, channel_axis=-1,
                                 gaussian_weights=True, sigma=1.5, use_sample_covariance=False, full=True)
    return s.mean(axis=2)


def _ssim_interior(shape: tuple[int, ...]) -> np.ndarray:
    pad = (SSIM_MIN_SIDE - 1) // 2
    m = np.zeros(shape[:2], dtype=bool)
    m[pad:shape[0] - pad, pad:shape[1] - pad] = True
    return m


def ssim(test, ref, mask=None) -> float | None:
    """Mean SSIM (see :func:`ssim_map`) away from the border, optionally over ``mask``.

    Returns:
        1 for identical images; None for a mask with no interior pixel.
    """
    s = ssim_map(test, ref)
    m = _ssim_interior(s.shape)
    mask = _check_mask(mask, s.shape)
    return _mean(s, m if mask is None else m & mask)


def ciede2000_map(test, ref) -> np.ndarray:
    """Per-pixel CIEDE2000 colour difference ``(H, W)`` (colour-science).

    Both images go linear sRGB → XYZ → L*a*b* (D65) by :func:`linear_to_lab`,
    unclipped, then ``colour.delta_E(..., method="CIE 2000")``.
    """
    import colour
    t, r = check_pair(test, ref)
    return np.asarray(colour.delta_E(linear_to_lab(t), linear_to_lab(r), method="CIE 2000"))


def ciede2000(test, ref, mask=None) -> float | None:
    """Mean CIEDE2000 per pixel (:func:`ciede2000_map`), optionally over ``mask``."""
    d = ciede2000_map(test, ref)
    return _mean(d, _check_mask(mask, d.shape))


def flip_map(test, ref) -> np.ndarray:
    """Per-pixel ꟻLIP error ``(H, W)`` in [0, 1] (flip-evaluator).

    LDR-ꟻLIP on the sRGB-encoded images clipped to [0, 1] — what the PNG shows,
    as PSNR and SSIM see it — at :data:`FLIP_PPD` pixels per degree. (HDR-ꟻLIP
    on linear values would instead tone-map over a range of exposures.)
    """
    import flip_evaluator
    t, r = check_pair(test, ref)
    t = np.ascontiguousarray(linear_to_srgb(t), dtype=np.float32)
    r = np.ascontiguousarray(linear_to_srgb(r), dtype=np.float32)
    err, _, _ = flip_evaluator.evaluate(r, t, "LDR", inputsRGB=True, applyMagma=False,
                                        computeMeanError=False, parameters={"ppd": FLIP_PPD})
    return np.asarray(err, dtype=np.float64).reshape(r.shape[:2])


def flip(test, ref, mask=None) -> float | None:
    """Mean ꟻLIP (:func:`flip_map`), optionally over ``mask``; 0 for identical images."""
    e = flip_map(test, ref)
    return _mean(e, _check_mask(mask, e.shape))


def relmse(test, ref, mask=None, epsilon: float = RELMSE_EPSILON) -> float | None:
    """Relative MSE on linear values: mean of (t − r)² / (r² + ε) over pixels and channels.

    Args:
        test: image under test, linear RGB ``(H, W, 3)``.
        ref: reference, linear RGB ``(H, W, 3)``.
        mask: optional ``(H, W)`` booleans: only these pixels count.
        epsilon: ε, :data:`RELMSE_EPSILON` (10⁻²) by default.
    """
    t, r = check_pair(test, ref)
    return _mean((t - r) ** 2 / (r * r + epsilon), _check_mask(mask, r.shape))


# ----------------------------------------------------------------------------
#  Edge pixels
# ----------------------------------------------------------------------------

def _id_layer(layers: Mapping[str, np.ndarray] | None, key: str, shape: tuple[int, ...],
              name: str) -> np.ndarray | None:
    """Layer ``key`` as int64 ids (``(H, W)`` or ``(H, W, S)``), None if absent."""
    if not layers or key not in layers:
        return None
    a = np.asarray(layers[key])
    if a.shape[:2] != shape[:2] or a.ndim not in (2, 3):
        raise BeamtracerError(f"{name}: layer {key!r} has shape {a.shape}, the image is {shape[:2]}")
    if not np.all(np.isfinite(a)):
        raise BeamtracerError(f"{name}: layer {key!r} has NaN or infinite ids")
    return np.rint(a).astype(np.int64)


def _boundaries(ids: np.ndarray) -> np.ndarray:
    """Pixels whose id differs from a 4-neighbour's (both sides of each boundary).

    For ids per sample ``(H, W, S)``: the same per sample plane, or'ed, plus
    the pixels whose samples disagree among themselves.
    """
    if ids.ndim == 2:
        ids = ids[..., None]
    m = np.zeros(ids.shape[:2], dtype=bool)
    dx = (ids[:, 1:] != ids[:, :-1]).any(axis=2)
    dy = (ids[1:, :] != ids[:-1, :]).any(axis=2)
    m[:, 1:] |= dx
    m[:, :-1] |= dx
    m[1:, :] |= dy
    m[:-1, :] |= dy
    return m | (ids != ids[..., :1]).any(axis=2)


def edge_mask(ref_rgb, ref_layers: Mapping[str, np.ndarray] | None = None,
              threshold: float = GRADIENT_THRESHOLD, name: str = "reference") -> tuple[np.ndarray, str]:
    """Edge pixels of the reference: where antialiasing matters.

    With an ``object`` layer: the pixels on either side of a change of
    first-hit object, or of face where a ``face`` layer is present too
    (silhouettes and creases; shadow boundaries and texture do not count).
    Without: pixels whose Sobel gradient magnitude on the sRGB-encoded
    reference exceeds ``threshold`` in some channel (which also marks shadow
    boundaries and texture edges).

    Args:
        ref_rgb: reference, linear RGB ``(H, W, 3)``.
        ref_layers: the reference's layers (from :func:`beamtracer.film.read_exr`).
        threshold: Sobel magnitude for the gradient fallback.
        name: how errors name the reference.

    Returns:
        ``(mask, source)``: ``(H, W)`` booleans and ``"object"``,
        ``"object+face"`` or ``"gradient"``.
    """
    r = check_image(ref_rgb, name)
    obj = _id_layer(ref_layers, "object", r.shape, name)
    if obj is not None:
        face = _id_layer(ref_layers, "face", r.shape, name)
        if face is None:
            return _boundaries(obj), "object"
        return _boundaries(obj) | _boundaries(face), "object+face"
    from skimage.filters import sobel
    srgb = linear_to_srgb(r)
    g = np.stack([sobel(srgb[..., c]) for c in range(3)], axis=-1).max(axis=-1)
    return g > threshold, "gradient"


# ----------------------------------------------------------------------------
#  Detection of small objects and small shadows
# ----------------------------------------------------------------------------

def objects_seen(layers: Mapping[str, np.ndarray] | None, shape: tuple[int, ...] | None = None,
                 name: str = "image") -> set[int] | None:
    """Ids of the polyhedra shown by at least one pixel (or sample) of the ``object`` layer.

    Returns:
        A set of ids (misses, ``-1``, left out); None without an ``object`` layer.
    """
    if not layers or "object" not in layers:
        return None
    obj = _id_layer(layers, "object", shape or np.shape(layers["object"]), name)
    u = np.unique(obj)
    return {int(i) for i in u[u >= 0]}


def shadows_seen(layers: Mapping[str, np.ndarray] | None, shape: tuple[int, ...] | None = None,
                 name: str = "image") -> set[tuple[int, int]] | None:
    """Shadows shown: pairs ``(k, b)`` with some pixel in blocker ``b``'s shadow from light ``k``.

    Returns:
        A set of pairs from the ``blocker_<k>`` layers; None if there are none.
    """
    keys = sorted((int(m.group(1)), key) for key in (layers or {}) if (m := _BLOCKER.match(key)))
    if not keys:
        return None
    seen: set[tuple[int, int]] = set()
    for k, key in keys:
        b = _id_layer(layers, key, shape or np.shape(layers[key]), name)
        u = np.unique(b)
        seen.update((k, int(i)) for i in u[u >= 0])
    return seen


def detection_rate(test_seen: Iterable, ref_seen: Iterable, candidates: Iterable[int] | None = None) -> dict:
    """Fraction of what the reference shows that the test shows too.

    Args:
        test_seen: ids (or ``(light, blocker)`` pairs) seen by the image under test.
        ref_seen: the same, seen by the reference.
        candidates: optional ids to count (e.g. the small objects); for pairs,
            the blocker ids. None: everything the reference shows.

    Returns:
        ``{"rate", "seen_by_ref", "seen_by_both", "missed"}``; ``rate`` is None
        when the reference shows no candidate.
    """
    ref, test = set(ref_seen), set(test_seen)
    if candidates is not None:
        cand = {int(c) for c in candidates}
        ref = {s for s in ref if (s[1] if isinstance(s, tuple) else s) in cand}
    both = ref & test
    return {"rate": len(both) / len(ref) if ref else None, "seen_by_ref": len(ref),
            "seen_by_both": len(both), "missed": sorted(ref - both)}


# ----------------------------------------------------------------------------
#  Everything at once
# ----------------------------------------------------------------------------

def compare(test_rgb, ref_rgb, test_layers: Mapping[str, np.ndarray] | None = None,
            ref_layers: Mapping[str, np.ndarray] | None = None, *,
            small_objects: Iterable[int] | None = None,
            names: tuple[str, str] = ("test", "reference")) -> dict:
    """All metrics of a render against its reference, as one flat dict (a CSV row).

    Args:
        test_rgb: image under test, linear RGB ``(H, W, 3)``.
        ref_rgb: reference, linear RGB ``(H, W, 3)``.
        test_layers: the test's id layers (``object``, ``blocker_<k>``), optional.
        ref_layers: the reference's id layers, optional; ``object`` (and
            ``face``) define the edge pixels.
        small_objects: ids the detection rates count (objects, and blockers of
            shadows); None: all that the reference shows.
        names: how errors name the two images (e.g. their file names).

    Returns:
        ``width``, ``height``; ``psnr``, ``ssim``, ``ciede2000``, ``flip``,
        ``relmse``, ``rmse`` (linear) and each with ``_edges`` (None where there are no edge
        pixels); ``edge_pixels``, ``edge_source``; ``objects_rate``,
        ``objects_seen_by_ref``, ``objects_seen_by_both`` and the same for
        ``shadows_`` (None without the layers on both sides).

    Raises:
        BeamtracerError: bad images (:func:`check_pair`) or layers.
    """
    t, r = check_pair(test_rgb, ref_rgb, names)
    h, w = r.shape[:2]
    mask, source = edge_mask(r, ref_layers, name=names[1])

    s = ssim_map(t, r)
    interior = _ssim_interior(s.shape)
    d = ciede2000_map(t, r)
    f = flip_map(t, r)
    out = {"width": w, "height": h,
           "psnr": psnr(t, r), "ssim": _mean(s, interior), "ciede2000": _mean(d, None),
           "flip": _mean(f, None), "relmse": relmse(t, r), "rmse": rmse(t, r),
           "psnr_edges": psnr(t, r, mask), "ssim_edges": _mean(s, interior & mask),
           "ciede2000_edges": _mean(d, mask), "flip_edges": _mean(f, mask), "relmse_edges": relmse(t, r, mask),
           "rmse_edges": rmse(t, r, mask),
           "edge_pixels": int(mask.sum()), "edge_source": source}

    for kind, seen in (("objects", objects_seen), ("shadows", shadows_seen)):
        ts, rs = seen(test_layers, t.shape, names[0]), seen(ref_layers, r.shape, names[1])
        det = detection_rate(ts, rs, small_objects) if ts is not None and rs is not None else {}
        out[f"{kind}_rate"] = det.get("rate")
        out[f"{kind}_seen_by_ref"] = det.get("seen_by_ref")
        out[f"{kind}_seen_by_both"] = det.get("seen_by_both")
    return out
