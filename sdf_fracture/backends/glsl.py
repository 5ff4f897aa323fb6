"""GLSL backend: the lowered program as a GLSL function over ``shaders/``.

``to_glsl(shape)`` returns self-contained GLSL (no ``#version`` line, so it
can be pasted into GL 3.3, WebGL2 or Shadertoy) defining ``float sdf(vec3 p)``.
Numbers are inlined as literals by default; ``params="uniform"`` reads them
from ``uniform float <name>_params[N]`` instead, so a real-time host can move
shapes without recompiling the shader.
"""

from __future__ import annotations

import re
import sys
from functools import cache
from pathlib import Path

from ..sdf.node import ArgumentTypeError, Node
from ..sdf.program import CELL, INSTRUCTIONS, SCALAR, VEC, Program

_LIBRARY_FILES = ("sdf.glsl",)
_PATTERN_FILES = ("patterns.glsl",)  # written against sf_table; specialised per function


NO_GLSL = {
    "mesh_grid": "a mesh SDF (sf.from_mesh) is a sampled grid of thousands to millions of numbers, more than "
    "GLSL arrays hold; render it with sf.render (Taichi) or export its fragments' meshes"
}
"""Why an instruction without a GLSL function (``glsl=""``) has none."""


def shader_dir() -> Path:
    """The ``shaders/`` folder: beside the package in a checkout, or under
    ``<prefix>/share/sdf_fracture/shaders`` when installed."""
    candidates = [
        Path(__file__).resolve().parents[2] / "shaders",
        Path(sys.prefix) / "share" / "sdf_fracture" / "shaders",
    ]
    for c in candidates:
        if (c / _LIBRARY_FILES[0]).is_file():
            return c
    raise FileNotFoundError(f"GLSL library not found; looked in {[str(c) for c in candidates]}")


@cache
def glsl_library() -> str:
    """Text of the core GLSL library (``shaders/sdf.glsl``): include it once
    per shader."""
    return (shader_dir() / _LIBRARY_FILES[0]).read_text()


@cache
def _pattern_library_text() -> str:
    return (shader_dir() / _PATTERN_FILES[0]).read_text()


def pattern_library(name: str) -> str:
    """The pattern functions specialised for the function ``name``: they read
    its table ``<name>_params`` and carry the suffix ``_<name>``, so several
    pattern functions can share one shader."""
    text = _pattern_library_text()
    for fn in _pattern_functions():
        text = re.sub(rf"\b{fn}\b", f"{fn}_{name}", text)
    return re.sub(r"\bsf_table\b", f"{name}_params", text)


@cache
def _pattern_functions() -> tuple[str, ...]:
    return tuple(re.findall(r"^\w+\s+(\w+)\s*\(", _pattern_library_text(), flags=re.MULTILINE))


def literal(v: float) -> str:
    """``v`` as a GLSL float literal (ValueError for inf or nan)."""
    s = f"{v:.9g}"
    if s in ("inf", "-inf", "nan"):
        raise ValueError(f"cannot emit non-finite parameter {v} to GLSL")
    if "." not in s and "e" not in s:
        s += ".0"
    return s


def _function(program: Program, name: str, params: str) -> str:
    def prm(i: int) -> str:
        return f"{name}_params[{i}]" if params == "uniform" else literal(program.params[i])

    specialised = set(_pattern_functions())

    ret = "vec2" if program.kinds[program.output] == CELL else "float"
    lines = [f"{ret} {name}(vec3 v0) {{"]
    types = {SCALAR: "float", VEC: "vec3", CELL: "vec2"}
    for op in program.ops:
        ins = INSTRUCTIONS[op.name]
        args = [f"v{a}" for a in op.args]
        args += [
            prm(i) if size == 1 else f"vec{size}(" + ", ".join(prm(i + j) for j in range(size)) + ")"
            for i, size in op.param_groups()
        ]
        args += [str(s) for s in op.static]
        kind = types[ins.result]
        fn = f"{ins.glsl}_{name}" if ins.glsl in specialised else ins.glsl
        lines.append(f"    {kind} v{op.out} = {fn}({', '.join(args)});")
    lines.append(f"    return v{program.output};")
    lines.append("}")
    return "\n".join(lines)


def to_glsl(shape: Node, name: str = "sdf", *, params: str = "inline", library: bool = True) -> str:
    """GLSL source defining ``float <name>(vec3 p)`` for ``shape``.

    Parameters
    ----------
    name:
        A GLSL identifier for the function.
    params:
        ``"inline"`` (numbers as literals) or ``"uniform"`` (a
        ``uniform float <name>_params[N]`` array; fill it from
        :func:`glsl_params`).
    library:
        Prepend the core GLSL library (set False when emitting several
        functions into one shader: include :func:`glsl_library` once
        yourself).  Pattern functions are specialised per function and always
        emitted with it.

    A pattern compiles to ``vec2 <name>(vec3 p)`` returning (cell id, wall
    distance).  The whole renderer as one shader is the rendering layer's
    (``sf.to_glsl(..., shadertoy=True)``, ``rendering/shader.py``).
    """
    if not isinstance(shape, Node):
        raise ArgumentTypeError(f"to_glsl: expected an SDF or a pattern, got {type(shape).__name__}")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name.startswith("gl_") or "__" in name:
        raise ValueError(f"{name!r} is not a valid GLSL function name")
    if params not in ("inline", "uniform"):
        raise ValueError(f"params must be 'inline' or 'uniform', got {params!r}")
    program = shape.program()
    if program.kinds[program.output] not in (SCALAR, CELL):
        raise ValueError("only distance- or cell-valued graphs compile to GLSL")
    for op in program.ops:
        if not INSTRUCTIONS[op.name].glsl:
            raise ValueError(
                f"{op.name!r} has no GLSL form: {NO_GLSL.get(op.name, 'it is evaluated by numpy and Taichi only')}"
            )
    parts = []
    if library:
        parts.append(glsl_library())
    if program.tables or params == "uniform":
        # pattern tables hold absolute offsets into the parameter array, so the
        # whole array is declared (inline: a constant; GLSL patterns suit tables
        # of up to a few thousand numbers)
        n = max(len(program.params), 1)
        if params == "uniform":
            parts.append(f"uniform float {name}_params[{n}];")
        else:
            values = ", ".join(literal(v) for v in program.params)
            parts.append(f"const float {name}_params[{n}] = float[]({values});")
    if program.kinds[program.output] == CELL or program.tables:
        parts.append(pattern_library(name))
    parts.append(_function(program, name, params))
    return "\n\n".join(parts) + "\n"


def glsl_params(shape: Node) -> list[float]:
    """The numbers read by ``to_glsl(shape, params="uniform")`` from
    ``uniform float <name>_params[N]``, in order (pattern tables included)."""
    return list(shape.program().params)
