"""The random end-to-end suite (``sdf_fracture/fuzz.py``): its generator,
that each of its checks catches what it is for, and a bounded subset of the
cases ``make stress`` runs (1,000 of them, ``benchmarks/stress.py``)."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture import fuzz
from sdf_fracture.fracture.physics import Simulation

# a fixed subset of the stress run's cases: every stage, meshed and real-time,
# with and without an impact, a partial fracture, five pattern kinds
CI_CASES = (7, 8, 9, 13, 38)


def test_structure_comes_from_the_index_modulo_structures():
    a, b = fuzz.random_case(3, 10), fuzz.random_case(13, 10)
    assert a.structure == b.structure == 3
    assert a.shape.program().key == b.shape.program().key
    assert a.pattern_kind == b.pattern_kind
    assert a.describe() != b.describe()  # other numbers


def test_a_case_is_the_same_every_time():
    a, b = fuzz.random_case(7), fuzz.random_case(7)
    assert a.describe() == b.describe()
    pts = np.random.default_rng(0).uniform(-1, 1, (100, 3))
    np.testing.assert_array_equal(a.shape.evaluate(pts), b.shape.evaluate(pts))
    np.testing.assert_array_equal(a.pattern.cell_of(pts), b.pattern.cell_of(pts))


@pytest.mark.parametrize("index, structures", [(-1, 10), (1.5, 10), (0, 0)])
def test_bad_arguments_are_refused(index, structures):
    with pytest.raises(ValueError, match="index|structures"):
        fuzz.random_case(index, structures)


def test_the_generator_covers_every_pattern_kind_and_option():
    cases = [fuzz.random_case(i) for i in range(fuzz.STRUCTURES)]
    assert {c.pattern_kind for c in cases} == set(fuzz.PATTERN_KINDS)
    assert any(c.impact is None for c in cases) and any(c.impact is not None for c in cases)
    assert any(not c.options["meshes"] for c in cases)
    assert any("partial_radius" in c.options for c in cases)
    ops = {op.name for c in cases for op in c.shape.program().ops}
    for family in ("smin", "smax", "ssub", "twist", "bend", "repeat", "shell", "fbm", "translate", "permute"):
        assert family in ops, family
    for c in cases:
        assert c.shape.bounded


@pytest.fixture(scope="module")
def small():
    """A small real-time fracture to hand-craft simulations for."""
    shape = sf.sphere(0.5)
    pattern = sf.voronoi([[-0.2, 0, 0], [0.2, 0, 0]])
    case = fuzz.Case(0, 0, shape, pattern, "voronoi", None, dict(meshes=False, resolution=16, rtol=3e-2, seed=0))
    return case, sf.fracture(shape, pattern, None, meshes=False, rtol=3e-2)


def test_a_real_simulation_keeps_the_physics_properties(small):
    case, frac = small
    failures: list[str] = []
    fuzz._physics(case, frac, sf.simulate(frac, seconds=0.5, fps=30), failures, {})
    assert failures == []


def test_energy_from_nowhere_is_caught(small):
    case, frac = small
    n = len(frac.fragments)
    t = np.arange(16) / 30.0
    pos = np.zeros((16, n, 3))
    pos[:, 0, 0] = 40.0 * t**2  # accelerating sideways with nothing to push it
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (16, n, 1))
    failures: list[str] = []
    fuzz._physics(case, frac, Simulation(pos, quat, t, 30.0), failures, {})
    assert any(f.startswith("energy") for f in failures), failures
    assert any(f.startswith("speed") for f in failures), failures


def test_non_finite_values_are_caught():
    failures: list[str] = []
    fuzz._finite("poses", [0.0, np.nan, np.inf], failures)
    fuzz._finite("fine", [0.0, 1.0], failures)
    assert failures == ["poses: 2 non-finite values"]


def test_an_empty_object_is_a_refusal_not_a_failure():
    shape = sf.sphere(0.3) - sf.sphere(0.6)
    case = fuzz.Case(
        0, 0, shape, sf.voronoi([[0, 0, 0], [0.1, 0, 0]]), "voronoi", None, dict(meshes=True, resolution=16)
    )
    out = fuzz.run_case(case, determinism=False)
    assert out.status == "refused" and "ValueError" in out.reason


def test_a_crash_and_a_volume_off_its_error_bars_are_failures(monkeypatch):
    import importlib

    physics = importlib.import_module("sdf_fracture.fracture.physics")
    mass = importlib.import_module("sdf_fracture.sampling.mass")

    case = fuzz.Case(
        1,
        0,
        sf.box(0.8),
        sf.voronoi([[-0.2, 0, 0], [0.2, 0, 0]]),
        "voronoi",
        None,
        dict(meshes=True, resolution=16, rtol=3e-2),
    )
    real = mass.mass_properties

    def doubled(*args, **kwargs):
        mp = real(*args, **kwargs)
        return mp.part(2 * mp.volume, mp.center_of_mass, mp.inertia)

    monkeypatch.setattr(mass, "mass_properties", doubled)

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(physics, "simulate", broken)
    out = fuzz.run_case(case, determinism=False)
    assert out.status == "failed"
    assert any(f.startswith("volume") for f in out.failures), out.failures
    assert any("RuntimeError: boom" in f for f in out.failures), out.failures


@pytest.mark.parametrize("index", CI_CASES)
def test_random_case_keeps_every_property(index):
    out = fuzz.run_case(fuzz.random_case(index))
    assert out.status in ("ok", "refused"), f"{out.case.describe()}: {out.failures}"
    if out.status == "ok":
        assert out.fragments > 0
