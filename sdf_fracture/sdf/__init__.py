"""The SDF graph: nodes, the instruction table and the lowered program.

The graph's modules import no evaluator: each backend registers itself
(:func:`.node.register_backend`) and :meth:`SDF.evaluate` dispatches by name.
This package wires the two point evaluators in (last, below), so that
``shape(points)`` works wherever the graph is imported.
"""

from .csg import complement, difference, intersection, union
from .mesh import MeshSDF, as_shape, from_mesh, load_mesh
from .modifiers import displace, round_, shell, warp
from .node import SDF, ArgumentTypeError, Field, Node
from .noise import Noise, noise
from .primitives import (
    box,
    capped_cylinder,
    capsule,
    cone,
    cylinder,
    ellipsoid,
    everything,
    plane,
    rounded_box,
    sphere,
    torus,
)
from .transforms import bend, orient, repeat, rotate, rotation_matrix, scale, translate, twist

__all__ = [
    "ArgumentTypeError",
    "SDF",
    "Field",
    "MeshSDF",
    "Node",
    "Noise",
    "as_shape",
    "bend",
    "box",
    "capped_cylinder",
    "capsule",
    "cone",
    "cylinder",
    "complement",
    "difference",
    "everything",
    "displace",
    "ellipsoid",
    "from_mesh",
    "intersection",
    "load_mesh",
    "noise",
    "orient",
    "plane",
    "repeat",
    "rotate",
    "rotation_matrix",
    "round_",
    "rounded_box",
    "scale",
    "shell",
    "sphere",
    "torus",
    "translate",
    "twist",
    "union",
    "warp",
]

# the evaluators register themselves with the graph
from ..backends import numpy_backend as _numpy_backend  # noqa: E402,F401
from ..backends import taichi_backend as _taichi_backend  # noqa: E402,F401
