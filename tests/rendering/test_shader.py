"""The GLSL twin of the renderer: valid for glslangValidator, and drawn on
Mesa through moderngl it matches the Taichi image of the same camera."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.apps import gallery
from sdf_fracture.backends import gl
from sdf_fracture.rendering.scene import scene_of
from sdf_fracture.rendering.shader import complete, shadertoy
from sdf_fracture.rendering.tracer import default_camera

GL_OK, GL_REASON = gl.gl_available()
SIZE = (96, 72)

PRIMITIVES = {
    "sphere": sf.sphere(0.8),
    "box": sf.box((1.2, 0.8, 0.6)),
    "rounded_box": sf.rounded_box((1.2, 0.8, 0.6), 0.15),
    "cylinder": sf.cylinder(0.4, axis="y") & sf.box(1.4),
    "capped_cylinder": sf.capped_cylinder(0.4, 1.2, axis="x"),
    "capsule": sf.capsule((-0.5, 0, 0), (0.5, 0.2, 0.3), 0.3),
    "torus": sf.torus(0.7, 0.22),
    "plane": sf.plane((0.3, 0.2, 1.0), 0.1) & sf.sphere(0.9),
    "ellipsoid": sf.ellipsoid((0.9, 0.5, 0.4)),
    "cone": sf.cone(0.6, 1.2),
    "smooth_csg": sf.union(sf.sphere(0.5).translate((0.3, 0, 0)), sf.box(0.6), k=0.2).twist(0.8),
    "noise": sf.sphere(0.7).displace(sf.noise(0.4, seed=2), 0.06),
}


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def _compare(scene, camera=None):
    camera = camera or default_camera(scene)
    src = complete(shadertoy(scene, camera))
    gl.validate_glsl(src)
    if not GL_OK:
        pytest.skip(f"validated by glslangValidator; no headless GL 3.3 (EGL) to draw it: {GL_REASON}")
    ours = sf.Renderer(SIZE).render(scene, camera)
    theirs = np.round(np.clip(gl.render_fragment_shader(src, SIZE)[..., :3], 0, 1) * 255).astype(np.uint8)
    psnr = _psnr(ours, theirs)
    assert psnr >= 30.0, f"PSNR {psnr:.1f} dB"
    assert ours.std() > 5  # not a blank frame on both sides
    return psnr


def _validator():
    import shutil

    if shutil.which("glslangValidator") is None:
        pytest.skip("glslangValidator not on PATH (install glslang-tools)")


def test_csg_scene_and_its_fracture_match():
    _validator()
    _compare(scene_of(sf.csg_scene()))
    seeds = sf.impact_seeds(24, 1.0, falloff=1.5, inner_radius=0.1, seed=0)
    frac = sf.fracture(
        sf.csg_scene(), sf.voronoi(seeds), sf.Impact((0.55, 0.2, 0.75), (0, 0, -1), 150.0), resolution=32
    )
    _compare(scene_of(frac, explode=0.3))


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_every_primitive_matches(name):
    _validator()
    _compare(scene_of(PRIMITIVES[name]))


@pytest.mark.parametrize("case", gallery.SHOWCASES, ids=[c.script for c in gallery.SHOWCASES])
def test_every_pattern_script_matches(case):
    _validator()
    frac = gallery.showcase_fracture(case)
    scene = scene_of(frac, explode=case.explode)
    _compare(scene, gallery.showcase_camera(case, scene))


def test_to_glsl_emits_the_full_shader():
    src = sf.to_glsl(sf.csg_scene(), shadertoy=True)
    assert "void mainImage(out vec4 fragColor, in vec2 fragCoord)" in src
    assert "#version" not in src
    assert src.count("float sf_object(vec3 v0)") == 1
    with pytest.raises(ValueError, match="shadertoy=True"):
        sf.to_glsl(scene_of(sf.sphere(1)))
    with pytest.raises(ValueError, match="version"):
        complete(src, "450")
