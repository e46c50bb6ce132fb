"""Benchmarks (DESIGN §8): each module measures one thing, interleaved in one process, writes
``results/<name>/`` and is registered in :data:`experiments.runner.EXPERIMENTS` with
``by_default=False``, so every benchmark starts the same way: ``beamtracer reproduce NAME``."""
