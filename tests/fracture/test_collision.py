"""Collision shapes: inset hulls, exact convex cuts of concave fragments."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull, Delaunay

from sdf_fracture.fracture.collision import CONCAVE_TOLERANCE, collision_parts, convex_parts, inset_hull


def _l_shape() -> trimesh.Trimesh:
    # an L of two boxes (volume 1.5): its hull is 2.0, a third too large
    a = trimesh.creation.box((2.0, 0.5, 1.0), trimesh.transformations.translation_matrix((0.0, -0.25, 0.0)))
    b = trimesh.creation.box((1.0, 0.5, 1.0), trimesh.transformations.translation_matrix((-0.5, 0.25, 0.0)))
    return trimesh.boolean.union([a, b], engine="manifold")


def test_inset_hull_moves_every_face_by_the_margin():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    inner = inset_hull(cube, 0.01)
    assert np.allclose(inner.min(axis=0), 0.01) and np.allclose(inner.max(axis=0), 0.99)


def test_a_convex_mesh_keeps_its_hull():
    box = trimesh.creation.box((1.0, 2.0, 0.5))
    (part,) = convex_parts(box)
    np.testing.assert_allclose(np.sort(part, axis=0), np.sort(box.vertices, axis=0))


def test_a_concave_mesh_is_cut_into_parts_that_cover_it_tightly():
    mesh = _l_shape()
    assert mesh.is_watertight and abs(mesh.volume - 1.5) < 1e-9
    parts = convex_parts(mesh)
    assert len(parts) >= 2
    hulls = [trimesh.convex.convex_hull(p) for p in parts]
    assert sum(h.volume for h in hulls) <= (1 + CONCAVE_TOLERANCE) * mesh.volume
    # every point of the solid lies in some part (up to the float32 cuts)
    pts = np.random.default_rng(0).uniform(mesh.bounds[0], mesh.bounds[1], (4000, 3))
    pts = pts[mesh.contains(pts)]
    inside = np.zeros(len(pts), bool)
    for p in parts:
        inside |= Delaunay(p).find_simplex(pts, tol=1e-6) >= 0
    assert inside.mean() > 0.999


def test_an_open_mesh_falls_back_to_vhacd():
    mesh = _l_shape()
    open_mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False)  # one face missing
    parts = collision_parts([open_mesh], CONCAVE_TOLERANCE)
    assert len(parts) == 1 and len(parts[0]) >= 1
    assert all(len(p) >= 4 and np.isfinite(p).all() for p in parts[0])


def test_a_hull_too_thin_for_the_margin_is_inset_by_less_and_padded_back_by_as_much():
    from sdf_fracture.fracture.collision import THIN_INSET, inset_and_margin

    # 3 mm thick: the centre lies 1.5 mm from two faces, less than twice the 1 mm margin
    slab = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 0.003)], float)
    inset, margin = inset_and_margin(slab, 0.001)
    assert margin == pytest.approx(THIN_INSET * 0.0015)
    # every face moved in by that margin: the engine's padding puts it back
    assert np.ptp(inset, axis=0) == pytest.approx(np.array([1, 1, 0.003]) - 2 * margin)
    np.testing.assert_allclose(np.sort(inset_hull(slab, 0.001), axis=0), np.sort(inset, axis=0))
    thick, full = inset_and_margin(slab * [1, 1, 10], 0.001)
    assert full == 0.001


def test_body_shape_is_the_parts_in_the_principal_frame_inset_by_the_margin():
    from scipy.spatial import ConvexHull
    from scipy.spatial.transform import Rotation

    from sdf_fracture.fracture.collision import MARGIN, body_shape

    rng = np.random.default_rng(3)
    part = rng.normal(size=(200, 3)) * (0.3, 0.2, 0.1) + (1.0, -0.5, 0.2)
    com = part.mean(axis=0)
    axes = Rotation.from_euler("xyz", (0.3, -0.7, 1.1)).as_matrix()
    shape = body_shape((com, axes, np.array([1.0, 2.0, 3.0])), [part])
    assert np.allclose(Rotation.from_quat(shape.orientation).as_matrix(), axes)
    (hull,) = shape.hulls
    world = hull @ axes.T + com  # back to world coordinates
    outer = ConvexHull(part)
    # every inset vertex lies inside the part's hull, at least the margin from its faces
    depth = -(world @ outer.equations[:, :3].T + outer.equations[:, 3])
    assert depth.min() >= MARGIN * (1 - 1e-9)
    # and the inset hull's faces are the part's, moved in by the margin
    assert ConvexHull(world).volume == pytest.approx(outer.volume - MARGIN * outer.area, rel=0.02)


def test_quaternion_is_scipys():
    from scipy.spatial.transform import Rotation

    from sdf_fracture.fracture.collision import quaternion

    for r in Rotation.random(200, random_state=4):
        m = r.as_matrix()
        assert np.allclose(quaternion(m), Rotation.from_matrix(m).as_quat(), atol=1e-15)
    for m in (np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        assert np.allclose(Rotation.from_quat(quaternion(m)).as_matrix(), m)


def test_hull_and_inset_match_the_two_functions():
    from sdf_fracture.fracture.collision import MARGIN, hull_and_inset, hull_mesh

    pts = np.random.default_rng(9).normal(size=(300, 3)) * (0.2, 0.1, 0.05)
    mesh, inset, _ = hull_and_inset(pts, MARGIN)
    ref = hull_mesh(pts)
    assert np.array_equal(mesh.vertices, ref.vertices) and np.array_equal(mesh.faces, ref.faces)
    assert mesh.is_volume and mesh.volume > 0
    assert np.allclose(np.sort(inset, axis=0), np.sort(inset_hull(pts, MARGIN), axis=0))
    assert hull_and_inset(pts[:3], MARGIN) == (None, None, None)


def test_clip_parts_cuts_a_part_to_its_cell_and_keeps_those_inside():
    from sdf_fracture.fracture.collision import clip_parts

    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    planes = np.array([[1.0, 0, 0, 0.5], [0, 0, 1.0, 2.0]])  # x <= 0.5, z <= 2
    inside = cube * [0.4, 1, 1]
    far = cube + [3.0, 0, 0]
    got = clip_parts([cube, inside, far], planes)
    assert len(got) == 2  # the part wholly outside is dropped
    assert got[0][:, 0].max() <= 0.5 + 1e-12
    assert np.isclose(ConvexHull(got[0]).volume, 0.5)
    np.testing.assert_array_equal(got[1], inside)  # untouched
    assert len(clip_parts([far], planes)) == 1  # nothing left: the parts as they were


def test_an_inset_whose_dual_hull_fails_is_a_shrunk_hull(monkeypatch):
    import importlib

    col = importlib.import_module("sdf_fracture.fracture.collision")
    monkeypatch.setattr(col, "_dual_hull", lambda dual: None)
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    inset, margin = col.inset_and_margin(cube, 0.01)
    assert margin == 0.01
    hull = ConvexHull(cube)
    depth = -(inset @ hull.equations[:, :3].T + hull.equations[:, 3])
    assert depth.min() >= 0.01 - 1e-12  # every face at least the margin in


def test_batched_hulls_and_insets_match_qhulls_halfspace_intersection():
    from scipy.spatial import HalfspaceIntersection

    from sdf_fracture.fracture.collision import MARGIN, hulls_and_insets

    rng = np.random.default_rng(5)
    sets = [rng.normal(size=(n, 3)) * rng.uniform(0.01, 0.3, 3) + rng.normal(size=3) for n in (4, 9, 45, 128, 300)]
    sets += [np.zeros((3, 3)), np.c_[rng.uniform(size=(20, 2)), np.zeros(20)]]  # too few, flat
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    sets.append(cube * [0.5, 0.5, 0.003])  # thinner than twice the margin
    got = hulls_and_insets(sets, MARGIN)
    assert got[5] == (None, None, None) and got[6] == (None, None, None)
    for pts, (mesh, inset, used) in zip(sets, got, strict=True):
        if mesh is None:
            continue
        ref = ConvexHull(pts)
        assert mesh.is_volume and mesh.volume == pytest.approx(ref.volume, rel=1e-12)
        assert sorted(map(tuple, mesh.vertices)) == sorted(map(tuple, pts[ref.vertices]))
        centre = mesh.vertices.mean(axis=0)
        depth = float((-(ref.equations[:, :3] @ centre + ref.equations[:, 3])).min())
        assert used == pytest.approx(MARGIN if depth > 2 * MARGIN else 0.45 * depth)
        eq = ref.equations.copy()
        eq[:, 3] += used
        exact = HalfspaceIntersection(eq, centre).intersections
        assert ConvexHull(inset).volume == pytest.approx(ConvexHull(exact).volume, rel=1e-6)
        # every face moved in by the margin (to INSET_TOLERANCE of it), none by much more
        over = inset @ ref.equations[:, :3].T + ref.equations[:, 3]
        assert over.max() <= -used * (1 - 1e-3)
        assert np.all(over.max(axis=0) >= -used * (1 + 1e-6) - 1e-12)


def test_a_compound_keeps_its_thick_parts_and_makes_the_thickest_its_base():
    from sdf_fracture.fracture.collision import MARGIN, body_shape

    def box(lo, hi):
        return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], float)

    thin = box((0, 0, 0), (0.2, 0.2, 0.0015))  # thinner than twice the margin
    small = box((0, 0, 0.1), (0.05, 0.05, 0.15))
    big = box((0.3, 0, 0), (0.6, 0.3, 0.3))
    shape = body_shape((np.zeros(3), np.eye(3), np.ones(3)), [thin, small, big])
    assert len(shape.hulls) == 2 and shape.margins == [MARGIN, MARGIN]
    assert np.ptp(shape.hulls[0], axis=0)[0] == pytest.approx(0.3 - 2 * MARGIN)  # the big one is the base
    alone = body_shape((np.zeros(3), np.eye(3), np.ones(3)), [thin])
    assert len(alone.hulls) == 1 and alone.margins[0] < MARGIN  # a thin base keeps its own margin
