"""Benchmark: the kernels a render compiles on first contact — a fresh machine, a resolution
never rendered, warm — beside Mitsuba's stock ``direct`` (DESIGN §9).

    beamtracer reproduce bench_kernels            # cubes and room_soft, bt and rt 8×8
    python -m experiments.bench.kernels [--quick]

Each case runs in a child process whose Dr.Jit kernel cache is empty (``HOME`` a new temporary
folder: a fresh machine), and renders, in this order: the scene at ``WIDTHS[0]`` (the first
render of a fresh machine), at ``WIDTHS[1]`` (a resolution never rendered, the cache otherwise
warm), at ``WIDTHS[1]`` again (warm). Per render it records the wall time, the renderer's
``render_s``, and from ``dr.kernel_history()`` the kernels launched, the distinct ones, those
compiled (in neither Dr.Jit's memory nor its disk cache) and the seconds LLVM spent compiling
them. Mitsuba's stock ``direct`` at regular N×N (:class:`reference.stock.StockDirect`) runs the
same three renders in a child of its own. Results: ``results/bench_kernels/kernels.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from beamtracer import paths
from beamtracer.common import atomic_write_text

from .. import harness

NAME = "bench_kernels"
#: (scene, method, subdiv): ``direct`` is Mitsuba's stock integrator at regular N×N.
CASES = (("cubes", "bt", 8), ("cubes", "rt", 8), ("cubes", "direct", 8),
         ("room_soft", "bt", 8), ("room_soft", "rt", 8))
#: The first render's width, then a width never rendered before (odd sizes on purpose).
WIDTHS = (1024, 1000)
QUICK_WIDTHS = (256, 232)


def _renderer(scene: str, method: str, n: int, width: int):
    from beamtracer import bt, raytracer, scene as scene_mod
    s = scene_mod.load(paths.scene_path(scene)).with_width(width)
    if method == "bt":
        return lambda: bt.render(s, bt.BTSettings(subdiv=n), progress=False).stats["render_s"]
    if method == "rt":
        return lambda: raytracer.render(s, raytracer.RTSettings(subdiv=n), progress=False).stats["render_s"]
    from reference.stock import StockDirect
    direct = StockDirect(s, n * n, "regular")
    return lambda: direct.render().stats["render_s"]


def _child(spec: dict) -> list[dict]:
    """In the child: the three renders of one case, with their kernels."""
    import drjit as dr
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    rows = []
    for what, width in (("fresh machine", spec["widths"][0]), ("new resolution", spec["widths"][1]),
                        ("warm", spec["widths"][1])):
        dr.kernel_history_clear()
        t0 = time.perf_counter()
        render_s = _renderer(spec["scene"], spec["method"], spec["subdiv"], width)()
        wall = time.perf_counter() - t0
        jit = [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]
        compiled = [k for k in jit if not k["cache_hit"] and not k["cache_disk"]]
        rows.append({"render": what, "width": width, "wall_s": round(wall, 3), "render_s": round(render_s, 3),
                     "launches": len(jit), "distinct": len({k["hash"] for k in jit}),
                     "compiled": len({k["hash"] for k in compiled}),
                     "compile_s": round(sum(k["backend_time"] for k in compiled) / 1000, 3)})
    return rows


def measure(scene: str, method: str, n: int, widths) -> list[dict]:
    """One case in a child process on an empty kernel cache."""
    spec = {"scene": scene, "method": method, "subdiv": n, "widths": list(widths)}
    with tempfile.TemporaryDirectory(prefix="bench_kernels_") as home:
        env = dict(os.environ, HOME=home, XDG_CACHE_HOME=os.path.join(home, ".cache"))
        r = subprocess.run([sys.executable, "-m", "experiments.bench.kernels", "--child", json.dumps(spec)],
                           capture_output=True, text=True, env=env, cwd=paths.ROOT)
    if r.returncode != 0:
        raise RuntimeError(f"bench_kernels child {spec} failed (exit {r.returncode}): {r.stderr.strip()[-400:]}")
    rows = json.loads(r.stdout.strip().splitlines()[-1])
    return [{"scene": scene, "method": method, "subdiv": n, **row} for row in rows]


def main(quick: bool = False, force: bool = False) -> list[dict]:
    """Every case of :data:`CASES` (always measured anew), printed and written with the provenance."""
    from beamtracer import provenance
    widths = QUICK_WIDTHS if quick else WIDTHS
    rows = []
    for scene, method, n in CASES:
        for row in measure(scene, method, n, widths):
            rows.append(row)
            print(f"  {scene:10s} {method:6s} {n}x{n} {row['render']:15s} {row['width']:5d}²: wall "
                  f"{row['wall_s']:7.2f} s, render {row['render_s']:7.2f} s, {row['distinct']:4d} kernels, "
                  f"{row['compiled']:4d} compiled in {row['compile_s']:6.2f} s")
    out = paths.result_dir(NAME, quick) / "kernels.json"
    atomic_write_text(out, json.dumps({"rows": rows, "meta": provenance.meta({"widths": list(widths)})},
                                      indent=2) + "\n")
    return rows


def report(results) -> list[str]:
    """A table of every case's three renders, and how much of a fresh machine's first render is
    compiling kernels."""
    path = results / NAME / "kernels.json"
    if not path.exists():
        raise harness.NotRun(NAME)
    data = json.loads(path.read_text())
    rows, meta = data["rows"], data["meta"]
    out = [f"Each case in a process of its own on an empty Dr.Jit kernel cache (`HOME` a new folder), at "
           f"{rows[0]['width']}² then {rows[1]['width']}² (commit `{meta.get('commit', '?')}`, "
           f"{meta.get('cpu', '?')}).", "",
           "| scene | renderer | render | size | wall (s) | render_s (s) | kernels | compiled | compiling (s) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    label = {"bt": "bt", "rt": "rt", "direct": "Mitsuba direct"}
    for r in rows:
        out.append(f"| `{r['scene']}` | {label[r['method']]} {r['subdiv']}×{r['subdiv']} | {r['render']} | "
                   f"{r['width']}² | {r['wall_s']:.2f} | {r['render_s']:.2f} | {r['distinct']} | {r['compiled']} | "
                   f"{r['compile_s']:.2f} |")
    return out + [""]


TITLE = "Benchmark: the kernels a render compiles on first contact, beside Mitsuba"
EXPERIMENT = harness.Experiment(NAME, main, TITLE, None, report, by_default=False)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(_child(json.loads(sys.argv[2]))))
    else:
        ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
        ap.add_argument("--quick", action="store_true", help=f"widths {QUICK_WIDTHS} instead of {WIDTHS}")
        main(quick=ap.parse_args().quick)
