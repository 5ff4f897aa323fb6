"""Vertex splits in lattice cells that hold two junctions: they keep every
fragment closed and every seam shared, and they bring the worst vertex onto
the exact polytopes."""

import sys
from pathlib import Path

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.meshing import junctions

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import m3  # noqa: E402
from test_fragments import _triangles, box_hausdorff  # noqa: E402

SIZE = np.array([1.0, 0.7, 0.5])


def _fragments(seed=2, n=64):
    seeds = sf.uniform_seeds(8, -SIZE / 2, SIZE / 2, seed=seed)
    # refinement (refine.py) would take these cells over: splits alone here
    return sf.mesh_fragments(
        sf.box(SIZE), sf.voronoi(seeds), n, bounds=(-SIZE / 2 - 0.05, SIZE / 2 + 0.05), refine=False
    )


def test_splits_keep_fragments_closed_and_seams_shared():
    frs = _fragments()
    assert frs[0].metadata["junction_splits"] >= 1
    by = {fr.cell: fr for fr in frs}
    for fr in frs:
        m = fr.mesh
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0 and m.area_faces.min() > 0
        for j in np.unique(fr.neighbor[fr.neighbor >= 0]).tolist():
            mine = m.vertices[m.faces[fr.neighbor == j]]
            theirs = by[j].mesh.vertices[by[j].mesh.faces[by[j].neighbor == fr.cell]]
            assert _triangles(mine) == _triangles(theirs[:, ::-1])


@pytest.mark.skipif(m3 is None, reason="manifold3d is not installed (pip install manifold3d)")
def test_splits_bring_the_worst_vertex_onto_the_polytopes(monkeypatch):
    pytest.importorskip("rtree")
    with_splits = box_hausdorff(2, refine=False)
    monkeypatch.setattr(junctions, "SPLIT_TOL", np.inf)  # no cell is split
    without = box_hausdorff(2, refine=False)
    # measured 0.005 h against 0.457 h: one cell there holds two Voronoi vertices
    assert with_splits <= 0.05 < without


def test_fan_order_and_open_fans():
    tris = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]])
    order = junctions._fan(tris, 0)
    assert sorted(order) == [0, 1, 2]
    assert junctions._fan(tris[:2], 0) is None  # an open fan
