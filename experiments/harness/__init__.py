"""The experiments' harness: what every experiment shares, in four modules along its stages
(:mod:`.renders`: renders by spec, the cache, ground truths, metrics rows; :mod:`.panels`: panels,
plots and the image experiment; :mod:`.report`: the registry's entry and the report's pieces;
:mod:`.command`: the benchmarks' command line), their names gathered here so that an experiment
reads ``harness.render``, ``harness.Cache``, ``harness.verdict``.

- **Renders by spec.** A *spec* names one way of rendering an image:
  ``{"label": "bt 8x8", "method": "bt", "settings": {"grid": 70, "subdiv": 8}}``;
  ``method`` is ``rt`` (the ray tracer's ``RTSettings``), ``bt`` (the beam
  tracer's ``BTSettings``), ``mitsuba`` (our shading model's reference
  integrator, ours, in Python on Mitsuba: settings ``mode``, ``spp``, ``seed``
  of :func:`reference.render.render`) or ``direct`` (Mitsuba's stock ``direct``
  integrator, Mitsuba's own speed: settings ``spp``, ``sampler``, ``seed`` of
  :class:`reference.stock.StockDirect`). :func:`render` renders one,
  :func:`warm_renderer` returns a function that renders it again and again
  (what interleaved timing calls);
  the renderers are imported here and nowhere else in ``experiments/``
  (except the ray-casting benchmark, which times the grid tracer itself).
- **One cache** (:class:`Cache`): every render and every timing point already
  on disk is reused unless ``force``, keyed by the scene's content hash, the
  settings and the source of ``beamtracer/`` (:func:`source_hash`), so a rerun
  resumes and an edit of the renderers measures again. Mitsuba renders and
  ground truths are cached by :mod:`reference.render` under ``results/references/``.
- **Ground truths, what they show, metrics rows** (:func:`ground_truth`,
  :func:`reference_seen`, :func:`metrics_row`) and **panels and plots**. Beside the Monte Carlo
  ground truth, the analytic reference (DESIGN §7.1; :func:`analytic_truth`, None where it does
  not cover the scene: :func:`analytic_covers`): a row's every error metric is measured against
  both (``psnr`` and ``psnr_vs_analytic``, ...), and the ground truth's own against it
  (:func:`analytic_record`).
- **One image experiment** (:func:`run_images`: Images 1–4, textures).
- **The experiment registry's entry** (:class:`Experiment`) and **the report's
  pieces**: the one comparison behind every agree/disagree sentence
  (:func:`verdict`), rows looked up by label (:func:`row`, loud when missing),
  a section per experiment (:func:`section`).
- **The benchmarks' command line** (:func:`bench_command`).

Detection (paper §4.1, Image 1): what the ground truth *shows* is taken from
the per-sample id AOVs of a 64-spp jittered Mitsuba render (:func:`reference_seen`;
the ground truth itself keeps only the sample nearest each pixel centre),
what a renderer shows from its ``Render.seen`` (objects hit by camera
samples, blockers of shadow rays).
"""

from beamtracer.common import atomic_write_text  # noqa: F401 - shared by experiments/

from .renders import (  # noqa: F401
    QUICK_GT_SPP, SEEN_SPP, MITSUBA_SEED, REFERENCE_INTEGRATOR, SMALL_MATERIALS, tiny, load, spec, slug,
    small_objects, Result, render, settings_fields, warm_renderer, source_hash, Cache, cached_render,
    ground_truth, reference_seen, metrics_row, round_floats, write_json, VS_ANALYTIC, ERROR_METRICS,
    analytic_covers, analytic_truth, analytic_record, exact_share, edge_layers, vs_analytic)
from .panels import (  # noqa: F401
    crops_at, small_crops, panel, save_plot, run_images, object_crops, gradient_crops)
from .report import (  # noqa: F401
    Experiment, NotRun, MissingRow, summary, row, verdict, fmt, image_link, sentences, section,
    missing_row, paragraph, image_report, image_table, psnr_sentence, model_sentence, below_paper_size,
    analytic_line, ANALYTIC_COLUMNS)
from .command import (  # noqa: F401
    bench_command)
