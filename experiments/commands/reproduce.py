"""``beamtracer reproduce [NAME ...]``: run the experiments into ``results/`` (:mod:`experiments.runner`)."""

from __future__ import annotations

from .. import cluster

NAME = "reproduce"


def add_parser(sub) -> None:
    r = sub.add_parser(NAME, help="run the experiments into results/ (by default all but the long "
                                  "benchmarks, which run when named)")
    r.add_argument("names", nargs="*", help="experiments to run (default: every experiment marked by_default: "
                                            "all but those run only when named, e.g. bench_vs_mitsuba)")
    r.add_argument("--quick", action="store_true", help="reduced resolution and repeats (a few minutes)")
    r.add_argument("--force", action="store_true", help="recompute results already on disk")
    cluster.add_arguments(r)


def run(args) -> int:
    from beamtracer import backend

    from .. import runner
    cluster.check(args.scheduler, args.workers)
    backend.check()
    with cluster.engine(args.scheduler, args.workers) as engine:
        took = runner.run(args.names, quick=args.quick, force=args.force,
                          engine=None if isinstance(engine, cluster.Serial) else engine)
    print("done: " + ", ".join(f"{k} {v:.1f} s" for k, v in took.items()))
    return 0
