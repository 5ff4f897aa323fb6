"""Taichi and GLSL pattern evaluation agree with the numpy float64 reference."""

import numpy as np
import pytest
from cases import all_patterns

import sdf_fracture as sf
from sdf_fracture.backends import gl

PATTERNS = all_patterns()
GL_OK, GL_REASON = gl.gl_available()


def _size(pattern):
    return 2.0 / max(pattern.n_cells, 1) ** (1 / 3)  # typical cell size over the 2 m test domain


def _compare(pattern, ids, bd, ref_ids, ref_bd, tol):
    away = ref_bd > 1e-6
    assert np.all(ids[away] == ref_ids[away]), f"{np.sum(ids[away] != ref_ids[away])} ids differ"
    assert np.abs(bd[away] - ref_bd[away]).max() <= tol


@pytest.mark.parametrize("name", list(PATTERNS))
def test_taichi_matches_numpy(name):
    pattern = PATTERNS[name]
    p = np.random.default_rng(5).uniform(-1.5, 1.5, (100_000, 3))
    ref_ids, ref_bd = pattern.evaluate(p)
    ids, bd = pattern.evaluate(p, backend="taichi")
    _compare(pattern, ids, bd, ref_ids, ref_bd, 1e-5 * _size(pattern))


@pytest.mark.skipif(not GL_OK, reason=f"no headless GL 3.3 (EGL): {GL_REASON}")
@pytest.mark.parametrize("name", list(PATTERNS))
def test_glsl_matches_numpy(name):
    pattern = PATTERNS[name]
    p = np.random.default_rng(6).uniform(-1.5, 1.5, (20_000, 3))
    ref_ids, ref_bd = pattern.evaluate(p)
    src = sf.to_glsl(pattern)
    out = gl.evaluate_glsl_vec(src, p, "sdf", 2)
    _compare(pattern, np.rint(out[:, 0]).astype(np.int64), out[:, 1], ref_ids, ref_bd, 1e-5 * _size(pattern))


def test_many_seeds_stay_exact_in_taichi():
    seeds = sf.uniform_seeds(100_000, (-1, -1, -1), (1, 1, 1), seed=9)
    pattern = sf.voronoi(seeds)
    # inside the seeds' box: outside it cells are unbounded and float32 walls
    # far from their seeds lose digits (float64 kernels stay exact there)
    p = np.random.default_rng(7).uniform(-1.0, 1.0, (20_000, 3))
    ref_ids, ref_bd = pattern.evaluate(p)
    ids, bd = pattern.evaluate(p, backend="taichi")
    _compare(pattern, ids, bd, ref_ids, ref_bd, 1e-5 * 2.0 / 100_000 ** (1 / 3))
    ids, bd = pattern.evaluate(p * 1.1, backend="taichi", dtype="f64")
    ref_ids, ref_bd = pattern.evaluate(p * 1.1)
    _compare(pattern, ids, bd, ref_ids, ref_bd, 1e-12)


def test_reseeding_and_moving_do_not_recompile():
    p = np.random.default_rng(8).uniform(-1, 1, (1000, 3))
    sf.voronoi(sf.uniform_seeds(50, (-1, -1, -1), (1, 1, 1), seed=0)).placed(at=(0, 0, 0)).evaluate(p, backend="taichi")
    before = sf.kernel_stats()
    for s in range(1, 6):
        seeds = sf.uniform_seeds(50 + 40 * s, (-1, -1, -1), (1, 1, 1), seed=s)
        sf.voronoi(seeds).placed(at=(0.1 * s, 0, 0), rotation="random", seed=s).evaluate(p, backend="taichi")
    assert sf.kernel_stats()["compiled"] == before["compiled"]
