"""Interleaved timing (DESIGN §8): warm-up, then the median of runs taken in turn.

Shared by the benchmarks and the figure scripts (Fig. 13, Fig. 14, sweeps).
"""

from __future__ import annotations

import statistics
from collections.abc import Callable

import drjit as dr


def render_seconds(result) -> float:
    """Render phase of a render (``stats["render_s"]``) or of a Mitsuba reference (``stats["time"]``)."""
    s = result.stats
    return s["render_s"] if "render_s" in s else s["time"]["render_s"]


def interleaved(fns: dict[str, Callable], repeats: int, seconds: Callable = render_seconds,
                warmup: bool = True):
    """Median render time of each renderer, runs interleaved (a, b, a, b, ...) after a
    warm-up of each, so that a change in the machine's load hits both alike.

    Args:
        fns: name → a function that renders once and returns its result.
        repeats: timed runs of each (after the warm-up).
        seconds: the time of one result (default: its render phase).
        warmup: run each once untimed first (kernels compiled and cached).

    Returns:
        ``(median seconds by name, last result by name, all times by name)``.
    """
    last = {k: f() for k, f in fns.items()} if warmup else {}
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            dr.sync_thread()
            last[k] = f()
            times[k].append(seconds(last[k]))
    return {k: statistics.median(v) for k, v in times.items()}, last, times
