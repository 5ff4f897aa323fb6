"""Sphere tracing: intervals and first hits against analytic and float64 references."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.sampling import first_hit, inside_intervals


def _z_rays(n, half, z0, seed=0):
    xy = np.random.default_rng(seed).uniform(-half, half, (n, 2))
    return xy, np.c_[xy, np.full(n, z0)], np.array([0.0, 0.0, 1.0])


def test_sphere_chords_match_the_analytic_length():
    s = sf.sphere(0.5, center=(0.1, 0.0, 0.0))
    xy, o, d = _z_rays(50_000, 0.6, -1.0)
    chord = 2 * np.sqrt(np.maximum(0.25 - (xy[:, 0] - 0.1) ** 2 - xy[:, 1] ** 2, 0))
    iv = inside_intervals(s, o, d, 2.0, dtype="f64")
    assert iv.converged.all() and not iv.overflow.any()
    assert np.abs(iv.lengths() - chord).max() <= 1e-6
    iv32 = inside_intervals(s, o, d, 2.0)
    # float32 is ill-conditioned only where rays graze the silhouette
    clear = chord > 0.05
    assert np.abs(iv32.lengths() - chord)[clear].max() <= 2e-6
    assert np.abs(iv32.lengths() - chord).max() <= 5e-5


def _reference_intervals(shape, o, d, t_max, n=4000):
    """float64 reference: dense samples along each ray, then bisection."""
    t = np.linspace(0, t_max, n)
    out = []
    for oi in o:
        p = oi[None, :] + t[:, None] * d[None, :]
        inside = shape(p) < 0
        change = np.flatnonzero(inside[1:] != inside[:-1])
        ends = []
        for c in change:
            a, b = t[c], t[c + 1]
            ia = inside[c]
            for _ in range(60):
                m = (a + b) / 2
                if (shape((oi + m * d)[None])[0] < 0) == ia:
                    a = m
                else:
                    b = m
            ends.append((a + b) / 2)
        if inside[0]:
            ends.insert(0, 0.0)
        if inside[-1]:
            ends.append(t_max)
        out.append(np.array(ends).reshape(-1, 2))
    return out


def test_csg_scene_intervals_match_a_float64_reference():
    shape = sf.csg_scene()
    xy, o, d = _z_rays(300, 0.8, -1.0, seed=1)
    ref = _reference_intervals(shape, o, d, 2.0)
    iv = inside_intervals(shape, o, d, 2.0, dtype="f64", min_step=1e-4)
    for i, r in enumerate(ref):
        assert iv.count[i] == len(r), i
        got = np.c_[iv.starts[i, : iv.count[i]], iv.ends[i, : iv.count[i]]]
        np.testing.assert_allclose(got, r, atol=1e-6)


def test_rays_starting_inside_and_first_hits():
    s = sf.box(1.0)
    o = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -2.0], [3.0, 0.0, -2.0]])
    d = np.array([0.0, 0.0, 1.0])
    iv = inside_intervals(s, o, d, 4.0, dtype="f64", tol=1e-10)
    assert iv.count.tolist() == [1, 1, 0]
    np.testing.assert_allclose([iv.starts[0, 0], iv.ends[0, 0]], [0.0, 0.5], atol=1e-7)
    np.testing.assert_allclose([iv.starts[1, 0], iv.ends[1, 0]], [1.5, 2.5], atol=1e-7)
    h = first_hit(s, o, d, 4.0, dtype="f64", tol=1e-10)
    assert h.inside.tolist() == [True, False, False] and h.hit.tolist() == [True, True, False]
    assert h.t[1] == pytest.approx(1.5, abs=1e-7) and np.isinf(h.t[2])


def test_thin_shells_are_not_stepped_over():
    shell = sf.sphere(0.5).shell(1e-3)
    _, o, d = _z_rays(2000, 0.3, -1.0, seed=2)
    iv = inside_intervals(shell, o, d, 2.0, min_step=2e-4, dtype="f64")
    assert np.all(iv.count == 2)
    assert np.all(np.abs(iv.ends[:, :2] - iv.starts[:, :2]) > 9e-4)


def test_step_cap_reports_non_convergence():
    s = sf.sphere(0.5)
    _, o, d = _z_rays(100, 0.4, -1.0, seed=3)
    iv = inside_intervals(s, o, d, 2.0, max_steps=5)
    assert not iv.converged.any()
    assert inside_intervals(s, o, d, 2.0).converged.all()


def test_too_many_intervals_overflow():
    bars = sf.box((2.0, 2.0, 0.05)).repeat((1.0, 1.0, 0.2), count=(0, 0, 8))
    iv = inside_intervals(bars, [[0.0, 0.0, -2.0]], [0.0, 0.0, 1.0], 4.0, max_intervals=4)
    assert iv.overflow[0] and iv.count[0] == 4


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"origins": [[0, 0]], "directions": [0, 0, 1]}, "(N, 3) array"),
        ({"origins": [[0, 0, 0]], "directions": [0, 0, 0]}, "non-zero"),
        ({"origins": [[0, np.nan, 0]], "directions": [0, 0, 1]}, "finite"),
        ({"origins": [[0, 0, 0]], "directions": [0, 0, 1], "t_max": -1}, "t_max must be > 0"),
        ({"origins": [[0, 0, 0]], "directions": [0, 0, 1], "max_steps": 1}, "max_steps"),
    ],
)
def test_bad_rays_raise_value_error(kwargs, words):
    args = {"t_max": 1.0, **kwargs}
    with pytest.raises(ValueError) as err:
        inside_intervals(sf.sphere(1), **args)
    assert words in str(err.value)


def test_the_shared_march_step_finds_a_sphere_crossing():
    """roots.march_step (the step both tracing kernels loop over) alone: a
    ray from the centre of a sphere leaves it at its radius."""
    import taichi as ti

    from sdf_fracture.backends.taichi_backend import compiled
    from sdf_fracture.sampling.roots import march_step, next_eval

    sf.init("cpu")
    ball = sf.sphere(0.5)
    entry = compiled(ball, "f64")
    step = march_step(entry.func)

    @ti.kernel
    def walk(prm: ti.types.ndarray(dtype=ti.f64, ndim=1), out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        for _ in range(1):
            o = ti.Vector([0.0, 0.0, 0.0])
            d = ti.Vector([0.0, 0.6, 0.8])
            t, t_eval, v, inside, first, going, found, n_total = 0.0, 0.0, 0.0, False, True, True, -1.0, 0
            while going:
                v_next, now, crossed, tc, n = step(o, d, prm, t, t_eval, v, inside, first, 1e-9)
                n_total += n
                if crossed and found < 0:
                    found = tc
                inside = now
                first = False
                t, v = t_eval, v_next
                if t < 2.0:
                    t_eval = next_eval(t, v, 1.0, 1e-6, 2.0)
                else:
                    going = False
            out[0] = found
            out[1] = n_total

    out = np.zeros(2)
    walk(entry.params(ball.program()), out)
    assert out[0] == pytest.approx(0.5, abs=1e-8) and 2 < out[1] < 1000  # found, and the walk ended
