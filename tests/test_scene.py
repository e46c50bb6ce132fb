import copy
import json
import math

import numpy as np
import pytest

from hypothesis import given, settings, strategies as st

from beamtracer import catalog, scene
from beamtracer.errors import SceneError

ALL = list(catalog.GENERATORS)


@pytest.mark.parametrize("name", ALL)
def test_json_round_trip(name, scenes_dir, tmp_path):
    s = scene.load(scenes_dir / f"{name}.json")
    scene.save(s, tmp_path / "a.json")
    s2 = scene.load(tmp_path / "a.json")
    assert s2.to_json_text() == s.to_json_text() == (scenes_dir / f"{name}.json").read_text()
    assert s2.content_hash() == s.content_hash()
    for a, b in zip(s.objects, s2.objects):
        np.testing.assert_array_equal(a.polyhedron.planes, b.polyhedron.planes)


def _base():
    return json.loads((catalog_path := None) or scene.dumps(catalog.tiny_boxes()))


def _write(tmp_path, data, raw=None):
    p = tmp_path / "bad.json"
    p.write_text(raw if raw is not None else json.dumps(data))
    return p


def _expect(tmp_path, data, field, match, raw=None):
    p = _write(tmp_path, data, raw)
    with pytest.raises(SceneError) as e:
        scene.load(p)
    msg = str(e.value)
    assert msg.startswith(str(p)), msg
    assert e.value.field.startswith(field), msg
    assert match in msg, msg
    return msg


def test_malformed_json(tmp_path):
    _expect(tmp_path, None, "line 1 column", "malformed JSON", raw='{"format": "beamtracer-scene",')


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        scene.load(tmp_path / "nope.json")


def test_unknown_key(tmp_path):
    d = _base()
    d["objects"][1]["colour"] = [1, 0, 0]
    _expect(tmp_path, d, "objects[1].colour", "unknown key")
    d = _base()
    d["camera"]["zoom"] = 2
    _expect(tmp_path, d, "camera.zoom", "unknown key")


def test_unknown_material(tmp_path):
    d = _base()
    d["objects"][2]["material"] = "glas"
    _expect(tmp_path, d, "objects[2].material", "unknown material")
    d = _base()
    d["materials"]["red"]["type"] = "plastic"
    _expect(tmp_path, d, "materials.red.type", "unknown material type")


def test_nan_and_infinity(tmp_path):
    d = _base()
    text = scene.dumps(catalog.tiny_boxes()).replace('"fov": 45.0', '"fov": NaN')
    _expect(tmp_path, d, "", "NaN", raw=text)
    d = _base()
    d["lights"][0]["intensity"][1] = 1e400  # json writes Infinity
    _expect(tmp_path, d, "", "Infinity", raw=json.dumps(d))
    # A NaN constructed in memory: the reader names the field.
    d = _base()
    d["objects"][0]["vertices"][3][1] = math.nan
    with pytest.raises(SceneError) as e:
        scene.from_dict(d, "mem.json")
    assert e.value.field == "objects[0].vertices[3][1]"


def test_non_convex_polyhedron(tmp_path):
    d = _base()
    d["objects"][1]["vertices"][0] = [0.0, 0.0, 0.0]  # dent one corner toward the centre
    v = np.array(d["objects"][1]["vertices"])
    c = v.mean(axis=0)
    d["objects"][1]["vertices"][0] = list(c + 0.05 * (v[1] - c))
    _expect(tmp_path, d, "objects[1].", "")


def test_degenerate_polyhedron(tmp_path):
    d = _base()
    obj = d["objects"][1]
    obj["vertices"] = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0]]
    obj["faces"] = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    _expect(tmp_path, d, "objects[1].", "degenerate")


def test_zero_and_negative_sizes(tmp_path):
    for path, value, field in [(("camera", "width"), 0, "camera.width"),
                               (("camera", "height"), -4, "camera.height"),
                               (("camera", "fov"), 0, "camera.fov"),
                               (("camera", "fov"), 180, "camera.fov")]:
        d = _base()
        d[path[0]][path[1]] = value
        _expect(tmp_path, d, field, "must be")
    d = json.loads(scene.dumps(catalog.tiny_effects()))
    d["lights"][1]["radius"] = 0
    _expect(tmp_path, d, "lights[1].radius", "must be >")
    d = json.loads(scene.dumps(catalog.tiny_effects()))
    d["materials"]["floor"]["texture"]["scale"] = -1
    _expect(tmp_path, d, "materials.floor.texture.scale", "must be >")


def test_zero_size_image_texture(tmp_path):
    d = json.loads(scene.dumps(catalog.tiny_effects()))
    d["materials"]["floor"]["texture"] = {"type": "image", "path": "empty.png"}
    (tmp_path / "empty.png").write_bytes(b"")
    _expect(tmp_path, d, "materials.floor.texture.path", "image")


def test_image_texture_loads(tmp_path):
    from skimage import io as skio
    img = np.zeros((4, 8, 3), dtype=np.uint8)
    img[:, 4:] = 255
    skio.imsave(tmp_path / "tex.png", img, check_contrast=False)
    d = json.loads(scene.dumps(catalog.tiny_effects()))
    d["materials"]["floor"]["texture"] = {"type": "image", "path": "tex.png", "scale": 0.5}
    p = _write(tmp_path, d)
    s = scene.load(p)
    t = s.materials[0].texture
    assert t.image.shape == (4, 8, 3) and t.image.max() == pytest.approx(1.0)


def test_camera_inside_object(tmp_path):
    d = _base()
    d["camera"]["eye"] = [0.5, -0.1, -1.0]  # inside the floor slab
    _expect(tmp_path, d, "camera.eye", "inside objects[0]")


def test_light_inside_object(tmp_path):
    d = _base()
    d["lights"][1]["position"] = [0.0, -0.1, 0.0]
    _expect(tmp_path, d, "lights[1].position", "inside objects[0]")
    d = json.loads(scene.dumps(catalog.tiny_effects()))
    d["lights"][1]["center"] = [-1.0, 0.1, -0.5]  # the sphere dips into the floor
    _expect(tmp_path, d, "lights[1]", "intersects objects[0]")


def test_overlapping_polyhedra(tmp_path):
    d = _base()
    d["objects"].append(copy.deepcopy(d["objects"][2]))
    for v in d["objects"][-1]["vertices"]:
        v[0] += 0.05
    _expect(tmp_path, d, f"objects[{len(d['objects']) - 1}]", "overlaps objects[2]")


def test_touching_polyhedra_are_fine(tmp_path):
    d = _base()
    s = scene.from_dict(d)  # boxes stand on the floor: touching, accepted
    assert len(s.objects) == 6


def test_wrong_version(tmp_path):
    d = _base()
    d["version"] = 2
    _expect(tmp_path, d, "version", "unsupported version")


# ------------------------------------------------ bad input, many objects
def _crowd(count=300):
    return json.loads(scene.dumps(catalog.crowd(count=count)))


@pytest.mark.parametrize("where, value, field, match", [
    (("vertices", 2, 1), True, "objects[150].vertices[2][1]", "expected a number"),
    (("vertices", 2, 1), "1", "objects[150].vertices[2][1]", "expected a number"),
    (("vertices", 2, 1), 10 ** 400, "objects[150].vertices[2][1]", "must be finite"),
    (("vertices", 2), [0.0, 1.0], "objects[150].vertices[2]", "expected a list of 3 numbers"),
    (("faces", 1, 2), 2.0, "objects[150].faces", "expected a list of lists of vertex indices"),
    (("faces", 1, 2), 10 ** 30, "objects[150].faces[1]", "in range"),
    (("faces", 1, 2), -1, "objects[150].faces[1]", "in range"),
    (("material",), "nosuch", "objects[150].material", "unknown material"),
])
def test_a_bad_field_among_many_objects_is_named(tmp_path, where, value, field, match):
    d = _crowd()
    target = d["objects"][150]
    for k in where[:-1]:
        target = target[k]
    target[where[-1]] = value
    _expect(tmp_path, d, field, match)


def test_the_first_bad_object_is_reported(tmp_path):
    d = _crowd()
    d["objects"][200]["vertices"][0] = "x"             # a type error, later
    d["objects"][120]["faces"][0].reverse()            # a geometry error, earlier
    _expect(tmp_path, d, "objects[120].faces", "edge")
    d = _crowd()
    d["objects"][200]["faces"][3].reverse()            # a geometry error, later
    d["objects"][120]["colour"] = 1                    # a key error, earlier
    _expect(tmp_path, d, "objects[120].colour", "unknown key")


def test_bad_texture_frames(tmp_path):
    d = json.loads(scene.dumps(catalog.tiny_effects()))
    uv = d["objects"][0]["uv"]
    d["objects"][0]["uv"] = uv[:-1]
    _expect(tmp_path, d, "objects[0].uv", "one frame")
    d["objects"][0]["uv"] = [f[:] for f in uv]
    d["objects"][0]["uv"][2][4] = None
    _expect(tmp_path, d, "objects[0].uv[2][4]", "expected a number")
    d["objects"][0]["uv"][2][4] = 0.5
    s = scene.from_dict(d)
    assert s.objects[0].uv[2][4] == 0.5 and s.objects[0].uv.shape == (6, 9)
    del d["objects"][0]["uv"]                          # textured without frames: world-aligned ones
    s = scene.from_dict(d)
    np.testing.assert_array_equal(s.objects[0].uv, scene.default_uv_frames(s.objects[0].polyhedron))


def test_deeply_nested_json(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text('{"format": "beamtracer-scene", "objects": ' + "[" * 200000 + "]" * 200000 + "}")
    with pytest.raises(SceneError, match="nested too deeply"):
        scene.load(p)


def test_huge_file_and_absurd_sizes(tmp_path, monkeypatch):
    from beamtracer import limits
    d = _base()
    p = _write(tmp_path, d)
    monkeypatch.setattr(limits, "MAX_SCENE_BYTES", 1000)
    with pytest.raises(SceneError, match="more than the limit of 1,000"):
        scene.load(p)
    monkeypatch.undo()
    d["camera"]["width"] = 99999999
    _expect(tmp_path, d, "camera.width", "must be <= 16384")
    d = _base()
    d["camera"]["width"] = d["camera"]["height"] = 10000
    _expect(tmp_path, d, "camera", "pixels, more than the limit")
    d = _base()
    d["max_depth"] = 10 ** 9
    _expect(tmp_path, d, "max_depth", "must be <=")
    d = _base()
    d["lights"] = d["lights"] * 200
    _expect(tmp_path, d, "lights", "more than the limit")
    d = _base()
    d["objects"][1]["vertices"] = d["objects"][1]["vertices"] * 600
    _expect(tmp_path, d, "objects[1].vertices", "more than the limit of 4096")


def test_thin_rod_in_a_scene(tmp_path):
    from beamtracer import polyhedra as ph
    d = _base()
    rod = ph.oriented_box([0.0, 0.7, 0.0], [0.5, 0.0005, 0.0005], ph.rotation([0, 0, 1], 0.3))  # 1 m × 1 mm
    d["objects"].append({"material": "red", **rod.to_json()})
    s = scene.load(_write(tmp_path, d))
    assert s.objects[-1].polyhedron.volume() == pytest.approx(1e-6, rel=1e-3)


def test_placement_agrees_with_pair_by_pair(tmp_path):
    """Overlaps found through the broad phase are those of testing every pair."""
    from beamtracer import polyhedra as ph
    rng = np.random.default_rng(2)
    outcomes = set()
    for trial in range(6):
        d = _crowd(200)
        objs = d["objects"]
        for o in rng.choice(np.arange(1, len(objs)), 3, replace=False):
            shift = rng.uniform(-0.6, 0.6, 2)
            for v in objs[o]["vertices"]:
                v[0] += shift[0]
                v[2] += shift[1]
        s = scene.from_dict(d, validate_geometry=False)
        P = [o.polyhedron for o in s.objects]
        size = float(np.max(s.bounds[1] - s.bounds[0]))
        expected = None
        for i in range(len(P)):
            for j in range(i + 1, len(P)):
                depth = ph.penetration(P[i], P[j])
                if depth > 1e-7 * size:
                    expected = (i, j)
                    break
            if expected:
                break
        outcomes.add(expected is None)
        if expected is None:
            scene.validate_placement(s)
        else:
            with pytest.raises(SceneError) as e:
                scene.validate_placement(s)
            assert e.value.field == f"objects[{expected[1]}]" and f"overlaps objects[{expected[0]}]" in str(e.value)
    assert outcomes == {True, False}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=True, width=64), min_size=1, max_size=50),
       st.integers(-10**12, 10**12), st.sampled_from([-1, 0, 1]))
def test_exact_round_is_pythons_round(xs, k, nudge):
    """common.exact_round is ``round(x, 9)`` bit for bit (the scene files' text and content hash
    depend on it): on any doubles, and on the doubles next to a tie ``(k + 1/2) 10^-9``."""
    from beamtracer.common import exact_round
    tie = (k + 0.5) * 1e-9
    near = [tie, np.nextafter(tie, np.inf), np.nextafter(tie, -np.inf), tie + nudge * 1e-13, -tie]
    for values in (xs, near):
        a = np.array(values, dtype=np.float64)
        want = np.array([(lambda y: 0.0 if y == 0 else y)(round(float(x), 9)) for x in a])
        assert exact_round(a, 9).view(np.int64).tolist() == want.view(np.int64).tolist()


def test_with_width_keeps_the_cameras_aspect():
    """``Scene.with_width``: a side given alone sets the other by the camera's aspect, rounded as
    Python's ``round`` (half to even) and at least 1; both given set both; neither keeps the camera."""
    s = catalog.tiny_boxes().with_resolution(640, 480)
    size = lambda t: (t.camera.width, t.camera.height)  # noqa: E731
    assert size(s.with_width(320)) == (320, 240)
    assert size(s.with_width(None, 240)) == (320, 240)
    assert size(s.with_width(6)) == (6, 4)            # 4.5: half to even
    assert size(s.with_width(1)) == (1, 1)            # 0.75, at least 1
    assert size(s.with_width(None, 3)) == (4, 3)
    assert size(s.with_width(100, 7)) == (100, 7)
    assert size(s.with_width(None)) == size(s.with_width(None, None)) == (640, 480)
    for w in range(1, 200):
        assert size(s.with_width(w)) == (w, max(1, round(w * 480 / 640)))
        assert size(s.with_width(None, w)) == (max(1, round(w * 640 / 480)), w)
    t = s.with_width(320)
    assert t.camera.eye == s.camera.eye and t.camera.fov == s.camera.fov and t.objects is s.objects
