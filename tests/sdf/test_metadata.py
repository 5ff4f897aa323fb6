"""Metadata is true: Lipschitz constants, bounds, sub-level bounds and
exactness, checked by sampling every node type and the random compositions."""

import zlib

import numpy as np
import pytest
from conformance_cases import DOMAIN, IDS, SHAPES
from scipy.spatial import cKDTree

from sdf_fracture.sdf.primitives import PRIMITIVES
from sdf_fracture.testing import node_zoo

EXACT_NAMES = [n for n in node_zoo() if node_zoo()[n].exact]


@pytest.mark.parametrize("name", IDS)
def test_lipschitz_holds_on_sampled_pairs(name):
    shape = SHAPES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    a = rng.uniform(-DOMAIN, DOMAIN, (30000, 3))
    step = rng.normal(size=a.shape)
    step *= (10.0 ** rng.uniform(-4, -0.5, len(a)) / np.linalg.norm(step, axis=1))[:, None]
    b = a + step
    ratio = np.abs(shape(a) - shape(b)) / np.linalg.norm(a - b, axis=1)
    assert ratio.max() <= shape.lipschitz * (1 + 1e-6) + 1e-9, f"{name}: {ratio.max():.6g} > L={shape.lipschitz:.6g}"


@pytest.mark.parametrize("name", IDS)
def test_inside_points_lie_in_bounds(name):
    shape = SHAPES[name]
    rng = np.random.default_rng(1 + zlib.crc32(name.encode()))
    p = rng.uniform(-3, 3, (60000, 3))
    d = shape(p)
    lo, hi = shape.bounds
    inside = p[d < 0]
    assert np.all(inside >= lo - 1e-9) and np.all(inside <= hi + 1e-9), name
    # growth: points with f < t lie in the t-sub-level box
    for t in (0.05, 0.3):
        lo_t, hi_t = shape.sublevel_bounds(t)
        q = p[d < t]
        assert np.all(q >= lo_t - 1e-9) and np.all(q <= hi_t + 1e-9), (name, t)


def _surface_samples(shape, lo, hi, n=160):
    """Points on the zero set found from signs alone: bisect every grid edge
    whose ends differ in sign (independent of the distance values)."""
    axes = [np.linspace(lo[a], hi[a], n) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    inside = shape(grid.reshape(-1, 3)).reshape(n, n, n) < 0
    pts = []
    for a in range(3):
        sl0 = [slice(None)] * 3
        sl1 = [slice(None)] * 3
        sl0[a] = slice(0, -1)
        sl1[a] = slice(1, None)
        change = inside[tuple(sl0)] != inside[tuple(sl1)]
        p0 = grid[tuple(sl0)][change]
        p1 = grid[tuple(sl1)][change]
        in0 = inside[tuple(sl0)][change]
        for _ in range(30):
            mid = (p0 + p1) / 2
            m_in = shape(mid) < 0
            same = m_in == in0
            p0 = np.where(same[:, None], mid, p0)
            p1 = np.where(same[:, None], p1, mid)
        pts.append((p0 + p1) / 2)
    return np.concatenate(pts)


@pytest.mark.parametrize("name", EXACT_NAMES)
def test_exact_nodes_match_brute_force_distance(name):
    shape = node_zoo()[name]
    lo, hi = -np.full(3, 1.6), np.full(3, 1.6)
    surf = _surface_samples(shape, lo, hi)
    h = (hi - lo)[0] / 159
    tree = cKDTree(surf)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.2, 1.2, (4000, 3))
    d = shape(q)
    brute, _ = tree.query(q)
    # samples lie on the surface, so the sampled distance never undercuts the
    # true one; it overshoots by at most the sampling gap, about h on the
    # faces and up to 1.5 h next to sharp edges and apexes that no grid edge hits
    assert np.all(np.abs(d) <= brute + 1e-7), name
    assert np.all(np.abs(d) >= brute - 1.5 * h), f"{name}: worst {np.max(brute - np.abs(d)):.4g} vs h={h:.4g}"
    # eikonal: |grad f| = 1 away from the medial axis
    e = 1e-6
    grad = np.stack([(shape(q + e * np.eye(3)[a]) - shape(q - e * np.eye(3)[a])) / (2 * e) for a in range(3)], axis=1)
    norms = np.linalg.norm(grad, axis=1)
    assert np.median(np.abs(norms - 1)) < 1e-5, name


def test_every_primitive_is_in_the_zoo():
    zoo = node_zoo()
    assert set(PRIMITIVES) <= set(zoo)
    exact = {n for n in PRIMITIVES if zoo[n].exact}
    assert exact == set(PRIMITIVES) - {"ellipsoid"}


def test_bounds_are_tight_for_primitives():
    # not just conservative: the sphere's box is its own box
    import sdf_fracture as sf

    lo, hi = sf.sphere(0.5, center=(1, 2, 3)).bounds
    np.testing.assert_allclose(lo, [0.5, 1.5, 2.5])
    np.testing.assert_allclose(hi, [1.5, 2.5, 3.5])
    lo, hi = sf.cylinder(0.3, axis="x").bounds
    assert np.isinf(lo[0]) and np.isinf(hi[0]) and hi[1] == 0.3 and hi[2] == 0.3
