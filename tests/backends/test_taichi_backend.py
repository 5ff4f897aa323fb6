"""Taichi backend: compile once per structure, grids, dtypes."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.backends.taichi_backend import compiled, generate_source


def _scene(r, t, k):
    return sf.union(sf.sphere(r).translate(t), sf.box((0.6, 0.4, 0.3)).rotate(0.4, "x"), k=k) - sf.cylinder(0.1)


def test_parameter_only_changes_do_not_recompile():
    p = np.random.default_rng(0).uniform(-1, 1, (5000, 3))
    first = _scene(0.5, (0.1, 0, 0), 0.1)
    first.evaluate(p, backend="taichi")
    first.evaluate_grid((-1, -1, -1), (1, 1, 1), 16, backend="taichi")
    before = sf.kernel_stats()
    for i in range(10):
        shape = _scene(0.3 + 0.02 * i, (0.1 * i, -0.05 * i, 0.2), 0.05 + 0.01 * i)
        got = shape.evaluate(p, backend="taichi")
        np.testing.assert_allclose(got, shape(p), atol=2e-6)
        shape.evaluate_grid((-1, -1, -1), (1, 1, 1), 16, backend="taichi")
    after = sf.kernel_stats()
    assert after["builds"] == before["builds"]
    assert after["compiled"] == before["compiled"]


def test_structure_change_compiles_once():
    p = np.zeros((4, 3))
    before = sf.kernel_stats()["builds"]
    shape = sf.torus(0.5, 0.1).twist(0.3) | sf.sphere(0.2)
    shape.evaluate(p, backend="taichi")
    shape.evaluate(p, backend="taichi")
    assert sf.kernel_stats()["builds"] == before + 1


def test_grid_matches_numpy_and_reuses_output():
    shape = sf.csg_scene()
    lo, hi, n = (-0.825,) * 3, (0.825,) * 3, (17, 9, 33)
    ref = shape.evaluate_grid(lo, hi, n, backend="numpy")
    out = np.empty(n, np.float32)
    got = shape.evaluate_grid(lo, hi, n, backend="taichi", out=out)
    assert got is out
    np.testing.assert_allclose(got, ref, atol=1e-6)
    np.testing.assert_allclose(shape.evaluate_grid(lo, hi, n, backend="taichi", dtype="f64"), ref, atol=1e-12)
    with pytest.raises(ValueError, match="C-contiguous float32 array of shape"):
        shape.evaluate_grid(lo, hi, n, backend="taichi", out=np.empty((3, 3, 3), np.float32))
    with pytest.raises(ValueError, match="grid shape must be >= 1"):
        shape.evaluate_grid(lo, hi, (0, 4, 4))
    # numpy, the default of both evaluate and evaluate_grid, writes into out too
    out64 = np.empty(n)
    assert shape.evaluate_grid(lo, hi, n, out=out64) is out64 and np.array_equal(out64, ref)
    with pytest.raises(ValueError, match="out must be an array of shape"):
        shape.evaluate_grid(lo, hi, n, out=np.empty((3, 3, 3)))


def test_generated_source_holds_no_numbers_but_indices():
    a = generate_source(sf.sphere(0.123456).program())
    assert "0.123456" not in a and "prm[3]" in a
    assert compiled(sf.sphere(0.2)) is compiled(sf.sphere(0.9))


_REINIT = r"""
import numpy as np, sdf_fracture as sf
from sdf_fracture.backends.taichi_backend import KERNELS
sf.init("cpu")
a = sf.mesh(sf.sphere(0.5), resolution=12)
n = len(KERNELS.values("meshing.topology"))
sf.init("cpu")  # every compiled kernel is gone: the cache must not hand them out
assert KERNELS.values("meshing.topology") == [] and KERNELS.get(("meshing.topology", "f32")) is None
b = sf.mesh(sf.sphere(0.5), resolution=12)
assert n == 1 and len(a.faces) == len(b.faces) > 0
print("OK")
"""


def test_kernels_are_rebuilt_after_taichi_is_initialised_again():
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", _REINIT], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "OK" in proc.stdout, proc.stderr[-2000:]
