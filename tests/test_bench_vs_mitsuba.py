"""The benchmark against Mitsuba (experiments/bench/vs_mitsuba.py): the equal-error time on
synthetic curves with a known answer, its scenes and where its results go."""

import dataclasses
import json
import math

import numpy as np
import pytest

from experiments.bench import vs_mitsuba as bench
from experiments import harness, runner


def _power_law(spp, c=0.01, k=0.5, slope=0.5):
    """A Monte Carlo curve: time c·spp, error k/spp^slope (a straight line in log-log)."""
    return [(c * n, k / n ** slope) for n in spp]


@pytest.mark.parametrize("n", [4, 8, 32, 100, 256])
def test_equal_error_is_exact_on_a_power_law(n):
    """Between the points (and at them) the log-log interpolation is exact on a power law."""
    pts = _power_law(bench.STRATIFIED_SPP)
    e = bench.equal_error_time(pts, 0.5 / n ** 0.5)
    assert e["extrapolated"] is False and math.isclose(e["time_s"], 0.01 * n, rel_tol=1e-12)


@pytest.mark.parametrize("n", [1, 1024])
def test_equal_error_extrapolates_from_the_end_segments(n):
    """Below the curve's lowest error, from its last segment; above its highest, from its first;
    both flagged (exact on a power law)."""
    e = bench.equal_error_time(_power_law(bench.STRATIFIED_SPP), 0.5 / n ** 0.5)
    assert e["extrapolated"] is True and math.isclose(e["time_s"], 0.01 * n, rel_tol=1e-12)


def test_equal_error_takes_the_first_bracketing_segment_and_interpolates_in_logs():
    """A non-monotone curve (noise): the first segment in spp order that brackets the error; and
    the interpolation is geometric, not linear in time or error."""
    pts = [(1.0, 1.0), (2.0, 0.25), (4.0, 0.5), (8.0, 0.1)]
    e = bench.equal_error_time(pts, 0.5)                     # on 1→2 (first), also on 2→4 and 4→8
    assert not e["extrapolated"] and math.isclose(e["time_s"], 2.0 ** 0.5, rel_tol=1e-12)
    # Between (1, 1) and (4, 1/16): error 1/4 sits half-way in logs, at time 2 (linear would say 3.4).
    assert math.isclose(bench.equal_error_time([(1.0, 1.0), (4.0, 1 / 16)], 0.25)["time_s"], 2.0, rel_tol=1e-12)


def test_equal_error_gives_no_time_where_the_curve_does_not_fall():
    """An end segment whose error does not fall with time cannot be extrapolated; an exact image
    (error 0) has no time on the curve."""
    assert bench.equal_error_time([(1.0, 0.5), (2.0, 0.5)], 0.1) == {"time_s": None, "extrapolated": True}
    assert bench.equal_error_time([(1.0, 0.2), (2.0, 0.5)], 0.1)["time_s"] is None
    assert bench.equal_error_time(_power_law((4, 16)), 0.0)["time_s"] is None
    with pytest.raises(ValueError):
        bench.equal_error_time([(1.0, 0.5)], 0.1)


def test_mse_from_psnr_inverts_the_metric():
    from experiments import metrics
    a = np.full((8, 8, 3), 0.5, np.float32)
    b = a.copy()
    b[0, 0] = 0.8
    p = metrics.psnr(b, a)
    from beamtracer.film import linear_to_srgb
    srgb = lambda x: np.clip(linear_to_srgb(x.astype(np.float64)), 0, 1)  # noqa: E731
    assert math.isclose(bench.mse_from_psnr(p), float(np.mean((srgb(b) - srgb(a)) ** 2)), rel_tol=1e-6)


def _summary(bt8_s, m8_s, bt8_mse, curve):
    """Rows of one scene with known times and errors, for :func:`bench_vs_mitsuba.summarise`."""
    rows = []
    for m in ("rt", "bt"):
        for n in bench.SUBDIVS:
            t = bt8_s if (m, n) == ("bt", 8) else 1.0 + n
            e = bt8_mse if (m, n) == ("bt", 8) else 1e-3
            rows.append({"scene": "cubes", "label": bench.ours_label(m, n, "grid"), "renderer": m, "accel": "grid",
                         "subdiv": n, "spp": n * n, "sampler": "regular", "time_s": t, "mse": e,
                         "psnr": -10 * math.log10(e), "ciede2000": 10 * e})
    for (t, e), k in zip(curve, bench.STRATIFIED_SPP):
        rows.append({"scene": "cubes", "label": bench.mitsuba_label("stratified", k), "renderer": "mitsuba",
                     "accel": "embree (Mitsuba)", "subdiv": None, "spp": k, "sampler": "stratified", "time_s": t,
                     "mse": e, "psnr": -10 * math.log10(e), "ciede2000": 10 * e})
    rows.append({"scene": "cubes", "label": bench.mitsuba_label("regular", 64), "renderer": "mitsuba",
                 "accel": "embree (Mitsuba)", "subdiv": None, "spp": 64, "sampler": "regular", "time_s": m8_s,
                 "mse": 2e-4, "psnr": -10 * math.log10(2e-4), "ciede2000": 2e-3})
    return rows


def test_summary_ratios_follow_the_numbers():
    curve = _power_law(bench.STRATIFIED_SPP, c=0.1, k=0.01, slope=1.0)     # MSE ∝ 1/spp
    rows = _summary(bt8_s=1.6, m8_s=8.0, bt8_mse=0.01 / 32, curve=curve)    # Mitsuba needs 32 spp: 3.2 s
    x = bench.summarise(rows, [])["cubes"]["accels"]["grid"]
    assert math.isclose(x["bt8_over_mitsuba8"], 0.2) and x["error_no_higher"] is False   # 3.1e-4 > 2e-4
    assert math.isclose(x["equal_error"]["mse"]["time_s"], 3.2) and math.isclose(x["equal_error"]["mse"]["ratio"], 0.5)
    assert math.isclose(x["bt8_over_rt8"], 1.6 / 9.0) and math.isclose(x["bt1_over_rt1"], 1.0)


def test_report_states_a_reduced_run_and_the_targets(tmp_path):
    rows = _summary(1.6, 8.0, 0.01 / 32, _power_law(bench.STRATIFIED_SPP, c=0.1, k=0.01, slope=1.0))
    fresh = [{"scene": "cubes", "width": 64, "height": 64, "method": "bt", "subdiv": 8, "accel": "grid",
              "wall_s": 9.0, "render_s": 1.2, "build_s": 0.1, "warm_render_s": 0.5, "fresh_minus_warm_s": 0.7}]
    d = tmp_path / f"{bench.NAME}_64px"
    d.mkdir()
    st = {"scenes": ["cubes"], "width": 64, "repeats": 1, "grid": 70, "full_benchmark": False}
    (d / "summary.json").write_text(json.dumps({"ours": bench.summarise(rows, fresh), "settings": st, "rows": rows,
                                                "fresh": fresh}))
    text = "\n".join(harness.section(bench.EXPERIMENT, tmp_path))
    assert "**A reduced run (64², 1 repeat(s), scenes cubes)" in text
    assert "bt 8×8 takes 0.20× the time of Mitsuba's regular 8×8, but at a higher error than Mitsuba's: it meets" in text
    assert "bt takes 0.50× that (meets the target of 0.5)" in text
    assert "at most 0.70 s more render time than a warm one (cubes, bt 8x8): it misses the target of 0.5 s" in text
    assert f"]({bench.NAME}_64px/{bench.NAME}.png)" in text
    assert "Not run (`python -m experiments.bench.vs_mitsuba`" in "\n".join(harness.section(bench.EXPERIMENT,
                                                                                           tmp_path / "none"))


def test_results_of_a_reduced_run_are_named_by_their_size(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "result_dir", lambda name, quick=False: tmp_path / ("quick" if quick else "") / name)
    full = (bench.WIDTH, bench.REPEATS, bench.SCENES)
    assert bench.out_dir(False, *full).name == bench.NAME
    assert bench.out_dir(False, 128, bench.REPEATS, bench.SCENES).name == f"{bench.NAME}_128px"
    assert bench.out_dir(False, 128, 1, ("cubes",)).name == f"{bench.NAME}_128px_r1_cubes"
    assert bench.out_dir(True, *full).parent.name == "quick"


def test_scenes_are_checked_and_the_crowd_is_seeded():
    assert bench.check_scene("cubes") is None and bench.check_scene("crowd_20000") is None
    assert "unknown scene 'nope'" in bench.check_scene("nope") and bench.check_scene("crowd_0") is not None
    a, b = bench.lattice_of_cubes(30, 7, 32), bench.lattice_of_cubes(30, 7, 32)
    assert a.name == "crowd_30" and len(a.objects) == 31 and a.content_hash() == b.content_hash()
    assert bench.lattice_of_cubes(30, 8, 32).content_hash() != a.content_hash()
    from beamtracer import scene as scene_mod
    scene_mod.validate_placement(a)                                # no two cubes overlap


def test_accelerators_follow_the_settings(monkeypatch):
    assert bench.accels("rt") == (("embree", "grid") if "accel" in harness.settings_fields("rt") else (None,))
    monkeypatch.setattr(harness, "settings_fields", lambda m: {"grid", "subdiv", "accel"})
    specs = bench.ours_specs()
    assert {sp["settings"]["accel"] for sp in specs} == {"embree", "grid"} and len(specs) == 16
    monkeypatch.setattr(harness, "settings_fields", lambda m: {"grid", "subdiv"})
    specs = bench.ours_specs()
    assert len(specs) == 8 and all("accel" not in sp["settings"] for sp in specs)
    assert specs[-1]["label"] == "bt 8x8, grid"


def test_benchmark_is_registered_but_not_run_by_default(monkeypatch, tmp_path):
    """``beamtracer reproduce`` without names leaves the benchmark out; named, it runs."""
    monkeypatch.setattr(runner, "yardstick", lambda: 0.0)                          # no render, and
    monkeypatch.setattr(runner, "_times_file", lambda: tmp_path / "times.json")    # nothing in results/
    ran = []
    real = {n: runner.experiment(n) for n in runner.EXPERIMENTS}
    monkeypatch.setattr(runner, "experiment", lambda n: dataclasses.replace(
        real[n], run=lambda quick=False, force=False, n=n: ran.append(n)))
    runner.run()
    assert "bench_vs_mitsuba" not in ran and ran[-3:] == ["report", "report_html", "times"] and "fig14" in ran
    assert real["bench_vs_mitsuba"].report is not None             # its REPORT.md section all the same
    ran.clear()
    runner.run(["bench_vs_mitsuba"])
    assert ran == ["bench_vs_mitsuba"]


def test_command_line_refuses_an_unknown_scene(capsys):
    got = {}
    harness.bench_command(lambda **kw: got.update(kw), bench.__doc__, ["--scenes", "town", "crowd_50", "--width", "32"],
                          scenes=bench.check_scene)
    assert got == {"quick": False, "width": 32, "repeats": None, "scenes": ("town", "crowd_50")}
    with pytest.raises(SystemExit) as e:
        harness.bench_command(lambda **kw: None, bench.__doc__, ["--scenes", "nope"], scenes=bench.check_scene)
    assert e.value.code == 2 and "--scenes: unknown scene 'nope'" in capsys.readouterr().err


def test_errors_against_the_analytic_reference_are_summarised_and_reported(tmp_path):
    """Rows with errors against the analytic reference (``*_vs_analytic``) give bt 8×8 and Mitsuba 8×8
    against it and the equal-error time against it; the report shows their columns and the ground
    truth's own PSNR against it; a crowd is said to be left out, and results without them say so."""
    va = harness.VS_ANALYTIC
    rows = _summary(bt8_s=1.6, m8_s=8.0, bt8_mse=0.01 / 32, curve=_power_law(bench.STRATIFIED_SPP, c=0.1, k=0.01,
                                                                               slope=1.0))
    for r in rows:       # against the analytic reference every MSE is half as large: the same equal-error time
        r.update({"mse" + va: r["mse"] / 2, "psnr" + va: -10 * math.log10(r["mse"] / 2), "ciede2000" + va: 0.5})
    x = bench.summarise(rows, [])["cubes"]["accels"]["grid"]
    assert math.isclose(x["equal_error" + va]["mse"]["ratio"], 0.5) and x["mitsuba8_psnr" + va] > x["mitsuba8_psnr"]
    assert "bt8_psnr" + va not in bench.summarise(_summary(1.6, 8.0, 0.01 / 32, _power_law(
        bench.STRATIFIED_SPP, c=0.1, k=0.01, slope=1.0)), [])["cubes"]["accels"]["grid"]
    d = tmp_path / f"{bench.NAME}_64px"
    d.mkdir()
    st = {"scenes": ["cubes"], "width": 64, "repeats": 1, "grid": 70, "full_benchmark": False}
    analytic = {"cubes": {"covered": True, "exact_share": 1.0, "psnr" + va: 61.25},
                "crowd_20000": {"covered": False, "why": bench.CROWD_ANALYTIC}}
    (d / "summary.json").write_text(json.dumps({"ours": bench.summarise(rows, []), "settings": st, "rows": rows,
                                                "fresh": [], "analytic": analytic}))
    text = "\n".join(harness.section(bench.EXPERIMENT, tmp_path))
    assert "| PSNR [dB] | ΔE00 | PSNR vs analytic [dB] | ΔE00 vs analytic |" in text
    assert "`cubes`: the ground truth at 61.25 dB against it" in text and "`crowd_20000`: none (not computed" in text
    assert "Against the analytic reference on `cubes` (grid) bt 8×8 is at" in text
    assert "at equal error bt takes 0.50× Mitsuba stratified's time" in text
    (d / "summary.json").write_text(json.dumps({"ours": bench.summarise(rows, []), "settings": st, "rows": [
        {k: v for k, v in r.items() if not k.endswith(va)} for r in rows], "fresh": []}))
    text = "\n".join(harness.section(bench.EXPERIMENT, tmp_path))
    assert "vs analytic" not in text and "No errors against the analytic reference in these results" in text


def _run(root, name: str, scenes: list[str], width: int, rows: list[dict]) -> None:
    d = root / name
    d.mkdir()
    st = {"scenes": scenes, "width": width, "repeats": 3, "grid": 70, "full_benchmark": False}
    (d / "summary.json").write_text(json.dumps({"ours": bench.summarise(rows, []), "settings": st, "rows": rows,
                                                "fresh": []}))


def test_sphere_light_runs_are_reported_apart_with_their_target(tmp_path):
    """Images 2 and 4 (issue item: bt 8×8 at most 0.1× stock direct's time at equal error): a run of
    the sphere-light scenes is reported in a block of its own, and never taken for the point-light
    run even where it is wider."""
    curve = _power_law(bench.STRATIFIED_SPP, c=0.1, k=0.01, slope=1.0)
    point = _summary(1.6, 8.0, 0.01 / 32, curve)
    sphere = [dict(r, scene="pillars") for r in _summary(0.32, 8.0, 0.01 / 32, curve)]   # Mitsuba needs 3.2 s
    _run(tmp_path, f"{bench.NAME}_256px_cubes", ["cubes"], 256, point)
    text = "\n".join(harness.section(bench.EXPERIMENT, tmp_path))
    assert f"Not run (`{bench.SPHERE_COMMAND}`)" in text
    _run(tmp_path, f"{bench.NAME}_512px_pillars", ["pillars"], 512, sphere)
    text = "\n".join(harness.section(bench.EXPERIMENT, tmp_path))
    assert "**A reduced run (256², 3 repeat(s), scenes cubes)" in text      # the point-light run, not the wider one
    assert "| pillars | grid | 0.320 |" in text and "0.10 (≤ 0.1)" in text
    assert "bt takes 0.10× that (meets the target of 0.1)" in text
    assert bench.results_folder(tmp_path)[0].name == f"{bench.NAME}_256px_cubes"
