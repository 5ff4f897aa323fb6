"""Headless OpenGL evaluation of GLSL signed-distance functions.

This module is a test utility: it compiles GLSL generated elsewhere in
``sdf_fracture`` into a fragment shader, evaluates it at arbitrary 3-D points
on the GPU (or on a software rasteriser such as Mesa llvmpipe) and returns the
results as numpy arrays, so that generated shaders can be compared against a
numpy reference implementation.

The evaluation works as follows.  The points are packed, one per texel, into
an ``RGBA32F`` 2-D texture whose rows are :data:`LAYOUT_WIDTH` texels wide
(the last row is padded).  A full-screen triangle is drawn into a float
framebuffer of the same size; the fragment shader fetches its own point with
``texelFetch(u_points, ivec2(gl_FragCoord.xy), 0)``, calls the user function
and writes the result.  The framebuffer is read back (row 0 is ``y == 0``,
exactly like the uploaded texture, so no flip is involved) and unpadded.
Inputs larger than the maximum texture / framebuffer size are processed in
chunks.

Notes
-----
Points are converted to ``float32`` before upload and results are computed in
the shader's ``float`` precision, so results agree with a float64 reference
only to single precision.

Nothing here is thread-safe: the context and the compiled programs are cached
in module-level variables.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import moderngl

__all__ = [
    "LAYOUT_WIDTH",
    "GLUnavailable",
    "evaluate_glsl",
    "evaluate_glsl_vec",
    "gl_available",
    "gl_context",
    "render_fragment_shader",
    "validate_glsl",
]

#: Width, in texels, of the point / result textures (rows are padded).
LAYOUT_WIDTH = 1024

_GLSL_VERSION = "#version 330 core"
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_VERSION_LINE = re.compile(r"^\s*#\s*version\b", re.MULTILINE)
_STAGES = {"frag": ".frag", "vert": ".vert"}
_VALIDATOR_TIMEOUT_S = 120.0

_VERTEX_SHADER = f"""{_GLSL_VERSION}
// Full-screen triangle generated from gl_VertexID (no vertex buffers).
void main() {{
    vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}}
"""

_context: moderngl.Context | None = None
_context_error: GLUnavailable | None = None
# (fragment source) -> (program, vertex array); bound to ``_context``.
_programs: dict[str, tuple[Any, Any]] = {}


class GLUnavailable(RuntimeError):
    """No headless OpenGL 3.3 context (or GLSL tool) is available.

    Raised when moderngl cannot be imported, the EGL / GL libraries are
    missing, context creation fails, or ``glslangValidator`` is not on
    ``PATH``.  The message states the underlying reason.
    """


def gl_context() -> moderngl.Context:
    """Return the cached headless OpenGL 3.3 context, creating it if needed.

    Creation first tries ``moderngl.create_standalone_context(require=330,
    backend='egl')`` and then retries with ``libgl='libGL.so.1'`` and
    ``libegl='libEGL.so.1'``.  The outcome (context or failure) is cached for
    the lifetime of the process.

    Returns
    -------
    moderngl.Context
        A standalone (window-less) context supporting at least GL 3.3.

    Raises
    ------
    GLUnavailable
        If moderngl is not installed or no context could be created.  The
        message contains the text of every underlying exception.
    """
    global _context, _context_error
    if _context is not None:
        return _context
    if _context_error is not None:
        raise _context_error

    try:
        import moderngl
    except Exception as exc:  # ImportError, or a broken binary extension
        _context_error = GLUnavailable(f"moderngl could not be imported: {type(exc).__name__}: {exc}")
        raise _context_error from exc

    attempts: list[tuple[str, dict[str, str]]] = [
        ("backend='egl'", {}),
        (
            "backend='egl', libgl='libGL.so.1', libegl='libEGL.so.1'",
            {"libgl": "libGL.so.1", "libegl": "libEGL.so.1"},
        ),
    ]
    failures: list[str] = []
    last_exc: BaseException | None = None
    for label, extra in attempts:
        try:
            ctx = moderngl.create_standalone_context(require=330, backend="egl", **extra)
        except Exception as exc:  # noqa: BLE001 - any failure means "no GL"
            failures.append(f"[{label}] {type(exc).__name__}: {exc}".strip())
            last_exc = exc
            continue
        _context = ctx
        return ctx

    _context_error = GLUnavailable("could not create a headless OpenGL 3.3 context: " + "; ".join(failures))
    raise _context_error from last_exc


def gl_available() -> tuple[bool, str]:
    """Report whether headless GL evaluation is possible, without raising.

    Returns
    -------
    tuple of (bool, str)
        ``(True, renderer)`` where ``renderer`` is the ``GL_RENDERER``
        string, or ``(False, reason)`` explaining why no context exists.
    """
    try:
        ctx = gl_context()
    except GLUnavailable as exc:
        return False, str(exc)
    except Exception as exc:  # noqa: BLE001  # pragma: no cover - must not raise
        return False, f"{type(exc).__name__}: {exc}"
    try:
        renderer = str(ctx.info.get("GL_RENDERER", "unknown renderer"))
    except Exception as exc:  # noqa: BLE001  # pragma: no cover - must not raise
        renderer = f"unknown renderer ({exc})"
    return True, renderer


def validate_glsl(source: str, stage: str = "frag") -> None:
    """Check a complete GLSL shader with ``glslangValidator``.

    The source is written to a temporary file with extension ``.frag`` or
    ``.vert`` and checked as an OpenGL (not Vulkan / SPIR-V) shader, i.e.
    without the ``-V`` flag.  The source should therefore start with its own
    ``#version`` line and define ``main``.

    Parameters
    ----------
    source : str
        Full shader text.
    stage : {"frag", "vert"}
        Shader stage; selects the file extension glslangValidator uses to
        infer the stage.

    Raises
    ------
    ValueError
        If ``stage`` is unknown or the validator rejects the shader; the
        message contains the validator's output.
    GLUnavailable
        If ``glslangValidator`` is not on ``PATH`` or cannot be run.
    """
    if stage not in _STAGES:
        raise ValueError(f"unknown shader stage {stage!r}; expected one of {sorted(_STAGES)}")
    validator = shutil.which("glslangValidator")
    if validator is None:
        raise GLUnavailable("glslangValidator not found on PATH (install glslang-tools)")
    with tempfile.TemporaryDirectory(prefix="sdf_fracture_glsl_") as tmp:
        path = Path(tmp) / f"shader{_STAGES[stage]}"
        path.write_text(source, encoding="utf-8")
        try:
            result = subprocess.run(
                [validator, str(path)],
                capture_output=True,
                text=True,
                timeout=_VALIDATOR_TIMEOUT_S,
                check=False,
            )
        except (OSError, subprocess.SubprocessError) as exc:
            raise GLUnavailable(f"glslangValidator could not be run: {type(exc).__name__}: {exc}") from exc
    if result.returncode != 0:
        output = (result.stdout + result.stderr).strip()
        raise ValueError(f"glslangValidator rejected the {stage} shader (exit code {result.returncode}):\n{output}")


def evaluate_glsl(library_source: str, points: np.ndarray, function: str = "sdf") -> np.ndarray:
    """Evaluate a scalar GLSL function ``float <function>(vec3 p)`` at points.

    Parameters
    ----------
    library_source : str
        GLSL text without a ``#version`` line defining ``function`` and any
        helpers it needs.  The names ``u_points``, ``out_value`` and ``main``
        are used by the wrapper shader and must not be defined.
    points : numpy.ndarray
        Array of shape ``(N, 3)`` with finite real values (converted to
        ``float32``).
    function : str
        Name of the function to call.

    Returns
    -------
    numpy.ndarray
        ``float64`` array of shape ``(N,)``.

    Raises
    ------
    ValueError
        For malformed points, an invalid function name, or if the shader
        fails to compile or link (the message contains the shader log).
    GLUnavailable
        If no GL context can be created.
    """
    return evaluate_glsl_vec(library_source, points, function, 1)


def evaluate_glsl_vec(library_source: str, points: np.ndarray, function: str, components: int) -> np.ndarray:
    """Evaluate a GLSL function of a ``vec3`` at points.

    The function may return ``float``/``int``/``bool`` (``components == 1``)
    or a ``vecN``/``ivecN``/``bvecN`` with ``N == components``; the result is
    converted with ``float(...)`` / ``vecN(...)`` in the shader.

    Parameters
    ----------
    library_source : str
        GLSL text without a ``#version`` line defining ``function`` and any
        helpers it needs.  The names ``u_points``, ``out_value`` and ``main``
        are used by the wrapper shader and must not be defined.
    points : numpy.ndarray
        Array of shape ``(N, 3)`` with finite real values (converted to
        ``float32``).
    function : str
        Name of the function to call, ``<type> function(vec3 p)``.
    components : int
        Number of result components, 1 to 4.

    Returns
    -------
    numpy.ndarray
        ``float64`` array of shape ``(N,)`` if ``components == 1``, otherwise
        ``(N, components)``.

    Raises
    ------
    ValueError
        For malformed points, an invalid function name or component count, a
        ``#version`` line in ``library_source``, or if the shader fails to
        compile or link (the message contains the shader log).
    TypeError
        If ``components`` is not an int or ``library_source`` is not a str.
    GLUnavailable
        If no GL context can be created.
    """
    if not isinstance(components, (int, np.integer)) or isinstance(components, bool):
        raise TypeError(f"components must be an int in 1..4, got {components!r}")
    components = int(components)
    if not 1 <= components <= 4:
        raise ValueError(f"components must be in 1..4, got {components}")
    if not isinstance(function, str) or not _IDENTIFIER.fullmatch(function):
        raise ValueError(f"function must be a GLSL identifier, got {function!r}")
    if function.startswith("gl_") or "__" in function or function == "main":
        raise ValueError(f"function name {function!r} is reserved in GLSL")
    if not isinstance(library_source, str):
        raise TypeError(f"library_source must be str, got {type(library_source).__name__}")
    if _VERSION_LINE.search(library_source):
        raise ValueError(f"library_source must not contain a #version line; the wrapper adds '{_GLSL_VERSION}'")
    pts = _check_points(points)

    n = pts.shape[0]
    out_shape: tuple[int, ...] = (n,) if components == 1 else (n, components)
    if n == 0:
        return np.zeros(out_shape, dtype=np.float64)

    ctx = gl_context()
    fragment = _fragment_source(library_source, function, components)
    program, vao = _program(ctx, fragment)

    width = min(n, LAYOUT_WIDTH)
    chunk = width * _max_rows(ctx)
    result = np.empty((n, components), dtype=np.float64)
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        result[start:stop] = _evaluate_chunk(ctx, program, vao, pts[start:stop], width, components)
    return result.reshape(out_shape)


# --------------------------------------------------------------------------
# internals
# --------------------------------------------------------------------------


def _check_points(points: np.ndarray) -> np.ndarray:
    """Validate ``points`` and return a C-contiguous ``float32`` copy/view."""
    arr = np.asarray(points)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"points must have a real numeric dtype, got {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise ValueError(f"points contain non-finite values (NaN/inf) in {bad} rows")
    with np.errstate(over="ignore"):
        pts = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.all(np.isfinite(pts)):
        raise ValueError("points overflow float32 (|value| > 3.4e38)")
    return pts


def _fragment_source(library_source: str, function: str, components: int) -> str:
    """Build the full fragment shader wrapping ``library_source``."""
    if components == 1:
        out_decl = "out float out_value;"
        store = f"out_value = float({function}(p));"
    else:
        zeros = ", 0.0" * (4 - components)
        out_decl = "out vec4 out_value;"
        store = f"out_value = vec4(vec{components}({function}(p)){zeros});"
    return "\n".join(
        [
            _GLSL_VERSION,
            "uniform sampler2D u_points;",
            out_decl,
            "// ---- library source begins ----",
            library_source,
            "// ---- library source ends ----",
            "void main() {",
            "    ivec2 ij = ivec2(gl_FragCoord.xy);",
            "    vec3 p = texelFetch(u_points, ij, 0).xyz;",
            f"    {store}",
            "}",
            "",
        ]
    )


def _program(ctx: moderngl.Context, fragment: str) -> tuple[Any, Any]:
    """Return the cached (program, vertex array) for a fragment source."""
    cached = _programs.get(fragment)
    if cached is not None:
        return cached
    import moderngl

    try:
        program = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=fragment)
    except moderngl.Error as exc:
        # Library source starts on fragment-shader line 5.
        raise ValueError(
            f"GLSL compile/link failed (library_source line L is line L + 4 of the fragment shader):\n{exc}"
        ) from exc
    sampler = program.get("u_points", None)
    if sampler is not None:
        sampler.value = 0
    vao = ctx.vertex_array(program, [])
    _programs[fragment] = (program, vao)
    return program, vao


def _max_rows(ctx: moderngl.Context) -> int:
    """Largest texture / framebuffer height usable in one draw."""
    info = ctx.info
    limits = [int(info["GL_MAX_TEXTURE_SIZE"])]
    if "GL_MAX_RENDERBUFFER_SIZE" in info:
        limits.append(int(info["GL_MAX_RENDERBUFFER_SIZE"]))
    if "GL_MAX_VIEWPORT_DIMS" in info:
        limits.append(int(info["GL_MAX_VIEWPORT_DIMS"][1]))
    return max(1, min(limits))


def _evaluate_chunk(
    ctx: moderngl.Context,
    program: Any,
    vao: Any,
    pts: np.ndarray,
    width: int,
    components: int,
) -> np.ndarray:
    """Evaluate one chunk of float32 points; returns ``(len(pts), components)``."""
    n = pts.shape[0]
    height = math.ceil(n / width)
    padded = np.zeros((height * width, 4), dtype=np.float32)
    padded[:n, :3] = pts

    out_components = 1 if components == 1 else 4
    points_tex = None
    target = None
    fbo = None
    try:
        points_tex = ctx.texture((width, height), 4, padded.tobytes(), dtype="f4", alignment=4)
        points_tex.filter = (ctx.NEAREST, ctx.NEAREST)
        points_tex.repeat_x = False
        points_tex.repeat_y = False
        target = ctx.texture((width, height), out_components, dtype="f4", alignment=4)
        target.filter = (ctx.NEAREST, ctx.NEAREST)
        fbo = ctx.framebuffer(color_attachments=[target])
        fbo.use()
        fbo.viewport = (0, 0, width, height)
        ctx.disable(ctx.BLEND | ctx.DEPTH_TEST | ctx.CULL_FACE)
        points_tex.use(location=0)
        vao.render(mode=ctx.TRIANGLES, vertices=3)
        raw = fbo.read(
            viewport=(0, 0, width, height),
            components=out_components,
            dtype="f4",
            alignment=4,
        )
    finally:
        for obj in (fbo, target, points_tex):
            if obj is not None:
                obj.release()
    values = np.frombuffer(raw, dtype=np.float32).reshape(height * width, out_components)
    return values[:n, :components].astype(np.float64)


def render_fragment_shader(fragment: str, size: tuple[int, int], *, time: float = 0.0) -> np.ndarray:
    """Draw a complete fragment shader (its own ``#version``; uniforms
    ``iResolution`` and ``iTime`` are set when declared) over a ``size`` =
    (width, height) float framebuffer -> (h, w, 4) float32, row 0 at the top.

    Raises ValueError when the shader does not compile, GLUnavailable
    without a context."""
    ctx = gl_context()
    program, vao = _program(ctx, fragment)
    w, h = (int(v) for v in size)
    if w < 1 or h < 1:
        raise ValueError(f"size must be positive, got {size!r}")
    if "iResolution" in program:
        program["iResolution"].value = (float(w), float(h), 1.0)
    if "iTime" in program:
        program["iTime"].value = float(time)
    target = fbo = None
    try:
        target = ctx.texture((w, h), 4, dtype="f4", alignment=4)
        fbo = ctx.framebuffer(color_attachments=[target])
        fbo.use()
        fbo.viewport = (0, 0, w, h)
        ctx.disable(ctx.BLEND | ctx.DEPTH_TEST | ctx.CULL_FACE)
        vao.render(mode=ctx.TRIANGLES, vertices=3)
        raw = fbo.read(viewport=(0, 0, w, h), components=4, dtype="f4", alignment=4)
    finally:
        for obj in (fbo, target):
            if obj is not None:
                obj.release()
    return np.flipud(np.frombuffer(raw, dtype=np.float32).reshape(h, w, 4)).copy()
