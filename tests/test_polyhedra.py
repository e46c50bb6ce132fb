import numpy as np
import pytest

from beamtracer import polyhedra as ph
from oracle import box_pairs, overlap
from oracle import polyhedron as oracle_polyhedron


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


# ------------------------------------------------- many polyhedra at once
def _specimens(seed: int = 3, count: int = 48):
    """Valid polyhedra (hulls of random points, turned boxes, thin rods, prisms)
    and, after each, a copy with one defect."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        kind = k % 4
        if kind == 0:
            p = ph.convex_hull(rng.normal(size=(int(rng.integers(5, 30)), 3)))
        elif kind == 1:
            p = ph.oriented_box(rng.normal(size=3), rng.uniform(0.001, 1.0, 3),
                                ph.rotation(rng.normal(size=3), rng.uniform(0, np.pi)))
        elif kind == 2:
            t = np.arange(int(rng.integers(3, 12))) * 2 * np.pi / 12
            p = ph.prism(np.stack([np.cos(t), 0 * t, np.sin(t)], axis=1), rng.uniform(0.01, 3.0, 3))
        else:
            lo = rng.normal(size=3)
            p = ph.box(lo, lo + rng.uniform(0.002, 2.0, 3))
        v, faces = p.vertices.copy(), [list(f) for f in p.faces]
        out.append((v, faces))
        v, faces = v.copy(), [list(f) for f in faces]
        j = int(rng.integers(len(faces)))
        defect = k % 10
        if defect == 0:
            faces[j].reverse()
        elif defect == 1:
            del faces[j]
        elif defect == 2:
            v[faces[j][0]] += 0.2 * (v[faces[j][0]] - v.mean(axis=0))
        elif defect == 3:
            faces[j][1] = faces[j][0]
        elif defect == 4:
            faces[j][0] = len(v) + 3 if k % 20 < 10 else -2
        elif defect == 5:
            v = np.vstack([v, v.mean(axis=0)])
        elif defect == 6:
            faces = [f[::-1] for f in faces]
        elif defect == 7:
            v[faces[j][1]] = v[faces[j][0]]
        elif defect == 8:
            v[int(rng.integers(len(v)))][1] = np.nan
        else:
            v[:, 1] = 0.0
        out.append((v, faces))
    return out


def _csr(specimens):
    faces = [f for _, fs in specimens for f in fs]
    return (np.vstack([v for v, _ in specimens]),
            np.concatenate([[0], np.cumsum([len(v) for v, _ in specimens])]),
            np.array([i for f in faces for i in f]),
            np.concatenate([[0], np.cumsum([len(f) for f in faces])]),
            np.concatenate([[0], np.cumsum([len(fs) for _, fs in specimens])]))


def test_check_agrees_with_the_face_by_face_oracle():
    specimens = _specimens()
    c = ph.check(*_csr(specimens))
    invalid = 0
    for k, (v, faces) in enumerate(specimens):
        error, planes, edges, dirs = oracle_polyhedron(v, faces)
        if error is None:
            assert c.failed[k] == ph.VALID, (k, c.message(k))
            assert k % 2 == 0
            p = ph.Polyhedron.from_faces(v, faces)
            np.testing.assert_allclose(p.planes, planes, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(p.edges, edges)
            np.testing.assert_allclose(p.edge_directions, dirs, rtol=0, atol=1e-12)
        else:
            invalid += 1
            assert c.failed[k] != ph.VALID, (k, error)
            assert c.message(k) == error, k
    assert invalid >= 40  # nearly every defect is caught (a reversed face of a hull may stay closed)


def test_a_set_is_bit_for_bit_its_polyhedra_alone():
    valid = _specimens()[::2]
    s = ph.PolyhedronSet.build(*_csr(valid))
    for (v, faces), p in zip(valid, s.polyhedra()):
        alone = ph.Polyhedron.from_faces(v, faces)
        assert p.faces == alone.faces == tuple(tuple(f) for f in faces)
        for a, b in ((p.vertices, alone.vertices), (p.planes, alone.planes), (p.edges, alone.edges),
                     (p.edge_directions, alone.edge_directions)):
            np.testing.assert_array_equal(a, b)


def test_the_first_invalid_polyhedron_is_named():
    specimens = _specimens()
    with pytest.raises(ph.PolyhedronError) as e:
        ph.PolyhedronSet.build(*_csr([specimens[0], specimens[2], specimens[4], specimens[3], specimens[1]]))
    assert e.value.index == 3  # specimens[3], the first with a defect
    assert (e.value.field, str(e.value)) == ph.check(*_csr(specimens[3:4])).message(0)


def test_thin_rod_is_valid_and_a_sliver_face_is_not():
    rod = ph.box([0, 0, 0], [1.0, 0.001, 0.001])  # 1:1000
    assert rod.volume() == pytest.approx(1e-6)
    turned = ph.oriented_box([1, 2, 3], [0.5, 0.0005, 0.0005], ph.rotation([1, 2, 3], 0.7))
    assert turned.volume() == pytest.approx(1e-6)
    # Its end faces (1 mm × 1 mm) once failed a tolerance relative to the rod's 1 m length.
    ph.Polyhedron.from_faces(rod.vertices, rod.faces)
    # A wedge whose cross-section is 1e-7 as high as it is wide: its faces are slivers.
    tri = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-7, 0]])
    v = np.vstack([tri, tri + [0, 0, 1]])
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4, 3], [1, 2, 5, 4], [2, 0, 3, 5]]
    with pytest.raises(ph.PolyhedronError, match="degenerate face") as e:
        ph.Polyhedron.from_faces(v, faces)
    assert e.value.field == "faces[0]"
    # The same wedge 1e-3 high is fine.
    v[[2, 5], 1] = 1e-3
    assert ph.Polyhedron.from_faces(v, faces).volume() == pytest.approx(0.5e-3)


def test_penetrations_of_many_pairs_agree_with_one_by_one():
    rng = np.random.default_rng(9)
    polys = [ph.box([0, 0, 0], [1, 1, 1])]
    for _ in range(40):
        polys.append(ph.oriented_box(rng.uniform(-0.5, 1.5, 3), rng.uniform(0.1, 0.6, 3),
                                     ph.rotation(rng.normal(size=3), rng.uniform(0, np.pi))))
    polys.append(ph.convex_hull(rng.normal(size=(20, 3))))
    s = ph.PolyhedronSet.of(polys)
    a, b = np.triu_indices(len(polys), 1)
    depth = ph.penetrations(s, a, b)
    expected = [ph.penetration(polys[i], polys[j]) for i, j in zip(a, b)]
    np.testing.assert_allclose(depth, expected, rtol=0, atol=1e-12)
    assert (depth > 0).sum() > 20 and (depth < 0).sum() > 20


def test_box_pairs_against_brute_force():
    rng = np.random.default_rng(4)
    lo = rng.uniform(0, 10, (400, 3))
    hi = lo + rng.uniform(0.05, 0.8, (400, 3)) ** 3
    hi[:3] = lo[:3] + [8.0, 0.3, 8.0]               # large ones: tested against all
    lo[5], hi[5] = lo[6], hi[6]                     # two identical boxes
    hi[7] = lo[7]                                   # an empty box
    for tol in (0.0, 0.01):
        i, j = ph.box_pairs(lo, hi, tol)
        assert list(zip(i.tolist(), j.tolist())) == box_pairs(lo, hi, tol)
