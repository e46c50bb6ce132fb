"""Ground truths of the paper's four scenes at 512², summarised (DESIGN §7).

``python -m experiments.bench.references_summary [--force]`` renders (or reuses from
``results/references/``) the ``ground-truth`` reference of ``cubes``,
``town``, ``room`` and ``pillars`` at 512², each run until its mean relative
standard error is below the same target
(:data:`reference.render.GROUND_TRUTH_TARGET`), and writes, per scene, the
passes, the error reached, what stopped it and the time to
``results/references_summary.json`` (small; committed). The EXRs stay in the
cache, which is not committed.
"""

from __future__ import annotations

import argparse
import json
import os

from .. import harness

PAPER_SCENES = ("cubes", "town", "room", "pillars")
RESOLUTION = 512


def main(force: bool = False, scenes=PAPER_SCENES) -> dict:
    """Render or reuse the ground truths and write the summary; return it."""
    from beamtracer import provenance
    from beamtracer.common import atomic_write_text
    from beamtracer.scene import load
    from beamtracer.paths import RESULTS, scene_file

    from reference import render
    rows = {}
    for name in scenes:
        load_avg = os.getloadavg()[0]
        ref = render.render(load(scene_file(name)), render.Request("ground-truth", width=RESOLUTION, height=RESOLUTION),
                            force=force)
        st = ref.stats
        gt = st["ground_truth"]
        rows[name] = {
            "target": gt["target"], "achieved": gt["achieved"], "stopped_by": gt["stopped_by"],
            "spp": st["settings"]["spp"], "passes": st["settings"]["passes"],
            "pass_spp": st["settings"]["pass_spp"], "max_spp": gt["max_spp"],
            "resolution": [st["settings"]["width"], st["settings"]["height"]],
            "render_s": round(st["time"]["render_s"], 2), "total_s": round(st["time"]["total_s"], 2),
            "median_pass_s": round(st["time"]["median_pass_s"], 3),
            "mean_pixel_rel_se": st["standard_error"]["mean_pixel_rel"],
            "mean_rel_se": st["standard_error"]["mean_rel"], "mean_se": st["standard_error"]["mean"],
            "max_se": st["standard_error"]["max"], "image_mean": st["standard_error"]["image_mean"],
            "scene_hash": st["scene"]["content_hash"], "cache": ref.path.name,
            "rendered_at_commit": st["meta"]["commit"],
            "load_avg_1min_before": None if ref.cached else round(load_avg, 2),
        }
        r = rows[name]
        print(f"{name:8s} {r['spp']:5d} spp ({r['passes']} passes, stopped by the {r['stopped_by']})  "
              f"{r['render_s']:7.1f} s  mean relative SE {100 * r['achieved']:.3f}% "
              f"(target {100 * r['target']:.3g}%)")
    meta = provenance.meta()
    summary = {
        "what": "Mitsuba 3 ground-truth references (reference/render.py, mode ground-truth) at 512x512",
        "command": "python -m experiments.bench.references_summary  (each scene: beamtracer reference NAME --mode ground-truth "
                   "--width 512 --height 512)",
        "se_estimator": "spread of the pass means over independent jittered-stratified passes",
        "error": "achieved = mean_pixel_rel_se: per pixel SE / value (channels averaged), averaged over the "
                 f"pixels above {render.RELATIVE_ERROR_FLOOR} x the image mean (reference.render.relative_error); "
                 "mean_rel_se = mean SE / image mean, the older measure",
        "rule": f"passes of {render.GROUND_TRUTH_PASS_SPP} spp until achieved < target, at least "
                f"{render.GROUND_TRUTH_MIN_PASSES} passes, at most {render.GROUND_TRUTH_MAX_SPP} spp",
        "target": render.GROUND_TRUTH_TARGET,
        "scenes": rows,
        "machine": {"cpu": meta["cpu"], "cores": meta["cores"], "backend": meta["backend"],
                    "libllvm": meta.get("libllvm")},
        "versions": {k: meta["versions"][k] for k in ("mitsuba", "drjit", "numpy")},
        "note": "times are wall-clock seconds on a shared 2-core machine (run under nice -n 10; "
                "load_avg_1min_before is the 1-minute load average when each render started, "
                "null when read from the cache); compare them only with care",
    }
    atomic_write_text(RESULTS / "references_summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _reproduce(quick: bool = False, force: bool = False):
    """``beamtracer reproduce references_summary``: :func:`main` (no quick mode: the summary is of the
    committed ground truths)."""
    return main(force=force)


TITLE = "Ground truths of the paper's four scenes at 512², summarised (DESIGN §7)"
EXPERIMENT = harness.Experiment("references_summary", _reproduce, TITLE, by_default=False)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="re-render even if cached")
    main(force=ap.parse_args().force)
