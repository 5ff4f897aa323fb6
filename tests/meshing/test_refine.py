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
@pytest.mark.parametrize("seed", [5, 2])
def test_crowded_cells_come_onto_the_polytopes(seed):
    # 16 cells over the box at 64: clusters of four or five cells meeting
    # within a lattice cell or two; measured 0.036 h and |dV| <= 3.7e-6
    # (seed 5) and 0.030 h and 4.6e-6 (seed 2) with refinement, 0.769 h and
    # 0.608 h without
    pytest.importorskip("rtree")
    volumes = []
    assert box_hausdorff(seed, 64, count=16, volumes=volumes) <= 0.05
    assert max(abs(v) for v in volumes) <= 1e-5


def test_polygons_along_a_feature_line_get_an_area(monkeypatch):
    # 32 cells at 64: an edge beside a feature line whose four leaves all
    # hold the line gives a polygon with no area; its points are nudged, so
    # every region passes its checks (with NUDGE = 0, one of 15 fails as
    # degenerate)
    verdicts = []
    real = refine._closed
    monkeypatch.setattr(refine, "_closed", lambda *a, **k: verdicts.append(real(*a, **k)) or verdicts[-1])
    frs = _fragments(count=32, seed=7, n=64)
    assert len(verdicts) >= 10 and all(verdicts)
    assert frs[0].metadata["refined_regions"] == len(verdicts)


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


def test_curved_surface_cells_are_told_from_flat_and_creased_ones():
    # cell 1: two normals 1 degree apart (curved); 2: a right-angle crease of
    # two flat faces; 3: one flat face; 4: a single crossing
    t = np.radians(1.0)
    nrm = np.array([[0, 0, 1], [np.sin(t), 0, np.cos(t)], [0, 0, 1], [1, 0, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0]])
    cells = np.array([1, 1, 2, 2, 3, 3, 4])
    assert refine._curved_cells(cells, np.arange(7), nrm.astype(float)).tolist() == [1]
    assert refine._curved_cells(np.zeros(0, np.int64), np.zeros(0, np.int64), nrm).tolist() == []


def test_regions_are_built_together_and_kept_one_by_one(monkeypatch):
    # every region of one octree is checked on its own: failing the first
    # check given leaves the other regions refined
    full = _fragments()[0].metadata["refined_regions"]
    assert full >= 3
    calls = []
    real = refine._closed

    def first_fails(*a, **k):
        calls.append(1)
        return len(calls) > 1 and real(*a, **k)

    monkeypatch.setattr(refine, "_closed", first_fails)
    frs = _fragments()
    assert frs[0].metadata["refined_regions"] == full - 1
    _shared(frs)


def test_refine_must_be_a_bool():
    with pytest.raises(ValueError, match="refine"):
        _fragments(count=4, n=16, refine="yes")
