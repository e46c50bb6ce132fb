"""``beamtracer compare TEST.exr REF.exr [--json]``: a render's metrics against a reference.

Prints a small table of the metrics of :mod:`experiments.metrics` (whole
image, and edge pixels only) and the detection rates when both files carry id
layers; ``--json`` prints the flat dict of :func:`experiments.metrics.compare`
instead, with ``null`` for values that are undefined or infinite (the PSNR of
identical images).
"""

from __future__ import annotations

import json
import math

NAME = "compare"

_ROWS = (("PSNR (dB)", "psnr", "{:.2f}"), ("SSIM", "ssim", "{:.4f}"), ("CIEDE2000", "ciede2000", "{:.4f}"),
         ("FLIP", "flip", "{:.4f}"), ("relMSE", "relmse", "{:.3e}"))


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(NAME, help="metrics of a render against a reference (PSNR, SSIM, CIEDE2000, "
                                          "FLIP, relMSE, edge error, detection rates)")
    p.add_argument("test", help="the render under test (EXR, linear RGB)")
    p.add_argument("ref", help="the reference (EXR, linear RGB)")
    p.add_argument("--json", action="store_true", help="print JSON (undefined or infinite values as null)")


def _fmt(v, spec: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return spec.format(v)


def _json_value(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def run(args) -> int:
    from beamtracer.film import read_exr

    from .. import metrics
    test_rgb, test_layers = read_exr(args.test)
    ref_rgb, ref_layers = read_exr(args.ref)
    m = metrics.compare(test_rgb, ref_rgb, test_layers, ref_layers, names=(args.test, args.ref))
    if args.json:
        print(json.dumps({k: _json_value(v) for k, v in m.items()}, indent=2, allow_nan=False))
        return 0
    print(f"test       {args.test}")
    print(f"reference  {args.ref}  ({m['width']}x{m['height']})")
    print(f"edges      {m['edge_pixels']} pixels, from {m['edge_source']}")
    print(f"{'metric':<12}{'image':>12}{'edges':>12}")
    for label, key, spec in _ROWS:
        print(f"{label:<12}{_fmt(m[key], spec):>12}{_fmt(m[key + '_edges'], spec):>12}")
    for label, kind in (("objects", "objects"), ("shadows", "shadows")):
        if m[f"{kind}_rate"] is None:
            continue
        print(f"detected {label}: {m[f'{kind}_seen_by_both']} of {m[f'{kind}_seen_by_ref']} "
              f"({100 * m[f'{kind}_rate']:.1f}%)")
    return 0
