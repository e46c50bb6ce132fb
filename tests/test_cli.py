import json
import os
import subprocess
import sys

import pytest


def run(*args, env=None):
    e = dict(os.environ, **(env or {}))
    return subprocess.run([sys.executable, "-m", "beamtracer", *args], capture_output=True, text=True, env=e)


def test_scenes_info_counts(scenes_dir):
    r = run("scenes", "info", str(scenes_dir / "cubes.json"))
    assert r.returncode == 0, r.stderr
    assert "polyhedra  2060" in r.stdout
    r = run("scenes", "info", "--json", str(scenes_dir / "town.json"))
    assert json.loads(r.stdout)["polyhedra"] == 1519


def _one_line_error(r):
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("beamtracer: error: "), r.stderr
    return lines[0]


def test_bad_scene_file_is_one_line(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{ nope")
    line = _one_line_error(run("scenes", "info", str(p)))
    assert str(p) in line and "malformed JSON" in line


def test_old_llvm_is_refused_with_one_line(tmp_path, scenes_dir):
    candidates = ["/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", "/usr/lib/x86_64-linux-gnu/libLLVM-14.so.1"]
    old = next((c for c in candidates if os.path.exists(c)), "/nonexistent/libLLVM.so")
    r = run("export-mitsuba", str(scenes_dir / "tiny_plane.json"), str(tmp_path / "t.xml"),
            env={"DRJIT_LIBLLVM_PATH": old})
    line = _one_line_error(r)
    assert "libLLVM >= 17" in line and "DRJIT_LIBLLVM_PATH" in line and "libllvm19" in line
    assert not (tmp_path / "t.xml").exists()


def test_export_mitsuba_writes_xml(tmp_path, scenes_dir):
    r = run("export-mitsuba", str(scenes_dir / "tiny_effects.json"), str(tmp_path / "t.xml"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "t.xml").exists() and (tmp_path / "t_meshes").is_dir()


def test_unknown_scene_name_for_generate(tmp_path):
    _one_line_error(run("scenes", "generate", "nosuch", "--dir", str(tmp_path)))


def test_reproduce_quick_smoke(tmp_path):
    # A tiny set (BEAMTRACER_TINY: one scene per figure, 32-48 pixels wide): the full
    # --quick run of every experiment takes a few minutes.
    names = ("scenes", "fig13", "image1", "report")
    r = run("reproduce", "--quick", *names, env={"BEAMTRACER_RESULTS": str(tmp_path), "BEAMTRACER_TINY": "1"})
    assert r.returncode == 0, r.stderr
    assert "done:" in r.stdout
    q = tmp_path / "quick"
    for n in names[:-1]:
        assert (q / n / "meta.json").exists(), n
    assert (q / "fig13" / "fig13.png").exists() and (q / "fig13" / "fig13.csv").exists()
    assert (q / "image1" / "image1_panel.png").exists()
    rows = json.loads((q / "image1" / "image1.json").read_text())
    assert [x["label"] for x in rows] == ["rt 1x1", "bt 1x1", "rt adaptive 8x8", "bt 8x8"]
    assert all(x["psnr"] > 15 for x in rows)
    report = (q / "REPORT.md").read_text()
    assert "## Figure 13" in report and "](fig13/fig13.png)" in report
    assert "Not run (`beamtracer reproduce fig14`)" in report
    # Rerun: everything is reused from disk (renders, references, timing points).
    r = run("reproduce", "--quick", "image1", env={"BEAMTRACER_RESULTS": str(tmp_path), "BEAMTRACER_TINY": "1"})
    assert r.returncode == 0, r.stderr
    assert all(x["cached"] for x in json.loads((q / "image1" / "image1.json").read_text()))


@pytest.mark.parametrize("args, words", [
    (("--grid", "10,x"), "--grid must be comma-separated integers"),
    (("--subdiv", "3"), "--subdiv: 3 is not one of"),
    (("--method", "bt,zz"), "--method must be"),
    (("--repeats", "0"), "--repeats must be >= 1"),
    (("--width", "0"), "--width must be positive"),
])
def test_sweep_bad_settings_are_one_line(scenes_dir, args, words):
    line = _one_line_error(run("sweep", str(scenes_dir / "tiny_boxes.json"), *args))
    assert words in line


def test_reproduce_unknown_experiment_is_one_line():
    assert "unknown experiment 'nosuch'" in _one_line_error(run("reproduce", "nosuch"))


def test_bad_texture_filter_is_one_line(scenes_dir, tmp_path):
    out = tmp_path / "never.exr"
    line = _one_line_error(run("render", str(scenes_dir / "tiny_plane.json"), "--method", "bt",
                               "--texture-filter", "box", "-o", str(out)))
    assert "--texture-filter must be one of pixel, corners" in line and not out.exists()


@pytest.mark.parametrize("method", ["rt", "bt"])
def test_bad_accel_is_one_line(method, scenes_dir, tmp_path):
    out = tmp_path / "never.exr"
    line = _one_line_error(run("render", str(scenes_dir / "tiny_plane.json"), "--method", method,
                               "--accel", "kdtree", "-o", str(out)))
    assert "--accel must be one of embree, grid, got 'kdtree'" in line and not out.exists()


def test_render_records_its_accelerator(scenes_dir, tmp_path):
    """``--accel`` reaches the renderer: the JSON names it, and both accelerators render the scene alike."""
    images = {}
    for kind in ("embree", "grid"):
        out = tmp_path / f"{kind}.exr"
        r = run("render", str(scenes_dir / "tiny_boxes.json"), "--method", "bt", "--accel", kind,
                "--width", "32", "--height", "32", "--no-progress", "-o", str(out))
        assert r.returncode == 0, r.stderr
        stats = json.loads(out.with_suffix(".json").read_text())
        assert stats["settings"]["accel"] == kind and stats["accel"]["kind"] == kind
        from beamtracer.film import read_exr
        images[kind] = read_exr(out)[0]
    assert abs(images["embree"] - images["grid"]).max() < 1e-6
