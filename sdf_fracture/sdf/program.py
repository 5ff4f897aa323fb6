"""The instruction table and the linear program every backend runs.

An SDF graph is lowered once into a *program*: a list of SSA instructions over
two kinds of variables, points (vec3) and scalars (distances, noise values).
Points flow down the graph through transforms, distances flow back up.  Each
backend is an emitter over this one list:

* numpy float64 interprets it (the reference),
* Taichi generates a kernel from it, with every number read from a parameter
  array so that a parameter-only change reuses the compiled kernel,
* GLSL generates a function ``float sdf(vec3 p)`` calling ``shaders/*.glsl``.

Every instruction is registered once in :data:`INSTRUCTIONS`, with its numpy
function, its Taichi ``ti.func`` and the name of its GLSL function side by side
(they are defined next to each other in the module of the node that uses them).

The graph is walked with an explicit stack, never Python recursion, so deep
trees lower as well as shallow ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .node import Node

VEC = "vec"
SCALAR = "scalar"
CELL = "cell"  # a pattern value: (cell id, distance to the cell's wall) as a vec2

F32_INT = 1 << 24
"""Integers a float32 parameter array holds exactly: table offsets stay below it."""


@dataclass(frozen=True)
class Instruction:
    """One operation of the program, in every backend.

    Attributes
    ----------
    name:
        Unique name; also the structural identity of the operation.
    args:
        Kinds of the variable arguments, in order (``"vec"`` or ``"scalar"``).
    params:
        Sizes of the numeric parameter groups, in order: 1 (a float), 3 (a
        vec3).  Parameters are numbers that may change without recompiling.
    static:
        Number of static integer arguments (structure: changing them
        recompiles).
    table:
        The instruction reads a variable-length table from the parameter
        array: its first parameter is the table's offset there, filled in by
        the builder; numpy and Taichi receive the whole parameter array right
        after the variable arguments, GLSL reads the global ``sf_table``.
    result:
        Kind of the produced variable.
    numpy:
        ``numpy(*args, *param_groups, *static) -> ndarray``; float64 reference.
    taichi:
        A ``@ti.func`` with the same argument order.
    glsl:
        Name of the GLSL function in ``shaders/*.glsl`` with the same order;
        empty when the instruction has none (``to_glsl`` then refuses).
    """

    name: str
    args: tuple[str, ...]
    params: tuple[int, ...]
    result: str
    numpy: Callable[..., Any]
    taichi: Any
    glsl: str
    static: int = 0
    table: bool = False

    @property
    def nparams(self) -> int:
        return int(sum(self.params))


INSTRUCTIONS: dict[str, Instruction] = {}


def instruction(
    name: str,
    *,
    args: Sequence[str],
    params: Sequence[int] = (),
    result: str = SCALAR,
    numpy: Callable[..., Any],
    taichi: Any,
    glsl: str,
    static: int = 0,
    table: bool = False,
) -> Instruction:
    """Register an instruction (once per name) and return it."""
    if name in INSTRUCTIONS:
        raise ValueError(f"instruction {name!r} registered twice")
    if table and (not params or params[0] != 1):
        raise ValueError(f"{name}: a table instruction's first parameter is its offset")
    ins = Instruction(name, tuple(args), tuple(params), result, numpy, taichi, glsl, static, table)
    INSTRUCTIONS[name] = ins
    return ins


@dataclass(frozen=True)
class Op:
    """One emitted instruction: ``out = name(args..., params[p0:p0+n], static...)``."""

    name: str
    out: int
    args: tuple[int, ...]
    p0: int
    static: tuple[int, ...]

    def param_groups(self) -> list[tuple[int, int]]:
        """``(first index into Program.params, size)`` of each of the
        instruction's parameter groups, in order: size 1 a float, 2 or 3 a
        vector.  Every backend's emitter reads parameters through this."""
        out, i = [], self.p0
        for size in INSTRUCTIONS[self.name].params:
            out.append((i, size))
            i += size
        return out


@dataclass
class Program:
    """A lowered SDF graph.

    ``key`` identifies the structure (instruction sequence without numbers):
    two programs with equal keys run the same compiled kernel, fed with
    different ``params``.
    """

    ops: list[Op] = field(default_factory=list)
    params: list[float] | np.ndarray = field(default_factory=list)  # a float64 array once finished
    tables: bool = False  # some instruction reads a table appended to params
    kinds: list[str] = field(default_factory=lambda: [VEC])  # variable 0 is the input point
    output: int = -1
    _arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    @property
    def key(self) -> tuple:
        return (tuple((o.name, o.out, o.args, o.static) for o in self.ops), self.output)

    def param_array(self, dtype: Any = np.float64) -> np.ndarray:
        """The parameters as an array of ``dtype`` (at least one element),
        made once per dtype: mesh tables hold millions of numbers."""
        key = np.dtype(dtype).str
        hit = self._arrays.get(key)
        if hit is None:
            hit = np.asarray(self.params, dtype=dtype) if len(self.params) else np.zeros(1, dtype=dtype)
            hit.setflags(write=False)
            self._arrays[key] = hit
        return hit


class Builder:
    """Emits instructions with common-subexpression elimination."""

    def __init__(self) -> None:
        self.program = Program()
        self._cse: dict[tuple, int] = {}
        self._tables: list[tuple[int, np.ndarray]] = []

    def emit(
        self,
        name: str,
        args: Sequence[int] = (),
        params: Sequence[float] = (),
        static: Sequence[int] = (),
        table: np.ndarray | None = None,
    ) -> int:
        """Emit ``name``; a table instruction takes its parameters after the
        offset slot and its ``table`` (1-D floats), appended at the end."""
        ins = INSTRUCTIONS[name]
        args = tuple(int(a) for a in args)
        params = tuple(float(v) for v in params)
        digest = None
        if ins.table:
            if table is None:
                raise ValueError(f"{name}: needs a table")
            table = np.ascontiguousarray(table, dtype=np.float64).reshape(-1)
            digest = (len(table), hash(table.tobytes()))
            params = (0.0, *params)
        static = tuple(int(s) for s in static)
        if len(args) != len(ins.args):
            raise ValueError(f"{name}: expected {len(ins.args)} arguments, got {len(args)}")
        for a, kind in zip(args, ins.args, strict=True):
            if self.program.kinds[a] != kind:
                raise ValueError(f"{name}: argument {a} is {self.program.kinds[a]}, expected {kind}")
        if len(params) != ins.nparams:
            raise ValueError(f"{name}: expected {ins.nparams} parameters, got {len(params)}")
        if len(static) != ins.static:
            raise ValueError(f"{name}: expected {ins.static} static arguments, got {len(static)}")
        key = (name, args, params, static, digest)
        hit = self._cse.get(key)
        if hit is not None:
            return hit
        prog = self.program
        out = len(prog.kinds)
        prog.kinds.append(ins.result)
        if ins.table:
            self._tables.append((len(prog.params), table))
            prog.tables = True
        prog.ops.append(Op(name, out, args, len(prog.params), static))
        prog.params.extend(params)
        self._cse[key] = out
        return out

    def finish(self, output: int) -> Program:
        """Append the tables after every fixed parameter, so their sizes
        never move another instruction's parameters (no recompiles)."""
        prog = self.program
        parts = [np.asarray(prog.params, dtype=np.float64)]
        size = len(prog.params)
        for slot, table in self._tables:
            if size >= F32_INT:
                raise ValueError(
                    f"the program's tables need over {F32_INT:,} numbers before the last one starts, more "
                    "than float32 kernels index exactly: lower the mesh resolution or the number of cells"
                )
            parts[0][slot] = float(size)
            parts.append(table)
            size += len(table)
        prog.params = np.concatenate(parts) if len(parts) > 1 else parts[0]
        prog.output = output
        return prog


def lower(root: Node) -> Program:
    """Lower a graph into a :class:`Program` with an explicit stack.

    Each node implements ``enter(builder, p) -> [(child, point_var), ...]``
    (emitting any point transform) and ``exit(builder, p, child_vars) -> var``.
    Results are memoised per (node, point variable), so a shared subgraph seen
    through the same transform is emitted once.
    """
    b = Builder()
    memo: dict[tuple[int, int], int] = {}
    keep: list[Node] = []  # keeps ids stable while lowering
    stack: list[tuple[Node, int, list | None]] = [(root, 0, None)]
    while stack:
        node, p, children = stack.pop()
        key = (id(node), p)
        if key in memo:
            continue
        if children is None:
            kids = node.enter(b, p)
            stack.append((node, p, kids))
            for child, cp in reversed(kids):
                if (id(child), cp) not in memo:
                    stack.append((child, cp, None))
            keep.append(node)
        else:
            values = [memo[(id(c), cp)] for c, cp in children]
            memo[key] = node.exit(b, p, values)
    return b.finish(memo[(id(root), 0)])
