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


def _every_instruction() -> list:
    """Shapes whose programs use every instruction between them."""
    import trimesh

    mesh = trimesh.creation.icosphere(2, 0.4)
    return [
        sf.csg_scene(),
        sf.union(sf.sphere(0.5).translate((0.1, 0, 0)), sf.box((0.6, 0.4, 0.3)).rotate(0.4, "x"), k=0.1)
        - sf.cylinder(0.1),
        sf.intersection(sf.capsule((0, 0, -0.3), (0, 0, 0.3), 0.3), sf.ellipsoid((0.5, 0.3, 0.4)), k=0.05),
        sf.difference(sf.capped_cylinder(0.4, 0.3), sf.cone(0.3, 0.4, 0.1), k=0.05),
        sf.torus(0.5, 0.1).twist(0.3).bend(0.2) | sf.complement(sf.plane((0, 0, 1), 0.2)),
        sf.repeat(sf.scale(sf.shell(sf.rounded_box((0.5, 0.4, 0.3), 0.05), 0.02), (1.3, 1.1, 0.9)), (0.8, 0.8, 0.8), 2),
        sf.displace(sf.sphere(0.5), sf.noise(4.0, octaves=3, seed=1), 0.03),
        sf.warp(sf.box((0.5, 0.5, 0.5)), sf.noise(3.0, octaves=2, seed=2), 0.05),
        sf.from_mesh(mesh, resolution=16) & sf.round_(sf.sphere(0.35), 0.02),
        sf.orient(sf.capped_cylinder(0.1, 0.3), "x") | sf.cone(0.3, 0.4, 0.1, axis="y") | sf.cylinder(0.2, axis="y"),
        sf.everything() & sf.sphere(0.3),
        sf.voronoi(sf.uniform_seeds(12, (-1,) * 3, (1,) * 3, seed=4)),
        sf.voronoi(sf.impact_seeds(16, 1.0, seed=0)).placed(at=(0.1, 0, 0), normal=(0, 0, -1), seed=0),
        sf.radial(3, 8).placed(at=(0.1, 0, 0), normal=(0, 0, -1), seed=0),
        sf.bricks(4, 5),
    ]


@pytest.mark.parametrize("dtype", ["f32", "f64"])
def test_pasted_bodies_give_the_called_functions_numbers_bit_for_bit(dtype):
    import linecache

    from sdf_fracture._taichi import ti
    from sdf_fracture.backends.taichi_backend import DTYPES
    from sdf_fracture.sdf.program import INSTRUCTIONS

    shapes = _every_instruction()
    used = {op.name for s in shapes for op in s.program().ops}
    assert {"sphere", "round_box", "permute", "mesh_grid", "fbm", "constant"} <= used
    shape_side = {
        n for n, ins in INSTRUCTIONS.items() if ins.taichi.func.func.__module__.startswith("sdf_fracture.sdf")
    }
    assert shape_side | {"voronoi", "sector_cells", "box_cells"} <= used  # and the patterns' usual cells
    pts = np.random.default_rng(7).uniform(-1.2, 1.2, (4000, 3))
    for k, shape in enumerate(shapes):
        prog = shape.program()
        got = []
        for paste in (True, False):
            ns = {"ti": ti, "F": DTYPES[dtype][0]}
            ns.update({f"T_{n}": ins.taichi for n, ins in INSTRUCTIONS.items()})
            src = generate_source(prog, dtype, ns if paste else None)
            assert ("T_" not in src.split("@ti.kernel")[0]) == paste or k == 8  # the mesh table reads its own helper
            name = f"<test-paste-{k}-{paste}-{dtype}>"
            linecache.cache[name] = (len(src), None, src.splitlines(True), name)
            exec(compile(src, name, "exec"), ns)  # noqa: S102 - the backend's own generated code
            cell = prog.kinds[prog.output] == "cell"
            out = np.zeros((len(pts), 2) if cell else len(pts), DTYPES[dtype][1])
            ns["eval_points"](pts.astype(DTYPES[dtype][1]), out, prog.param_array(DTYPES[dtype][1]))
            got.append(out)
        assert np.array_equal(got[0], got[1], equal_nan=True), f"shape {k}"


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
