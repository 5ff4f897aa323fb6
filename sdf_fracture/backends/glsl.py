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

from ..sdf.node import Node
from ..sdf.program import CELL, INSTRUCTIONS, SCALAR, VEC, Program

_LIBRARY_FILES = ("sdf.glsl",)
_PATTERN_FILES = ("patterns.glsl",)  # read the global sf_table: included only with a table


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
def glsl_library(patterns: bool = False) -> str:
    """Text of the GLSL library: the SDF core, plus the pattern functions
    (which read the global ``float sf_table[]``) when ``patterns``."""
    d = shader_dir()
    names = _LIBRARY_FILES + (_PATTERN_FILES if patterns else ())
    return "\n".join((d / name).read_text() for name in names)


def _literal(v: float) -> str:
    s = f"{v:.9g}"
    if s in ("inf", "-inf", "nan"):
        raise ValueError(f"cannot emit non-finite parameter {v} to GLSL")
    if "." not in s and "e" not in s:
        s += ".0"
    return s


def _function(program: Program, name: str, params: str) -> str:
    def prm(i: int) -> str:
        return f"{name}_params[{i}]" if params == "uniform" else _literal(program.params[i])

    ret = "vec2" if program.kinds[program.output] == CELL else "float"
    lines = [f"{ret} {name}(vec3 v0) {{"]
    types = {SCALAR: "float", VEC: "vec3", CELL: "vec2"}
    for op in program.ops:
        ins = INSTRUCTIONS[op.name]
        args = [f"v{a}" for a in op.args]
        i = op.p0
        for size in ins.params:
            if size == 1:
                args.append(prm(i))
            else:
                args.append(f"vec{size}(" + ", ".join(prm(i + j) for j in range(size)) + ")")
            i += size
        args += [str(s) for s in op.static]
        kind = types[ins.result]
        lines.append(f"    {kind} v{op.out} = {ins.glsl}({', '.join(args)});")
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
        Prepend the GLSL library (set False when emitting several functions
        into one shader: include :func:`glsl_library` once yourself).
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name.startswith("gl_") or "__" in name:
        raise ValueError(f"{name!r} is not a valid GLSL function name")
    if params not in ("inline", "uniform"):
        raise ValueError(f"params must be 'inline' or 'uniform', got {params!r}")
    program = shape.program()
    if program.kinds[program.output] not in (SCALAR, CELL):
        raise ValueError("only distance- or cell-valued graphs compile to GLSL")
    parts = []
    if program.tables:
        # tables hold absolute offsets into the parameter array, so the whole
        # array goes into the table (GLSL patterns suit up to a few thousand entries)
        qual = "uniform" if params == "uniform" else "const"
        body = "" if params == "uniform" else " = float[](" + ", ".join(_literal(v) for v in program.params) + ")"
        parts.append(f"{qual} float sf_table[{len(program.params)}]{body};")
    if library:
        parts.append(glsl_library(patterns=program.tables))
    if params == "uniform":
        parts.append(f"uniform float {name}_params[{max(len(program.params), 1)}];")
    parts.append(_function(program, name, params))
    return "\n\n".join(parts) + "\n"


def glsl_params(shape: Node) -> list[float]:
    """The numbers read by ``to_glsl(shape, params="uniform")``, in order."""
    return list(shape.program().params)
