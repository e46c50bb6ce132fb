import numpy as np
import pytest

from beamtracer import catalog, scene


@pytest.mark.slow
def test_generator_is_deterministic_and_matches_committed_files(tmp_path, scenes_dir):
    names = [n for n in catalog.GENERATORS if n != "cubes"]  # cubes: see below
    catalog.generate_all(tmp_path, names)
    catalog.generate_all(tmp_path / "again", names)
    for n in names:
        a = (tmp_path / f"{n}.json").read_bytes()
        assert a == (tmp_path / "again" / f"{n}.json").read_bytes()
        assert a == (scenes_dir / f"{n}.json").read_bytes(), f"scenes/{n}.json is stale: run `beamtracer scenes generate`"


@pytest.mark.slow
def test_cubes_generator_matches_committed_file(tmp_path, scenes_dir):
    catalog.generate_all(tmp_path, ["cubes"])
    assert (tmp_path / "cubes.json").read_bytes() == (scenes_dir / "cubes.json").read_bytes()


def test_paper_scene_counts(load_scene):
    assert len(load_scene("cubes").objects) == 2060
    assert len(load_scene("town").objects) == 1519
    pillars = load_scene("pillars")
    assert len(pillars.objects) == 8 and [l.type for l in pillars.lights] == ["sphere"]
    room = load_scene("room")
    kinds = {m.type for m in room.materials}
    assert kinds == {"diffuse", "mirror", "dielectric"}
    assert any(m.texture is not None and m.texture.type == "checkerboard" for m in room.materials)
    assert [l.type for l in room.lights] == ["point", "point"]
    assert [l.type for l in load_scene("room_soft").lights] == ["sphere"]


def test_room_has_subpixel_objects_and_thin_rods(load_scene):
    room = load_scene("room")
    sizes = [o.polyhedron.size for o in room.objects if room.materials[o.material].name == "small"]
    assert len(sizes) >= 20 and max(sizes) < 0.006  # a pixel is ~5.5 mm at 1024²
    rods = [o.polyhedron for o in room.objects if room.materials[o.material].name == "rod"]
    assert rods and all(sorted(r.bounds[1] - r.bounds[0])[0] < 0.006 for r in rods)


def test_town_has_roofs_and_posts(load_scene):
    town = load_scene("town")
    names = [town.materials[o.material].name for o in town.objects]
    assert names.count("post") > 50
    faces = {len(o.polyhedron.faces) for o in town.objects}
    assert {5, 6} <= faces  # prisms and pyramids have 5 faces, boxes 6


def test_crowd_is_deterministic_and_valid(tmp_path):
    from beamtracer import polyhedra as ph
    assert catalog.BOX_FACES == ph.box([0, 0, 0], [1, 2, 3]).faces
    a = catalog.crowd_file(tmp_path, 500)
    b = catalog.crowd_file(tmp_path / "again", 500)
    assert a.name == "crowd_500.json" and a.read_bytes() == b.read_bytes()
    c = catalog.crowd_file(tmp_path, 500, seed=7)
    assert c.name == "crowd_500_seed7.json" and c.read_bytes() != a.read_bytes()
    s = scene.load(a)  # validates: no overlaps, camera and lights outside
    assert len(s.objects) == 501 and {len(o.polyhedron.faces) for o in s.objects} == {6}
    # The cubes are those the hull builder makes of the same corners.
    p = s.objects[17].polyhedron
    hull = ph.convex_hull(p.vertices)
    assert hull.faces == p.faces
    np.testing.assert_allclose(hull.planes, p.planes, atol=1e-12)


def test_crowd_is_not_among_the_committed_scenes():
    assert "crowd" not in catalog.GENERATORS
