"""GLSL emitter: names, uniform parameters, the shader library."""

import re

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.backends import gl
from sdf_fracture.sdf.program import INSTRUCTIONS

GL_OK, GL_REASON = gl.gl_available()


def test_every_instruction_has_its_glsl_function_in_shaders():
    import sdf_fracture.patterns  # noqa: F401 - registers the pattern instructions
    from sdf_fracture.backends.glsl import NO_GLSL, pattern_library

    lib = sf.glsl_library() + pattern_library("x")
    for name, ins in INSTRUCTIONS.items():
        if not ins.glsl:
            assert name in NO_GLSL, f"{name} has no GLSL function and no reason why"
            continue
        assert re.search(rf"\b(float|vec2|vec3)\s+{ins.glsl}(_x)?\s*\(", lib), (
            f"{name}: {ins.glsl} missing from shaders/"
        )


def test_named_function_and_uniform_params():
    shape = sf.sphere(0.5).translate((0.1, 0.2, 0.3)) | sf.box(0.4)
    src = sf.to_glsl(shape, name="scene", params="uniform")
    assert "float scene(vec3 v0)" in src
    n = len(sf.glsl_params(shape))
    assert f"uniform float scene_params[{n}];" in src
    assert "0.1" not in src.split("uniform float scene_params")[1]
    inline = sf.to_glsl(shape, name="scene", library=False)
    assert "fSphere" in inline and "float fSphere" not in inline


@pytest.mark.skipif(not GL_OK, reason=f"no headless GL 3.3 (EGL): {GL_REASON}")
def test_uniform_mode_compiles_and_library_validates():
    import shutil

    if shutil.which("glslangValidator") is None:
        pytest.skip("glslangValidator not installed")
    shape = sf.csg_scene()
    src = (
        "#version 330 core\n"
        + sf.to_glsl(shape, params="uniform")
        + "out vec4 c;\nvoid main(){ c = vec4(sdf(gl_FragCoord.xyz)); }\n"
    )
    gl.validate_glsl(src)


@pytest.mark.skipif(not GL_OK, reason=f"no headless GL 3.3 (EGL): {GL_REASON}")
def test_noise_is_bit_identical_in_glsl_hash():
    # the integer hash is exact in every backend: noise values agree to float32 rounding
    n = sf.noise(0.37, octaves=2, seed=123)
    p = np.random.default_rng(5).uniform(-3, 3, (50000, 3))
    shape = sf.plane((0, 0, 1), 0).displace(n, 1.0)
    got = gl.evaluate_glsl(sf.to_glsl(shape), p) - (p[:, 2])
    np.testing.assert_allclose(got, n(p), atol=2e-5)


@pytest.mark.skipif(not GL_OK, reason=f"no headless GL 3.3 (EGL): {GL_REASON}")
def test_two_patterns_share_one_shader():
    a = sf.voronoi(sf.uniform_seeds(20, (-1, -1, -1), (1, 1, 1), seed=1))
    b = sf.radial(2, 5)
    src = sf.glsl_library() + sf.to_glsl(a, name="pa", library=False) + sf.to_glsl(b, name="pb", library=False)
    src += "vec2 sdf(vec3 p) { return pa(p) + 1000.0 * pb(p); }\n"
    p = np.random.default_rng(3).uniform(-1, 1, (5000, 3))
    out = gl.evaluate_glsl_vec(src, p, "sdf", 2)
    ia, wa = a.evaluate(p)
    ib, wb = b.evaluate(p)
    ok = (wa > 1e-5) & (wb > 1e-5)
    np.testing.assert_allclose(out[ok, 0], (ia + 1000 * ib)[ok], atol=1e-3)
