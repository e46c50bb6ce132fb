"""The figure scripts' helpers: ratios, best grids, crops, and the report's templated sentences."""

import json

import numpy as np

from experiments import harness, sweep
from experiments.figures import fig13, fig14


def _rows():
    t = {("rt", 10): 4.0, ("rt", 70): 1.0, ("rt", 90): 1.5, ("bt", 10): 6.0, ("bt", 70): 1.8, ("bt", 90): 2.0}
    rows = [{"scene": "town", "method": m, "grid": g, "subdiv": 1, "time_s": v, "build_s": 0.1}
            for (m, g), v in t.items()]
    return rows + [{"scene": "town", "method": "mitsuba", "grid": None, "subdiv": 1, "time_s": 0.5, "build_s": None}]


def test_ratio_and_best_grid():
    rows = _rows()
    assert sweep.best_grid(rows, "town", "rt") == 70 and sweep.best_grid(rows, "town", "bt") == 70
    assert abs(sweep.ratio(rows, "town", 70, 1) - 1.8) < 1e-12
    assert abs(sweep.ratio(rows, "town", 10, 1) - 1.5) < 1e-12
    assert abs(sweep.ratio(rows, "town", 70, 1, "rt", "mitsuba") - 2.0) < 1e-12
    assert sweep.ratio(rows, "town", 70, 8) is None


def test_mitsuba_line_is_named_for_what_it_timed(tmp_path):
    """Stock ``direct`` rows (method ``direct``, no grid) count at every grid; results written
    before, whose Mitsuba line timed our reference integrator (method ``mitsuba``), say so."""
    rows = [r if r["method"] != "mitsuba" else {**r, "method": "direct"} for r in _rows()]
    assert sweep.mitsuba_method(rows) == "direct" and sweep.mitsuba_method(_rows()) == "mitsuba"
    assert abs(sweep.ratio(rows, "town", 90, 1, "bt", "direct") - 4.0) < 1e-12
    assert "no ambient term" in sweep.STYLE["direct"]["label"]
    assert sweep.STYLE["mitsuba"]["label"] == "reference integrator (ours, Python)"
    for mm, said in (("direct", "Mitsuba's stock `direct` (direct light only: no ambient term"),
                     ("mitsuba", "our reference integrator (ours, Python")):
        d = tmp_path / mm / "fig14"
        d.mkdir(parents=True)
        t = {"rt": {"8x8": 9.0}, "bt": {"8x8": 3.0}, mm: {"8x8": 6.0}}
        v = {"bt_over_rt": {"8x8": 1 / 3}, "mitsuba_method": mm, "time_s": t,
             "rays_per_pixel": {"rt": {"8x8": 64.0}, "bt": {"8x8": 7.0}}}
        (d / "summary.json").write_text(json.dumps({"paper": fig14.PAPER, "ours": {"town": v},
                                                    "settings": {"width": 1024, "grid": 70, "repeats": 3,
                                                                 "subdivs": [8]}}))
        text = "\n".join(harness.section(fig14.EXPERIMENT, tmp_path / mm))
        assert f"the beam tracer takes 0.50× the time of {said}" in text
        assert "| town | 8x8 | 9.000 | 3.000 | 6.000 | 0.50 |" in text


def test_crops_are_apart_and_inside():
    pts = [(0, 0, "a"), (2, 2, "b"), (60, 60, "c"), (63, 10, "d")]
    c = harness.crops_at(pts, (64, 64), 16, 3)
    assert [x[3] for x in c] == ["a", "c", "d"]          # b is within 16 px of a
    assert all(0 <= x0 <= 48 and 0 <= y0 <= 48 and s == 16 for x0, y0, s, _ in c)


def _fig13_summary(tmp_path, ratio, best):
    d = tmp_path / "fig13"
    d.mkdir(parents=True)
    v = {"best_grid_rt": best, "best_grid_bt": 70, "rt_best_s": 1.0, "bt_best_s": ratio, "bt_over_rt_best": ratio,
         "bt_over_rt_at_70": ratio, "mitsuba_s": 0.5, "rt_over_mitsuba_at_70": 2.0, "build_s_at_70": 0.1}
    (d / "summary.json").write_text(json.dumps({"paper": {"best_grid": 70, "bt_over_rt_at_best": [1.5, 2.0],
                                                          "width": 1024},
                                                "ours": {"town": v},
                                                "settings": {"width": 1024, "grids": [10, 70], "repeats": 3}}))


def test_report_sentences_follow_the_numbers(tmp_path):
    _fig13_summary(tmp_path / "a", 1.7, 70)
    text = "\n".join(harness.section(fig13.EXPERIMENT, tmp_path / "a"))
    assert "70³ for ray tracing and 70³ for beam tracing (as in the paper)" in text
    assert "bt/rt is 1.70, within the paper's 1.5–2.0, so, as in the paper" in text
    _fig13_summary(tmp_path / "b", 0.8, 30)
    text = "\n".join(harness.section(fig13.EXPERIMENT, tmp_path / "b"))
    assert "30³ for ray tracing" in text and "not as in the paper" in text
    assert "bt/rt is 0.80, below the paper's 1.5–2.0, so, unlike the paper" in text
    assert "Not run (`beamtracer reproduce fig14`)" in "\n".join(harness.section(fig14.EXPERIMENT, tmp_path / "b"))


def test_metrics_row_detection_from_seen_sets():
    img = np.full((16, 16, 3), 0.5, np.float32)

    class GT:
        image = img
        aovs = {"object_id": np.zeros((16, 16), np.int32)}
    r = harness.Result("t", img.copy(), seen_objects={1, 2, 5}, seen_blockers={2})
    seen = {"objects": {1: (0, 0), 2: (1, 1), 3: (2, 2)}, "blockers": {2: (0, 0), 3: (1, 1)}}
    m = harness.metrics_row(r, GT(), seen, small=[1, 2, 3])
    assert (m["objects_seen_by_both"], m["objects_seen_by_ref"], m["objects_missed"]) == (2, 3, [3])
    assert (m["shadows_seen_by_both"], m["shadows_seen_by_ref"]) == (1, 2)
    assert m["psnr"] == float("inf")


class _Cam:
    width, height = 8, 6


class _Scene:
    """What the cache reads of a scene: its name, content hash and resolution."""
    name, camera = "box", _Cam()

    def __init__(self, content: str = "c0"):
        self.content = content

    def content_hash(self) -> str:
        return self.content * 8


def test_cache_reuses_unless_forced_and_drops_stale_sources(tmp_path, monkeypatch):
    monkeypatch.setattr(harness.renders, "source_hash", lambda: "0" * 16)
    cache = harness.Cache(tmp_path)
    k = cache.key(_Scene(), "point", {"grid": 10})
    assert k.startswith("box_c0c0c0c0c0c0_8x6_point_") and k.endswith("_" + "0" * 16)
    assert cache.load(k) is None
    img = np.full((6, 8, 3), 0.25, np.float32)
    cache.store(k, {"rows": [1, 2]}, img, {"object": np.zeros((6, 8), np.float32)})
    assert cache.load(k) == {"rows": [1, 2]} and (tmp_path / f"{k}.exr").exists()
    assert harness.Cache(tmp_path, force=True).load(k) is None
    # Another scene content, settings or kind: another entry; the same ones: the same key.
    assert len({k, cache.key(_Scene("c1"), "point", {"grid": 10}), cache.key(_Scene(), "point", {"grid": 20}),
                cache.key(_Scene(), "bt", {"grid": 10})}) == 4
    assert cache.key(_Scene(), "point", {"grid": 10}) == k
    # An edit of the renderers: a new key, and storing it drops the entry of the older source.
    other = cache.key(_Scene(), "point", {"grid": 20})
    cache.store(other, {"rows": []})
    monkeypatch.setattr(harness.renders, "source_hash", lambda: "1" * 16)
    k2 = cache.key(_Scene(), "point", {"grid": 10})
    assert k2 != k and cache.load(k2) is None
    cache.store(k2, {"rows": [3]})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([f"{k2}.json", f"{other}.json"])


def test_cached_render_reuses_the_render(tmp_path, monkeypatch):
    calls = []

    def fake_render(scene, sp, grid=None, progress=False, cache=False, force=False):
        calls.append(sp["label"])
        return harness.Result(sp["label"], np.full((6, 8, 3), 0.5, np.float32), {"object": np.ones((6, 8), np.float32)},
                              {"render_s": 1.5}, {3, 1}, {2})
    monkeypatch.setattr(harness.renders, "render", fake_render)
    monkeypatch.setattr(harness.renders, "source_hash", lambda: "0" * 16)
    sp = harness.spec("bt 8x8", "bt", grid=70, subdiv=8)
    a = harness.cached_render(_Scene(), sp, harness.Cache(tmp_path))
    b = harness.cached_render(_Scene(), sp, harness.Cache(tmp_path))
    assert calls == ["bt 8x8"] and not a.cached and b.cached
    assert b.render_s == 1.5 and b.seen_objects == {1, 3} and b.seen_blockers == {2}
    assert np.array_equal(a.image, b.image) and np.array_equal(b.layers["object"], np.ones((6, 8)))
    harness.cached_render(_Scene(), harness.spec("bt 8x8", "bt", grid=70, subdiv=8, textures="unfiltered"),
                          harness.Cache(tmp_path))
    harness.cached_render(_Scene(), sp, harness.Cache(tmp_path, force=True))
    assert calls == ["bt 8x8"] * 3


def test_panel_has_an_error_row_of_flip_maps(tmp_path):
    """With the reference given, the panel gains a row (the FLIP maps of the other columns against
    it): one more image-row of height, and the row's maps differ where the columns' errors do."""
    import matplotlib.image as mpimg

    from experiments import harness
    rng = np.random.default_rng(0)
    g = (rng.random((32, 32, 3)) * 0.5).astype(np.float32)
    cols = [("gt", g), ("same", g.copy()), ("off", g + 0.2)]
    plain = mpimg.imread(harness.panel(tmp_path / "a.png", cols, [(2, 2, 8, "c")]))
    with_err = mpimg.imread(harness.panel(tmp_path / "b.png", cols, [(2, 2, 8, "c")], reference=g))
    assert with_err.shape[0] > plain.shape[0] * 1.3 and with_err.shape[1] == plain.shape[1]
    h, w = with_err.shape[:2]
    row = with_err[int(h * 0.36):int(h * 0.6)]                      # the error row's band
    same, off = row[:, w // 3 + 20:2 * w // 3 - 20], row[:, 2 * w // 3 + 20:w - 20]
    assert off[..., :3].mean() > same[..., :3].mean() + 0.02         # a brighter FLIP map where the error is


# ----------------------------------------------------------------------------
#  Errors against the analytic reference (DESIGN §7.1, §8)
# ----------------------------------------------------------------------------

class _Ref:
    """What the harness reads of a reference (:class:`reference.render.Reference`): image, id layers,
    standard error, statistics (a ground truth's and an analytic reference's)."""

    def __init__(self, image, exact_pixels=None, spp=128):
        h, w = image.shape[:2]
        self.image, self.se = image.astype(np.float32), np.zeros_like(image, np.float32)
        ids = np.zeros((h, w), np.int32)
        ids[:, w // 2:] = 1
        self.aovs, self.cached = {"object_id": ids, "face": ids.copy()}, True
        self.stats = {"settings": {"spp": spp}, "time": {"render_s": 0.5},
                      "standard_error": {"mean_rel": 1e-3, "mean": 1e-4},
                      "analytic": {"exact_pixels": h * w if exact_pixels is None else exact_pixels, "pixels": h * w,
                                   "sampled_pieces": 0 if exact_pixels is None else 3}}


def _ramp(h=16, w=16) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x / w, y / h, np.full((h, w), 0.3)], -1).astype(np.float32) * 0.8 + 0.05


def test_metrics_row_measures_every_error_against_the_analytic_image_too():
    """``metrics_row(..., analytic=)``: each error metric again against the analytic image, on the same
    edge pixels, beside the ones against the ground truth (unchanged), and the exact pixels' share."""
    from experiments import metrics
    img = _ramp()
    gt = _Ref(img)
    r = harness.Result("t", img.copy())
    plain = harness.metrics_row(r, gt)
    assert plain["psnr"] == float("inf") and plain["rmse"] == 0.0
    assert not any(k.endswith(harness.VS_ANALYTIC) for k in plain)
    rows = {}
    for shift in (0.01, 0.04):
        a = _Ref(img + shift, exact_pixels=200)
        m = harness.metrics_row(r, gt, analytic=a)
        assert {k: m[k] for k in plain} == plain                          # the ground truth's columns stay
        assert {k + harness.VS_ANALYTIC for k in harness.ERROR_METRICS} <= set(m)
        assert m["psnr" + harness.VS_ANALYTIC] == metrics.psnr(img, a.image)
        assert abs(m["rmse" + harness.VS_ANALYTIC] - shift) < 1e-6
        assert abs(m["rmse_edges" + harness.VS_ANALYTIC] - shift) < 1e-6
        assert m["analytic_exact_share"] == 200 / 256
        rows[shift] = m
    assert rows[0.04]["psnr" + harness.VS_ANALYTIC] < rows[0.01]["psnr" + harness.VS_ANALYTIC] < 60
    rec = harness.analytic_record(None, _Ref(img + 0.02, exact_pixels=128), gt)
    assert rec["covered"] and rec["exact_share"] == 0.5 and abs(rec["rmse" + harness.VS_ANALYTIC] - 0.02) < 1e-6


def test_run_images_reports_against_the_analytic_reference(tmp_path, monkeypatch):
    """An image experiment's rows carry the errors against what ``analytic_truth`` returns (moved by
    a shift, they move; against the ground truth they do not), its record the ground truth's own,
    and the report shows both; without it (not covered) the rows have no such column."""
    from beamtracer import paths
    from experiments import metrics
    from experiments.harness import panels
    monkeypatch.setenv("BEAMTRACER_TINY", "1")
    monkeypatch.setattr(paths, "result_dir", lambda name, quick=False: (tmp_path / name).mkdir(exist_ok=True)
                        or tmp_path / name)
    sp = harness.spec("rt 1x1", "rt", grid=4, subdiv=1)
    first = harness.render(harness.load("tiny_boxes", 48), sp)
    monkeypatch.setattr(panels, "ground_truth", lambda s, quick, force=False: _Ref(first.image + 0.01))
    out = {}
    for shift in (0.0, 0.03, None):
        analytic = None if shift is None else _Ref(first.image + shift, exact_pixels=2000)
        monkeypatch.setattr(panels, "analytic_truth", lambda s, quick, force=False, a=analytic: a)
        out[shift] = harness.run_images("fig_test", "tiny_boxes", [sp], True, False, detection=False)
    r0, r3 = out[0.0]["rows"][0], out[0.03]["rows"][0]
    assert r0["psnr"] == r3["psnr"] and r0["psnr" + harness.VS_ANALYTIC] == float("inf")
    assert abs(r3["psnr" + harness.VS_ANALYTIC] - metrics.psnr(first.image, first.image + 0.03)) < 1e-4
    assert abs(out[0.03]["analytic"]["rmse" + harness.VS_ANALYTIC] - 0.02) < 1e-5   # the ground truth's own
    assert out[0.03]["analytic"]["exact_share"] == 2000 / 48 ** 2
    assert (tmp_path / "fig_test" / "analytic_reference.png").exists()
    assert "psnr" + harness.VS_ANALYTIC not in out[None]["rows"][0] and out[None]["analytic"]["covered"] is False
    assert "psnr" + harness.VS_ANALYTIC not in (tmp_path / "fig_test" / "fig_test.csv").read_text()


def test_image_report_shows_the_analytic_columns_when_there(tmp_path):
    """The section's table has the columns against the analytic reference and the ground truth's own
    row where the results have them; older results (no ``analytic`` record) get a line saying so."""
    from experiments.figures import image3
    va = harness.VS_ANALYTIC
    rows = [{"label": sp["label"], "render_s": 1.0, "rays_per_pixel": 4.0, "psnr": 50.0 + k, "ssim": 0.99,
             "ciede2000": 0.2, "flip": 0.01, "relmse": 1e-4, "psnr_edges": 45.0, "psnr" + va: 55.0 + k,
             "psnr_edges" + va: 48.0, "ciede2000" + va: 0.1, "rmse" + va: 1e-3} for k, sp in enumerate(image3.SPECS)]
    analytic = {"covered": True, "render_s": 2.0, "exact_share": 1.0, "psnr" + va: 51.5,
                "psnr_edges" + va: 49.0, "ciede2000" + va: 0.15, "rmse" + va: 2.5e-3}
    for name, s in (("new", {"analytic": analytic}), ("old", {})):
        d = tmp_path / name / image3.NAME
        d.mkdir(parents=True)
        old_rows = rows if s else [{k: v for k, v in r.items() if not k.endswith(va)} for r in rows]
        (d / "summary.json").write_text(json.dumps({"rows": old_rows, "ground_truth": {"spp": 128, "mean_rel_se": 1e-3},
                                                    "settings": {"scene": "town", "width": 128, "height": 128},
                                                    **s}))
    new = "\n".join(harness.section(image3.EXPERIMENT, tmp_path / "new"))
    assert "| PSNR vs analytic | PSNR edges vs analytic | ΔE00 vs analytic | RMSE vs analytic |" in new
    assert "| bt 8x8 | 1.00 | 4.00 | 50.00 |" in new and "| 55.00 | 48.00 | 0.100 | 1.00e-03 |" in new
    assert "| ground truth (128 spp) | – | – | – | – | – | – | – | – | 51.50 | 49.00 | 0.150 | 2.50e-03 |" in new
    assert "The ground truth itself is at 51.50 dB PSNR against it (RMSE 2.50e-03)" in new
    assert "Within 3 dB of that, the PSNR against the ground truth of bt 8x8, rt 8x8 measures" in new
    assert "Against the analytic reference: 55.00 dB against 56.00 dB (worse)." in new
    old = "\n".join(harness.section(image3.EXPERIMENT, tmp_path / "old"))
    assert "vs analytic" not in old and "written before the figures read it" in old and "Missing row" not in old


def test_analytic_truth_covers_what_the_analytic_reference_renders(monkeypatch, load_scene):
    """Every catalog scene is covered (its materials, textures and lights are all of the kinds the
    analytic reference takes); a light of another kind is not, and then no reference is asked for.
    Where covered, it is ``reference.render``'s analytic mode at the scene's resolution."""
    import dataclasses

    from reference import render as ref
    for name in ("room", "room_soft", "pillars", "checker_grazing", "cornell_box", "town", "tiny_effects"):
        s = load_scene(name)
        small = s.with_resolution(256, 256) if any(li.type == "sphere" for li in s.lights) else s
        assert harness.analytic_covers(small) is None, name
    # A sphere light's penumbrae above 256²: covered only where the reference is cached.
    big = load_scene("pillars").with_resolution(1024, 1024)
    monkeypatch.setattr(ref, "is_cached", lambda path: False)
    assert "--mode analytic --width 1024" in harness.analytic_covers(big)
    monkeypatch.setattr(ref, "is_cached", lambda path: True)
    assert harness.analytic_covers(big) is None
    asked = []
    monkeypatch.setattr(ref, "render", lambda scene, request, **kw: asked.append((scene, request)) or _Ref(_ramp()))
    s = load_scene("tiny_boxes").with_resolution(24, 16)
    assert harness.analytic_truth(s, quick=True) is not None
    assert asked[0][1].mode == "analytic" and asked[0][0].camera.width == 24
    odd = dataclasses.replace(s, lights=(dataclasses.replace(s.lights[0], type="spot"),))
    assert "does not render light 'spot'" in harness.analytic_covers(odd)
    assert harness.analytic_truth(odd, quick=True) is None and len(asked) == 1
    assert harness.analytic_record(odd, None) == {"covered": False, "why": harness.analytic_covers(odd)}


def test_sweep_rows_carry_errors_against_the_analytic_image():
    img = _ramp()
    e = sweep.errors(img, img, img + 0.02)
    assert e["psnr"] == float("inf") and e["rmse"] == 0.0
    assert abs(e["rmse" + harness.VS_ANALYTIC] - 0.02) < 1e-6 and e["psnr" + harness.VS_ANALYTIC] < 45
    assert sweep.errors(img, img).keys() == {"psnr", "ciede2000", "rmse"}
    rows = [{"scene": "room", "method": m, "grid": 70, "subdiv": 8, "time_s": 1.0, "psnr": 40.0,
             "psnr" + harness.VS_ANALYTIC: v} for m, v in (("bt", 44.0), ("rt", 46.5))]
    assert sweep.best_psnr_sentence(rows, "psnr" + harness.VS_ANALYTIC) == (
        "At 8×8 the best PSNR against the analytic reference is 44.00 dB for bt and 46.50 dB for rt: the beam "
        "tracer's PSNR is 2.5 dB below the ray tracer's at the same limit.")
    assert sweep.best_psnr_sentence([{k: v for k, v in r.items() if k != "psnr"} for r in rows]) == ""
