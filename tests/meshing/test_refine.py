"""Adaptive refinement where fragments crowd into a lattice cell: it keeps
every fragment closed and every seam shared, brings crowded Voronoi
fragments of a box onto the exact polytopes, and falls back to the lattice
mesh wherever a region fails its checks."""

import sys
from pathlib import Path

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.meshing import refine
from sdf_fracture.meshing.surface import lattice

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import m3  # noqa: E402
from test_fragments import _closed, _triangles, box_hausdorff  # noqa: E402

SIZE = np.array([1.0, 0.7, 0.5])


def _fragments(count=16, seed=5, n=64, **kw):
    seeds = sf.uniform_seeds(count, -SIZE / 2, SIZE / 2, seed=seed)
    return sf.mesh_fragments(sf.box(SIZE), sf.voronoi(seeds), n, bounds=(-SIZE / 2 - 0.05, SIZE / 2 + 0.05), **kw)


def _shared(frs):
    by = {fr.cell: fr for fr in frs}
    for fr in frs:
        _closed(fr.mesh)
        for j in np.unique(fr.neighbor[fr.neighbor >= 0]).tolist():
            mine = fr.mesh.vertices[fr.mesh.faces[fr.neighbor == j]]
            theirs = by[j].mesh.vertices[by[j].mesh.faces[by[j].neighbor == fr.cell]]
            assert _triangles(mine) == _triangles(theirs[:, ::-1])


def test_refined_fragments_stay_closed_with_shared_seams():
    frs = _fragments()
    assert frs[0].metadata["refined_regions"] >= 1
    _shared(frs)


@pytest.mark.skipif(m3 is None, reason="manifold3d is not installed (pip install manifold3d)")
def test_crowded_cells_come_onto_the_polytopes():
    # 16 cells over the box at 64: clusters of four or five cells meeting
    # within a lattice cell or two; measured 0.036 h and |dV| <= 3.7e-6
    # with refinement, 0.769 h and 1.6e-4 without
    pytest.importorskip("rtree")
    volumes = []
    assert box_hausdorff(5, 64, count=16, volumes=volumes) <= 0.05
    assert max(abs(v) for v in volumes) <= 1e-5


def test_a_region_that_fails_its_checks_keeps_the_lattice_mesh(monkeypatch):
    plain = _fragments(refine=False)
    monkeypatch.setattr(refine, "_closed", lambda *a, **k: False)
    fallback = _fragments()
    assert fallback[0].metadata["refined_regions"] == 0
    assert [f.cell for f in plain] == [f.cell for f in fallback]
    for a, b in zip(plain, fallback, strict=True):
        assert np.array_equal(a.mesh.faces, b.mesh.faces) and np.allclose(a.mesh.vertices, b.mesh.vertices)


def test_same_input_same_refinement():
    a, b = _fragments(n=48), _fragments(n=48)
    for fa, fb in zip(a, b, strict=True):
        assert np.array_equal(fa.mesh.vertices, fb.mesh.vertices) and np.array_equal(fa.mesh.faces, fb.mesh.faces)


def test_leaf_crossings_are_exact_on_planes():
    # a slab x < 0.1 cut by the plane y = 0.03 into two cells: crossings on
    # fine edges land on the planes, with their normals
    shape = sf.box((0.2, 1.0, 1.0))
    pattern = sf.voronoi(np.array([[0.0, -0.2, 0.0], [0.0, 0.26, 0.0]]))
    lat, _ = lattice(shape, pattern, 32, ((-0.5,) * 3, (0.5,) * 3), "f32")
    lat.sample(lat.cull())
    fld = refine._Field(lat)
    s = fld.s
    # fine points (integer, units of h / s) around the wall and the surface
    wall_y = int(np.floor((0.03 - lat.lo[1]) / lat.h * s))
    face_x = int(np.floor((0.1 - lat.lo[0]) / lat.h * s))
    mid = int(np.floor((0.0 - lat.lo[2]) / lat.h * s))
    p0 = np.array([[face_x - 20, wall_y, mid], [face_x, wall_y - 40, mid]])
    p1 = p0 + np.array([[0, 1, 0], [1, 0, 0]])
    la, lb = fld.labels(p0), fld.labels(p1)
    assert la[0] != lb[0] and la[0] >= 0 and lb[0] >= 0  # a wall
    assert lb[1] == -1 and la[1] >= 0  # the surface
    x, n, clean = fld.crossings(p0, p1, la, lb)
    # the local frame is centred on the bounds: the origin here
    assert abs(x[0, 1] - 0.03) <= 1e-9 and abs(abs(n[0, 1]) - 1) <= 1e-9
    assert abs(x[1, 0] - 0.1) <= 1e-9 and abs(abs(n[1, 0]) - 1) <= 1e-9
    assert clean.all()
