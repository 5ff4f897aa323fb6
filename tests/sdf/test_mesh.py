"""Mesh SDFs (sdf/mesh.py): distance against a brute-force float64
reference, sign, the Lipschitz bound, backends, CSG and bad input."""

import os
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

import sdf_fracture as sf
from sdf_fracture.sdf import mesh as M

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import brute_signed_distance  # noqa: E402

pybullet_data = pytest.importorskip("pybullet_data")
DATA = pybullet_data.getDataPath()


@pytest.fixture(scope="module")
def bunny_mesh():
    return trimesh.load(os.path.join(DATA, "bunny.obj"), force="mesh", process=False)


@pytest.fixture(scope="module")
def bunny(bunny_mesh):
    return sf.from_mesh(bunny_mesh, 48)


def _near_surface(mesh, h, n, seed=0):
    rng = np.random.default_rng(seed)
    return mesh.sample(n, seed=seed) + rng.normal(0.0, 1.5 * h, (n, 3))


def test_distance_within_half_a_cell_of_brute_force_near_the_surface(bunny, bunny_mesh):
    g = bunny.grid
    pts = _near_surface(bunny_mesh, g.h, 400)
    ref = brute_signed_distance(pts, np.asarray(bunny_mesh.vertices), np.asarray(bunny_mesh.faces))
    near = np.abs(ref) < g.band - g.h
    assert near.sum() > 300
    err = np.abs(bunny(pts)[near] - ref[near]) / g.h
    assert err.max() < 0.5, f"worst {err.max():.3f} cells"


def test_meshed_analytic_sphere_matches_its_exact_distance():
    exact = sf.sphere(0.5)
    surf = sf.mesh(exact, resolution=96)  # its own error: far below a cell of the grid below
    s = sf.from_mesh(surf, 32)
    g = s.grid
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(2000, 3))
    pts = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(0.5 - 2 * g.h, 0.5 + 2 * g.h, (2000, 1))
    err = np.abs(s(pts) - exact(pts)) / g.h
    assert err.max() < 0.5, f"worst {err.max():.3f} cells"


def test_sign_right_on_a_grid_for_watertight_input(bunny, bunny_mesh):
    g = bunny.grid
    lo, hi = bunny_mesh.bounds
    axes = [np.linspace(lo[a] - 0.2, hi[a] + 0.2, 14) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ref = brute_signed_distance(pts, np.asarray(bunny_mesh.vertices), np.asarray(bunny_mesh.faces))
    got = bunny(pts)
    # within half a cell of the surface the interpolation may round to either side
    clear = np.abs(ref) > 0.5 * g.h
    assert clear.sum() > 0.95 * len(pts)
    wrong = np.sign(got[clear]) != np.sign(ref[clear])
    assert not np.any(wrong), f"{wrong.sum()} of {clear.sum()} grid points have the wrong sign"


def test_lipschitz_bound_holds_and_value_never_exceeds_the_distance(bunny, bunny_mesh):
    rng = np.random.default_rng(2)
    lo, hi = bunny.bounds
    a = rng.uniform(lo - 1.0, hi + 1.0, (20000, 3))
    b = a + rng.normal(0.0, 0.05, a.shape)
    fa, fb = bunny(a), bunny(b)
    assert np.all(np.abs(fa - fb) <= bunny.lipschitz * np.linalg.norm(a - b, axis=1) + 1e-6)
    assert 1.0 <= bunny.lipschitz < 2.0
    sub = a[:600]
    ref = brute_signed_distance(sub, np.asarray(bunny_mesh.vertices), np.asarray(bunny_mesh.faces))
    # a bound: never larger than the true distance (up to the interpolation error near it)
    assert np.all(np.abs(bunny(sub)) <= np.abs(ref) + 0.5 * bunny.grid.h)
    # the region f < 0 lies in the bounds, and the growth property holds outside them
    inside = bunny(a) < 0
    assert np.all((a[inside] >= lo) & (a[inside] <= hi))
    out = ~np.all((a >= lo) & (a <= hi), axis=1)
    gap = np.linalg.norm(np.maximum(np.maximum(lo - a[out], a[out] - hi), 0.0), axis=1)
    assert np.all(bunny(a[out]) >= bunny.growth * gap - 1e-9)


def test_trilinear_lipschitz_is_the_interpolants_gradient_bound():
    rng = np.random.default_rng(3)
    s = rng.normal(size=(3, 3, 3, 3)).astype(np.float32)
    bound = M._trilinear_lipschitz(s, 1.0)
    t = np.linspace(0, 1, 21)
    worst = 0.0
    for k in range(3):
        for i in range(2):
            for j in range(2):
                for l in range(2):
                    c = s[k, i : i + 2, j : j + 2, l : l + 2].astype(float)
                    x, y, z = np.meshgrid(t, t, t, indexing="ij")
                    gx = sum(
                        (c[1, b, d] - c[0, b, d]) * (y if b else 1 - y) * (z if d else 1 - z)
                        for b in (0, 1)
                        for d in (0, 1)
                    )
                    gy = sum(
                        (c[a, 1, d] - c[a, 0, d]) * (x if a else 1 - x) * (z if d else 1 - z)
                        for a in (0, 1)
                        for d in (0, 1)
                    )
                    gz = sum(
                        (c[a, b, 1] - c[a, b, 0]) * (x if a else 1 - x) * (y if b else 1 - y)
                        for a in (0, 1)
                        for b in (0, 1)
                    )
                    worst = max(worst, float(np.sqrt(gx**2 + gy**2 + gz**2).max()))
    assert worst <= bound + 1e-9
    assert bound <= 1.1 * worst  # the split bound is tight


def test_taichi_f32_agrees_with_numpy_and_csg_works(bunny):
    lo, hi = bunny.bounds
    pts = np.random.default_rng(4).uniform(lo - 0.3, hi + 0.3, (5000, 3))
    shape = (bunny | sf.sphere(0.3, (0, 0, 1.2))) - sf.box(0.5, (0.3, 0, 0)).rotate(0.5, "z")
    ref = shape(pts)
    assert np.abs(shape.evaluate(pts, backend="taichi") - ref).max() < 1e-5
    assert np.abs(shape.evaluate(pts, backend="taichi", dtype="f64") - ref).max() < 1e-12
    moved = bunny.translate((1.0, 2.0, 3.0)).scale(2.0)
    assert np.allclose(moved((pts + [1.0, 2.0, 3.0]) * 2.0), 2.0 * bunny(pts))


def test_same_mesh_gives_the_same_node_and_it_pickles(bunny_mesh, bunny):
    again = sf.from_mesh(bunny_mesh, 48)
    assert again is bunny
    back = pickle.loads(pickle.dumps(bunny))
    assert back is bunny or back.grid == bunny.grid
    pts = np.random.default_rng(5).uniform(-1, 1, (100, 3))
    assert np.array_equal(back(pts), bunny(pts))


def test_glsl_refuses_with_a_reason(bunny):
    with pytest.raises(ValueError, match="mesh SDF"):
        sf.to_glsl(bunny)


def test_open_mesh_gets_an_inside_from_the_winding_number():
    duck = sf.from_mesh(os.path.join(DATA, "duck.obj"), 32)
    m = trimesh.load(os.path.join(DATA, "duck.obj"), force="mesh")
    assert not m.is_watertight
    inside = m.sample(500, seed=0) - 0.05 * m.face_normals[m.nearest.on_surface(m.sample(500, seed=0))[2]]
    assert np.mean(duck(inside) < 0) > 0.95


def _write(path, text):
    path.write_text(text)
    return path


def test_bad_input_is_refused_with_a_clear_error(tmp_path, monkeypatch):
    before = set(os.listdir(tmp_path))
    with pytest.raises(ValueError, match="does not exist"):
        sf.from_mesh(tmp_path / "missing.obj")
    with pytest.raises(ValueError, match="cannot read|holds no triangles|empty"):
        sf.from_mesh(_write(tmp_path / "garbage.glb", "this is not a mesh"))
    with pytest.raises(ValueError, match="text.obj' holds no triangles"):
        sf.from_mesh(_write(tmp_path / "text.obj", "just some words\n"))
    with pytest.raises(ValueError, match="empty"):
        sf.from_mesh(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int)))
    box = trimesh.creation.box()
    nan = box.copy()
    nan.vertices[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        sf.from_mesh(nan)
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="flat"):
        sf.from_mesh(flat)
    # two rods far thinner than a cell, between the grid's points: nothing inside at this resolution
    rods = trimesh.util.concatenate(
        [trimesh.creation.box((10, 0.01, 0.01)).apply_translation((0, y, 0)) for y in (-1.0, 1.0)]
    )
    with pytest.raises(ValueError, match="encloses no volume"):
        sf.from_mesh(rods, 16)
    with pytest.raises(ValueError, match="resolution"):
        sf.from_mesh(box, 4)
    with pytest.raises(ValueError, match="resolution"):
        sf.from_mesh(box, 64.5)
    with pytest.raises(sf.ArgumentTypeError, match="trimesh"):
        sf.from_mesh(42)
    from sdf_fracture import _memory

    monkeypatch.setattr(_memory, "available_bytes", lambda: 1 << 20)
    with pytest.raises(sf.MemoryBudgetError, match="lower resolution"):
        sf.from_mesh(box, 256)
    assert set(os.listdir(tmp_path)) - before == {"garbage.glb", "text.obj"}


def test_up_axis_turns_a_y_up_mesh_upright(bunny_mesh):
    upright = sf.from_mesh(bunny_mesh, 24, up="y")
    lying = sf.from_mesh(bunny_mesh, 24)
    lo, hi = upright.bounds
    llo, lhi = lying.bounds
    assert np.allclose(hi[2] - lo[2], lhi[1] - llo[1]) and np.allclose(hi[1] - lo[1], lhi[2] - llo[2])
    p = np.random.default_rng(6).uniform(-1, 1, (200, 3))
    # the mesh's +y is +z: the upright node at (x, y, z) is the lying one at (x, z, -y)
    assert np.allclose(upright(p), lying(np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1)))
    x_up = sf.from_mesh(bunny_mesh, 24, up="x")
    assert np.allclose(x_up.bounds[1][2] - x_up.bounds[0][2], lhi[0] - llo[0])
    with pytest.raises(ValueError, match="up must be one of"):
        sf.from_mesh(bunny_mesh, 24, up="w")
