"""Taichi backend: kernels generated from the lowered program.

Strategy (measured on a 256^3 grid, docs/DESIGN.md): generated source with
every number in a parameter ndarray compiled in 0.09 / 0.41 / 11.7 s and ran in
0.18 / 0.64 / 4.8 s for 5 / 50 / 500 nodes, against 0.15-0.19 s compile and
0.18 / 1.26 / 14.1 s runs for a tape interpreter.  Fracture scenes are a few
to a few hundred nodes evaluated billions of times (sampling, meshing,
rendering), so run time wins: we generate source, keyed by the program's
structure only.  Changing a radius or a position changes ``params`` and reuses
the compiled kernel; only a change of structure compiles.

The generated module also defines ``sdf(p, prm)`` as a ``ti.func``, which later
stages (sphere tracing, meshing, rendering) call inside their own kernels via
:func:`compiled`.
"""

from __future__ import annotations

import hashlib
import linecache
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import runtime
from .._taichi import ti
from ..sdf.node import Node, register_backend
from ..sdf.program import CELL, INSTRUCTIONS, SCALAR, Program

DTYPES = {"f32": (ti.f32, np.float32), "f64": (ti.f64, np.float64)}
"""Kernel dtype name -> (Taichi type, numpy type), for every kernel of the package."""


class KernelCache:
    """Compiled kernels (or sets of them) by key, valid for one Taichi
    initialisation: :meth:`get` misses once :func:`sdf_fracture.init` has
    run again (its kernels are gone).  One instance, :data:`KERNELS`, serves
    every kernel module; keys start with the module's own tag."""

    def __init__(self) -> None:
        self._entries: dict[tuple, tuple[int, Any]] = {}

    def get(self, key: tuple) -> Any | None:
        """The value stored under ``key`` in this initialisation, else None
        (initialises Taichi on the CPU if nobody has)."""
        hit = self._entries.get(key)
        if hit is None or hit[0] != runtime.ensure_init():
            return None
        return hit[1]

    def put(self, key: tuple, value: Any) -> Any:
        """Store ``value`` under ``key`` for this initialisation; returns it."""
        self._entries[key] = (runtime.ensure_init(), value)
        return value

    def values(self, tag: str) -> list[Any]:
        """The values of this initialisation whose key starts with ``tag``."""
        now = runtime.ensure_init()
        return [v for k, (g, v) in self._entries.items() if k[0] == tag and g == now]


KERNELS = KernelCache()


@dataclass
class CompiledSDF:
    """The Taichi side of one program structure and dtype."""

    key: tuple
    dtype: str
    source: str
    namespace: dict[str, Any]

    @property
    def func(self) -> Any:
        """``ti.func`` ``sdf(p, prm) -> distance`` (prm: the parameter ndarray)."""
        return self.namespace["sdf"]

    @property
    def points_kernel(self) -> Any:
        return self.namespace["eval_points"]

    @property
    def grid_kernel(self) -> Any:
        return self.namespace["eval_grid"]

    def params(self, program: Program) -> np.ndarray:
        return program.param_array(DTYPES[self.dtype][1])


_STATS = {"builds": 0}


def _param_exprs(op) -> list[str]:
    """Taichi expressions of an instruction's parameter groups (``prm[i]``, or a vector of them)."""
    return [
        f"prm[{i}]" if size == 1 else "ti.Vector([" + ", ".join(f"prm[{i + j}]" for j in range(size)) + "])"
        for i, size in op.param_groups()
    ]


def generate_source(program: Program, dtype: str = "f32") -> str:
    """Python/Taichi source of the ``sdf`` ti.func and two kernels."""
    lines = ["@ti.func", "def sdf(v0, prm: ti.template()):"]
    for op in program.ops:
        args = [f"v{a}" for a in op.args]
        if INSTRUCTIONS[op.name].table:
            args.append("prm")
        args += _param_exprs(op) + [str(s) for s in op.static]
        lines.append(f"    v{op.out} = T_{op.name}({', '.join(args)})")
    lines.append(f"    return v{program.output}")
    out_t = "ti.types.vector(2, F)" if program.kinds[program.output] == CELL else "F"
    lines += [
        "",
        "",
        "@ti.kernel",
        "def eval_points(pts: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=1),",
        f"                out: ti.types.ndarray(dtype={out_t}, ndim=1),",
        "                prm: ti.types.ndarray(dtype=F, ndim=1)):",
        "    for i in range(pts.shape[0]):",
        "        out[i] = sdf(pts[i], prm)",
        "",
        "",
        "@ti.kernel",
        f"def eval_grid(out: ti.types.ndarray(dtype={out_t}, ndim=3),",
        "              prm: ti.types.ndarray(dtype=F, ndim=1),",
        "              geo: ti.types.ndarray(dtype=F, ndim=1)):",
        "    # rows in parallel, z innermost: 3-5x faster than a 3-D ndrange on CPU",
        "    for i, j in ti.ndrange(out.shape[0], out.shape[1]):",
        "        for k in range(out.shape[2]):",
        "            p = ti.Vector([geo[0] + i * geo[3], geo[1] + j * geo[4], geo[2] + k * geo[5]])",
        "            out[i, j, k] = sdf(p, prm)",
        "",
    ]
    return "\n".join(lines)


def compiled(node: Node, dtype: str = "f32") -> CompiledSDF:
    """The compiled form of ``node``'s structure (built once per structure,
    dtype and Taichi initialisation)."""
    if dtype not in DTYPES:
        raise ValueError(f"unknown dtype {dtype!r}: expected 'f32' or 'f64'")
    program = node.program()
    if program.kinds[program.output] not in (SCALAR, CELL):
        raise ValueError("only distance- or cell-valued graphs compile to Taichi")
    cache_key = (program.key, dtype)
    hit = KERNELS.get(("sdf", *cache_key))
    if hit is not None:
        return hit
    source = generate_source(program, dtype)
    digest = hashlib.sha1(source.encode()).hexdigest()[:16]
    filename = f"<sdf_fracture-kernel-{digest}-{dtype}>"
    # Taichi reads kernel source through inspect/linecache
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    namespace: dict[str, Any] = {"ti": ti, "F": DTYPES[dtype][0]}
    namespace.update({f"T_{name}": ins.taichi for name, ins in INSTRUCTIONS.items()})
    exec(compile(source, filename, "exec", dont_inherit=True), namespace)  # noqa: S102 - our own generated code
    _STATS["builds"] += 1
    return KERNELS.put(("sdf", *cache_key), CompiledSDF(cache_key, dtype, source, namespace))


def kernel_stats() -> dict[str, int]:
    """Counters that let tests prove parameter-only changes do not recompile.

    ``builds``: generated kernel modules (one per structure and dtype);
    ``compiled``: Taichi kernel instances actually JIT-compiled so far.
    """
    compiled_instances = 0
    entries = KERNELS.values("sdf")
    for entry in entries:
        for name in ("eval_points", "eval_grid"):
            primal = getattr(entry.namespace[name], "_primal", None)
            if primal is not None:
                compiled_instances += len(primal.compiled_kernels)
    return {"builds": _STATS["builds"], "compiled": compiled_instances, "cached_structures": len(entries)}


def evaluate_taichi(node: Node, points: np.ndarray, dtype: str = "f32") -> np.ndarray:
    """Evaluate at validated (N, 3) points -> (N,) distances or (N, 2) cell
    values, in the kernel's dtype (callers widen what they keep)."""
    entry = compiled(node, dtype)
    np_dtype = DTYPES[dtype][1]
    pts = np.ascontiguousarray(points, dtype=np_dtype)
    program = node.program()
    width = (2,) if program.kinds[program.output] == CELL else ()
    out = np.empty((len(pts), *width), dtype=np_dtype)
    if len(pts):
        entry.points_kernel(pts, out, entry.params(program))
    return out


def evaluate_grid_taichi(
    node: Node,
    lo: np.ndarray,
    hi: np.ndarray,
    shape: tuple[int, int, int],
    dtype: str = "f32",
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Evaluate on a regular grid (see :meth:`SDF.evaluate_grid`); ``out``, a
    C-contiguous array of ``shape`` and the kernel's dtype, is reused if given
    (a fresh 256^3 array costs more in page faults than the evaluation)."""
    entry = compiled(node, dtype)
    np_dtype = DTYPES[dtype][1]
    n = np.asarray(shape, dtype=np.float64)
    step = np.where(n > 1, (hi - lo) / np.maximum(n - 1, 1), 0.0)
    geo = np.concatenate([lo, step]).astype(np_dtype)
    if out is None:
        out = np.empty(shape, dtype=np_dtype)
    elif out.shape != tuple(shape) or out.dtype != np_dtype or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous {np.dtype(np_dtype).name} array of shape {tuple(shape)}")
    entry.grid_kernel(out, entry.params(node.program()), geo)
    return out


register_backend(
    "taichi",
    lambda node, points, dtype: evaluate_taichi(node, points, dtype=dtype),
    lambda node, lo, hi, shape, dtype, out: evaluate_grid_taichi(node, lo, hi, shape, dtype=dtype, out=out),
)
