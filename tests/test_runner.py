"""``beamtracer reproduce``'s whole-run view: the plan up front, a summary at the end (DESIGN §8)."""

import json
import os
import subprocess
import sys

import pytest


def _reproduce(tmp_path, *names):
    env = {**os.environ, "BEAMTRACER_RESULTS": str(tmp_path), "BEAMTRACER_TINY": "1"}
    r = subprocess.run([sys.executable, "-m", "beamtracer", "reproduce", "--quick", *names], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.mark.slow
def test_plan_estimates_and_summary(tmp_path):
    first = _reproduce(tmp_path, "scenes", "subdivision", "report")
    assert "3 experiments, no estimate yet" in first
    assert "subdivision        new" in first
    assert "| subdivision |" in first and "yardstick: cubes 256²" in first
    times = json.loads((tmp_path / "reproduce_times.json").read_text())
    assert set(times["quick"]) == {"scenes", "subdivision", "report"} and times["yardstick_s"] > 0
    # The second run knows how long each took, finds the results on disk and reuses the renders.
    second = _reproduce(tmp_path, "scenes", "subdivision", "report")
    assert "3 experiments, estimated" in second
    assert "subdivision        on disk" in second
    row = next(line for line in second.splitlines() if line.startswith("| subdivision |"))
    computed, reused = (int(x) for x in row.strip("| ").split(" | ")[3:5])
    assert computed == 0 and reused > 0
