"""Compare two folders of renders bit for bit: every ``*.exr`` layer and the ray and region counts.

    python scripts/same_images.py BEFORE_DIR AFTER_DIR

Prints one line per image (identical, or how many values differ and by how
much) and exits 1 if any differs. The refactors that must not change
behaviour are checked with it (the README says which renders).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from beamtracer.film import read_exr

#: Statistics that must agree exactly (timings and provenance are left out).
COUNTS = ("rays", "regions_per_level", "beams", "object_tests", "soft", "seen")


def compare(a: Path, b: Path) -> list[str]:
    """The differences between render ``a`` and render ``b`` (empty: identical)."""
    out = []
    (rgb_a, la), (rgb_b, lb) = read_exr(a), read_exr(b)
    la, lb = {"rgb": rgb_a, **la}, {"rgb": rgb_b, **lb}
    for name in sorted(set(la) | set(lb)):
        if name not in la or name not in lb:
            out.append(f"layer {name} only in one")
            continue
        x, y = np.asarray(la[name]), np.asarray(lb[name])
        if x.shape != y.shape:
            out.append(f"layer {name}: shapes {x.shape} vs {y.shape}")
        elif x.tobytes() != y.tobytes():
            d = np.abs(x.astype(np.float64) - y.astype(np.float64))
            out.append(f"layer {name}: {int(np.count_nonzero(x != y))} values differ, max |diff| {d.max():.3g}")
    if not a.with_suffix(".json").exists():   # a reference's OUT_se.exr: layers only
        return out
    ja, jb = (json.loads(p.with_suffix(".json").read_text()) for p in (a, b))
    for key in COUNTS:
        if ja.get(key) != jb.get(key):
            out.append(f"stats {key} differ")
    return out


def main(argv: list[str]) -> int:
    before, after = Path(argv[0]), Path(argv[1])
    bad = 0
    for a in sorted(before.glob("*.exr")):
        b = after / a.name
        if not b.exists():
            print(f"{a.name}: missing in {after}")
            bad += 1
            continue
        diffs = compare(a, b)
        bad += bool(diffs)
        print(f"{a.name}: " + ("identical" if not diffs else "; ".join(diffs)))
    print(f"{bad} of {len(list(before.glob('*.exr')))} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
