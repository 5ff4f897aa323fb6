"""Mass properties from sphere-traced rays against analytic values, exact
polyhedral references (manifold3d) and independent estimators."""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, optimize

import sdf_fracture as sf
from sdf_fracture.sampling import fragment_mass_properties, mass_properties

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import csg_scene_manifold, fragment_volumes, m3  # noqa: E402


def _rel(a, b):
    return abs(a / b - 1)


def test_sphere_volume_to_1e6_and_its_centre_and_inertia():
    c = np.array([0.1, 0.2, -0.3])
    mp = mass_properties(sf.sphere(0.5, center=c), density=3.0, rtol=1e-6)
    v = 4 / 3 * np.pi * 0.5**3
    assert mp.converged and mp.mass == pytest.approx(3.0 * mp.volume, rel=1e-15)
    assert _rel(mp.volume, v) <= 1e-6
    np.testing.assert_allclose(mp.center_of_mass, c, atol=1e-6 * 0.5)
    i = 0.4 * 3.0 * v * 0.25
    np.testing.assert_allclose(mp.inertia, i * np.eye(3), atol=1e-5 * i)


def test_rotated_box_centre_and_full_inertia_tensor():
    sides = np.array([1.0, 0.6, 0.4])
    rot = sf.rotation_matrix(0.7, (1.0, 2.0, 0.5))
    c = np.array([0.3, -0.2, 0.1])
    mp = mass_properties(sf.box(tuple(sides)).rotate(matrix=rot).translate(c), density=2.0, rtol=3e-6)
    m = 2.0 * sides.prod()
    assert _rel(mp.volume, sides.prod()) <= 1e-5
    i0 = m / 12 * np.diag([sides[1] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[1] ** 2])
    np.testing.assert_allclose(mp.center_of_mass, c, atol=1e-5 * np.cbrt(sides.prod()))
    np.testing.assert_allclose(mp.inertia, rot @ i0 @ rot.T, atol=1e-5 * i0.max())


def test_torus_volume_and_inertia():
    big, small = 0.6, 0.2
    mp = mass_properties(sf.torus(big, small), rtol=3e-6)
    v = 2 * np.pi**2 * big * small**2
    assert _rel(mp.volume, v) <= 1e-5
    np.testing.assert_allclose(mp.center_of_mass, 0, atol=1e-5 * np.cbrt(v))
    ref = v * np.diag([big**2 / 2 + 5 / 8 * small**2] * 2 + [big**2 + 3 / 4 * small**2])
    np.testing.assert_allclose(mp.inertia, ref, atol=1e-5 * ref.max())


def test_csg_scene_volume_to_1e5():
    mp = mass_properties(sf.csg_scene(), rtol=1e-5)
    assert _rel(mp.volume, sf.scenes.CSG_SCENE_VOLUME) <= 1e-5
    # symmetric scene: centre at the origin, isotropic inertia
    np.testing.assert_allclose(mp.center_of_mass, 0, atol=1e-5)
    np.testing.assert_allclose(np.diag(mp.inertia), mp.inertia[0, 0], rtol=1e-4)


@pytest.mark.skipif(m3 is None, reason="manifold3d (the exact polyhedral reference) is not installed")
def test_csg_scene_fragments_match_exact_polyhedral_references():
    seeds = sf.uniform_seeds(32, (-0.75,) * 3, (0.75,) * 3, seed=1)
    fm = fragment_mass_properties(sf.csg_scene(), sf.voronoi(seeds), rtol=1e-4)
    ref = fragment_volumes(csg_scene_manifold, seeds)
    assert _rel(ref.sum(), sf.scenes.CSG_SCENE_VOLUME) <= 1e-7  # the reference itself
    assert len(fm) == 32 and fm.converged
    # the total within three of its standard errors (about 8e-6 of it here;
    # over seeds 0-5 the error was 0.3 to 1.7 of them, up to 1.5e-5)
    total_err = fm.total_volume - sf.scenes.CSG_SCENE_VOLUME
    assert abs(total_err) <= 3 * np.sqrt((fm.volume_stderr**2).sum())
    assert _rel(fm.total_volume, sf.scenes.CSG_SCENE_VOLUME) <= 3e-5
    big = ref > 1e-3 * ref.sum()
    assert big.sum() >= 20
    # rtol is each fragment's standard error: the worst of 30 lies within 3 of them
    assert np.max(np.abs(fm.volume[big] / ref[big] - 1)) <= 3e-4
    # error bars on the fragments are of the right size
    z = (fm.volume - ref)[big] / fm.volume_stderr[big]
    assert np.mean(z**2) <= 4.0
    # centres lie inside their cells, masses follow density
    assert np.array_equal(sf.voronoi(seeds).cell_of(fm.center_of_mass[big]), np.flatnonzero(big))
    np.testing.assert_allclose(fm.mass, fm.volume)
    one = fm[int(np.flatnonzero(big)[0])]
    assert isinstance(one, sf.MassProperties) and one.volume == fm.volume[big][0]


def test_cells_that_miss_the_object_are_empty_not_nan():
    seeds = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, -0.2], [50.0, 0.0, 0.0]])
    fm = fragment_mass_properties(sf.sphere(0.5), sf.voronoi(seeds), rtol=1e-3)
    assert fm.empty.tolist() == [False, False, True]
    assert fm.volume[2] == 0 and np.all(fm.center_of_mass[2] == 0) and np.all(fm.inertia[2] == 0)
    assert np.all(np.isfinite(fm.center_of_mass)) and np.all(np.isfinite(fm.inertia_stderr))
    assert _rel(fm.volume[0], fm.volume[1]) <= 1e-2
    assert _rel(fm.total_volume, 4 / 3 * np.pi * 0.125) <= 1e-3


@pytest.mark.parametrize(
    "shape, volume",
    [
        (sf.sphere(0.5), 4 / 3 * np.pi * 0.125),
        (sf.torus(0.6, 0.2), 2 * np.pi**2 * 0.6 * 0.04),
    ],
    ids=["sphere", "torus"],
)
def test_error_bars_are_honest_over_100_runs(shape, volume):
    inside = 0
    for seed in range(100):
        mp = mass_properties(shape, rtol=1e-3, min_rays=1024, seed=seed)
        inside += abs(mp.volume - volume) <= 3 * mp.volume_stderr
    assert inside >= 95


# --- stress ------------------------------------------------------------------
def test_thin_shell():
    r, t = 0.5, 1e-3
    mp = mass_properties(sf.sphere(r).shell(t), rtol=3e-4)
    v = 4 / 3 * np.pi * ((r + t / 2) ** 3 - (r - t / 2) ** 3)
    assert _rel(mp.volume, v) <= 1e-3 and abs(mp.volume - v) <= 4 * mp.volume_stderr


def test_smooth_union_against_axisymmetric_quadrature():
    shape = sf.union(sf.sphere(0.4, center=(0, 0, -0.3)), sf.sphere(0.3, center=(0, 0, 0.3)), k=0.2)

    def radius(z):
        f = lambda rho: float(shape(np.array([[rho, 0.0, z]]))[0])  # noqa: E731
        return optimize.brentq(f, 0.0, 1.0, xtol=1e-14) if f(0.0) < 0 else 0.0

    zs = [p[2] for p in shape.bounds]
    lo = optimize.brentq(lambda z: float(shape(np.array([[0, 0, z]]))[0]), zs[0], -0.5, xtol=1e-14)
    hi = optimize.brentq(lambda z: float(shape(np.array([[0, 0, z]]))[0]), 0.5, zs[1], xtol=1e-14)
    ref, _ = integrate.quad(lambda z: np.pi * radius(z) ** 2, lo, hi, epsabs=1e-13, epsrel=1e-11, limit=200)
    mp = mass_properties(shape, rtol=1e-5)
    assert _rel(mp.volume, ref) <= 3e-5
    assert abs(mp.volume - ref) <= 4 * mp.volume_stderr + 1e-7 * ref


def test_noise_displacement_agrees_with_float64_monte_carlo():
    shape = sf.sphere(0.5).displace(sf.noise(scale=0.2, octaves=3, seed=3), 0.05)
    mp = mass_properties(shape, rtol=1e-4)
    lo, hi = shape.bounds
    pts = np.random.default_rng(0).uniform(lo, hi, (2_000_000, 3))
    p = float(np.mean(shape(pts) < 0))
    box = float(np.prod(hi - lo))
    mc, mc_err = p * box, box * np.sqrt(p * (1 - p) / len(pts))
    assert abs(mp.volume - mc) <= 4 * np.hypot(mc_err, mp.volume_stderr)
    # a 10x finer minimum step finds no feature the default missed
    fine = mass_properties(shape, rtol=1e-4, min_step=1e-5)
    assert abs(fine.volume - mp.volume) <= 4 * np.hypot(fine.volume_stderr, mp.volume_stderr)


def test_per_axis_scale_is_a_bound_and_still_exact_in_volume():
    a = np.array([0.5, 1.0, 0.25])
    mp = mass_properties(sf.sphere(1.0).scale(tuple(a)), rtol=1e-5)
    v = 4 / 3 * np.pi * a.prod()
    assert _rel(mp.volume, v) <= 1e-5
    ref = v / 5 * np.diag([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])
    np.testing.assert_allclose(mp.inertia, ref, atol=1e-5 * ref.max())


@pytest.mark.parametrize("factor, offset", [(1e-3, 0.0), (1e3, 0.0), (1.0, 1e4)], ids=["1e-3", "1e3", "1e4-away"])
def test_scale_and_distance_keep_relative_accuracy(factor, offset):
    c = np.array([offset, -offset, 0.5 * offset])
    shape = sf.torus(0.6, 0.2).scale(factor).translate(c)
    mp = mass_properties(shape, rtol=1e-5)
    v = 2 * np.pi**2 * 0.6 * 0.04 * factor**3
    assert _rel(mp.volume, v) <= 1e-5
    np.testing.assert_allclose(mp.center_of_mass, c, rtol=0, atol=1e-5 * factor)
    izz = v * (0.36 + 0.75 * 0.04) * factor**2
    assert _rel(mp.inertia[2, 2], izz) <= 2e-5


def test_float32_kernels_agree():
    a = mass_properties(sf.csg_scene(), rtol=1e-4, dtype="f32")
    assert _rel(a.volume, sf.scenes.CSG_SCENE_VOLUME) <= 4e-4


def test_same_seed_same_bits_and_bad_input():
    seeds = sf.uniform_seeds(8, (-0.6,) * 3, (0.6,) * 3, seed=2)
    a = fragment_mass_properties(sf.torus(0.6, 0.2), sf.voronoi(seeds), rtol=1e-3, seed=4)
    b = fragment_mass_properties(sf.torus(0.6, 0.2), sf.voronoi(seeds), rtol=1e-3, seed=4)
    assert np.array_equal(a.volume, b.volume) and np.array_equal(a.inertia, b.inertia)
    with pytest.raises(ValueError, match="finite bounds"):
        mass_properties(sf.plane())
    with pytest.raises(ValueError, match="density must be > 0"):
        mass_properties(sf.sphere(1), density=0)
    with pytest.raises(ValueError, match="density"):
        mass_properties(sf.sphere(1), density=float("nan"))
    with pytest.raises(ValueError, match="runs must be an integer >= 2"):
        mass_properties(sf.sphere(1), runs=1)
    with pytest.raises(ValueError, match="rtol"):
        mass_properties(sf.sphere(1), rtol=-1)
    with pytest.raises(ValueError, match="expected a pattern"):
        fragment_mass_properties(sf.sphere(1), sf.sphere(2))
    with pytest.raises(ValueError, match="dtype"):
        mass_properties(sf.sphere(1), dtype="f16")
    with pytest.warns(UserWarning, match="rtol 1e-08 not met"):
        mp = mass_properties(sf.sphere(1), rtol=1e-8, max_rays=4096)
    assert not mp.converged


def test_fragments_of_other_pattern_kinds():
    # 4 slabs 0.25 thick along z through a unit cube: the middle two are exact
    # boxes, the end ones take the rest (slabs extend to infinity)
    fm = fragment_mass_properties(sf.box(1.0), sf.slices(4, 0.25), rtol=1e-4)
    assert _rel(fm.total_volume, 1.0) <= 1e-4
    np.testing.assert_allclose(np.sort(fm.volume), [0.25] * 4, rtol=3e-4)
    # a radial glass pattern within a disc-shaped pane: shards sum to the pane
    pane = sf.cylinder(0.8).intersection(sf.box((2.0, 2.0, 0.02)))
    fm = fragment_mass_properties(pane, sf.radial(rings=2, sectors=6, radius=0.8, seed=1), rtol=1e-3)
    assert _rel(fm.total_volume, np.pi * 0.64 * 0.02) <= 1e-3
    assert np.count_nonzero(~fm.empty) >= 10


def test_small_feature_is_found():
    # a 1 cm sphere beside a 0.5 m one: 8e-6 of the volume, thinner than the
    # coarsest grids' spacing; refinement to rtol finds it
    shape = sf.union(sf.sphere(0.5), sf.sphere(0.01, center=(0.7, 0.0, 0.0)))
    mp = mass_properties(shape, rtol=1e-6)
    v = 4 / 3 * np.pi * (0.5**3 + 0.01**3)
    assert _rel(mp.volume, v) <= 2e-6


@pytest.mark.parametrize("method", ["trace", "chords"])
def test_recorded_ray_pieces_carry_the_cells_moments(method):
    # with every ray of the (single) level recorded, each cell's pieces give
    # back its moments: the closed-form chord integrals of the kernel (the
    # exact-chord path corrects a full cell by its polytope's exact moments,
    # so there the pieces agree within the error bars)
    from sdf_fracture.sampling.mass import segment_mass_properties

    shape = sf.csg_scene()
    lo, hi = shape.bounds
    pattern = sf.voronoi(sf.uniform_seeds(8, lo, hi, seed=2))
    props = fragment_mass_properties(
        shape, pattern, 700.0, rtol=1e-2, runs=4, min_rays=1024, max_rays=1024, boundary_rays=1024, method=method
    )
    assert len(props.boundary_segments) == len(props) == 8
    for c in np.flatnonzero(~props.empty):
        seg = props.boundary_segments[c]
        assert seg.ends.shape == (len(seg), 2, 3) and set(np.unique(seg.run)) <= set(range(4))
        assert np.allclose(props.boundary_points[c], seg.ends.reshape(-1, 3))
        (whole,) = segment_mass_properties(seg, np.zeros(len(seg), np.int64), 1, 700.0, props.runs)
        if method == "trace":
            assert whole.volume == pytest.approx(props.volume[c], rel=1e-9)
            assert whole.volume_stderr == pytest.approx(props.volume_stderr[c], rel=1e-6)
            assert np.allclose(whole.center_of_mass, props.center_of_mass[c], rtol=0, atol=1e-9)
            assert np.allclose(whole.inertia, props.inertia[c], rtol=1e-7, atol=1e-9 * np.abs(props.inertia[c]).max())
        else:
            spread = 4 * np.hypot(whole.volume_stderr, props.volume_stderr[c]) + 1e-12
            assert abs(whole.volume - props.volume[c]) <= spread
            assert np.linalg.norm(whole.center_of_mass - props.center_of_mass[c]) <= 0.02 * np.cbrt(whole.volume)
        # split in two by a plane: the halves add up
        halves = segment_mass_properties(
            seg, (seg.ends.mean(axis=1)[:, 0] > props.center_of_mass[c][0]).astype(int), 2, 700.0, props.runs
        )
        assert sum(h.volume for h in halves) == pytest.approx(whole.volume, rel=1e-12)
    with pytest.raises(ValueError, match="labels"):
        segment_mass_properties(props.boundary_segments[0], np.zeros(3, np.int64), 1, 1.0, 4)


def test_a_part_keeps_the_density_and_scales_the_errors_to_its_share():
    whole = sf.mass_properties(sf.sphere(0.5), density=800.0, rtol=1e-2, seed=3)
    half = whole.part(whole.volume / 2, np.array([0.1, 0.0, 0.0]), whole.inertia / 2)
    assert half.volume == whole.volume / 2 and half.mass == 800.0 * whole.volume / 2
    assert half.density == 800.0 and half.rays == whole.rays and half.runs == whole.runs
    np.testing.assert_allclose(half.volume_stderr, whole.volume_stderr / 2)
    np.testing.assert_allclose(half.inertia_stderr, whole.inertia_stderr / 2)
    np.testing.assert_array_equal(half.center_of_mass_stderr, whole.center_of_mass_stderr)
    np.testing.assert_array_equal(half.center_of_mass, [0.1, 0.0, 0.0])


@pytest.mark.parametrize("method", ["chords", "trace"])
def test_cells_all_below_min_fraction_answer_through_the_total(method):
    # thousands of cells leave none above min_fraction (1e-3 of the total): the total decides
    shape = sf.sphere(0.5)
    seeds = sf.uniform_seeds(6, (-0.5,) * 3, (0.5,) * 3, seed=1)
    out = sf.fragment_mass_properties(shape, sf.voronoi(seeds), rtol=3e-2, min_fraction=0.9, method=method)
    assert out.volume.sum() == pytest.approx(4 / 3 * np.pi * 0.125, rel=0.05)


class _PassedTheGuard(Exception):
    pass


@pytest.mark.parametrize("share, refused", [(0.7, False), (1.6, True)])
def test_too_many_cells_are_refused_before_anything_is_allocated(monkeypatch, share, refused):
    from sdf_fracture._memory import HEADROOM, available_bytes
    from sdf_fracture.sampling import mass

    fit = int(HEADROOM * available_bytes() / mass.CELL_BYTES)  # cells this machine holds now
    seeds = np.random.default_rng(0).uniform(-0.8, 0.8, (int(share * fit), 3))

    def passed(*args, **kwargs):
        raise _PassedTheGuard

    monkeypatch.setattr(mass, "cell_polytopes", passed)  # the first big allocation
    with pytest.raises(sf.MemoryBudgetError if refused else _PassedTheGuard) as err:
        sf.fragment_mass_properties(sf.csg_scene(), sf.voronoi(seeds), rtol=1e-2)
    if refused:
        assert f"mass properties of {len(seeds)} cells" in str(err.value)
        assert "use fewer cells (about" in str(err.value)


def test_a_subset_of_cells_gets_the_numbers_of_a_call_over_all():
    # each cell its own random stream and one reference volume for all:
    # computing some cells alone (a split fracture's group) changes nothing
    shape = sf.csg_scene()
    pattern = sf.voronoi(sf.impact_seeds(64, 1.0, falloff=1.5, inner_radius=0.1, seed=0))
    kw = dict(rtol=1e-3, min_rays=4096, boundary_rays=4096, seed=3)
    full = fragment_mass_properties(shape, pattern, **kw)
    sub = np.arange(1, pattern.n_cells, 3)
    part = fragment_mass_properties(shape, pattern, cells=sub[::-1], **kw)  # any order
    for name in ("volume", "volume_stderr", "center_of_mass", "inertia", "inertia_stderr", "empty"):
        assert np.array_equal(getattr(full, name)[sub], getattr(part, name)[sub]), name
    for c in sub:
        assert np.array_equal(full.boundary_segments[c].ends, part.boundary_segments[c].ends)
    others = np.setdiff1d(np.arange(pattern.n_cells), sub)
    assert part.empty[others].all() and not part.volume[others].any()
    assert part.reference_volume == full.reference_volume
    assert full.reference_volume == pytest.approx(full.total_volume, rel=1e-2)
    assert part.rays < full.rays
    with pytest.raises(ValueError, match=r"cell indices in \[0, 64\)"):
        fragment_mass_properties(shape, pattern, cells=[0, 64])
    with pytest.raises(ValueError, match="integer cell indices"):
        fragment_mass_properties(shape, pattern, cells=[0.5])
    with pytest.raises(ValueError, match="exact-chord path"):
        fragment_mass_properties(shape, pattern, cells=[0], method="trace")
