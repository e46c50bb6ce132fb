"""The figure scripts' helpers: ratios, best grids, crops, and the report's templated sentences."""

import json

import numpy as np

from experiments import figures, report, sweep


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


def test_crops_are_apart_and_inside():
    pts = [(0, 0, "a"), (2, 2, "b"), (60, 60, "c"), (63, 10, "d")]
    c = figures.crops_at(pts, (64, 64), 16, 3)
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
    text = "\n".join(report.fig13(tmp_path / "a"))
    assert "70³ for ray tracing and 70³ for beam tracing (as in the paper)" in text
    assert "bt/rt is 1.70, within the paper's 1.5–2.0, so, as in the paper" in text
    _fig13_summary(tmp_path / "b", 0.8, 30)
    text = "\n".join(report.fig13(tmp_path / "b"))
    assert "30³ for ray tracing" in text and "not as in the paper" in text
    assert "bt/rt is 0.80, below the paper's 1.5–2.0, so, unlike the paper" in text
    assert "Not run" in "\n".join(report.fig14(tmp_path / "b"))


def test_metrics_row_detection_from_seen_sets():
    img = np.full((16, 16, 3), 0.5, np.float32)

    class GT:
        image = img
        aovs = {"object_id": np.zeros((16, 16), np.int32)}
    r = figures.Result("t", img.copy(), seen_objects={1, 2, 5}, seen_blockers={2})
    seen = {"objects": {1: (0, 0), 2: (1, 1), 3: (2, 2)}, "blockers": {2: (0, 0), 3: (1, 1)}}
    m = figures.metrics_row(r, GT(), seen, small=[1, 2, 3])
    assert (m["objects_seen_by_both"], m["objects_seen_by_ref"], m["objects_missed"]) == (2, 3, [3])
    assert (m["shadows_seen_by_both"], m["shadows_seen_by_ref"]) == (1, 2)
    assert m["psnr"] == float("inf")
