"""Points on a Dask cluster (experiments/cluster.py, DESIGN §8): a local cluster of two worker
processes (127.0.0.1 only) measures a small sweep with the serial sweep's error to the bit, resumes
from the same cache, reports a point that fails twice and goes on, and loses no point when a
worker is killed mid-sweep."""

import json
import math
import os
import signal
import time
import socket
import subprocess
import sys
import types

import pytest

from beamtracer.errors import BackendError, SettingsError
from experiments import cluster, harness, sweep
from experiments.commands import sweep as sweep_command
from experiments.figures import fig13

GRIDS, SUBDIVS = [4, 8], [1, 2]
#: The columns that must not depend on where a point ran.
ERROR_COLUMNS = ("psnr", "ciede2000", "rays_per_pixel", "traversals_per_pixel")


@pytest.fixture(scope="module")
def scene():
    return harness.load("tiny_boxes", 24)


@pytest.fixture(scope="module")
def gt(scene):
    """A stand-in ground truth (our ray tracer at 8×8): the error columns compare with it alike."""
    return types.SimpleNamespace(image=harness.render(scene, harness.spec("gt", "rt", grid=8, subdiv=8)).image)


@pytest.fixture(scope="module")
def local():
    with cluster.engine(workers=2, out=lambda line: None) as engine:
        yield engine


def _point_rows(rows):
    return {(r["grid"], r["subdiv"], r["method"]): r for r in rows}


class _NoPoints:
    """An engine that fails the test when it is handed a point (everything must come from the cache)."""

    name = "none"

    def results(self, tasks, progress):
        assert not tasks, [t.label for t in tasks]
        return iter(())


@pytest.mark.slow
def test_local_cluster_sweep_equals_serial_and_resumes_from_its_cache(scene, gt, local, tmp_path):
    assert isinstance(local, cluster.Cluster) and local.slots() == 2
    assert local.client.scheduler.address.startswith("tcp://127.0.0.1:")
    serial = sweep.measure(scene, GRIDS, SUBDIVS, gt=gt, repeats=1, progress=False)
    cache = harness.Cache(tmp_path / "points")
    away = sweep.measure(scene, GRIDS, SUBDIVS, gt=gt, repeats=1, cache=cache, progress=False, engine=local)
    assert [(r["grid"], r["subdiv"], r["method"]) for r in away] == [(r["grid"], r["subdiv"], r["method"])
                                                                     for r in serial]
    for r, s in zip(away, serial):
        for c in ERROR_COLUMNS:
            assert r[c] == s[c], (r["grid"], r["subdiv"], r["method"], c)
        assert r["host"] == s["host"] == socket.gethostname() and r["backend"] == s["backend"]
        assert r["worker"] in ("0", "1") and s["worker"] is None
        assert r["threads"] == max(1, os.cpu_count() // 2)
    # The same cache, serially: nothing to measure; one entry lost: only that point measured again.
    assert sweep.measure(scene, GRIDS, SUBDIVS, gt=gt, repeats=1, cache=cache, progress=False,
                         engine=_NoPoints()) == away
    lost = sorted(cache.folder.glob("*.json"))
    assert len(lost) == len(GRIDS) * len(SUBDIVS)
    lost[0].unlink()
    again = sweep.measure(scene, GRIDS, SUBDIVS, gt=gt, repeats=1, cache=cache, progress=False)
    assert sum(r["worker"] is None for r in again) == len(sweep.METHODS)
    assert [{c: r[c] for c in ERROR_COLUMNS} for r in again] == [{c: r[c] for c in ERROR_COLUMNS} for r in serial]


@pytest.mark.slow
def test_mitsuba_stock_direct_is_timed_in_the_point_nearest_70_on_its_worker(scene, local):
    """With ``mitsuba``, the point at the grid nearest 70 times stock ``direct`` (method ``direct``, no
    grid, no error columns) interleaved with bt and rt on one worker, so its ratios are per machine;
    the other points have no Mitsuba row."""
    rows = sweep.measure(scene, GRIDS, SUBDIVS, repeats=1, mitsuba=True, progress=False, engine=local)
    direct = [r for r in rows if r["method"] == "direct"]
    assert sorted(r["subdiv"] for r in direct) == SUBDIVS
    near = min(GRIDS, key=lambda g: abs(g - 70))
    for r in direct:
        assert r["grid"] is None and r["build_s"] is None and "psnr" not in r and r["time_s"] > 0
        same = [o for o in rows if o["grid"] == near and o["subdiv"] == r["subdiv"]]
        assert sorted(o["method"] for o in same) == sorted(sweep.METHODS)
        assert {o["worker"] for o in same} == {r["worker"]} and r["worker"] in ("0", "1")
        assert sweep.ratio(rows, scene.name, near, r["subdiv"], "bt", "direct") == same[
            [o["method"] for o in same].index("bt")]["time_s"] / r["time_s"]
    assert sweep.hosts(rows) == {socket.gethostname(): len(GRIDS) * len(SUBDIVS)}
    assert sweep.mitsuba_method(rows) == "direct"


def _tasks():
    return [cluster.Task("ok 1", dict, {"a": 1}), cluster.Task("bad", math.sqrt, {"x": 4.0}),
            cluster.Task("ok 2", dict, {"b": 2})]


@pytest.mark.parametrize("where", ["serial", "cluster"])
def test_a_point_that_fails_is_reported_and_the_others_go_on(where, local):
    engine = cluster.Serial() if where == "serial" else local
    bar = cluster.Progress(3, "test", enabled=False)
    out = {o.task.label: o for o in engine.results(_tasks(), bar)}
    assert out["ok 1"].value == {"a": 1} and out["ok 2"].value == {"b": 2}
    assert out["ok 1"].error is None and out["bad"].value is None
    assert out["bad"].error.startswith("TypeError:") and "keyword" in out["bad"].error


class _Points(cluster.Serial):
    """In this process, recording the grid of every point handed to it; points at ``fail`` grids fail."""

    def __init__(self, fail=()):
        self.fail, self.handed = fail, []

    def results(self, tasks, progress):
        for t in tasks:
            self.handed.append(t.kwargs["N"])
            if t.kwargs["N"] in self.fail:
                yield cluster.Outcome(t, error="RuntimeError: boom")
            else:
                yield from super().results([t], progress)


def test_a_partly_failed_sweep_writes_the_rest_and_resumes(scene, tmp_path):
    out = tmp_path / "sweep"
    failed = []
    rows = sweep.sweep(scene, [4, 8], [1], list(sweep.METHODS), 1, out, error=False, engine=_Points(fail=(8,)),
                       failed=failed)
    assert failed == [{"grid": 8, "subdiv": 1, "error": "RuntimeError: boom"}]
    assert {r["grid"] for r in rows} == {4} and (out / "sweep.csv").exists()
    assert json.loads((out / "meta.json").read_text())["settings"]["failed"] == failed
    engine = _Points(fail=(8,))
    with pytest.raises(sweep.PointsFailed, match="1 points failed.*boom"):
        sweep.sweep(scene, [4, 8], [1], list(sweep.METHODS), 1, out, error=False, engine=engine)
    assert engine.handed == [8]                                       # grid 4 came from the cache
    engine = _Points()
    rows = sweep.sweep(scene, [4, 8], [1], list(sweep.METHODS), 1, out, error=False, engine=engine)
    assert engine.handed == [8] and sorted({r["grid"] for r in rows}) == [4, 8]


def test_the_command_lists_failed_points_and_exits_1(scenes_dir, tmp_path, monkeypatch, capsys):
    import argparse
    import contextlib
    monkeypatch.setattr(cluster, "engine", lambda scheduler, workers: contextlib.nullcontext(_Points(fail=(4,))))
    args = argparse.Namespace(scene=str(scenes_dir / "tiny_boxes.json"), method="bt,rt", grid="4", subdiv="1",
                              width=16, repeats=1, no_error=True, no_analytic=False, mitsuba=False,
                              output=str(tmp_path / "out"),
                              force=False, scheduler=None, workers=None)
    assert sweep_command.run(args) == 1
    printed = capsys.readouterr()
    assert "wrote" not in printed.out
    err = [line for line in printed.err.splitlines() if line.startswith("beamtracer: ")]
    assert err[0] == "beamtracer: point grid 4 1x1 failed: RuntimeError: boom" and len(err) == 2
    assert err[-1].startswith("beamtracer: 1 points failed") and "rerun to retry them" in err[-1]
    assert not (tmp_path / "out" / "sweep.csv").exists()               # nothing measured, nothing written


class _Killer:
    """The cluster's engine, killing (SIGKILL) the process of a worker that holds a point, once,
    after the first point comes back: it waits (up to 5 s) for a worker to hold one, since on a
    quiet machine the next point may not have been handed out yet when a result arrives."""

    def __init__(self, inner):
        self.inner, self.name, self.killed = inner, inner.name, None

    def _busy(self, wait_s: float) -> list:
        deadline = time.monotonic() + wait_s
        while True:
            busy = [w for w, keys in self.inner.client.processing().items() if keys]
            if busy or time.monotonic() > deadline:
                return busy
            time.sleep(0.01)

    def results(self, tasks, progress):
        for o in self.inner.results(tasks, progress):
            if self.killed is None:
                busy = self._busy(5.0)
                if busy:
                    pid = self.inner.client.run(os.getpid, workers=busy[:1])[busy[0]]
                    os.kill(pid, signal.SIGKILL)
                    self.killed = (busy[0], pid)
            yield o


@pytest.mark.slow
def test_a_killed_worker_loses_no_point(scene, gt, local):
    grids, subdivs = [4, 8, 16], [1, 2]
    killer = _Killer(local)
    failed = []
    rows = sweep.measure(scene, grids, subdivs, gt=gt, repeats=1, progress=False, engine=killer, failed=failed)
    assert killer.killed is not None, "no worker held a point when the first came back"
    assert killer.killed[1] not in local.client.run(os.getpid).values()      # it is gone (the nanny restarts one)
    assert not failed
    assert sorted(_point_rows(rows)) == sorted((g, n, m) for g in grids for n in subdivs for m in sweep.METHODS)


def test_adopt_refuses_another_backend_or_source():
    from beamtracer import backend
    other = "cuda" if backend.NAME == "llvm" else "llvm"
    with pytest.raises(BackendError, match=f"BEAMTRACER_BACKEND={other}"):
        cluster.adopt(cluster.Environment(other, harness.source_hash()))
    with pytest.raises(SettingsError, match="another beamtracer/"):
        cluster.adopt(cluster.Environment(backend.NAME, "0" * 16))
    cluster.adopt(cluster.Environment(backend.NAME, harness.source_hash()))


def test_no_ratio_across_hosts():
    rows = [{"scene": "s", "method": m, "grid": g, "subdiv": 1, "time_s": t, "build_s": 0.1, "host": h,
             "backend": "llvm"}
            for m, g, t, h in (("bt", 70, 2.0, "a"), ("rt", 70, 1.0, "a"), ("bt", 10, 3.0, "b"), ("rt", 10, 1.5, "a"))]
    assert sweep.ratio(rows, "s", 70, 1) == 2.0
    assert sweep.ratio(rows, "s", 10, 1) is None                      # one point on two hosts
    assert sweep.time_ratio(rows[2], rows[1]) is None and sweep.time_ratio(rows[3], rows[1]) == 1.5
    assert sweep.hosts(rows) == {"a": 2, "b": 1}
    summary = fig13.summarise(rows, ["s"])["s"]                       # fastest bt on a, fastest rt on a
    assert summary["best_grid_bt"] == 70 and summary["bt_over_rt_best"] == 2.0
    rows[0]["host"] = "b"
    assert fig13.summarise(rows, ["s"])["s"]["bt_over_rt_best"] is None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, words", [
    (("--workers", "0"), "--workers must be >= 1, got 0"),
    (("--workers", "2", "--scheduler", "tcp://127.0.0.1:1"), "--scheduler and --workers: give one"),
    (("--scheduler", "tcp://127.0.0.1:{port}"), "cannot reach 127.0.0.1:{port}"),
    (("--scheduler", "nonsense"), "not an address like tcp://HOST:PORT"),
])
@pytest.mark.parametrize("command", ["sweep", "reproduce"])
def test_bad_cluster_arguments_are_one_line(command, args, words, scenes_dir, tmp_path):
    port = str(_free_port())
    args = [a.replace("{port}", port) for a in args]
    first = [str(scenes_dir / "tiny_boxes.json"), "--no-error", "-o", str(tmp_path / "out")] \
        if command == "sweep" else ["sweep", "--quick"]
    r = subprocess.run([sys.executable, "-m", "beamtracer", command, *first, *args], capture_output=True, text=True,
                       env=dict(os.environ, BEAMTRACER_RESULTS=str(tmp_path)), timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("beamtracer: error: ") and words.replace("{port}", port) in lines[0]
    assert not (tmp_path / "out").exists() and not (tmp_path / "quick").exists()
