"""Culling a pattern to a box: the cells kept are the ones that meet it, the
partition inside it is unchanged, and a placed pattern culls in the world."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.patterns.base import Placed

LO, HI = np.array([-0.75, -0.6, -0.5]), np.array([0.75, 0.6, 0.5])


@pytest.mark.parametrize("placed", [False, True])
def test_cull_keeps_the_partition_inside_the_box(placed):
    pattern = sf.voronoi(sf.uniform_seeds(80, LO - 1.0, HI + 1.0, seed=2))
    if placed:
        pattern = pattern.placed(at=(0.2, -0.1, 0.5), normal=(0.3, 0, -1), rotation="random", seed=4)
    reduced, keep = pattern.cull(LO, HI)
    assert 0 < len(keep) < pattern.n_cells and reduced.n_cells == len(keep)
    assert type(reduced) is type(pattern)
    p = np.random.default_rng(1).uniform(LO, HI, (20000, 3))
    # every point of the box lies in the same cell before and after (by original id)
    assert np.array_equal(keep[reduced.cell_of(p)], pattern.cell_of(p))
    # every cell that owns a point of the box is kept
    assert set(np.unique(pattern.cell_of(p))) <= set(keep.tolist())
    assert np.allclose(reduced.world_seeds(), pattern.world_seeds()[keep])


def test_placed_frames_round_trip_and_other_kinds_stay_whole():
    placed = sf.voronoi(sf.uniform_seeds(10, LO, HI, seed=3)).placed(
        at=(1.0, 2.0, 3.0), normal=(0, 1, 0), rotation=0.4, scale=2.0
    )
    assert isinstance(placed, Placed)
    q = np.random.default_rng(0).normal(size=(5, 3))
    assert np.allclose(placed.to_local(placed.to_world(q)), q)
    slabs = sf.slices(5, 0.3)
    same, keep = slabs.cull(LO, HI)
    assert same is slabs and np.array_equal(keep, np.arange(slabs.n_cells))
    assert slabs.world_seeds() is None
    with pytest.raises(TypeError, match="no seeds"):
        slabs.with_seeds(np.zeros((2, 3)))
    # seeds far off: the nearest one's cell holds the whole box, the other is dropped
    far = sf.voronoi(np.array([[10.0, 0, 0], [11.0, 0, 0]]))
    one, keep = far.cull(LO, HI)
    assert one.n_cells == 1 and keep.tolist() == [0]
