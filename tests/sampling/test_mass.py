"""Mass properties from sphere-traced rays against analytic values."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.sampling import mass_properties


def test_sphere_volume_centre_and_inertia():
    c = np.array([0.1, 0.2, -0.3])
    mp = mass_properties(sf.sphere(0.5, center=c), density=3.0, rtol=1e-5)
    v = 4 / 3 * np.pi * 0.5**3
    assert mp.converged and mp.mass == pytest.approx(3.0 * mp.volume)
    assert abs(mp.volume / v - 1) <= 1e-5 and abs(mp.volume - v) <= 5 * mp.volume_stderr + 1e-12
    np.testing.assert_allclose(mp.center_of_mass, c, atol=1e-5)
    i = 0.4 * 3.0 * v * 0.25
    np.testing.assert_allclose(mp.inertia, i * np.eye(3), atol=2e-5 * i)


def test_error_bars_are_honest():
    v = 4 / 3 * np.pi * 0.5**3
    inside = 0
    runs = 40
    for seed in range(runs):
        mp = mass_properties(sf.sphere(0.5), rtol=1e-2, min_grid=24, seed=seed, runs=4, max_rays=24 * 24)
        inside += abs(mp.volume - v) <= 3 * mp.volume_stderr
    assert inside >= 0.9 * runs


def test_same_seed_same_result_and_bad_input():
    a = mass_properties(sf.torus(0.6, 0.2), rtol=1e-3, seed=4)
    b = mass_properties(sf.torus(0.6, 0.2), rtol=1e-3, seed=4)
    assert a.volume == b.volume and np.array_equal(a.inertia, b.inertia)
    with pytest.raises(ValueError, match="finite bounds"):
        mass_properties(sf.plane())
    with pytest.raises(ValueError, match="density must be > 0"):
        mass_properties(sf.sphere(1), density=0)
    with pytest.raises(ValueError, match="runs must be an integer >= 2"):
        mass_properties(sf.sphere(1), runs=1)
