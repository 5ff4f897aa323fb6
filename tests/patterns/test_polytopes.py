"""Cells as polytopes clipped to a box: every path agrees, the cells tile the
box, and each polytope is its cell (its vertices on the cell's side of
every wall, the cell's sampled points inside its hull)."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

import sdf_fracture as sf
from sdf_fracture.patterns.polytopes import (
    box_halfspaces,
    cell_halfspaces,
    clip_polytope,
    clip_polytopes,
    pattern_polytopes,
)
from sdf_fracture.patterns.voronoi import cull_cells

LO, HI = np.array([-0.75, -0.6, -0.5]), np.array([0.75, 0.6, 0.5])


def _voronoi_cases():
    yield "uniform 40", sf.voronoi(sf.uniform_seeds(40, LO, HI, seed=3))
    # seeds around an impact on the box's face: most cells cross the face, some miss the box
    placed = sf.voronoi(sf.impact_seeds(64, 1.0, falloff=2.0, seed=1)).placed(
        at=(0.3, 0.1, 0.5), normal=(0, 0, -1), rotation=True, seed=2
    )
    yield "impact 64, placed", placed
    yield "impact 64, culled", cull_cells(placed, LO, HI)[0]
    yield "two seeds", sf.voronoi(np.array([[-0.2, 0.0, 0.0], [0.3, 0.1, 0.0]]))


@pytest.mark.parametrize("name, pattern", list(_voronoi_cases()))
def test_voronoi_cells_tile_the_box(name, pattern):
    planes, verts = pattern_polytopes(pattern, LO, HI)
    vol = sum(ConvexHull(v).volume for v in verts if v is not None)
    assert vol == pytest.approx(float(np.prod(HI - LO)), rel=1e-9)
    rng = np.random.default_rng(0)
    p = rng.uniform(LO, HI, (4000, 3))
    owner = pattern.cell_of(p)
    for c, (pl, v) in enumerate(zip(planes, verts, strict=True)):
        mine = p[owner == c]
        if v is None:
            assert len(mine) == 0, f"cell {c} has points but no polytope"
            continue
        assert not v.flags.writeable and not pl.flags.writeable
        assert (v @ pl[:, :3].T - pl[:, 3] <= 1e-9).all()  # every vertex on the inner side of every wall
        if len(mine):
            assert (Delaunay(v).find_simplex(mine) >= 0).all()


@pytest.mark.parametrize("name, pattern", list(_voronoi_cases()))
def test_batched_voronoi_path_matches_one_cell_at_a_time(name, pattern):
    planes, verts = pattern_polytopes(pattern, LO, HI)
    box = box_halfspaces(LO, HI)
    for c in range(pattern.n_cells):
        pl, seed = cell_halfspaces(pattern, c)
        got = clip_polytope(pl, LO, HI, seed)
        if got is None:
            assert verts[c] is None
            continue
        v, active = got
        assert verts[c] is not None
        # the same polytope: the same set of vertices, up to order and repeats
        a = np.unique(np.round(v, 9), axis=0)
        b = np.unique(np.round(verts[c], 9), axis=0)
        assert a.shape == b.shape and np.allclose(a, b, atol=1e-9)
        walls = planes[c][~np.isin(planes[c], box).all(axis=1)]
        assert len(walls) == int(active.sum())


def test_vertex_enumeration_matches_qhull():
    pattern = sf.voronoi(sf.uniform_seeds(24, LO - 0.3, HI + 0.3, seed=5))
    cells = [cell_halfspaces(pattern, c) for c in range(pattern.n_cells)]
    enumerated = clip_polytopes([pl for pl, _ in cells], LO, HI)
    for (pl, seed), got in zip(cells, enumerated, strict=True):
        ref = clip_polytope(pl, LO, HI, seed)
        assert (got is None) == (ref is None)
        if got is not None:
            assert ConvexHull(got[0]).volume == pytest.approx(ConvexHull(ref[0]).volume, rel=1e-9)
            assert (got[1] == ref[1]).all()


def test_other_convex_patterns_and_none():
    planes, verts = pattern_polytopes(sf.slices(5, 0.3), LO, HI)
    assert sum(ConvexHull(v).volume for v in verts if v is not None) == pytest.approx(float(np.prod(HI - LO)))
    planes, verts = pattern_polytopes(None, LO, HI)
    assert len(verts) == 1 and ConvexHull(verts[0]).volume == pytest.approx(float(np.prod(HI - LO)))
    assert len(planes[0]) == 6
