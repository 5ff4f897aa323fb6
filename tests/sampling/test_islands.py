"""Islands from the SDF (sampling/islands.py): necks thinner than a lattice
box, gaps narrower than one, crumbs found by rays, Voronoi and other
patterns, bad input."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.sampling.islands import find_islands

# one cell holds the whole object (the other seed is far away)
WHOLE = sf.voronoi([[10.0, 10.0, 10.0], [11.0, 10.0, 10.0]])


def _balls(gap: float) -> sf.SDF:
    return sf.sphere(0.5, (-0.5 - gap / 2, 0, 0)) | sf.sphere(0.5, (0.5 + gap / 2, 0, 0))


@pytest.mark.parametrize("base", [12, 16, 24, 32])
def test_a_neck_thinner_than_a_lattice_box_joins_its_pieces(base):
    # two balls joined by a rod of radius 0.015: 1/6 to 1/14 of a lattice box
    shape = (
        sf.sphere(0.5, (-0.8, 0, 0))
        | sf.sphere(0.5, (0.8, 0, 0))
        | sf.capsule((-0.8, 0.01, 0.007), (0.8, 0.01, 0.007), 0.015)
    )
    isl = find_islands(shape, WHOLE, base=base)
    assert isl.counts.tolist() == [1, 0]
    # without the rod: two
    assert find_islands(sf.sphere(0.5, (-0.8, 0, 0)) | sf.sphere(0.5, (0.8, 0, 0)), WHOLE, base=base).counts[0] == 2


@pytest.mark.parametrize("gap", [0.03, 0.05])
def test_a_gap_narrower_than_a_lattice_box_keeps_pieces_apart(gap):
    isl = find_islands(_balls(gap), WHOLE, base=16)  # lattice box 0.13 m, finest 0.008 m
    assert isl.counts[0] == 2
    # labels follow the pieces
    lab = isl.label(0, np.array([[-0.5 - gap / 2, 0, 0], [0.5 + gap / 2, 0, 0]]))
    assert lab[0] != lab[1]
    lo0, hi0 = isl.bounds(0, int(lab[0]))
    assert hi0[0] <= 0.1 and lo0[0] >= -1.2


def test_voronoi_cells_and_other_patterns_agree():
    # a ring in the xy plane cut at x = -0.4, 0, 0.4: one arc in each end
    # cell, two in each middle one (the hole parts them)
    ring = sf.torus(0.6, 0.15)
    seeds = np.array([[-0.6, 0, 0], [-0.2, 0, 0], [0.2, 0, 0], [0.6, 0, 0]])
    assert find_islands(ring, sf.voronoi(seeds)).counts.tolist() == [1, 2, 2, 1]
    # the same cuts as slabs (no Voronoi planes: each cell's own SDF)
    slabs = find_islands(ring, sf.slices(4, 0.4, axis="x"))
    assert sorted(slabs.counts.tolist()) == [1, 1, 2, 2]


def test_ray_segments_find_a_crumb_between_lattice_samples():
    # a flake 6 mm thick, 0.2 m from a large block: thinner than a lattice
    # box, so the lattice alone may miss it; the rays do not
    shape = sf.box((1.0, 1.0, 1.0)) | sf.box((0.006, 0.2, 0.2), (0.713, 0.0, 0.0))
    plain = find_islands(shape, WHOLE, base=12, levels=2)
    props = sf.fragment_mass_properties(
        shape, WHOLE, 1.0, rtol=1e-2, min_rays=4096, max_rays=4096, runs=4, boundary_rays=4096
    )
    segs = [s.ends for s in props.boundary_segments]
    with_rays = find_islands(shape, WHOLE, segments=segs, base=12, levels=2)
    assert with_rays.counts[0] == 2 and plain.counts[0] <= 2
    lab = with_rays.segment_island[0]
    assert lab.min() >= 0
    # the flake's segments carry its own island
    mid = segs[0].mean(axis=1)
    flake = mid[:, 0] > 0.6
    assert flake.any() and len(set(lab[flake].tolist())) == 1 and len(set(lab[~flake].tolist())) == 1
    assert lab[flake][0] != lab[~flake][0]


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="base"):
        find_islands(sf.sphere(1.0), WHOLE, base=1)
    with pytest.raises(ValueError, match="levels"):
        find_islands(sf.sphere(1.0), WHOLE, levels=-1)
    with pytest.raises(ValueError, match="finite bounds"):
        find_islands(sf.plane(), WHOLE)
    with pytest.raises(ValueError, match="pattern"):
        find_islands(sf.sphere(1.0), sf.sphere(1.0))
    with pytest.raises(ValueError, match="one entry per cell"):
        find_islands(sf.sphere(1.0), WHOLE, segments=[None])


def test_thin_cells_of_any_pattern_are_one_piece_each():
    # slabs 0.015 m thick (2.4 finest boxes), tilted: each is convex, so one
    # island each; none missed between lattice points
    isl = find_islands(sf.sphere(1.0), sf.slices(60, 0.015, tilt=0.5, seed=3))
    assert isl.counts.tolist() == [1] * 60
    radial = find_islands(sf.sphere(1.0), sf.radial(4, 32, radius=1.0, center_radius=0.1, jitter=0.3))
    assert set(radial.counts.tolist()) == {1}


def test_cells_must_name_cells():
    for bad in ([-1], [0.5], [2]):
        with pytest.raises(ValueError, match="cells must be"):
            find_islands(sf.sphere(1.0), WHOLE, cells=bad)
    assert find_islands(sf.sphere(1.0), WHOLE, cells=[1]).counts.tolist() == [0, 0]


def test_cells_known_to_hold_one_convex_piece_need_no_boxes(monkeypatch):
    from sdf_fracture.sampling import islands

    # a slab with a bore: cells away from the bore hold convex pieces
    shape = sf.box((2.0, 2.0, 0.5)) - sf.cylinder(0.15)
    pattern = sf.voronoi(sf.uniform_seeds(24, (-1, -1, -0.25), (1, 1, 0.25), seed=3))
    props = sf.fragment_mass_properties(
        shape, pattern, 1.0, rtol=1e-2, min_rays=2048, max_rays=2048, runs=4, boundary_rays=2048
    )
    segs = [s.ends for s in props.boundary_segments]
    known, _ = islands._known_cells(shape, pattern)
    assert np.count_nonzero((known == islands.CONVEX) | (known == islands.WHOLE)) >= 12
    fast = find_islands(shape, pattern, segments=segs)
    monkeypatch.setattr(islands, "_known_cells", lambda shape, pattern: (None, []))
    plain = find_islands(shape, pattern, segments=segs)
    assert fast.counts.tolist() == plain.counts.tolist()
    assert fast.evaluations < 0.8 * plain.evaluations
    # every segment of a known cell lies in its one island, and labels still work there
    for c in np.flatnonzero((known == islands.CONVEX) | (known == islands.WHOLE)):
        if len(segs[c]):
            assert fast.counts[c] == 1 and np.all(fast.segment_island[c] == 0)
            assert np.all(fast.label(c, segs[c].reshape(-1, 2, 3).mean(axis=1)) == 0)


def test_touching_boxes_of_one_size_are_the_brute_force_pairs():
    from sdf_fracture.sampling.islands import _same_level_pairs

    rng = np.random.default_rng(7)
    # compact cells (a table over each cell's box) and boxes of one cell far apart (sorted search)
    for side, n, cells, span in ((1, 400, 5, 12), (2, 900, 30, 40), (4, 60, 2, 200), (1, 5, 1, 5000)):
        ijk = rng.integers(0, span, size=(n, 3)) * 2 * side + side  # centres, half finest units
        key = np.unique(np.column_stack([ijk, rng.integers(0, cells, n) * 10**6]), axis=0)
        got = {tuple(sorted(p)) for p in _same_level_pairs(key, side).tolist()}
        d = np.abs(key[:, None, :3] - key[None, :, :3]).max(axis=2)
        same = key[:, None, 3] == key[None, :, 3]
        i, j = np.nonzero(np.triu(same & (d <= 2 * side), 1))
        assert got == set(zip(i.tolist(), j.tolist(), strict=True))


def test_far_apart_boxes_of_one_cell_need_no_table_over_their_span():
    import tracemalloc

    from sdf_fracture.sampling.islands import _same_level_pairs

    span = 1 << 16  # base 256 with 8 levels: a table over this cell's box would be 2 PiB
    key = np.array([[1, 1, 1, 0], [2 * span + 1, 2 * span + 1, 2 * span + 1, 0], [3, 1, 1, 0]])
    tracemalloc.start()
    pairs = _same_level_pairs(key, 1)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert sorted(map(sorted, pairs.tolist())) == [[0, 2]] and peak < 1 << 20
