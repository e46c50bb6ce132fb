import numpy as np
import pytest

from beamtracer import polyhedra as ph
from oracle import overlap


def test_box_planes_edges_and_directions():
    b = ph.box([0, 0, 0], [1, 2, 3])
    assert len(b.vertices) == 8 and len(b.faces) == 6 and len(b.edges) == 12
    assert len(b.edge_directions) == 3
    assert b.volume() == pytest.approx(6.0)
    # Outward normals: the centre is inside every plane by half the extent.
    depth = b.planes[:, 3] - b.planes[:, :3] @ np.array([0.5, 1.0, 1.5])
    assert sorted(np.round(depth, 9)) == [0.5, 0.5, 1.0, 1.0, 1.5, 1.5]


def test_builders_are_valid_and_have_expected_counts():
    r = ph.rotation([1, 2, 3], 0.7)
    ob = ph.oriented_box([1, 1, 1], [0.5, 0.2, 0.1], r)
    assert ob.volume() == pytest.approx(8 * 0.5 * 0.2 * 0.1)
    assert len(ob.edge_directions) == 3
    tri = [[0, 0, 0], [1, 0, 0], [0, 0, 1]]
    pr = ph.prism(tri, [0, 2, 0])
    assert (len(pr.vertices), len(pr.faces)) == (6, 5)
    assert pr.volume() == pytest.approx(1.0)
    py = ph.pyramid([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], [0.5, 3, 0.5])
    assert (len(py.vertices), len(py.faces)) == (5, 5)
    assert py.volume() == pytest.approx(1.0)
    pts = np.random.default_rng(0).normal(size=(50, 3))
    hull = ph.convex_hull(pts)
    assert np.all(hull.signed_distance_planes(pts) <= 1e-9)


def test_faces_are_ccw_from_outside():
    b = ph.box([0, 0, 0], [1, 1, 1])
    for f, plane in zip(b.faces, b.planes):
        p = b.vertices[list(f)]
        n = np.cross(p[1] - p[0], p[2] - p[1])
        assert n @ plane[:3] > 0


@pytest.mark.parametrize("verts,faces,field", [
    # A cube with one vertex pushed inward: not convex.
    ([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0.5, 0.5, 0.6], [0, 1, 1]],
     [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]], "faces"),
    # Open: a missing face.
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [1, 2, 3]], "faces"),
    # Degenerate: all points on a plane.
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 3, 2], [0, 2, 3, 1], [0, 1, 2], [1, 2, 3]], "faces"),
])
def test_invalid_polyhedra_are_rejected(verts, faces, field):
    with pytest.raises(ph.PolyhedronError) as e:
        ph.Polyhedron.from_faces(verts, faces)
    assert e.value.field.startswith(field)


def test_inward_faces_rejected():
    b = ph.box([0, 0, 0], [1, 1, 1])
    flipped = [tuple(reversed(f)) for f in b.faces]
    with pytest.raises(ph.PolyhedronError, match="not convex"):
        ph.Polyhedron.from_faces(b.vertices, flipped)


def test_penetration_separated_touching_overlapping():
    a = ph.box([0, 0, 0], [1, 1, 1])
    assert ph.penetration(a, ph.box([2, 0, 0], [3, 1, 1])) < 0
    assert ph.penetration(a, ph.box([1, 0, 0], [2, 1, 1])) == pytest.approx(0, abs=1e-12)
    assert ph.penetration(a, ph.box([0.9, 0.9, 0.9], [2, 2, 2])) == pytest.approx(0.1)
    # A diamond whose bounding box overlaps the cube's, separated by its own face normal.
    b = ph.oriented_box([1.6, 1.6, 0.5], [0.5, 0.5, 0.5], ph.rotation([0, 0, 1], np.pi / 4))
    assert np.all(b.bounds[0] < a.bounds[1])
    assert ph.penetration(a, b) < 0


def test_penetration_agrees_with_point_sampling():
    rng = np.random.default_rng(5)
    a = ph.box([0, 0, 0], [1, 1, 1])
    checked = 0
    for _ in range(60):
        b = ph.oriented_box(rng.uniform(0.5, 2.0, 3), rng.uniform(0.2, 0.6, 3),
                            ph.rotation(rng.normal(size=3), rng.uniform(0, np.pi)))
        p = ph.penetration(a, b)
        if abs(p) < 0.02:
            continue  # too close to call by sampling
        assert (p > 0) == overlap(a, b), p
        checked += 1
    assert checked > 30


def test_distance():
    a = ph.box([0, 0, 0], [1, 1, 1])
    assert a.distance([0.5, 0.5, 0.5]) == 0
    assert a.distance([2, 0.5, 0.5]) == pytest.approx(1)
    assert a.distance([2, 2, 0.5]) == pytest.approx(np.sqrt(2))
