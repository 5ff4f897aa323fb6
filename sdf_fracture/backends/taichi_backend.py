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
:func:`compiled`.  Its instructions' bodies are pasted into it as text (their
locals renamed, their parameters replaced by the arguments, a parameter the
body writes to copied first, as Taichi copies arguments) rather than called:
Taichi inlines every ``ti.func`` call anyway, but a call costs its frontend a
parse and argument copies, and LLVM the temporaries, at each of the places the
meshing kernels inline ``sdf``.  The same numbers bit for bit
(``tests/backends/test_taichi_backend.py`` runs every instruction both ways);
an instruction whose body is not plain text (a closure, an early ``return``)
is called as before.
"""

from __future__ import annotations

import ast
import builtins
import copy
import hashlib
import inspect
import linecache
import textwrap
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


@dataclass(frozen=True)
class _Body:
    """An instruction's ``ti.func`` as text to paste: its parameters, which
    of them its body assigns to and how often each is read, its statements
    before the final ``return`` and that return's expression (ASTs), and the
    module globals it reads."""

    params: tuple[str, ...]
    assigned: frozenset[str]
    uses: dict[str, int]
    locals_: frozenset[str]
    statements: tuple[ast.stmt, ...]
    result: ast.expr
    globals_: dict[str, Any]


_BODIES: dict[str, _Body | None] = {}


def _body(name: str) -> _Body | None:
    """The inlinable form of instruction ``name``'s ``ti.func`` (once per
    instruction), or None where it is not straight text: a closure, a
    ``return`` anywhere but last, no source."""
    if name in _BODIES:
        return _BODIES[name]
    out = None
    fn = getattr(getattr(INSTRUCTIONS[name].taichi, "func", None), "func", None)
    if fn is not None and not fn.__code__.co_freevars:
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(fn))).body[0]
        except (OSError, TypeError, SyntaxError):
            tree = None
        if isinstance(tree, ast.FunctionDef) and not tree.args.vararg and not tree.args.kwarg:
            body = list(tree.body)
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                body = body[1:]  # the docstring
            returns = [n for n in ast.walk(tree) if isinstance(n, ast.Return)]
            if body and isinstance(body[-1], ast.Return) and body[-1].value is not None and len(returns) == 1:
                params = tuple(a.arg for a in tree.args.args)
                stored = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
                # a parameter written to (whole, or an element of it) is copied first, as Taichi does
                written = set(stored) & set(params)
                for n in ast.walk(tree):
                    if isinstance(n, (ast.Subscript, ast.Attribute)) and isinstance(n.ctx, ast.Store):
                        base = n.value
                        while isinstance(base, (ast.Subscript, ast.Attribute)):
                            base = base.value
                        if isinstance(base, ast.Name) and base.id in params:
                            written.add(base.id)
                names = [n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)]
                loads = set(names)
                free = loads - stored - set(params)
                missing = [g for g in free if g not in fn.__globals__ and not hasattr(builtins, g)]
                if not missing:
                    out = _Body(
                        params,
                        frozenset(written),
                        {p: names.count(p) for p in params},
                        frozenset(stored - set(params)),
                        tuple(body[:-1]),
                        body[-1].value,
                        {g: fn.__globals__[g] for g in free if g in fn.__globals__},
                    )
    _BODIES[name] = out
    return out


class _Rename(ast.NodeTransformer):
    """Names of one pasted body: its locals prefixed, its parameters
    replaced by the caller's expressions (or their copies), its globals by
    the generated module's aliases for them."""

    def __init__(self, mapping: dict[str, ast.expr]):
        self.mapping = mapping

    def visit_Name(self, node: ast.Name) -> ast.AST:
        hit = self.mapping.get(node.id)
        if hit is None:
            return node
        if isinstance(hit, ast.Name):
            return ast.copy_location(ast.Name(hit.id, node.ctx), node)
        return ast.copy_location(copy.deepcopy(hit), node)


def _pasted(op, args: list[str], namespace: dict[str, Any]) -> list[str] | None:
    """Lines computing ``v{op.out}`` with instruction ``op``'s body pasted in
    (no ``ti.func`` call), or None to call it instead."""
    body = _body(op.name)
    if body is None or len(args) != len(body.params):
        return None
    prefix = f"_{op.out}_"
    mapping: dict[str, ast.expr] = {}
    lines = []
    for param, arg in zip(body.params, args, strict=True):
        expr = ast.parse(arg, mode="eval").body
        simple = isinstance(expr, (ast.Name, ast.Constant)) or (
            isinstance(expr, ast.Subscript) and isinstance(expr.value, ast.Name)
        )
        if param in body.assigned or (not simple and body.uses[param] > 1):
            lines.append(f"    {prefix}{param} = {arg}")
            mapping[param] = ast.Name(prefix + param, ast.Load())
        else:
            mapping[param] = expr
    for name in body.locals_:
        mapping[name] = ast.Name(prefix + name, ast.Load())
    for name, value in body.globals_.items():
        if namespace.setdefault(name, value) is not value:  # another object of that name: an alias
            alias = f"G_{op.name}_{name}"
            namespace[alias] = value
            mapping[name] = ast.Name(alias, ast.Load())
    rename = _Rename(mapping)
    for st in body.statements:
        text = ast.unparse(rename.visit(copy.deepcopy(st)))
        lines += ["    " + ln for ln in text.splitlines()]
    lines.append(f"    v{op.out} = {ast.unparse(rename.visit(copy.deepcopy(body.result)))}")
    return lines


PASTE = True
"""Paste the instructions' bodies into the generated ``sdf`` rather than call
their ``ti.func`` (module notes: the same numbers, less for Taichi and LLVM
to compile at each of the thirty-odd places the meshing kernels inline it)."""


def generate_source(program: Program, dtype: str = "f32", namespace: dict[str, Any] | None = None) -> str:
    """Python/Taichi source of the ``sdf`` ti.func and two kernels; with a
    ``namespace`` (the one the source will run in) and :data:`PASTE`, the
    instructions' bodies pasted in, the globals they read added to it."""
    lines = ["@ti.func", "def sdf(v0, prm: ti.template()):"]
    for op in program.ops:
        args = [f"v{a}" for a in op.args]
        if INSTRUCTIONS[op.name].table:
            args.append("prm")
        args += _param_exprs(op) + [str(s) for s in op.static]
        pasted = _pasted(op, args, namespace) if namespace is not None and PASTE else None
        if pasted is None:
            lines.append(f"    v{op.out} = T_{op.name}({', '.join(args)})")
        else:
            lines += pasted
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
    namespace: dict[str, Any] = {"ti": ti, "F": DTYPES[dtype][0]}
    namespace.update({f"T_{name}": ins.taichi for name, ins in INSTRUCTIONS.items()})
    source = generate_source(program, dtype, namespace)
    digest = hashlib.sha1(source.encode()).hexdigest()[:16]
    filename = f"<sdf_fracture-kernel-{digest}-{dtype}>"
    # Taichi reads kernel source through inspect/linecache
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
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
