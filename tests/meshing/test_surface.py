"""Sparse marching cubes, dual contouring and surface nets: closed, outward
meshes, accuracy, sharp features, sparsity, bad input."""

import numpy as np
import pytest

import sdf_fracture as sf


def _check_closed(m):
    assert len(m.faces) > 0
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0  # outward
    assert np.min(m.area_faces) > 0 and m.nondegenerate_faces().all()  # no degenerate faces


@pytest.fixture(scope="module")
def csg_meshes():
    d = sf.scenes.CSG_SCENE_DOMAIN
    return {m: sf.mesh(sf.csg_scene(), 128, m, bounds=d) for m in ("mc", "dc", "nets")}


@pytest.mark.parametrize("method", ["mc", "dc", "nets"])
def test_csg_scene_closed_accurate_and_sparse(csg_meshes, method):
    m = csg_meshes[method]
    _check_closed(m)
    err = abs(m.volume / sf.scenes.CSG_SCENE_VOLUME - 1)
    h = m.metadata["cell_size"]
    dist = np.abs(sf.csg_scene()(m.vertices)).max()
    # measured at 128: mc 4.3e-4 / 0.08 h, dc 3.3e-5 / 0.02 h, nets 8.8e-4 / 0.37 h
    bound_err, bound_dist = {"mc": (1e-3, 0.2), "dc": (5e-5, 0.05), "nets": (2e-3, 0.6)}[method]
    assert err <= bound_err and dist <= bound_dist * h
    # a few evaluations per triangle (dc, measured 3.5: lattice gradients
    # where the field is smooth or linear beside a crease; 5.8 without)
    assert m.metadata["evaluations"] < 4 * len(m.faces)


def test_default_bounds_keep_the_shapes_faces_off_the_lattice_planes():
    # the box faces of the CSG scene are its bounds: on a lattice plane, marching cubes lost
    # 3.0e-4 of the volume at 256; half a cell off, measured 1.8e-4 (the padded domain: 1.9e-4)
    m = sf.mesh(sf.csg_scene(), 256, "mc")
    _check_closed(m)
    assert abs(m.volume / sf.scenes.CSG_SCENE_VOLUME - 1) <= 2.2e-4


def test_evaluations_follow_the_surface_not_the_volume():
    d = sf.scenes.CSG_SCENE_DOMAIN
    counts = [sf.mesh(sf.csg_scene(), n, "mc", bounds=d).metadata["evaluations"] for n in (64, 128, 256)]
    # area-like growth (x4 per doubling), not volume-like (x8); far below the dense lattice
    assert counts[2] / counts[1] < 4.5 and counts[1] / counts[0] < 4.5
    assert counts[2] < 0.2 * 257**3  # measured 0.16


def test_marching_cubes_vertices_lie_on_the_surface(csg_meshes):
    m = csg_meshes["mc"]
    # one secant step on each crossing edge: second order, far below h
    inside_faces = np.abs(sf.csg_scene()(m.vertices))
    assert np.median(inside_faces) <= 1e-3 * m.metadata["cell_size"]


def test_dual_contouring_beats_the_others_on_volume(csg_meshes):
    err = {k: abs(m.volume / sf.scenes.CSG_SCENE_VOLUME - 1) for k, m in csg_meshes.items()}
    assert err["dc"] < err["mc"] and err["dc"] < err["nets"]


def test_dual_contouring_keeps_box_corners_sharp_and_stays_manifold():
    rot = sf.rotation_matrix(0.5, (1.0, 2.0, 3.0))
    shape = sf.box((1.0, 0.7, 0.5)).rotate(matrix=rot)
    m = sf.mesh(shape, 64, "dc")
    _check_closed(m)
    h = m.metadata["cell_size"]
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.35, 0.35) for z in (-0.25, 0.25)]) @ rot.T
    nearest = np.min(np.linalg.norm(m.vertices[None] - corners[:, None], axis=2), axis=1)
    assert nearest.max() <= 1e-3 * h  # measured 5e-4 h
    assert abs(m.volume / 0.35 - 1) <= 1e-5  # measured 1.0e-6 at 64
    # marching cubes and surface nets round the corners
    for method in ("mc", "nets"):
        r = sf.mesh(shape, 64, method)
        _check_closed(r)
        near = np.min(np.linalg.norm(r.vertices[None] - corners[:, None], axis=2), axis=1)
        assert near.min() > 0.1 * h


def test_sub_cell_noise_marching_cubes_stays_manifold():
    # a noisy field at low resolution visits most of the 256 cases, with
    # ambiguous faces and features below a cell
    shape = sf.sphere(0.6).displace(sf.noise(scale=0.15, seed=3), 0.25)
    m = sf.mesh(shape, 24, "mc", bounds=((-1, -1, -1), (1, 1, 1)))
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    for method in ("dc", "nets"):
        m = sf.mesh(shape, 24, method, bounds=((-1, -1, -1), (1, 1, 1)))
        _, counts = np.unique(np.sort(m.edges, axis=1), axis=0, return_counts=True)
        # closed (every edge has an even number of faces); known gap: where a
        # cell's loop crosses an ambiguous face twice on both sides through
        # the outside, one vertex pair keeps four quads (2 of 6,460 edges here)
        assert np.all(counts % 2 == 0) and np.mean(counts != 2) < 1e-3
        assert m.is_winding_consistent and m.volume > 0


def test_far_from_origin_keeps_precision():
    c = np.array([1e4, -1e4, 5e3])
    m = sf.mesh(sf.sphere(0.5, center=c), 48, "dc")
    _check_closed(m)
    assert abs(m.volume / (4 / 3 * np.pi * 0.125) - 1) <= 2e-3
    assert np.abs(np.linalg.norm(m.vertices - c, axis=1) - 0.5).max() <= 0.05 * m.metadata["cell_size"]


def test_bad_input_and_empty():
    with pytest.raises(ValueError, match="bounds"):
        sf.mesh(sf.plane())
    with pytest.raises(ValueError, match="method"):
        sf.mesh(sf.sphere(1), 32, "marching")
    with pytest.raises(ValueError, match="dtype"):
        sf.mesh(sf.sphere(1), 32, dtype="f16")
    with pytest.raises(ValueError, match="resolution"):
        sf.mesh(sf.sphere(1), 1)
    with pytest.raises(ValueError, match="bounds must be finite"):
        sf.mesh(sf.sphere(1), 32, bounds=((0, 0, 0), (np.nan, 1, 1)))
    with pytest.warns(UserWarning, match="no surface"):
        m = sf.mesh(sf.sphere(0.1), 16, bounds=((2, 2, 2), (3, 3, 3)))
    assert len(m.faces) == 0
    # an unbounded shape meshes inside the bounds it is given
    m = sf.mesh(sf.plane().intersection(sf.sphere(0.5)), 32, bounds=((-1, -1, -1), (1, 1, 1)))
    _check_closed(m)
    # a shape cut by the bounds is clipped to them and still closes
    m = sf.mesh(sf.plane(), 32, "dc", bounds=((-1, -1, -1), (1, 1, 1)))
    _check_closed(m)
    assert abs(m.volume - 4.0) <= 1e-4


def test_same_input_same_mesh():
    a = sf.mesh(sf.csg_scene(), 48, "dc")
    b = sf.mesh(sf.csg_scene(), 48, "dc")
    assert np.array_equal(a.faces, b.faces) and np.array_equal(a.vertices, b.vertices)
