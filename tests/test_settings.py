"""Settings check themselves, once, wherever a render starts (DESIGN §10): made with a bad value
they refuse at once; at an image they cannot render (samples, corner records) every path that
renders (the command line, an experiment's spec, a sweep's point) refuses with the same line."""

import pytest

from beamtracer import bt, cli, limits, raytracer
from beamtracer.errors import SettingsError


@pytest.mark.parametrize("cls", [raytracer.RTSettings, bt.BTSettings])
def test_settings_refuse_a_bad_value_when_made(cls):
    with pytest.raises(SettingsError, match="--subdiv must be 1, 2, 4, 8 or 16, got 3"):
        cls(subdiv=3)
    with pytest.raises(SettingsError, match="--max-depth"):
        cls(max_depth=0)
    assert cls(subdiv=16).subdiv == 16


def test_subdivisions_are_one_constant():
    assert limits.SUBDIVS == (1, 2, 4, 8, 16)
    help_text = cli._parser()._subparsers._group_actions[0].choices["render"].format_help()
    assert "1, 2, 4, 8, 16" in " ".join(help_text.split())


def test_light_samples_limit_is_the_settings_own():
    with pytest.raises(SettingsError, match="--light-samples 65 is more than the limit"):
        raytracer.RTSettings(light_samples=limits.MAX_LIGHT_SAMPLES + 1)


def _over_limit(monkeypatch):
    """A corner-record limit that the chunk of a 64² image at 8×8 exceeds (65² records: a corner
    every pixel, :meth:`beamtracer.bt.BTSettings.lattice_step`)."""
    monkeypatch.setattr(limits, "MAX_CORNER_RECORDS", 4000)
    return r"chunks of 64x64 pixels need 4,225 corner records, more than the limit of 4,000"


def test_command_line_refuses_an_over_limit_lattice(monkeypatch, tmp_path, capsys):
    msg = _over_limit(monkeypatch)
    out = tmp_path / "x.exr"
    assert cli.main(["render", "tiny_plane", "--method", "bt", "--subdiv", "8", "--width", "64",
                     "--no-progress", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "beamtracer: error: --tile 16 with --subdiv 8 at 64x64: " + msg
    assert not out.exists()


def test_harness_and_sweep_renders_refuse_an_over_limit_lattice(monkeypatch, load_scene):
    from experiments import harness, sweep
    msg = _over_limit(monkeypatch)
    s = load_scene("tiny_plane").with_width(64)
    with pytest.raises(SettingsError, match=msg):
        harness.render(s, harness.spec("bt 8x8", "bt", subdiv=8))
    with pytest.raises(SettingsError, match=msg):
        sweep.point(s, 10, 8, methods=("bt",), repeats=1)
