"""Tests for the headless OpenGL evaluator ``sdf_fracture.backends.gl``."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from sdf_fracture.backends import gl
from sdf_fracture.backends.gl import (
    GLUnavailable,
    evaluate_glsl,
    evaluate_glsl_vec,
    gl_available,
    validate_glsl,
)

_AVAILABLE, _REASON = gl_available()
if not _AVAILABLE:
    pytest.skip(f"headless OpenGL unavailable: {_REASON}", allow_module_level=True)

SPHERE = """
float sdf(vec3 p) {
    return length(p - vec3(0.1, 0.2, 0.3)) - 0.5;
}
"""

needs_validator = pytest.mark.skipif(
    shutil.which("glslangValidator") is None,
    reason="glslangValidator not found on PATH",
)


def _sphere_reference(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points - np.array([0.1, 0.2, 0.3]), axis=1) - 0.5


def test_gl_available_reports_renderer() -> None:
    ok, renderer = gl_available()
    assert ok
    assert isinstance(renderer, str) and renderer


def test_sphere_matches_numpy() -> None:
    rng = np.random.default_rng(12345)
    points = rng.uniform(-1.5, 1.5, size=(100_003, 3))
    values = evaluate_glsl(SPHERE, points)
    assert values.shape == (100_003,)
    assert values.dtype == np.float64
    np.testing.assert_allclose(values, _sphere_reference(points), rtol=0, atol=1e-5)


def test_float32_and_integer_inputs() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-1, 1, size=(257, 3)).astype(np.float32)
    np.testing.assert_allclose(evaluate_glsl(SPHERE, points), _sphere_reference(points), atol=1e-5)
    ints = np.arange(30, dtype=np.int64).reshape(10, 3)
    np.testing.assert_allclose(evaluate_glsl(SPHERE, ints), _sphere_reference(ints.astype(float)), atol=1e-4)


def test_point_order_no_flip() -> None:
    # x encodes the point index exactly; any row/column mix-up shows up here.
    n = 3 * gl.LAYOUT_WIDTH + 17
    points = np.zeros((n, 3))
    points[:, 0] = np.arange(n)
    points[:, 1] = -np.arange(n)
    source = "float sdf(vec3 p) { return p.x + 0.5 * p.y; }"
    np.testing.assert_array_equal(evaluate_glsl(source, points), 0.5 * np.arange(n))


def test_vec3_function() -> None:
    source = """
    vec3 grad(vec3 p) {
        return vec3(2.0 * p.x, sin(p.y), p.x * p.z);
    }
    """
    rng = np.random.default_rng(7)
    points = rng.normal(size=(5_001, 3))
    values = evaluate_glsl_vec(source, points, "grad", 3)
    assert values.shape == (5_001, 3)
    assert values.dtype == np.float64
    expected = np.stack(
        [2.0 * points[:, 0], np.sin(points[:, 1]), points[:, 0] * points[:, 2]],
        axis=1,
    )
    np.testing.assert_allclose(values, expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("components", [2, 4])
def test_vec2_vec4_functions(components: int) -> None:
    body = {2: "vec2(p.x, p.y * p.z)", 4: "vec4(p, dot(p, p))"}[components]
    source = f"vec{components} f(vec3 p) {{ return {body}; }}"
    rng = np.random.default_rng(components)
    points = rng.uniform(-2, 2, size=(999, 3))
    values = evaluate_glsl_vec(source, points, "f", components)
    if components == 2:
        expected = np.stack([points[:, 0], points[:, 1] * points[:, 2]], axis=1)
    else:
        expected = np.concatenate([points, (points**2).sum(1, keepdims=True)], 1)
    np.testing.assert_allclose(values, expected, atol=1e-5)


def test_int_function() -> None:
    source = """
    int region(vec3 p) {
        return p.x < 0.0 ? -3 : (p.y < 0.0 ? 7 : 42);
    }
    """
    rng = np.random.default_rng(3)
    points = rng.uniform(-1, 1, size=(2_048, 3))
    values = evaluate_glsl_vec(source, points, "region", 1)
    expected = np.where(points[:, 0] < 0, -3, np.where(points[:, 1] < 0, 7, 42))
    assert values.shape == (2_048,)
    np.testing.assert_array_equal(values, expected.astype(np.float64))


def test_helpers_and_custom_function_name() -> None:
    source = """
    float sd_box(vec3 p, vec3 b) {
        vec3 q = abs(p) - b;
        return length(max(q, 0.0)) + min(max(q.x, max(q.y, q.z)), 0.0);
    }
    float scene(vec3 p) { return sd_box(p, vec3(0.5, 0.25, 1.0)); }
    """
    rng = np.random.default_rng(11)
    points = rng.uniform(-2, 2, size=(4_321, 3))
    q = np.abs(points) - np.array([0.5, 0.25, 1.0])
    expected = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
    np.testing.assert_allclose(evaluate_glsl(source, points, function="scene"), expected, atol=1e-5)


def test_chunking(monkeypatch: pytest.MonkeyPatch) -> None:
    # Force at most 3 rows per draw so the input is split into several chunks.
    monkeypatch.setattr(gl, "_max_rows", lambda ctx: 3)
    rng = np.random.default_rng(5)
    points = rng.uniform(-1, 1, size=(10 * gl.LAYOUT_WIDTH + 5, 3))
    np.testing.assert_allclose(evaluate_glsl(SPHERE, points), _sphere_reference(points), atol=1e-5)


def test_small_and_empty_inputs() -> None:
    one = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_allclose(evaluate_glsl(SPHERE, one), [-0.5], atol=1e-6)
    assert evaluate_glsl(SPHERE, np.zeros((0, 3))).shape == (0,)
    assert evaluate_glsl_vec(SPHERE, np.zeros((0, 3)), "sdf", 3).shape == (0, 3)


def test_program_cache_reused() -> None:
    source = "float sdf(vec3 p) { return p.x * 3.0; }"
    points = np.ones((4, 3))
    evaluate_glsl(source, points)
    count = len(gl._programs)
    np.testing.assert_allclose(evaluate_glsl(source, points), 3.0)
    assert len(gl._programs) == count


@pytest.mark.parametrize(
    "points",
    [
        np.zeros((10, 2)),
        np.zeros((10, 4)),
        np.zeros(3),
        np.zeros((2, 3, 3)),
    ],
    ids=["N2", "N4", "1d", "3d"],
)
def test_wrong_shape_raises(points: np.ndarray) -> None:
    with pytest.raises(ValueError, match="shape"):
        evaluate_glsl(SPHERE, points)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_raises(bad: float) -> None:
    points = np.zeros((10, 3))
    points[4, 1] = bad
    with pytest.raises(ValueError, match="non-finite"):
        evaluate_glsl(SPHERE, points)


def test_float32_overflow_raises() -> None:
    with pytest.raises(ValueError, match="float32"):
        evaluate_glsl(SPHERE, np.full((2, 3), 1e300))


def test_compile_error_raises_value_error() -> None:
    broken = "float sdf(vec3 p) { return length(p) - 0.5 }"
    with pytest.raises(ValueError, match="compile"):
        evaluate_glsl(broken, np.zeros((4, 3)))


def test_undefined_function_raises_value_error() -> None:
    with pytest.raises(ValueError):
        evaluate_glsl(SPHERE, np.zeros((4, 3)), function="missing")


@pytest.mark.parametrize("name", ["not a name", "gl_foo", "main", "a__b", ""])
def test_bad_function_name_raises(name: str) -> None:
    with pytest.raises(ValueError, match="function"):
        evaluate_glsl(SPHERE, np.zeros((4, 3)), function=name)


@pytest.mark.parametrize("components", [0, 5])
def test_bad_components_raises(components: int) -> None:
    with pytest.raises(ValueError, match="components"):
        evaluate_glsl_vec(SPHERE, np.zeros((4, 3)), "sdf", components)


@pytest.mark.parametrize("components", [2.0, True, "3"])
def test_non_int_components_raises(components: object) -> None:
    with pytest.raises(TypeError, match="components"):
        evaluate_glsl_vec(SPHERE, np.zeros((4, 3)), "sdf", components)  # type: ignore[arg-type]


def test_version_line_rejected() -> None:
    with pytest.raises(ValueError, match="#version"):
        evaluate_glsl("#version 330 core\n" + SPHERE, np.zeros((4, 3)))


def _wrap_fragment(library: str) -> str:
    return (
        "#version 330 core\n"
        "out vec4 frag_color;\n"
        f"{library}\n"
        "void main() { frag_color = vec4(sdf(vec3(gl_FragCoord.xyz))); }\n"
    )


@needs_validator
def test_validate_glsl_accepts_good_source() -> None:
    validate_glsl(_wrap_fragment(SPHERE))
    validate_glsl("#version 330 core\nout vec4 c;\nvoid main() { c = vec4(1.0); }\n", "frag")
    validate_glsl(
        "#version 330 core\nin vec3 pos;\nvoid main() { gl_Position = vec4(pos, 1.0); }\n",
        stage="vert",
    )


@needs_validator
def test_validate_glsl_rejects_syntax_error() -> None:
    broken = _wrap_fragment("float sdf(vec3 p) { return length(p) - 0.5 }")
    with pytest.raises(ValueError, match="glslangValidator") as info:
        validate_glsl(broken)
    assert "ERROR" in str(info.value)


def test_validate_glsl_unknown_stage() -> None:
    with pytest.raises(ValueError, match="stage"):
        validate_glsl(_wrap_fragment(SPHERE), stage="geom")


def test_validate_glsl_missing_validator(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gl.shutil, "which", lambda name: None)
    with pytest.raises(GLUnavailable, match="glslangValidator not found"):
        validate_glsl(_wrap_fragment(SPHERE))


def test_context_failure_raises_gl_unavailable(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import moderngl

    calls: list[dict[str, object]] = []

    def fail(**kwargs: object) -> None:
        calls.append(kwargs)
        raise RuntimeError(f"boom {len(calls)}")

    monkeypatch.setattr(gl, "_context", None)
    monkeypatch.setattr(gl, "_context_error", None)
    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    with pytest.raises(GLUnavailable, match="boom 1") as info:
        gl.gl_context()
    assert "boom 2" in str(info.value)
    assert len(calls) == 2
    assert calls[1]["libgl"] == "libGL.so.1"
    assert calls[1]["libegl"] == "libEGL.so.1"
    ok, reason = gl_available()
    assert not ok
    assert "boom 1" in reason
