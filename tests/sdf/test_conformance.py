"""One conformance suite for every backend against the numpy float64 reference:
every node type plus 220 seeded random compositions on shared points."""

import numpy as np
import pytest
from conformance_cases import IDS, POINTS, SCENE_SIZE, SHAPES

import sdf_fracture as sf
from sdf_fracture.backends import gl
from sdf_fracture.testing import node_zoo

REFERENCE = {name: SHAPES[name](POINTS) for name in IDS}


def test_suite_is_large_enough():
    assert len(IDS) >= 200 + len(node_zoo())
    assert all(np.all(np.isfinite(v)) for v in REFERENCE.values())


@pytest.mark.parametrize("name", IDS)
def test_taichi_f32_matches_numpy(name):
    got = SHAPES[name].evaluate(POINTS, backend="taichi", dtype="f32")
    err = np.abs(got - REFERENCE[name]).max()
    assert err <= 1e-5 * SCENE_SIZE, f"{name}: max |taichi f32 - numpy f64| = {err:.3g}"


@pytest.mark.parametrize("name", list(node_zoo()))
def test_taichi_f64_matches_numpy(name):
    got = SHAPES[name].evaluate(POINTS, backend="taichi", dtype="f64")
    err = np.abs(got - REFERENCE[name]).max()
    assert err <= 1e-9 * SCENE_SIZE, f"{name}: max |taichi f64 - numpy f64| = {err:.3g}"


GL_OK, GL_REASON = gl.gl_available()


@pytest.mark.skipif(not GL_OK, reason=f"no headless GL 3.3 (EGL): {GL_REASON}")
@pytest.mark.parametrize("name", IDS)
def test_glsl_matches_numpy(name):
    src = sf.to_glsl(SHAPES[name])
    got = gl.evaluate_glsl(src, POINTS)
    err = np.abs(got - REFERENCE[name]).max()
    assert err <= 1e-4 * SCENE_SIZE, f"{name}: max |GLSL - numpy f64| = {err:.3g}"


def _validator_missing():
    import shutil

    return shutil.which("glslangValidator") is None


@pytest.mark.skipif(_validator_missing(), reason="glslangValidator not installed (Debian: glslang-tools)")
@pytest.mark.parametrize("name", IDS[:: max(1, len(IDS) // 60)] + list(node_zoo()))
def test_glsl_passes_glslang(name):
    src = (
        "#version 330 core\n"
        + sf.to_glsl(SHAPES[name])
        + "out vec4 c;\nvoid main() { c = vec4(sdf(gl_FragCoord.xyz)); }\n"
    )
    gl.validate_glsl(src)
