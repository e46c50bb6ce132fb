import copy
import json
import math

import numpy as np
import pytest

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
