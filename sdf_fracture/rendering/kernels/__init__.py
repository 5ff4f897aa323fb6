"""The Taichi sphere-tracing kernel (one per object and pattern structure).

Every pixel runs one state machine -- primary march, normal taps, ambient
occlusion taps, soft-shadow march -- around a single call of the scene
distance, so the object's and the pattern's code are inlined once and the
kernel compiles about as fast as one evaluation kernel (each phase calling
the scene itself would inline it four times).  Numbers come in ndarrays, so
moving pieces or the camera never recompiles.  The GLSL twin
(``shaders/render.glsl``) runs the same steps in the same order.

In stages, a module each: ``layout.py`` (the configuration vector),
``scene.py`` (the scene distance: pieces, their walls, the BVH) and
``trace.py`` (the state machine); :func:`kernel` puts them together.
"""

from ...backends.taichi_backend import DTYPES, KERNELS, compiled
from .layout import (
    BIG,
    C_AO,
    C_ASPECT,
    C_EYE,
    C_FWD,
    C_GROUND,
    C_GZ,
    C_H,
    C_HI,
    C_INV_LF,
    C_INV_LP,
    C_LO,
    C_NODES,
    C_RIGHT,
    C_SHADOWS,
    C_SIZE,
    C_SPP,
    C_SUN,
    C_TAN,
    C_UP,
    C_W,
    CFG_SIZE,
    MAX_CANDIDATES,
)
from .scene import scene_funcs
from .trace import trace_kernels


def kernel(shape, pattern, dtype: str = "f32"):
    """The render kernel for ``shape`` (and ``pattern`` when some piece is
    clipped by the pattern function)."""
    obj = compiled(shape, dtype)
    pat = compiled(pattern, dtype) if pattern is not None else None
    key = ("render", obj.key, None if pat is None else pat.key, dtype)
    hit = KERNELS.get(key)
    if hit is not None:
        return obj, pat, hit
    has_pat = pat is not None
    funcs = scene_funcs(obj.func, pat.func if has_pat else obj.func, has_pat)
    render, distance = trace_kernels(DTYPES[dtype][0], funcs)
    render.scene_distance = distance  # the scene function at points (tests, picking)
    return obj, pat, KERNELS.put(key, render)


__all__ = [
    "BIG",
    "CFG_SIZE",
    "C_AO",
    "C_ASPECT",
    "C_EYE",
    "C_FWD",
    "C_GROUND",
    "C_GZ",
    "C_H",
    "C_HI",
    "C_INV_LF",
    "C_INV_LP",
    "C_LO",
    "C_NODES",
    "C_RIGHT",
    "C_SHADOWS",
    "C_SIZE",
    "C_SPP",
    "C_SUN",
    "C_TAN",
    "C_UP",
    "C_W",
    "MAX_CANDIDATES",
    "kernel",
    "scene_funcs",
    "trace_kernels",
]
