"""Every pattern partitions space: one cell per point, cell_of agrees with
the sign of cell(i), cells do not overlap; boundary distances are exact."""

import numpy as np
import pytest
from cases import all_patterns, base_kinds, composites

import sdf_fracture as sf
from sdf_fracture.patterns import NO_WALL, Warped

PATTERNS = all_patterns()
N = 100_000


def _points(seed=0, n=N, extent=1.6):
    return np.random.default_rng(seed).uniform(-extent, extent, (n, 3))


def _unwarp(pattern, p):
    """Warped patterns' cells are the inner cells at W(p): test the partition there."""
    while isinstance(pattern, Warped):
        inner, noise = pattern.children
        p = p + pattern.params[0] * noise.vector(p)
        pattern = inner
    return pattern, p


@pytest.mark.parametrize("name", list(PATTERNS))
def test_partition_property(name):
    pattern = PATTERNS[name]
    # 100k points for every kind; the 400-rectangle shipped cutout costs
    # 27 x 434 box evaluations per point, so its script gets 20k
    p = _points(1, 20_000 if name == "script_shatter_cutout" else N)
    ids, bd = pattern.evaluate(p)
    assert ids.min() >= 0 and ids.max() < pattern.n_cells
    inner, q = _unwarp(pattern, p)
    if inner is not pattern:  # the warped cell is the inner cell at the warped point
        few = p[:200]
        np.testing.assert_allclose(
            pattern.cell(int(ids[0]))(few), inner.cell(int(ids[0]))(_unwarp(pattern, few)[1]), atol=1e-12
        )
    negative = np.zeros(len(p), np.int64)
    own = np.empty(len(p))
    for i in range(pattern.n_cells):
        v = inner.cell(i)(q)
        negative += v < 0
        own[ids == i] = v[ids == i]
    away = bd > 1e-6  # ties on a wall may go either way
    assert np.all(negative[away] == 1), f"{name}: {np.sum(negative[away] != 1)} points in 0 or 2+ cells"
    assert np.all(own[away] < 0), f"{name}: cell_of disagrees with the sign of cell(i)"


@pytest.mark.parametrize("name", list(base_kinds()))
def test_boundary_distance_matches_brute_force(name):
    pattern = base_kinds()[name]
    p = _points(2, 20000)
    ids, bd = pattern.evaluate(p)
    if isinstance(pattern, sf.patterns.Voronoi):
        s = pattern.seeds
        d2 = ((p[:, None, :] - s[None]) ** 2).sum(-1)
        i1 = d2.argmin(1)
        e = np.linalg.norm(s[None] - s[i1][:, None], axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            walls = (d2 - d2[np.arange(len(p)), i1][:, None]) / (2 * e)
        walls[e == 0] = np.inf
        ref_ids, ref = i1, walls.min(1)
    elif isinstance(pattern, sf.patterns.Cutout):  # nearest box of another label, exact box SDFs
        rows = pattern.rows
        box = np.stack([sf.patterns.kinds.IntervalBox((), tuple(r[:6]))(p) for r in rows], axis=1)
        ref_ids = rows[box.argmin(1), 6].astype(np.int64)
        ref = np.where(rows[None, :, 6] != ref_ids[:, None], box, np.inf).min(1)
    else:  # the other cells tile the complement, and their SDFs are exact outside
        vals = np.stack([pattern.cell(i)(p) for i in range(pattern.n_cells)], axis=1)
        ref_ids = vals.argmin(1)
        vals[np.arange(len(p)), ref_ids] = np.inf
        ref = vals.min(1)
    ref = np.minimum(ref, NO_WALL)
    away = ref > 1e-6
    assert np.all(ids[away] == ref_ids[away])
    assert np.abs(bd - ref).max() <= 1e-9, name


def test_composite_boundary_distances_follow_their_definitions():
    c = composites()
    p = _points(3, 20000)
    vor = c["within"].children[0]
    ids, bd = vor.evaluate(p)
    # within: min(inner wall, distance to the region's surface) inside, the latter outside
    w_ids, w_bd = c["within"].evaluate(p)
    r = np.linalg.norm(p, axis=1) - 0.8
    np.testing.assert_allclose(w_bd, np.where(r < 0, np.minimum(bd, -r), r), atol=1e-12)
    assert np.all(w_ids[r >= 0] == vor.n_cells) and np.all(w_ids[r < 0] == ids[r < 0])
    # placed: the local pattern at R^T (p - t) / s, distances times s
    pl = c["placed"]
    local = (p - np.array(pl.params[:3])) @ pl.matrix / pl.params[12]
    l_ids, l_bd = pl.children[0].evaluate(local)
    p_ids, p_bd = pl.evaluate(p)
    np.testing.assert_array_equal(p_ids, l_ids)
    np.testing.assert_allclose(p_bd, l_bd * pl.params[12], atol=1e-12)
    # refine: refined cells take the smaller wall of parent and sub-pattern
    rf = c["refined"]
    s_ids, s_bd = rf.children[1].evaluate(p)
    f_ids, f_bd = rf.evaluate(p)
    refined = np.isin(ids, [0, 3])
    np.testing.assert_allclose(f_bd[refined], np.minimum(bd, s_bd)[refined], atol=1e-12)
    np.testing.assert_allclose(f_bd[~refined], bd[~refined], atol=1e-12)
    assert rf.n_cells == 30 + 2 * 2 and set(np.unique(f_ids)) <= set(range(rf.n_cells))


def test_warped_distance_is_a_valid_bound():
    pat = sf.radial(3, 6).warp(sf.noise(0.4, octaves=2, seed=1), 0.06)
    p = _points(4, 4000, 1.0)
    ids, bd = pat.evaluate(p)
    # a step of bd in any direction never leaves the cell
    rng = np.random.default_rng(0)
    d = rng.normal(size=p.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    moved = pat.cell_of(p + 0.999 * bd[:, None] * d)
    assert np.all(moved == ids)
