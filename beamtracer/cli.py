"""The ``beamtracer`` command line.

Subcommands::

    beamtracer scenes generate [NAME ...] [--dir scenes] [--count N] [--seed S]
    beamtracer scenes info FILE
    beamtracer export-mitsuba SCENE OUT.xml
    beamtracer render SCENE --method rt|bt [--accel embree|grid] [--grid N] [--subdiv N] [--sphere-light exact|paper] ... -o OUT.exr
    beamtracer reproduce [NAME ...] [--quick] [--force] [--scheduler tcp://HOST:PORT | --workers N]
    beamtracer sweep SCENE --method bt,rt --grid 10,30,50,70,90 --subdiv 1,2,4,8 [--width W] [-o DIR]
                     [--scheduler tcp://HOST:PORT | --workers N]

Bad input (a malformed scene, an impossible or absurd setting, an option of
the other rendering method, a missing or too old libLLVM) is reported as one
line on stderr with exit status 2, never as a traceback; output cut short by a
closed pipe (``beamtracer scenes info X | head -1``) ends quietly.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path

from . import limits
from .errors import BeamtracerError, SettingsError

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"

#: Modules that add a subcommand: each has ``NAME``, ``add_parser(subparsers)``
#: and ``run(args) -> int``, and imports nothing heavy at module level.
EXTENSIONS: tuple[str, ...] = (
    "experiments.compare_command",
    "experiments.sweep",
    "reference.command",
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="beamtracer", description=(
        "Beam tracing with precise antialiasing for polyhedral scenes "
        "(Ghazanfarpour & Hasenfratz 1998), its ray-tracing baseline, and Mitsuba 3 references."))
    p.add_argument("--backend", choices=("llvm", "cuda"), default=None,
                   help="Dr.Jit backend (default: $BEAMTRACER_BACKEND or llvm)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sc = sub.add_parser("scenes", help="generate the paper's scenes or describe a scene file")
    scs = sc.add_subparsers(dest="scenes_command", required=True, metavar="ACTION")
    g = scs.add_parser("generate", help="(re)write the generated scenes, byte-identically")
    g.add_argument("names", nargs="*", help="scene names (default: all committed ones; "
                                            "crowd only when named)")
    g.add_argument("--dir", default=str(SCENES_DIR), help="output folder (default: %(default)s)")
    g.add_argument("--count", type=int, default=None,
                   help="crowd: the number of cubes (default 2000); writes crowd_<count>.json")
    g.add_argument("--seed", type=int, default=None, help="crowd: the random seed (default 1998)")
    i = scs.add_parser("info", help="print counts of a scene file (polyhedra, faces, lights, materials, bounds)")
    i.add_argument("file")
    i.add_argument("--json", action="store_true", help="print JSON")

    e = sub.add_parser("export-mitsuba", help="write the scene as Mitsuba 3 XML (+ PLY meshes)")
    e.add_argument("scene")
    e.add_argument("out")
    e.add_argument("--spp", type=int, default=64, help="sampler sample count written to the XML")
    rd = sub.add_parser("render", help="render a scene with the ray tracer (rt) or the beam tracer (bt)")
    rd.add_argument("scene")
    rd.add_argument("--method", default="rt", help="rt (ray tracing) or bt (beam tracing)")
    rd.add_argument("--accel", default="embree",
                    help="what rays are traced through: embree (Mitsuba's Embree, the default) or grid "
                         "(the paper's regular grid, 3D-DDA)")
    rd.add_argument("--grid", default="70", help="grid resolution N (N³ voxels) or Nx,Ny,Nz (default 70; "
                    "the beams always walk it)")
    rd.add_argument("--subdiv", type=int, default=1, help="N×N samples (rt) or at most N×N sub-beams (bt) per pixel: 1, 2, 4, 8")
    # Both methods read --sphere-light (its value is checked with the settings both share).
    rd.add_argument("--sphere-light", default="exact",
                    help="sphere lights: exact (the irradiance of the visible part of the sphere, each "
                         "direction by its own cosine, the default) or paper (the centre's I cosθ/r² "
                         "times the visible solid-angle fraction, paper §3.2)")
    rd.add_argument("--record-blockers", action="store_true",
                    help="find the object that blocks each shadow ray and count them in the statistics' "
                         "seen.blockers (the detection of small shadows; on Embree a nearest-hit query "
                         "on every blocked ray where a yes/no query otherwise does)")
    # The options of one method default to None: given explicitly to the other
    # method with a value other than their default, they are refused (METHOD_OPTIONS).
    rd.add_argument("--adaptive", action="store_true", default=None, help="rt: adaptive over-sampling up to N×N")
    rd.add_argument("--threshold", type=float, default=None, help="rt --adaptive: corner colour difference that splits (default 0.05)")
    rd.add_argument("--light-samples", type=int, default=None, help="rt: K×K stratified shadow rays per sphere light (default 1)")
    rd.add_argument("--light-subdiv", type=int, default=None,
                    help="bt: sphere lights' P′ split into at most N×N cells per penumbra sample (a power of two, default 8)")
    rd.add_argument("--width", type=int, default=None, help="image width (default: the scene's)")
    rd.add_argument("--height", type=int, default=None, help="image height (default: the scene's)")
    rd.add_argument("--tile", type=int, default=None, help="bt: level-0 tile side in pixels (a power of two, "
                    "default 16; the image size reproduces the paper's single root)")
    rd.add_argument("--paper-planes", action="store_true", default=None,
                    help="bt: the paper's separating planes only (without the polyhedra's face planes)")
    rd.add_argument("--no-specular-beams", action="store_true", default=None,
                    help="bt: no reflection and refraction beams (regions on mirrors and glass subdivide to the limit)")
    rd.add_argument("--no-beam-payoff", action="store_true", default=None,
                    help="bt: beam-test every level down to the limit, as the paper does, even where the level "
                         "above found so few regions uniform that the tests cost more than they save")
    rd.add_argument("--texture-filter", default=None,
                    help="bt: a uniform pixel's texture filtered over the pixel's ABCD (pixel, the default) "
                         "or the mean of its four corner rays' lookups (corners, the paper's colour rule)")
    rd.add_argument("--seed", type=int, default=0)
    rd.add_argument("--max-depth", type=int, default=None, help="ray-tree depth (default: the scene's)")
    rd.add_argument("--no-progress", action="store_true")
    rd.add_argument("-o", "--output", required=True, help="OUT.exr (also writes OUT.png and OUT.json)")

    r = sub.add_parser("reproduce", help="run the experiments into results/ (by default all but the long "
                                         "benchmarks, which run when named)")
    r.add_argument("names", nargs="*", help="experiments to run (default: every experiment marked by_default: "
                                            "all but those run only when named, e.g. bench_vs_mitsuba)")
    r.add_argument("--quick", action="store_true", help="reduced resolution and repeats (a few minutes)")
    r.add_argument("--force", action="store_true", help="recompute results already on disk")
    from experiments import cluster
    cluster.add_arguments(r)
    for module in EXTENSIONS:
        importlib.import_module(module).add_parser(sub)
    return p


#: ``render`` options that only one method reads, with their defaults: given to
#: the other method with another value, they are refused rather than ignored
#: (``--sphere-light`` is read by both, never refused).
METHOD_OPTIONS: dict[str, dict[str, tuple[str, object]]] = {
    "rt": {"adaptive": ("--adaptive", False), "threshold": ("--threshold", 0.05),
           "light_samples": ("--light-samples", 1)},
    "bt": {"tile": ("--tile", 16), "light_subdiv": ("--light-subdiv", 8), "paper_planes": ("--paper-planes", False),
           "no_specular_beams": ("--no-specular-beams", False),
           "no_beam_payoff": ("--no-beam-payoff", False), "texture_filter": ("--texture-filter", "pixel")},
}


def _method_options(args) -> None:
    """Refuse the other method's options; fill in this method's defaults."""
    for method, options in METHOD_OPTIONS.items():
        for attr, (flag, default) in options.items():
            value = getattr(args, attr)
            if method != args.method and value is not None and value != default:
                raise SettingsError(f"{flag} is an option of --method {method}, not of --method {args.method}")
            if value is None:
                setattr(args, attr, default)


def _resolution(scene, width, height, subdiv: int = 1):
    w = scene.camera.width if width is None else width
    h = scene.camera.height if height is None else height
    if width is not None and height is None:
        h = max(1, round(width * scene.camera.height / scene.camera.width))
    if height is not None and width is None:
        w = max(1, round(height * scene.camera.width / scene.camera.height))
    limits.check_image(w, h, subdiv)
    return w, h


def _check_lattice(settings, width: int, height: int) -> None:
    """``--tile`` at most one tile over the image (or the default), and the beam tracer's
    per-chunk corner lattice, ``(C N + 1)²`` records for chunks of ``C`` pixels
    (its chunk size rounded up to whole tiles, at most the image rounded up to
    a tile) and ``--subdiv N``, within bounds."""
    # One tile over the whole image (the paper's single root), or the default.
    root = max(1 << (max(width, height) - 1).bit_length(), METHOD_OPTIONS["bt"]["tile"][1])
    if settings.tile > root:
        raise SettingsError(f"--tile {settings.tile} is larger than the image ({width}x{height}): at most {root}")
    C = settings.chunk_pixels(width, height)
    points = settings.lattice_points(C)
    if points > limits.MAX_LATTICE_POINTS:
        raise SettingsError(f"--tile {settings.tile} with --subdiv {settings.subdiv} at {width}x{height}: chunks of "
                            f"{C}x{C} pixels need {points:,} corner records, more than the limit of "
                            f"{limits.MAX_LATTICE_POINTS:,}")


def _cmd_render(args) -> int:
    from . import backend, film, provenance, scene as scene_mod
    if args.method not in ("rt", "bt"):
        raise SettingsError(f"--method must be rt or bt, got {args.method!r}")
    _method_options(args)
    if not args.output.lower().endswith(".exr"):
        raise SettingsError(f"-o/--output must end in .exr, got {args.output!r}")
    # Absurd sizes fail here, before the scene is read or anything allocated.
    for name, v in (("--width", args.width), ("--height", args.height)):
        if v is not None:
            if v < 1:
                raise SettingsError(f"--width/--height must be positive, got {v}")
            limits.check_at_most(name, v, limits.MAX_IMAGE_SIDE, " pixels per side")
    limits.check_at_most("--light-samples", args.light_samples, limits.MAX_LIGHT_SAMPLES)
    if args.max_depth is not None:
        limits.check_at_most("--max-depth", args.max_depth, limits.MAX_DEPTH)
    backend.check()
    from . import grid as grid_mod
    grid_res = grid_mod.parse_resolution(args.grid)
    if args.method == "rt":
        from . import raytracer as renderer
        settings = renderer.RTSettings(grid=grid_res, subdiv=args.subdiv, accel=args.accel, adaptive=args.adaptive,
                                       threshold=args.threshold, light_samples=args.light_samples,
                                       seed=args.seed, max_depth=args.max_depth,
                                       sphere_light=args.sphere_light,
                                       record_blockers=args.record_blockers).validate()
    else:
        from . import bt as renderer
        settings = renderer.BTSettings(grid=grid_res, subdiv=args.subdiv, accel=args.accel, tile=args.tile,
                                       seed=args.seed,
                                       face_normals=not args.paper_planes, max_depth=args.max_depth,
                                       specular_beams=not args.no_specular_beams,
                                       beam_payoff=not args.no_beam_payoff,
                                       light_subdiv=args.light_subdiv, sphere_light=args.sphere_light,
                                       texture_filter=args.texture_filter,
                                       record_blockers=args.record_blockers).validate()
    s = scene_mod.load(args.scene)
    s = s.with_resolution(*_resolution(s, args.width, args.height, args.subdiv))
    if args.method == "bt":
        _check_lattice(settings, s.camera.width, s.camera.height)
    r = renderer.render(s, settings, progress=not args.no_progress)
    stats = {**r.stats, "scene_file": args.scene, "provenance": provenance.meta()}
    paths = film.write_render(args.output, r.image, stats, r.layers)
    film.write_aov_pngs(args.output, r.layers)
    print(f"{args.method} {s.camera.width}x{s.camera.height}: build {r.stats['build_s']:.2f} s, "
          f"render {r.stats['render_s']:.2f} s, {r.stats['rays']['traced']} rays traced -> "
          f"{paths['exr']}, {paths['png'].name}, {paths['json'].name}")
    return 0


def _cmd_reproduce(args) -> int:
    from experiments import cluster, runner

    from . import backend
    cluster.check(args.scheduler, args.workers)
    backend.check()
    with cluster.engine(args.scheduler, args.workers) as engine:
        took = runner.run(args.names, quick=args.quick, force=args.force,
                          engine=None if isinstance(engine, cluster.Serial) else engine)
    print("done: " + ", ".join(f"{k} {v:.1f} s" for k, v in took.items()))
    return 0


def _cmd_scenes(args) -> int:
    from . import catalog
    if args.scenes_command == "generate":
        known = [*catalog.GENERATORS, "crowd"]
        unknown = [n for n in args.names if n not in known]
        if unknown:
            raise SettingsError(f"unknown scene {unknown[0]!r} (known: {', '.join(known)})")
        crowd = "crowd" in args.names
        for flag, v in (("--count", args.count), ("--seed", args.seed)):
            if v is not None and not crowd:
                raise SettingsError(f"{flag} applies to the crowd scene only (beamtracer scenes generate crowd {flag} N)")
        count = catalog.CROWD_COUNT if args.count is None else args.count
        if count < 1:
            raise SettingsError(f"--count must be >= 1, got {count}")
        limits.check_at_most("--count", count, limits.MAX_CROWD_COUNT, " cubes")
        print(f"writing scenes into {args.dir}")
        names = [n for n in args.names if n != "crowd"]
        if names or not crowd:
            catalog.generate_all(args.dir, names or None, progress=True)
        if crowd:
            seed = catalog.DEFAULT_SEED if args.seed is None else args.seed
            path = catalog.crowd_file(args.dir, count, seed)
            print(f"  {path}: {count + 1} polyhedra")
        return 0
    from . import scene as scene_mod
    s = scene_mod.load(args.file)
    info = s.counts()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    lo, hi = info["bounds"]
    print(f"scene      {info['name']} ({args.file})")
    print(f"polyhedra  {info['polyhedra']}")
    print(f"faces      {info['faces']}")
    print(f"vertices   {info['vertices']}")
    print(f"lights     {info['lights']['point']} point, {info['lights']['sphere']} sphere")
    print("materials  " + ", ".join(f"{k} ({v})" for k, v in info["materials"].items()))
    print("bounds     [" + ", ".join(f"{x:.3f}" for x in lo) + "] .. [" + ", ".join(f"{x:.3f}" for x in hi) + "]")
    c = info["camera"]
    print(f"camera     {c['width']}x{c['height']}, fov {c['fov']:g}°")
    return 0


def _cmd_export(args) -> int:
    from . import backend, scene as scene_mod
    backend.check()
    from reference import export
    if args.spp < 1:
        raise SettingsError(f"--spp must be >= 1, got {args.spp}")
    limits.check_at_most("--spp", args.spp, limits.MAX_SPP, " samples per pixel")
    s = scene_mod.load(args.scene)
    path = export.write_xml(s, args.out, spp=args.spp)
    print(f"wrote {path} and {path.parent / (path.stem + '_meshes')}/")
    return 0


COMMANDS = {"scenes": _cmd_scenes, "export-mitsuba": _cmd_export, "render": _cmd_render,
            "reproduce": _cmd_reproduce}


def _run(args) -> int:
    if args.command in COMMANDS:
        return COMMANDS[args.command](args)
    for module in EXTENSIONS:
        ext = importlib.import_module(module)
        if ext.NAME == args.command:
            return ext.run(args)
    raise AssertionError(f"no handler for {args.command}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.backend:
        os.environ["BEAMTRACER_BACKEND"] = args.backend
    try:
        status = _run(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler
        return status
    except BeamtracerError as e:
        print(f"beamtracer: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("beamtracer: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``| head``): Python's documented way out, so
        # that the interpreter's own flush at exit does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
