"""The benchmarks' command line (``python -m experiments.bench.<name>``)."""

from __future__ import annotations

import argparse
from collections.abc import Callable



# ----------------------------------------------------------------------------
#  The benchmarks' command line
# ----------------------------------------------------------------------------

def bench_command(main: Callable[..., object], doc: str, argv: list[str] | None = None,
                  scenes: Callable[[str], str | None] | None = None):
    """``python -m experiments.bench_<x> [--width W] [--repeats R] [--quick] [--scenes NAME ...]``:
    the command line the benchmarks share; calls ``main(quick=, width=, repeats=)`` (and
    ``scenes=`` when the benchmark takes ``--scenes``), ``None`` for the defaults.

    Args:
        scenes: a benchmark that takes ``--scenes`` gives the check of one name: it returns
            None for a name it knows, else why not (one line).

    A non-positive ``--width`` or ``--repeats``, or a scene that ``scenes`` refuses, is refused
    (one line, exit status 2).
    """
    ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    ap.add_argument("--width", type=int, default=None, help="image width in pixels (default: the benchmark's)")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed runs of each renderer after a warm-up (default: the benchmark's)")
    ap.add_argument("--quick", action="store_true", help="a small, fast run into results/quick/")
    if scenes is not None:
        ap.add_argument("--scenes", nargs="+", default=None, metavar="NAME",
                        help="scenes to run (default: the benchmark's)")
    a = ap.parse_args(argv)
    for flag, v in (("--width", a.width), ("--repeats", a.repeats)):
        if v is not None and v < 1:
            ap.error(f"{flag} must be >= 1, got {v}")
    if scenes is None:
        return main(quick=a.quick, width=a.width, repeats=a.repeats)
    for name in a.scenes or ():
        why = scenes(name)
        if why is not None:
            ap.error(f"--scenes: {why}")
    return main(quick=a.quick, width=a.width, repeats=a.repeats, scenes=tuple(a.scenes) if a.scenes else None)
