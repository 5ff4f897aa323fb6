"""Degenerate input has a documented behaviour; same seed, same pattern."""

import json
import warnings

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.patterns import NO_WALL


def _brute(seeds, p):
    d2 = ((p[:, None, :] - seeds[None]) ** 2).sum(-1)
    i1 = d2.argmin(1)
    e = np.linalg.norm(seeds[None] - seeds[i1][:, None], axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (d2 - d2[np.arange(len(p)), i1][:, None]) / (2 * e)
    w[e == 0] = np.inf
    return i1, w.min(1)


def test_duplicate_seeds_are_merged_with_a_warning():
    s = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 1e-7], [0, 1, 0]], float)
    with pytest.warns(UserWarning, match="2 duplicate seeds merged"):
        v = sf.voronoi(s)
    assert v.n_cells == 3
    np.testing.assert_array_equal(v.seeds, s[[0, 1, 4]])


def test_ties_between_seeds_give_zero_walls_not_nan():
    v = sf.voronoi(np.vstack([np.eye(3), -np.eye(3)]))
    p = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.3, 0.3, 0.3]], float)
    for backend in ("numpy", "taichi"):
        _, bd = v.evaluate(p, backend=backend)
        assert np.all(np.isfinite(bd)) and np.all(np.abs(bd) < 1e-6)


def test_single_seed_is_all_of_space():
    v = sf.voronoi([[0.3, 0.2, 0.1]])
    p = np.random.default_rng(0).uniform(-5, 5, (1000, 3))
    for backend in ("numpy", "taichi"):
        ids, bd = v.evaluate(p, backend=backend)
        assert np.all(ids == 0) and np.all(bd == NO_WALL)
    assert np.all(v.cell(0)(p) < 0)


@pytest.mark.parametrize(
    "seeds",
    [
        np.c_[np.random.default_rng(1).uniform(-1, 1, (200, 2)), np.full(200, 0.5)],  # coplanar
        np.c_[np.linspace(-1, 1, 30), np.linspace(-1, 1, 30) * 0.5, np.zeros(30)],  # collinear
        np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(4)], float) * 0.5,  # cospherical grid
    ],
    ids=["coplanar", "collinear", "grid"],
)
def test_degenerate_seed_sets_stay_exact(seeds):
    v = sf.voronoi(seeds)
    p = np.random.default_rng(2).uniform(-1.5, 2.0, (5000, 3))
    ids, bd = v.evaluate(p)
    ref_ids, ref = _brute(v.seeds, p)
    away = ref > 1e-6
    assert np.all(ids[away] == ref_ids[away])
    assert np.abs(bd - ref).max() <= 1e-9
    t_ids, t_bd = v.evaluate(p, backend="taichi")
    assert np.all(t_ids[away] == ref_ids[away]) and np.abs(t_bd - ref).max() <= 1e-5
    # cell(i) from the (2-D or 1-D) neighbour graph partitions space too
    vals = np.stack([v.cell(i)(p) for i in range(v.n_cells)], axis=1)
    assert np.all((vals[away] < 0).sum(1) == 1)


def test_seeds_far_from_the_origin():
    base = sf.uniform_seeds(200, (-1, -1, -1), (1, 1, 1), seed=3)
    far = base + 1e4
    v = sf.voronoi(far)
    p = np.random.default_rng(4).uniform(-1, 1, (5000, 3)) + 1e4
    ids, bd = v.evaluate(p)
    ref_ids, ref = _brute(far, p)
    away = ref > 1e-6
    assert np.all(ids[away] == ref_ids[away]) and np.abs(bd - ref).max() <= 1e-9
    # float64 kernels are exact; float32 kernels work in the seeds' local
    # frame but the points themselves carry float32 rounding at 1e4 (~5e-4 m)
    t_ids, t_bd = v.evaluate(p, backend="taichi", dtype="f64")
    assert np.all(t_ids[away] == ref_ids[away]) and np.abs(t_bd - ref).max() <= 1e-9
    # the same pattern placed at 1e4 (local seeds, float64 placement) stays
    # accurate in float32 once points are given relative to the impact
    local = sf.voronoi(base)
    q = p - 1e4
    l_ids, l_bd = local.evaluate(q, backend="taichi")
    r_ids, r_bd = local.evaluate(q)
    assert np.all(l_ids[away] == r_ids[away]) and np.abs(l_bd - r_bd).max() <= 1e-5 * 0.34


def test_seeds_outside_the_object_still_partition():
    obj = sf.sphere(0.5)
    seeds = sf.uniform_seeds(40, (2, 2, 2), (3, 3, 3), seed=5)
    v = sf.voronoi(seeds)
    p = sf.seeds_in(obj, 20000, seed=6)
    ids, bd = v.evaluate(p)
    vals = np.stack([v.cell(i)(p) for i in range(v.n_cells)], axis=1)
    assert np.all((vals[bd > 1e-6] < 0).sum(1) == 1)


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: sf.voronoi([[0, 0, np.nan]]), "seeds contain NaN"),
        (lambda: sf.voronoi(np.zeros((0, 3))), "at least one seed"),
        (lambda: sf.voronoi([[0, 0]]), "shape (n, 3)"),
        (lambda: sf.uniform_seeds(0, (0, 0, 0), (1, 1, 1)), "count must be a positive integer"),
        (lambda: sf.slices(3, 0.1, jitter=1.5), "jitter must be < 1"),
        (lambda: sf.radial(3, [4, 5]), "one count per ring"),
        (lambda: sf.bricks(0, 3), "rows must be an integer"),
        (lambda: sf.voronoi([[0, 0, 0], [1, 0, 0]]).cell(2), "cell index must be an integer in [0, 2)"),
        (lambda: sf.voronoi([[0, 0, 0]]).placed(rotation="spin"), "rotation must be an angle"),
        (lambda: sf.voronoi([[0, 0, 0]]).within(3), "expected an SDF region"),
        (lambda: sf.voronoi([[0, 0, 0]]).warp(sf.sphere(1), 0.1), "expected a noise field"),
        (lambda: sf.voronoi([[0, 0, 0], [1, 0, 0]]).refine([5], sf.slices(2, 0.1)), "cell index"),
        (lambda: sf.cutout(np.zeros((0, 4))), "non-empty 2-D"),
        (lambda: sf.cutout("/nonexistent.png"), "does not exist"),
    ],
)
def test_bad_input_raises_value_error(make, words):
    with pytest.raises(ValueError) as err:
        make()
    assert words in str(err.value)


def test_same_seed_same_pattern_bit_for_bit():
    def build(seed):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return [
                sf.impact_seeds(50, 1.0, seed=seed),
                sf.clustered_seeds(4, 5, (-1, -1, -1), (1, 1, 1), 0.1, seed=seed),
                sf.seeds_in(sf.sphere(1), 30, seed=seed),
                np.array(sf.radial(3, 5, seed=seed).params),
                np.array(sf.slices(4, 0.2, jitter=0.5, tilt=0.1, seed=seed).params),
                np.array(sf.voronoi([[0, 0, 0], [1, 0, 0]]).placed(rotation="random", seed=seed).params),
            ]

    for a, b in zip(build(11), build(11), strict=True):
        assert a.tobytes() == b.tobytes()
    assert build(11)[0].tobytes() != build(12)[0].tobytes()
    p1 = json.dumps(sf.patterns.to_json(sf.load_pattern("patterns/rock.py", seed=3)))
    p2 = json.dumps(sf.patterns.to_json(sf.load_pattern("patterns/rock.py", seed=3)))
    assert p1 == p2


def test_impact_seeds_are_denser_near_the_impact():
    s = sf.impact_seeds(4000, 1.0, falloff=2.0, inner_radius=0.05, seed=0)
    r = np.linalg.norm(s, axis=1)
    near = np.sum(r < 0.25) / (0.25**3)
    far = np.sum((r > 0.75) & (r < 1.0)) / (1.0 - 0.75**3)
    assert near > 5 * far
