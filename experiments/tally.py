"""What a ``reproduce`` run of one experiment computed and what it reused (the plan's summary).

The counts belong to the run that opened them (:func:`counting`, a context variable): code that
reuses or computes a result calls :func:`count`, which counts into the innermost run open in
this context, or nowhere when none is (a test, a benchmark run on its own).
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Iterator
from contextvars import ContextVar

_RUN: ContextVar[Counter | None] = ContextVar("experiments_tally", default=None)


@contextlib.contextmanager
def counting() -> Iterator[Counter]:
    """Count what the block computes and reuses; yields the counts."""
    counts = Counter()
    token = _RUN.set(counts)
    try:
        yield counts
    finally:
        _RUN.reset(token)


def count(what: str) -> None:
    """One more ``what`` (``reused``, ``computed``, ``references rendered``, …) in the open run."""
    counts = _RUN.get()
    if counts is not None:
        counts[what] += 1
