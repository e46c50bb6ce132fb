"""``beamtracer sweep SCENE``: render time, rays and error against grid resolution and pixel
subdivision (:mod:`experiments.sweep`, DESIGN §8)."""

from __future__ import annotations

import sys
from pathlib import Path

from beamtracer import limits
from beamtracer.errors import SettingsError
from beamtracer.import_command import add_scene_options

from .. import cluster

NAME = "sweep"


def _ints(text: str, what: str, allowed=None) -> list[int]:
    try:
        v = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SettingsError(f"--{what} must be comma-separated integers, got {text!r}") from None
    if not v:
        raise SettingsError(f"--{what} is empty")
    for x in v:
        if allowed is not None and x not in allowed:
            raise SettingsError(f"--{what}: {x} is not one of {', '.join(map(str, allowed))}")
        if x < 1:
            raise SettingsError(f"--{what} values must be positive, got {x}")
    return sorted(set(v))


def add_parser(sub) -> None:
    p = sub.add_parser(NAME, help="render time, rays and error against grid resolution and pixel subdivision")
    p.add_argument("scene", help="scene file, name in scenes/, or a Mitsuba XML")
    add_scene_options(p)
    p.add_argument("--method", default="bt,rt", help="comma-separated: rt, bt (default: %(default)s)")
    p.add_argument("--grid", default="10,30,50,70,90", help="grid resolutions (default: %(default)s)")
    p.add_argument("--subdiv", default="1,2,4,8",
                   help=f"pixel subdivisions, each one of {', '.join(map(str, limits.SUBDIVS))} "
                        "(default: %(default)s)")
    p.add_argument("--width", type=int, default=None, help="image width (default: the scene's)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per point after a warm-up (default: 3)")
    p.add_argument("--no-error", action="store_true", help="no ground truth, no error columns")
    p.add_argument("--no-analytic", action="store_true",
                   help="no analytic reference: errors against the Monte Carlo ground truth only")
    p.add_argument("--mitsuba", action="store_true",
                   help="add the render time of Mitsuba's stock direct integrator at regular NxN")
    p.add_argument("-o", "--output", default=None, help="output folder (default: results/sweep/<scene>)")
    p.add_argument("--force", action="store_true", help="measure points already cached")
    cluster.add_arguments(p)


def run(args) -> int:
    from beamtracer import backend
    from beamtracer.import_command import load_scene
    from beamtracer.paths import result_dir

    from .. import sweep
    cluster.check(args.scheduler, args.workers)
    methods = [m.strip() for m in args.method.split(",") if m.strip()]
    bad = [m for m in methods if m not in sweep.METHODS]
    if bad or not methods:
        raise SettingsError(f"--method must be a comma-separated list of rt, bt; got {args.method!r}")
    grids = _ints(args.grid, "grid")
    subdivs = _ints(args.subdiv, "subdiv", limits.SUBDIVS)
    if args.repeats < 1:
        raise SettingsError(f"--repeats must be >= 1, got {args.repeats}")
    if args.width is not None:
        limits.check_side("--width", args.width)
    backend.check()
    s = load_scene(args, args.scene, validate_geometry=False).with_width(args.width)
    limits.check_image(s.camera.width, s.camera.height, max(subdivs), what="--width")
    out = Path(args.output) if args.output else result_dir(sweep.NAME) / s.name
    failed = []
    with cluster.engine(args.scheduler, args.workers) as engine:
        rows = sweep.sweep(s, grids, subdivs, methods, args.repeats, out, error=not args.no_error,
                           mitsuba=args.mitsuba, force=args.force, quick=False, engine=engine, failed=failed,
                           analytic=not args.no_analytic)
    if rows:
        print(f"wrote {out / 'sweep.csv'} and plots in {out}: "
              + ", ".join(f"{n} points on {h}" for h, n in sweep.hosts(rows).items()))
    if failed:
        for f in failed:
            print(f"beamtracer: point grid {f['grid']} {f['subdiv']}x{f['subdiv']} failed: {f['error']}",
                  file=sys.stderr)
        print(f"beamtracer: {len(failed)} points failed (listed in {out / 'meta.json'}); rerun to retry them",
              file=sys.stderr)
        return 1
    return 0
