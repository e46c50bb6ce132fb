"""The commands the experiments add to ``beamtracer`` (``compare``, ``reproduce``, ``sweep``).

Each module here is a command: ``NAME``, ``add_parser(subparsers)`` and
``run(args) -> int``, registered under the entry-point group
``beamtracer.commands`` in ``pyproject.toml``, which the command line reads
(:mod:`beamtracer.cli`): the core never imports the experiments (DESIGN §10).
A command's module imports nothing heavy at module level, since every
invocation of ``beamtracer`` builds every command's parser.
"""
