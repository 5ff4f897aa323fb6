"""Exact ray chords (sampling/chords.py): which graphs they take, every
primitive and transform against analytic values and the sphere tracer,
convex cells against exact polytopes, error bars, determinism, bad input."""

import sys
from pathlib import Path

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.patterns.polytopes import clip_polytope, polytope_moments
from sdf_fracture.sampling import fragment_mass_properties, mass_properties
from sdf_fracture.sampling.chords import castable, flat_directions

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import csg_scene_manifold, fragment_volumes, m3  # noqa: E402


def test_which_graphs_are_cast_exactly():
    yes = [
        sf.csg_scene(),
        sf.box(1.0).rotate(0.4, "x").scale(2.0),
        sf.capped_cylinder(0.3, 0.8, axis="x") | sf.ellipsoid((0.5, 0.3, 0.2)).translate((1, 0, 0)),
        sf.sphere(1.0) & sf.plane((0, 0, 1), 0.2),
        sf.sphere(1.0).scale((1.0, 2.0, 0.5)),
        sf.capsule((0, 0, 0), (1, 0, 0), 0.2) - sf.box(0.3),
    ]
    no = [
        sf.torus(0.6, 0.2),
        sf.rounded_box(1.0, 0.1),
        sf.sphere(1.0).union(sf.box(1.2), k=0.1),
        sf.box(1.0).twist(1.0),
        sf.sphere(1.0).shell(0.05),
    ]
    assert all(castable(s.program()) for s in yes)
    assert not any(castable(s.program()) for s in no)
    # a rounded box is the same structure as a box: the radius decides
    assert not castable(sf.rounded_box(1.0, 0.1).program()) and castable(sf.box(1.0).program())


def test_flat_directions_follow_the_transforms():
    rot = sf.rotation_matrix(0.5, (1.0, 1.0, 0.0))
    normals, axes = flat_directions(sf.box(1.0).rotate(matrix=rot).program())
    assert len(axes) == 0
    # the box's face normals turn with it
    np.testing.assert_allclose(np.abs(normals @ rot), np.eye(3), atol=1e-12)
    normals, axes = flat_directions(sf.capped_cylinder(0.5, 1.0, axis="x").program())
    np.testing.assert_allclose(np.abs(axes), [[1.0, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(np.abs(normals), [[1.0, 0, 0]], atol=1e-12)


def _box_inertia(sides, m):
    a, b, c = sides
    return m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


@pytest.mark.parametrize(
    "name, shape, volume, centre, inertia",
    [
        (
            "sphere",
            sf.sphere(0.5, center=(0.1, 0.2, -0.3)),
            4 / 3 * np.pi / 8,
            (0.1, 0.2, -0.3),
            0.4 * (4 / 3 * np.pi / 8) * 0.25 * np.eye(3),
        ),
        ("box", sf.box((1.0, 0.6, 0.4), center=(0.2, 0, 0)), 0.24, (0.2, 0, 0), _box_inertia((1.0, 0.6, 0.4), 0.24)),
        (
            "ellipsoid",
            sf.ellipsoid((0.6, 0.4, 0.2)),
            4 / 3 * np.pi * 0.048,
            (0, 0, 0),
            4 / 3 * np.pi * 0.048 / 5 * np.diag([0.2, 0.4, 0.52]),
        ),
        (
            "capped cylinder",
            sf.capped_cylinder(0.3, 0.5, axis="y"),
            np.pi * 0.045,
            (0, 0, 0),
            np.pi * 0.045 * np.diag([0.09 / 4 + 0.25 / 12, 0.09 / 2, 0.09 / 4 + 0.25 / 12]),
        ),
        (
            "half box",
            sf.box(1.0) & sf.plane((0, 0, 1), 0.0),
            0.5,
            (0, 0, -0.25),
            0.5 * np.diag([1 / 12 + 1 / 48, 1 / 12 + 1 / 48, 1 / 6]),
        ),
        ("box minus cylinder", sf.box(1.0) - sf.cylinder(0.25), 1 - np.pi / 16, (0, 0, 0), None),
        ("scaled sphere", sf.sphere(0.5).scale((1.0, 2.0, 0.5)), 4 / 3 * np.pi / 8, (0, 0, 0), None),
        (
            "capsule",
            sf.capsule((-0.3, 0.1, 0.0), (0.4, -0.2, 0.3), 0.2),
            np.pi * 0.04 * np.sqrt(0.49 + 0.09 + 0.09) + 4 / 3 * np.pi * 0.008,
            (0.05, -0.05, 0.15),
            None,
        ),
    ],
)
def test_primitives_and_transforms_against_analytic_values(name, shape, volume, centre, inertia):
    mp = mass_properties(shape, rtol=1e-5, method="chords")
    assert mp.converged
    assert abs(mp.volume / volume - 1) <= 4e-5, name
    assert abs(mp.volume - volume) <= 5 * mp.volume_stderr + 1e-12, name
    np.testing.assert_allclose(mp.center_of_mass, centre, atol=1e-4 * np.cbrt(volume))
    if inertia is not None:
        np.testing.assert_allclose(mp.inertia, inertia, atol=1e-4 * np.abs(inertia).max())


def test_chords_agree_with_the_sphere_tracer():
    shape = (sf.sphere(0.8) & sf.box(1.2).rotate(0.3, "z")) - sf.capped_cylinder(0.25, 0.4).translate((0.2, 0, 0))
    a = mass_properties(shape, rtol=2e-4, method="chords")
    b = mass_properties(shape, rtol=2e-4, method="trace")
    assert abs(a.volume - b.volume) <= 4 * np.hypot(a.volume_stderr, b.volume_stderr)
    np.testing.assert_allclose(a.center_of_mass, b.center_of_mass, atol=2e-3)
    np.testing.assert_allclose(a.inertia, b.inertia, atol=2e-3 * np.abs(b.inertia).max())


def test_a_thin_plate_is_never_missed():
    # 1 mm thick: exact chords need no step size to find it
    plate = sf.box((1.0, 1.0, 1e-3)).rotate(0.2, "x")
    mp = mass_properties(plate, rtol=1e-4, method="chords")
    assert abs(mp.volume / 1e-3 - 1) <= 5e-4


def test_polytope_moments_of_a_tetrahedron_and_clipped_cells():
    tet = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    planes = np.array([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 0], [1, 1, 1, 1 / np.sqrt(1)]])
    planes[3] /= np.array([np.sqrt(3)] * 3 + [np.sqrt(3)])
    m, area = polytope_moments([(tet, planes)])
    assert m[0, 0] == pytest.approx(1 / 6)
    np.testing.assert_allclose(m[0, 1:4], 1 / 24)  # centroid 1/4
    np.testing.assert_allclose(m[0, 4:7], 1 / 60)  # integral of x^2
    np.testing.assert_allclose(m[0, 7:10], 1 / 120)  # integral of xy
    assert area[0] == pytest.approx(1.5 + np.sqrt(3) / 2)
    # Voronoi cells clipped to a box tile it
    seeds = sf.uniform_seeds(20, (-1, -1, -1), (1, 1, 1), seed=3)
    pattern = sf.voronoi(seeds)
    cells = []
    for i in range(20):
        rows = []
        for j in range(20):
            if j != i:
                n = seeds[j] - seeds[i]
                rows.append(
                    [*(n / np.linalg.norm(n)), (seeds[j] @ seeds[j] - seeds[i] @ seeds[i]) / 2 / np.linalg.norm(n)]
                )
        planes = np.array(rows)
        v, active = clip_polytope(planes, -np.ones(3), np.ones(3), seeds[i])
        box = np.concatenate([np.column_stack([np.eye(3), np.ones(3)]), np.column_stack([-np.eye(3), np.ones(3)])])
        cells.append((v, np.concatenate([planes[active], box])))
    m, _ = polytope_moments(cells)
    assert m[:, 0].sum() == pytest.approx(8.0, rel=1e-12)
    np.testing.assert_allclose(m[:, 1:4].sum(axis=0), 0, atol=1e-12)
    # each centroid lies in its own cell
    assert np.array_equal(pattern.cell_of(m[:, 1:4] / m[:, :1]), np.arange(20))


def test_a_cell_inside_the_object_is_exact():
    # the control variate: a cell wholly inside the sphere is its polytope
    seeds = np.array([[0.0, 0, 0], [0.3, 0, 0], [-0.3, 0, 0], [0, 0.3, 0], [0, -0.3, 0], [0, 0, 0.3], [0, 0, -0.3]])
    fm = fragment_mass_properties(sf.sphere(2.0), sf.voronoi(seeds), rtol=1e-3, method="chords")
    assert fm.volume[0] == pytest.approx(0.3**3, rel=1e-12)  # the cube between the six neighbours
    assert fm.volume_stderr[0] <= 1e-12
    assert fm.total_volume == pytest.approx(4 / 3 * np.pi * 8, rel=1e-3)


@pytest.mark.skipif(m3 is None, reason="manifold3d (the exact polyhedral reference) is not installed")
def test_fragments_against_exact_polyhedra_with_honest_error_bars():
    shape = sf.csg_scene()
    lo, hi = shape.bounds
    seeds = sf.uniform_seeds(32, lo, hi, seed=1)
    ref = fragment_volumes(csg_scene_manifold, seeds, (512, 1024))  # Richardson: ~1e-7, far below rtol
    big = ref >= 1e-3 * ref.sum()
    z = []
    for seed in range(5):
        fm = fragment_mass_properties(shape, sf.voronoi(seeds), rtol=3e-4, seed=seed, method="chords")
        assert np.max(np.abs(fm.volume[big] / ref[big] - 1)) <= 2e-3
        z.append((fm.volume - ref)[big] / fm.volume_stderr[big])
    z = np.concatenate(z)
    # t-distributed with 7 degrees of freedom: within 3 standard errors 98% of the time
    assert np.mean(np.abs(z) <= 3) >= 0.93 and np.mean(z**2) <= 2.5


def test_box_cells_and_placed_patterns_take_the_exact_path():
    shape = sf.csg_scene()
    for pattern in (
        sf.slices(5, 0.3, axis="z", tilt=0.2),
        sf.bricks(4, 4, (0.4, 0.3)),
        sf.voronoi(sf.uniform_seeds(12, (-0.7,) * 3, (0.7,) * 3, seed=4)).placed(at=(0.1, 0, 0)),
    ):
        a = fragment_mass_properties(shape, pattern, rtol=1e-3, method="chords")
        b = fragment_mass_properties(shape, pattern, rtol=1e-3, method="trace")
        assert a.total_volume == pytest.approx(sf.scenes.CSG_SCENE_VOLUME, rel=1e-3)
        keep = b.volume > 1e-3 * b.total_volume
        assert np.all(np.abs(a.volume - b.volume)[keep] <= 5 * np.hypot(a.volume_stderr, b.volume_stderr)[keep] + 1e-9)


def test_same_seed_same_bits_and_bad_input():
    from sdf_fracture.sampling import mass

    shape = sf.csg_scene()
    pattern = sf.voronoi(sf.uniform_seeds(16, (-0.7,) * 3, (0.7,) * 3, seed=2))
    mass.clear_reference_cache()
    a = fragment_mass_properties(shape, pattern, rtol=1e-3, seed=5, method="chords")
    assert len(mass._REFERENCE_CACHE) == 1
    b = fragment_mass_properties(shape, pattern, rtol=1e-3, seed=5, method="chords")  # the remembered reference
    assert np.array_equal(a.volume, b.volume) and np.array_equal(a.inertia, b.inertia)
    fragment_mass_properties(shape.translate((0.01, 0, 0)), pattern, rtol=1e-2, seed=5, method="chords")
    assert len(mass._REFERENCE_CACHE) == 2  # another object, its own reference
    c = fragment_mass_properties(shape, pattern, rtol=1e-3, seed=6, method="chords")
    assert not np.array_equal(a.volume, c.volume)
    with pytest.raises(ValueError, match="method='chords' needs"):
        mass_properties(sf.torus(0.6, 0.2), method="chords")
    with pytest.raises(ValueError, match="method must be"):
        mass_properties(shape, method="exact")
    with pytest.raises(ValueError, match="method='chords' needs"):
        fragment_mass_properties(shape, sf.radial(3, 8), method="chords")


def test_low_quantile_is_numpys_linear_quantile():
    from sdf_fracture.sampling.chords import _low_quantile

    rng = np.random.default_rng(3)
    a = rng.uniform(size=(5, 7, 48))
    a[0, :, 1:] = np.inf  # one finite value: numpy interpolates inf - inf there
    a[1, 0, :] = np.inf
    for q in (0.0, 0.02, 0.3, 0.6):
        with np.errstate(invalid="ignore"):  # numpy's own inf - inf where it interpolates
            ref = np.quantile(a, q, axis=-1)
        got = _low_quantile(a, q)
        finite = np.isfinite(ref)
        assert np.array_equal(got[finite], ref[finite])
        assert not np.isfinite(got[~finite]).any()


def test_batch_enumeration_matches_qhull_on_cells_outside_the_box():
    # impact seeds partly outside the object's bounds: the cells no seed
    # lies in go through vertex enumeration, and agree with qhull and the LP
    from sdf_fracture.patterns.polytopes import clip_polytopes
    from sdf_fracture.patterns.voronoi import bisector_planes

    lo, hi = np.full(3, -0.75), np.full(3, 0.75)
    seeds = sf.impact_seeds(48, 1.0, falloff=2.0, seed=3) + np.array([0.55, 0.2, 0.75])
    s, indptr, _, normals, offsets = bisector_planes(sf.voronoi(seeds))
    rows = [
        np.column_stack([normals[indptr[c] : indptr[c + 1]], offsets[indptr[c] : indptr[c + 1]]]) for c in range(48)
    ]
    box = np.concatenate([np.column_stack([np.eye(3), hi]), np.column_stack([-np.eye(3), -lo])])
    fast = clip_polytopes(rows, lo, hi)
    for c in range(48):
        slow = clip_polytope(rows[c], lo, hi, s[c])
        assert (slow is None) == (fast[c] is None), c
        if slow is not None:
            assert np.array_equal(slow[1], fast[c][1]), c
            (a,), _ = polytope_moments([(slow[0], np.concatenate([rows[c][slow[1]], box]))])
            (b,), _ = polytope_moments([(fast[c][0], np.concatenate([rows[c][fast[c][1]], box]))])
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-14)
    assert sum(f is not None for f in fast) >= 20


def test_cell_shapes_follow_the_tree():
    from sdf_fracture.sampling.chords import CONVEX, EMPTY, UNKNOWN, WHOLE, cell_shapes, leaf_modes

    shape = sf.box((2.0, 2.0, 2.0)) - sf.cylinder(0.2)  # a cube with a bore along z
    prog = shape.program()

    def cube(centre, half):
        c = np.asarray(centre, float)
        return c + half * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)

    cells = [
        cube((0.6, 0.6, 0.0), 0.1),  # inside the cube, away from the bore
        cube((0.95, 0.6, 0.0), 0.1),  # across the cube's face, away from the bore
        cube((0.0, 0.0, 0.0), 0.3),  # around the bore
        cube((0.0, 0.0, 0.0), 0.1),  # inside the bore
        cube((3.0, 0.0, 0.0), 0.1),
    ]  # outside
    mid = np.array([v.mean(axis=0) for v in cells])
    rad = np.array([np.linalg.norm(v - m, axis=1).max() for v, m in zip(cells, mid, strict=True)])
    got = cell_shapes(prog, leaf_modes(prog, cells, mid, rad))
    assert got.tolist() == [WHOLE, CONVEX, UNKNOWN, EMPTY, EMPTY]
    # a union is convex only where one side is whole or empty
    two = sf.sphere(0.5, (-1, 0, 0)) | sf.sphere(0.5, (1, 0, 0))
    cells = [cube((-1.0, 0.0, 0.0), 0.6), cube((0.0, 0.0, 0.0), 1.2)]
    mid = np.array([v.mean(axis=0) for v in cells])
    rad = np.array([np.linalg.norm(v - m, axis=1).max() for v, m in zip(cells, mid, strict=True)])
    assert cell_shapes(two.program(), leaf_modes(two.program(), cells, mid, rad)).tolist() == [CONVEX, UNKNOWN]
