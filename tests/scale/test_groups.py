"""Groups of a split fracture: coherent, equal, deterministic partitions of the cells."""

import numpy as np
import pytest

from sdf_fracture.scale.groups import spatial_groups


def test_groups_are_coherent_equal_and_the_same_every_time():
    pts = np.random.default_rng(0).uniform(-1, 1, (1001, 3)) * [3, 1, 1]
    for k in (1, 2, 3, 7):
        g = spatial_groups(pts, k)
        assert len(g) == k
        assert np.array_equal(np.sort(np.concatenate(g)), np.arange(len(pts)))
        sizes = [len(x) for x in g]
        assert max(sizes) - min(sizes) <= 1 + k // 2
        assert all(np.array_equal(a, b) for a, b in zip(g, spatial_groups(pts, k), strict=True))
    left, right = spatial_groups(pts, 2)
    assert pts[left, 0].max() <= pts[right, 0].min()  # cut across the longest side
    with pytest.raises(ValueError, match="groups"):
        spatial_groups(pts, 0)
