"""Pattern files: Python pattern scripts and a safe JSON format.

* ``load_pattern("patterns/rock.py", cells=40)`` runs a pattern script: a
  Python file defining ``pattern(**params) -> Pattern``.  Scripts are
  programs: run only your own.
* ``save_pattern(p, "x.json")`` / ``load_pattern("x.json")``: a file someone
  sends you is data.  The JSON holds the node graph (type, numbers, static
  integers, children) and loading it executes no code: every node type is
  looked up in a fixed table, every number checked, every child checked for
  its kind, and a bad file raises ValueError saying what is wrong.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write
from ..sdf import csg, modifiers, primitives, transforms
from ..sdf.node import SDF, ArgumentTypeError, Field, Node
from ..sdf.noise import MAX_SEED, Noise
from . import base, kinds
from .base import Pattern
from .cutout import Cutout
from .voronoi import Voronoi

FORMAT = "sdf_fracture.pattern"
VERSION = 1

# type name -> (class, child kinds, number of params or a check, static rule)
_S, _P, _N = "sdf", "pattern", "noise"


def _count(n: int) -> Callable[[int], bool]:
    return lambda k: k == n


def _multiple(m: int, least: int = 1) -> Callable[[int], bool]:
    return lambda k: k >= least * m and k % m == 0


_TYPES: dict[str, tuple[type[Node], Any, Callable[[int], bool], int]] = {
    "Sphere": (primitives.Sphere, (), _count(4), 0),
    "Box": (primitives.Box, (), _count(7), 0),
    "Orient": (primitives.Orient, (_S,), _count(0), 1),
    "Cylinder": (primitives.Cylinder, (), _count(1), 0),
    "CappedCylinder": (primitives.CappedCylinder, (), _count(2), 0),
    "Capsule": (primitives.Capsule, (), _count(7), 0),
    "Torus": (primitives.Torus, (), _count(2), 0),
    "Plane": (primitives.Plane, (), _count(4), 0),
    "Ellipsoid": (primitives.Ellipsoid, (), _count(3), 0),
    "Cone": (primitives.Cone, (), _count(3), 0),
    "Everything": (primitives.Everything, (), _count(0), 0),
    "Union": (csg.Union, "sdf+", lambda k: k <= 1, 0),
    "Intersection": (csg.Intersection, "sdf+", lambda k: k <= 1, 0),
    "Difference": (csg.Difference, "sdf+", lambda k: k <= 1, 0),
    "Complement": (csg.Complement, (_S,), _count(0), 0),
    "Translate": (transforms.Translate, (_S,), _count(3), 0),
    "Rotate": (transforms.Rotate, (_S,), _count(9), 0),
    "Scale": (transforms.Scale, (_S,), _count(3), 0),
    "Twist": (transforms.Twist, (_S,), _count(3), 0),
    "Bend": (transforms.Bend, (_S,), _count(3), 0),
    "Repeat": (transforms.Repeat, (_S,), _count(9), 1),
    "Round": (modifiers.Round, (_S,), _count(1), 0),
    "Shell": (modifiers.Shell, (_S,), _count(1), 0),
    "Displace": (modifiers.Displace, (_S, _N), _count(1), 0),
    "Warp": (modifiers.Warp, (_S, _N), _count(1), 0),
    "Noise": (Noise, (), _count(4), 1),
    "IntervalBox": (kinds.IntervalBox, (), _count(6), 0),
    "Sector": (kinds.Sector, (), _count(4), 0),
    "Voronoi": (Voronoi, (), _multiple(3), 0),
    "BoxCells": (kinds.BoxCells, (), _multiple(6), 0),
    "Sectors": (kinds.Sectors, (), _multiple(4), 0),
    "Cutout": (Cutout, (), _multiple(7), 0),
    "Placed": (base.Placed, (_P,), _count(13), 0),
    "Warped": (base.Warped, (_P, _N), _count(2), 0),
    "Within": (base.Within, (_P, _S), _count(2), 0),
    "Refined": (base.Refined, (_P, _P), lambda k: k >= 1, 0),
}
_NAMES = {cls: name for name, (cls, *_rest) in _TYPES.items()}


def _kind(node: Node) -> str:
    if isinstance(node, Pattern):
        return _P
    if isinstance(node, Field):
        return _N
    return _S


def to_json(root: Node) -> dict:
    """The node graph of ``root`` as JSON-ready data (children before parents)."""
    order: list[Node] = []
    index: dict[int, int] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:  # iterative post-order
        node, done = stack.pop()
        if id(node) in index:
            continue
        if done:
            index[id(node)] = len(order)
            order.append(node)
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in reversed(node.children) if id(c) not in index)
    nodes = []
    for n in order:
        name = _NAMES.get(type(n))
        if name is None:
            raise ValueError(f"{type(n).__name__} cannot be saved")
        nodes.append(
            {
                "type": name,
                "params": list(n.params),
                "static": list(n.static),
                "children": [index[id(c)] for c in n.children],
            }
        )
    return {"format": FORMAT, "version": VERSION, "nodes": nodes, "root": index[id(root)]}


def _check_semantics(name: str, params: list[float], static: list[int], kids: list[Node]) -> None:
    """Value checks that the public constructors make, for nodes read from files."""
    p = np.array(params)
    positive = {
        "Sphere": [3],
        "Box": [3, 4, 5],
        "Cylinder": [0],
        "CappedCylinder": [0, 1],
        "Capsule": [6],
        "Torus": [0, 1],
        "Ellipsoid": [0, 1, 2],
        "Cone": [0, 2],
        "Scale": [0, 1, 2],
        "Shell": [0],
        "Twist": [1, 2],
        "Bend": [1, 2],
        "Repeat": [0, 1, 2],
        "Noise": [0, 1],
        "Placed": [12],
        "Warped": [1],
        "Within": [0],
    }.get(name, [])
    for i in positive:
        if not p[i] > 0:
            raise ValueError(f"{name}: parameter {i} must be > 0, got {p[i]}")
    if name in ("Rotate", "Placed"):
        m = p[:9].reshape(3, 3) if name == "Rotate" else p[3:12].reshape(3, 3)
        if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
            raise ValueError(f"{name}: the matrix is not a proper rotation")
    if name == "Plane" and abs(np.linalg.norm(p[:3]) - 1) > 1e-6:
        raise ValueError("Plane: the normal is not a unit vector")
    if name == "Box" and (p[6] < 0 or p[6] > p[3:6].min()):
        raise ValueError("Box: the corner radius must be in [0, smallest half-size]")
    if name == "Orient" and static not in ([0], [1]):
        raise ValueError(f"Orient: axis must be 0 or 1, got {static}")
    if name == "Noise" and (not 1 <= static[0] <= 12 or p[3] != int(p[3]) or not 0 <= p[3] < MAX_SEED or p[2] < 1):
        raise ValueError("Noise: octaves must be 1..12, seed an integer in [0, 2^23), lacunarity >= 1")
    if name == "Repeat" and not 0 <= static[0] <= 7:
        raise ValueError("Repeat: the axis mask must be 0..7")
    if name in ("Union", "Intersection", "Difference") and len(kids) < 2:
        raise ValueError(f"{name}: needs at least two children")
    if name in ("Union", "Intersection", "Difference") and len(p) == 1 and not p[0] > 0:
        raise ValueError(f"{name}: the blend radius k must be > 0")
    if name == "BoxCells":
        kinds.check_box_tiling(p.reshape(-1, 6), "BoxCells")
    if name == "Sectors":
        kinds.check_sector_tiling(p.reshape(-1, 4))
    if name == "Cutout":
        rows = p.reshape(-1, 7)
        lab = rows[:, 6]
        if np.any(lab != np.round(lab)) or np.any(lab < 0) or lab.max() >= 1 << 24:
            raise ValueError("Cutout: labels must be integers in [0, 2^24)")
        if set(np.unique(lab).astype(np.int64)) != set(range(int(lab.max()) + 1)):
            raise ValueError("Cutout: labels must be the integers 0..k-1, each used")
        kinds.check_box_tiling(rows, "Cutout")
    if name == "IntervalBox" and np.any(p[:3] >= p[3:]):
        raise ValueError("IntervalBox: needs lo < hi")
    if name == "Sector" and not (0 <= p[0] < p[1] and 0 < p[3] <= 2 * math.pi + 1e-9):
        raise ValueError("Sector: needs 0 <= r_in < r_out and 0 < span <= 2 pi")
    if name == "Cone" and p[1] < 0:
        raise ValueError("Cone: the top radius must be >= 0")
    if name == "Voronoi":
        seeds = p.reshape(-1, 3)
        if len(np.unique(seeds, axis=0)) != len(seeds):
            raise ValueError("Voronoi: duplicate seeds")
    if name == "Within" and (p[1] != kids[0].n_cells or p[0] > 1.0 / kids[1].lipschitz + 1e-12):
        raise ValueError("Within: params must be (1 / L(region), cells of the inner pattern)")
    if name == "Warped" and (p[0] < 0 or p[1] < 1.0 + p[0] * math.sqrt(3.0) * kids[1].lipschitz - 1e-9):
        raise ValueError("Warped: the warp Lipschitz constant is below 1 + a sqrt(3) L(noise)")
    if name == "Refined":
        n_parent = kids[0].n_cells
        if any(v != int(v) or not 0 <= v < n_parent for v in params) or len(set(params)) != len(params):
            raise ValueError(f"Refined: cells must be distinct integers in [0, {n_parent})")


def from_json(data: Any) -> Node:
    """Rebuild a graph from :func:`to_json` data, validating everything."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"not an sdf_fracture pattern file (format must be {FORMAT!r})")
    if data.get("version") != VERSION:
        raise ValueError(f"unsupported pattern file version {data.get('version')!r} (this is version {VERSION})")
    nodes = data.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        raise ValueError("'nodes' must be a non-empty list")
    built: list[Node] = []
    for i, entry in enumerate(nodes):
        where = f"node {i}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where}: must be an object")
        name = entry.get("type")
        if name not in _TYPES:
            raise ValueError(f"{where}: unknown node type {name!r}")
        cls, child_kinds, n_params_ok, n_static = _TYPES[name]
        params, static, children = entry.get("params", []), entry.get("static", []), entry.get("children", [])
        if not isinstance(params, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in params
        ):
            raise ValueError(f"{where} ({name}): params must be a list of numbers")
        try:
            params = [float(v) for v in params]
        except OverflowError:
            raise ValueError(f"{where} ({name}): params must be finite") from None
        if not all(math.isfinite(v) for v in params):
            raise ValueError(f"{where} ({name}): params must be finite")
        if not n_params_ok(len(params)):
            raise ValueError(f"{where} ({name}): wrong number of params ({len(params)})")
        if (
            not isinstance(static, list)
            or len(static) != n_static
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in static)
        ):
            raise ValueError(f"{where} ({name}): static must be a list of {n_static} integers")
        if not isinstance(children, list) or not all(isinstance(c, int) and 0 <= c < i for c in children):
            raise ValueError(f"{where} ({name}): children must be indices of earlier nodes")
        kids = [built[c] for c in children]
        expected = [_S] * len(kids) if child_kinds == "sdf+" else list(child_kinds)
        if [_kind(k) for k in kids] != expected or (child_kinds == "sdf+" and not kids):
            raise ValueError(f"{where} ({name}): children must be {child_kinds}, got {[_kind(k) for k in kids]}")
        _check_semantics(name, params, static, kids)
        node = cls(kids, params, static)
        _check_derived(name, node)
        if isinstance(node, SDF):
            node.bounds  # noqa: B018 - computes metadata, which validates the rest
        built.append(node)
    root = data.get("root")
    if not isinstance(root, int) or not 0 <= root < len(built):
        raise ValueError("'root' must be the index of a node")
    if _program_size(built[root]) > MAX_INSTRUCTIONS:
        raise ValueError(f"the pattern would lower to more than {MAX_INSTRUCTIONS} instructions")
    return built[root]


MAX_INSTRUCTIONS = 200_000
"""Largest program a loaded file may lower to (repeat nests multiply size by 8)."""


def _program_size(root: Node) -> int:
    """An upper bound on the instructions ``root`` lowers to, without lowering."""
    size: dict[int, int] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in size:
            continue
        if not done:
            stack.append((node, True))
            stack.extend((c, False) for c in node.children if id(c) not in size)
            continue
        copies = 1 << bin(node.static[0]).count("1") if isinstance(node, transforms.Repeat) else 1
        total = 4 + sum(copies * size[id(c)] for c in node.children) + copies
        size[id(node)] = min(total, 1 << 60)
    return size[id(root)]


def _check_derived(name: str, node: Node) -> None:
    """Numbers a constructor derives (twist radius and Jacobian bound, repeat
    fit, noise sums) must be what the constructor would compute."""
    if name in ("Twist", "Bend"):
        make = transforms.twist if name == "Twist" else transforms.bend
        ref = make(node.children[0], node.params[0])
        if not np.allclose(ref.params, node.params, rtol=1e-12, atol=0):
            raise ValueError(f"{name}: radius and Lipschitz factor must be {list(ref.params[1:])}")
    if name == "Repeat":
        period = np.array(node.params[:3])
        lo, hi = np.array(node.params[3:6]), np.array(node.params[6:9])
        if np.any(lo != -hi) or np.any(hi < 0) or np.any(hi != np.round(hi)):
            raise ValueError("Repeat: cell ranges must be -n..n with integer n >= 0")
        count = None if np.all(hi >= transforms._INFINITE) else hi
        ref = transforms.repeat(node.children[0], period, count)
        if ref is not node:
            raise ValueError("Repeat: the child must fit in one cell and the axis mask match the counts")
    if name == "Noise":
        try:
            finite = math.isfinite(node.lipschitz)
        except OverflowError:
            finite = False
        if not finite:
            raise ValueError("Noise: the octave frequencies overflow")


def save_pattern(pattern: Pattern, path: str | os.PathLike) -> Path:
    """Write ``pattern`` to a JSON file atomically (no half-written file on failure)."""
    if not isinstance(pattern, Pattern):
        raise ArgumentTypeError(f"save_pattern: expected a pattern, got {type(pattern).__name__}")
    return atomic_write(path, json.dumps(to_json(pattern)).encode())


def load_pattern(path: str | os.PathLike, **params: Any) -> Pattern:
    """Load a pattern: ``.json`` files as data (no code runs; ``params`` must
    be empty), ``.py`` pattern scripts by calling their ``pattern(**params)``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"pattern file {str(path)!r} does not exist")
    if path.suffix == ".json":
        if params:
            raise ValueError(f"JSON patterns take no parameters, got {sorted(params)}")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path.name}: malformed JSON ({exc})") from None
        except RecursionError:
            raise ValueError(f"{path.name}: malformed JSON (nested too deeply)") from None
        node = from_json(data)
        if not isinstance(node, Pattern):
            raise ValueError(f"{path.name}: the root node is not a pattern")
        return node
    if path.suffix == ".py":
        spec = importlib.util.spec_from_file_location(f"sdf_fracture_pattern_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        make = getattr(module, "pattern", None)
        if not callable(make):
            raise ValueError(f"{path.name}: a pattern script must define pattern(**params)")
        import inspect

        accepted = inspect.signature(make).parameters
        unknown = [k for k in params if k not in accepted]
        if unknown and not any(p.kind == p.VAR_KEYWORD for p in accepted.values()):
            raise ValueError(f"{path.name}: unknown parameter(s) {unknown}; accepted: {list(accepted)}")
        result = make(**params)
        if not isinstance(result, Pattern):
            raise ArgumentTypeError(f"{path.name}: pattern() returned {type(result).__name__}, not a pattern")
        return result
    raise ValueError(f"unknown pattern file type {path.suffix!r}: expected .json or .py")
