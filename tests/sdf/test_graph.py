"""The graph itself: hash-consing, flattening, lowering, deep trees, bad input."""

import pickle

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.sdf.csg import Union
from sdf_fracture.sdf.noise import NOISE_AMPLITUDE, NOISE_LIPSCHITZ


def test_identical_structures_are_one_object():
    a = sf.sphere(1.0).translate((1, 2, 3)) | sf.box(0.5)
    b = sf.sphere(1.0).translate((1, 2, 3)) | sf.box(0.5)
    assert a is b
    assert sf.sphere(1.0) is not sf.sphere(1.1)


def test_shared_subgraph_lowers_once():
    s = sf.sphere(0.3).translate((0.2, 0, 0))
    scene = s | (s & sf.box(1.0))
    names = [op.name for op in scene.program().ops]
    assert names.count("sphere") == 1 and names.count("translate") == 1


def test_unions_stay_flat_and_dedup():
    a, b, c = sf.sphere(1), sf.box(1), sf.torus(1, 0.2)
    u = (a | b) | (c | a)
    assert isinstance(u, Union) and len(u.children) == 3
    assert sf.union(a, a) is a
    # smooth unions are not associative: they do not flatten
    s = sf.union(sf.union(a, b, k=0.1), c, k=0.1)
    assert len(s.children) == 2


def test_chained_transforms_merge():
    s = sf.sphere(1).translate((1, 0, 0)).translate((0, 2, 0))
    assert s.params == (1.0, 2.0, 0.0) and s.children[0] is sf.sphere(1)
    r = sf.box(1).rotate(0.3, "z").rotate(0.4, "z")
    np.testing.assert_allclose(r.matrix, sf.rotation_matrix(0.7, "z"), atol=1e-12)


def test_rotation_forms_agree():
    q = (np.cos(0.25), 0, 0, np.sin(0.25))  # 0.5 rad about z
    m = sf.rotation_matrix(0.5, "z")
    np.testing.assert_allclose(sf.rotation_matrix(quaternion=q), m, atol=1e-12)
    b = sf.box((1, 0.5, 0.2))
    p = np.random.default_rng(0).uniform(-1, 1, (100, 3))
    np.testing.assert_allclose(b.rotate(0.5, "z")(p), b.rotate(matrix=m)(p), atol=1e-12)
    np.testing.assert_allclose(b.rotate(0.5, "z")(p), b(p @ m), atol=1e-12)  # f(R^T p)


def test_ten_thousand_unions_and_deep_chains():
    spheres = [sf.sphere(0.01, center=(i * 0.001, 0, 0)) for i in range(10000)]
    u = sf.union(*spheres)
    assert len(u.children) == 10000
    v = u([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    assert v[0] == pytest.approx(-0.01) and v[1] == pytest.approx(20 - 9.999 - 0.01)
    deep = sf.sphere(0.5)
    for i in range(3000):  # alternate node types so nothing merges
        deep = deep.round(0.0) if i % 2 else deep.shell(1.0)
    assert np.isfinite(deep([[0.1, 0.2, 0.3]])).all()
    assert deep.lipschitz == 1.0


def test_pickle_round_trip_returns_the_same_node():
    s = sf.csg_scene()
    assert pickle.loads(pickle.dumps(s)) is s


def test_noise_is_deterministic_and_bounded():
    p = np.random.default_rng(1).uniform(-20, 20, (200000, 3))
    n1 = sf.noise(1.0, octaves=1, seed=5)
    np.testing.assert_array_equal(n1(p), sf.noise(1.0, octaves=1, seed=5)(p))
    assert np.abs(n1(p) - sf.noise(1.0, octaves=1, seed=6)(p)).max() > 0.1
    assert np.abs(n1(p)).max() <= NOISE_AMPLITUDE
    e = 1e-6
    grad = np.stack([(n1(p + e * np.eye(3)[a]) - n1(p - e * np.eye(3)[a])) / (2 * e) for a in range(3)], axis=1)
    assert np.linalg.norm(grad, axis=1).max() <= NOISE_LIPSCHITZ
    fbm = sf.noise(0.5, octaves=4, seed=2)
    assert fbm.lipschitz == pytest.approx(NOISE_LIPSCHITZ * sum(0.5**o * 2.0 * 2.0**o for o in range(4)))


def test_noise_bound_derivation_reproduces_constants():
    from sdf_fracture.sdf.noise import _noise_bounds

    amp, lip, change = _noise_bounds(n=20, k=250)
    # between samples the bound can rise by about half a neighbour change
    assert amp <= NOISE_AMPLITUDE and lip + change / 2 <= NOISE_LIPSCHITZ


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: sf.sphere(float("nan")), "radius must be finite"),
        (lambda: sf.sphere(-1), "radius must be > 0"),
        (lambda: sf.sphere(0), "radius must be > 0"),
        (lambda: sf.box((1, 0, 1)), "size must be > 0"),
        (lambda: sf.box((1, 2)), "size must be a scalar or a 3-vector"),
        (lambda: sf.sphere(1, center=(0, np.inf, 0)), "center must be finite"),
        (lambda: sf.rounded_box(1, 0.7), "radius 0.7 exceeds"),
        (lambda: sf.cylinder(1, axis="w"), "unknown axis 'w'"),
        (lambda: sf.capped_cylinder(1, 1, axis=7), "unknown axis 7"),
        (lambda: sf.torus(1, -0.1), "minor must be > 0"),
        (lambda: sf.plane((0, 0, 0)), "normal must be non-zero"),
        (lambda: sf.sphere(1) | 3, "argument 2 is int"),
        (lambda: sf.union(sf.sphere(1), sf.noise()), "argument 2 is Noise"),
        (lambda: sf.union(), "at least one shape"),
        (lambda: sf.sphere(1).displace(sf.sphere(1), 0.1), "expected a noise field"),
        (lambda: sf.sphere(1).translate("up"), "offset must be a 3-vector"),
        (lambda: sf.sphere(1).rotate(0.1, (0, 0, 0)), "axis must be non-zero"),
        (lambda: sf.sphere(1).rotate(matrix=np.eye(3) * 2), "not a proper rotation"),
        (lambda: sf.sphere(1).scale(-1), "factor must be > 0"),
        (lambda: sf.sphere(1).union(sf.sphere(2), k=-1), "k must be >= 0"),
        (lambda: sf.cylinder(1).twist(1.0), "twist needs a bounded shape"),
        (lambda: sf.sphere(1).repeat(1.0), "does not fit in a cell"),
        (lambda: sf.noise(seed=-1), "seed must be an integer"),
        (lambda: sf.noise(octaves=0), "octaves must be an integer"),
        (lambda: sf.sphere(1).evaluate([[0, 0]]), "points must have shape (N, 3)"),
        (lambda: sf.sphere(1)(np.zeros((4, 3, 1))), "points must have shape (N, 3)"),
        (lambda: sf.sphere(1)([[0, np.nan, 0]]), "points contain NaN"),
        (lambda: sf.sphere(1).evaluate([[0, 0, 0]], backend="cuda"), "unknown backend"),
        (lambda: sf.sphere(1).evaluate([[0, 0, 0]], backend="taichi", dtype="f16"), "unknown dtype"),
        (lambda: sf.init("tpu"), "unknown arch"),
        (lambda: sf.init("cpu", optimize="fastest"), "unknown optimize"),
        (lambda: sf.to_glsl(sf.sphere(1), name="2bad"), "not a valid GLSL function name"),
    ],
)
def test_bad_input_raises_value_error_naming_the_problem(make, words):
    with pytest.raises(ValueError) as err:
        make()
    assert words in str(err.value)


def test_single_point_and_empty_input():
    s = sf.sphere(1)
    assert s([0, 0, 0]).shape == (1,)
    assert s(np.zeros((0, 3))).shape == (0,)
    assert s.evaluate(np.zeros((0, 3)), backend="taichi").shape == (0,)


def test_a_wrong_type_is_a_type_error_and_still_a_value_error():
    for call in (
        lambda: sf.sphere(1) | "box",
        lambda: sf.fracture("shape", sf.voronoi([[0, 0, 0], [1, 0, 0]])),
        lambda: sf.mesh(3.0),
        lambda: sf.mass_properties(None, 1.0),
    ):
        with pytest.raises(TypeError) as err:
            call()
        assert isinstance(err.value, ValueError) and isinstance(err.value, sf.ArgumentTypeError)
    with pytest.raises(ValueError) as err:  # a wrong value stays a ValueError only
        sf.sphere(-1.0)
    assert not isinstance(err.value, TypeError)


def test_fluent_methods_name_their_function_and_never_shadow_the_class():
    import inspect

    from sdf_fracture.sdf.node import sdf_methods

    assert sf.SDF.translate.__name__ == "translate" and "sdf_fracture.translate" in sf.SDF.translate.__doc__
    assert list(inspect.signature(sf.SDF.translate).parameters)[:2] == ["shape", "offset"]
    np.testing.assert_allclose(sf.sphere(1).translate((1, 0, 0))([[1.0, 0, 0]]), [-1.0])
    with pytest.raises(ValueError, match="evaluate"):
        sdf_methods(evaluate=lambda shape: shape)
    with pytest.raises(TypeError):
        _ = "box" | sf.sphere(1)
