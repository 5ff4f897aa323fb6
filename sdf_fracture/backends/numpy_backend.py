"""The float64 numpy reference: interprets a lowered program.

Every other backend is tested against this one.
"""

from __future__ import annotations

import numpy as np

from ..sdf.node import Node, register_backend
from ..sdf.program import INSTRUCTIONS, Program


def param_groups(program: Program, op, params: np.ndarray) -> list:
    """An instruction's parameter values by group (a float, or a vector)."""
    return [float(params[i]) if size == 1 else params[i : i + size] for i, size in op.param_groups()]


def run_program(program: Program, points: np.ndarray, outputs: tuple[int, ...] | None = None) -> np.ndarray | tuple:
    """Run ``program`` on (N, 3) float64 ``points``; intermediates are freed
    after their last use, so memory stays at a few arrays of N.  With
    ``outputs`` (variable ids), return those variables instead, running only
    the instructions up to the last of them."""
    params = program.param_array(np.float64)
    keep = set(outputs or (program.output,))
    last_use: dict[int, int] = {}
    for i, op in enumerate(program.ops):
        for a in op.args:
            last_use[a] = i
    values: dict[int, np.ndarray] = {0: points}
    for i, op in enumerate(program.ops):
        if outputs is not None and all(v in values for v in outputs):
            break
        ins = INSTRUCTIONS[op.name]
        args = [values[a] for a in op.args]
        if ins.table:
            args.append(params)
        values[op.out] = np.asarray(ins.numpy(*args, *param_groups(program, op, params), *op.static), dtype=np.float64)
        for a in op.args:
            if last_use.get(a) == i and a not in keep:
                values.pop(a, None)
    if outputs is not None:
        return tuple(values[v] for v in outputs)
    return values[program.output]


def evaluate_numpy(node: Node, points: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """Evaluate ``node`` at validated (N, 3) float64 points -> (N,) float64."""
    program = node.program()
    if len(points) <= chunk:
        return run_program(program, points)
    return np.concatenate([run_program(program, points[i : i + chunk]) for i in range(0, len(points), chunk)])


register_backend("numpy", lambda node, points, dtype: evaluate_numpy(node, points))
