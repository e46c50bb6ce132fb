"""Benchmark: a reference pass beside Mitsuba's stock ``direct`` integrator (DESIGN §7).

Per scene (``town`` and ``cubes`` at 1024²), in one process, runs alternating
after a warm-up of each:

- **ours**: ``reference.render.render(scene, Request("ss8x8"), cache=False)``, one pass
  of 64 regular samples per pixel with the image, its standard error and the
  AOVs; the time from the loaded Mitsuba scene to the result
  (``total_s − scene_load_s`` of its JSON);
- **stock direct**: ``mi.render`` of the same export with Mitsuba's ``direct``
  integrator (one emitter sample, no BSDF sample) and the same sampler
  (``stratified``, no jitter: the same 8×8 sample positions), warm, the time
  of ``mi.render`` and the image's copy to numpy. It picks one of the lights
  per sample and has no ambient term and no AOVs.

Each figure is the median of ``--repeats`` runs. With ``--before COMMIT``
the same measurement runs first on that commit's code (its tree exported with
``git archive`` to a temporary folder, measured in a process of its own), and
a set of references (every mode, the paper's scenes and two with sphere
lights, at ``--image-width``) is rendered by both codes and compared pixel
by pixel: the images, their standard errors and the AOV layers.

Run: ``python -m experiments.bench.reference [--before COMMIT] [--width 1024] [--repeats 3] [--quick]``.
Writes ``results/bench_reference/bench_reference.csv`` (times),
``bench_reference_images.csv`` (the comparison, with ``--before``), their
``.json`` and ``meta.json``.

.. note::
   The ratio is ours over stock, within one process (the two alternate, so a
   change in the machine's load hits both alike); ``before`` and ``after``
   are measured in two processes, one after the other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

SCENES = ("town", "cubes")
#: The references compared between two codes: (scene, mode, spp).
IMAGE_SET = tuple([(s, "ss8x8", 64) for s in ("town", "cubes", "room", "pillars", "room_soft")]
                  + [(s, "stochastic", 64) for s in ("cubes", "room", "pillars", "room_soft")]
                  + [(s, "ground-truth", 192) for s in ("cubes", "room", "pillars", "room_soft")])
ROOT = Path(__file__).resolve().parent.parent


# ------------------------------------------------------------------ workers
# Run as ``python bench_reference.py --worker ...`` with the code under test
# first on PYTHONPATH: only what both the old and the new code have is used.
def _worker_times(scene_files: list[str], width: int, repeats: int) -> list[dict]:
    import time

    import drjit as dr
    import numpy as np

    from beamtracer import provenance, scene
    from ..timing import interleaved
    from reference import export, render
    mi = export.mitsuba()
    rows = []
    for path in scene_files:
        s = scene.load(path).with_resolution(width, width)
        direct = mi.load_dict(export.to_mitsuba_dict(s, spp=64, sampler="stratified", jitter=False,
                                                     integrator={"type": "direct", "emitter_samples": 1,
                                                                 "bsdf_samples": 0}))
        last = {}

        def ours():
            last["ours"] = render.render(s, render.Request("ss8x8"), cache=False, progress=False)
            t = last["ours"].stats["time"]
            return t["total_s"] - t["scene_load_s"]

        def stock():
            dr.sync_thread()
            t0 = time.perf_counter()
            last["stock"] = np.array(mi.render(direct, seed=0, spp=64))
            return time.perf_counter() - t0

        load = os.getloadavg()[0]
        med, _, times = interleaved({"ours": ours, "stock": stock}, repeats, seconds=lambda t: t)
        rows.append({"scene": s.name, "width": width, "spp": 64, "commit": provenance.commit(),
                     "ours_s": round(med["ours"], 3), "stock_direct_s": round(med["stock"], 3),
                     "ratio": round(med["ours"] / med["stock"], 3),
                     "ours_render_s": round(last["ours"].stats["time"]["render_s"], 3),
                     "ours_times_s": [round(t, 3) for t in times["ours"]],
                     "stock_times_s": [round(t, 3) for t in times["stock"]],
                     "load_avg_1min_before": round(load, 2)})
        print(f"  {s.name:6s} {width}²: ours {med['ours']:6.2f} s, stock direct {med['stock']:6.2f} s, "
              f"ratio {med['ours'] / med['stock']:.2f}", file=sys.stderr, flush=True)
    return rows


def _worker_images(scene_dir: str, out: str, width: int) -> list[dict]:
    from beamtracer import scene
    from reference import render
    done = []
    for name, mode, spp in IMAGE_SET:
        s = scene.load(Path(scene_dir) / f"{name}.json")
        ref = render.render(s, render.Request(mode, spp, width, width), cache=True, cache_root=Path(out), force=True,
                            progress=False)
        done.append({"scene": name, "mode": mode, "spp": spp, "folder": str(ref.path)})
    return done


def _run_worker(code: Path, args: list[str]) -> list[dict]:
    """This file as a worker on the code in ``code``: its JSON answer."""
    env = dict(os.environ, PYTHONPATH=str(code))
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", *args], cwd=code, env=env,
                       stdout=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"bench_reference worker on {code} failed (exit {r.returncode})")
    return json.loads(r.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------- comparison
def compare(a: Path, b: Path) -> dict:
    """Two reference folders pixel by pixel: image, standard error and AOV layers."""
    import numpy as np

    from beamtracer import film
    ia, la = film.read_exr(a / "image.exr")
    ib, lb = film.read_exr(b / "image.exr")
    sa, _ = film.read_exr(a / "image_se.exr")
    sb, _ = film.read_exr(b / "image_se.exr")
    d = np.abs(ia.astype(np.float64) - ib.astype(np.float64))
    differ = np.any(ia != ib, axis=-1)
    rel = d / np.maximum(np.abs(ia.astype(np.float64)), 1e-6)
    return {"pixels": int(differ.size), "pixels_differing": int(differ.sum()),
            "max_abs": float(d.max()), "max_rel": float(rel.max()),
            "mean_abs": float(d.mean()),
            "se_pixels_differing": int(np.any(sa != sb, axis=-1).sum()),
            "se_max_abs": float(np.abs(sa.astype(np.float64) - sb).max()),
            "aov_layers": sorted(la), "same_aov_layers": sorted(la) == sorted(lb),
            "aov_pixels_differing": {k: int((la[k] != lb[k]).sum()) for k in la if k in lb}}


# --------------------------------------------------------------------- main
def main(quick: bool = False, before: str | None = None, width: int | None = None, repeats: int | None = None,
         image_width: int | None = None) -> list[dict]:
    from beamtracer.paths import SCENES as scene_dir
    from beamtracer.paths import result_dir
    from ..tables import write_rows
    width = width or (256 if quick else 1024)
    repeats = repeats or (2 if quick else 3)
    image_width = image_width or (64 if quick else 256)
    files = [str(scene_dir / f"{s}.json") for s in SCENES]
    codes = {"after": ROOT}
    with tempfile.TemporaryDirectory(prefix="bench_reference.") as tmp:
        if before is not None:
            rev = subprocess.run(["git", "rev-parse", before], cwd=ROOT, capture_output=True, text=True)
            if rev.returncode != 0:
                raise SystemExit(f"bench_reference: --before {before}: not a commit of this repository")
            old = Path(tmp) / "before"
            old.mkdir()
            archive = subprocess.run(["git", "archive", rev.stdout.strip()], cwd=ROOT, capture_output=True,
                                     check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
            codes = {"before": old, **codes}
        rows, images = [], {}
        for label, code in codes.items():
            print(f"{label}: pass times at {width}² ({repeats} runs each)", flush=True)
            for r in _run_worker(code, ["times", "--width", str(width), "--repeats", str(repeats), *files]):
                # The exported tree has no git history: name its commit here.
                rows.append({"code": label, **r, **({"commit": rev.stdout.strip()} if label == "before" else {})})
            if before is not None:
                print(f"{label}: references at {image_width}²", flush=True)
                images[label] = _run_worker(code, ["images", "--width", str(image_width), "--out",
                                                   str(Path(tmp) / f"images_{label}"), str(scene_dir)])
        image_rows = []
        if before is not None:
            for a, b in zip(images["before"], images["after"]):
                image_rows.append({"scene": a["scene"], "mode": a["mode"], "spp": a["spp"], "width": image_width,
                                   **compare(Path(a["folder"]), Path(b["folder"]))})
    for r in rows:
        print(f"{r['code']:6s} {r['scene']:6s} ours {r['ours_s']:7.2f} s  stock direct {r['stock_direct_s']:6.2f} s"
              f"  ratio {r['ratio']:.2f}")
    for r in image_rows:
        print(f"{r['scene']:9s} {r['mode']:12s} pixels differing {r['pixels_differing']:6d}/{r['pixels']}  "
              f"max abs {r['max_abs']:.2e}  AOV pixels differing {sum(r['aov_pixels_differing'].values())}")
    out = result_dir("bench_reference", quick)
    settings = {"width": width, "repeats": repeats, "scenes": SCENES, "before": before,
                "image_width": image_width if before else None, "image_set": IMAGE_SET if before else None,
                "note": "wall-clock seconds on a shared machine; ratio = ours / stock direct in one process"}
    if image_rows:
        write_rows(out, "bench_reference_images", image_rows, settings)
    write_rows(out, "bench_reference", rows, settings)
    return rows


def _worker_main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("kind", choices=("times", "images"))
    ap.add_argument("--width", type=int, required=True)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out")
    ap.add_argument("paths", nargs="+")
    a = ap.parse_args(argv)
    if a.kind == "times":
        res = _worker_times(a.paths, a.width, a.repeats)
    else:
        res = _worker_images(a.paths[0], a.out, a.width)
    print(json.dumps(res))


def _reproduce(quick: bool = False, force: bool = False):
    """``beamtracer reproduce bench_reference``: :func:`main` with its defaults (it always measures anew)."""
    return main(quick=quick)


if __name__ != "__main__":  # run as a worker on another commit's code (_run_worker), it needs no harness
    from experiments import harness
    TITLE = "Benchmark: a reference pass beside Mitsuba's stock ``direct`` integrator (DESIGN §7)"
    EXPERIMENT = harness.Experiment("bench_reference", _reproduce, TITLE, by_default=False)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        _worker_main(sys.argv[2:])
    else:
        ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
        ap.add_argument("--before", default=None, metavar="COMMIT",
                        help="also measure this commit's code, and compare its references with ours")
        ap.add_argument("--width", type=int, default=None, help="pass-time resolution (default 1024)")
        ap.add_argument("--repeats", type=int, default=None, help="timed runs of each (default 3)")
        ap.add_argument("--image-width", type=int, default=None, help="comparison resolution (default 256)")
        ap.add_argument("--quick", action="store_true")
        a = ap.parse_args()
        main(quick=a.quick, before=a.before, width=a.width, repeats=a.repeats, image_width=a.image_width)
