"""Immutable SDF graph nodes.

Conventions: SDF < 0 inside, > 0 outside; metres; right-handed, z up.

Every node knows

* ``exact``: whether its value is the true signed Euclidean distance,
* ``lipschitz``: a constant L with ``|f(a) - f(b)| <= L |a - b|``; since the
  node is zero on its surface, ``|f(p)| / L`` never exceeds the distance to it
  and sphere tracing may step by ``f / L``,
* ``bounds``: a conservative axis-aligned box ``(lo, hi)`` containing every
  point with ``f < 0`` (``±inf`` where unbounded),
* ``growth``: a constant m > 0 with ``f(p) >= m * dist(p, bounds)`` outside
  the box; it turns sub-level sets ``f < t`` into boxes (round, displace,
  smooth blends need them).

Nodes are hash-consed: building the same structure twice returns the same
object, so identical subgraphs are shared and lowered once.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:
    from .program import Builder, Program

Vec3 = Sequence[float] | np.ndarray

_INTERN: weakref.WeakValueDictionary[tuple, Node] = weakref.WeakValueDictionary()

AXES = {"x": 0, "y": 1, "z": 2}


# ---------------------------------------------------------------------------
# Validation helpers: every public constructor checks its numbers here so bad
# input raises a ValueError that names the parameter.
# ---------------------------------------------------------------------------
class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type (an SDF expected, a number given, ...).
    A TypeError, and a ValueError too: callers that catch every bad argument
    with ``except ValueError`` (wrong values raise ValueError) catch it."""


def check_scalar(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    """Return ``value`` as a finite float or raise ValueError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {v}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


def check_vec3(name: str, value: Any, *, positive: bool = False) -> np.ndarray:
    """Return ``value`` as a finite float64 3-vector (a scalar is broadcast)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3-vector of numbers, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"{name} must be a scalar or a 3-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 in every component, got {arr.tolist()}")
    return arr


def unit_vector(name: str, value: Any) -> np.ndarray:
    """``value`` (a finite, non-zero 3-vector) scaled to unit length; scaled
    by its largest component first so huge inputs do not overflow."""
    v = check_vec3(name, value)
    big = float(np.max(np.abs(v)))
    if big == 0:
        raise ValueError(f"{name} must be non-zero")
    v = v / big
    return v / np.linalg.norm(v)


def check_seed(seed: Any, name: str = "seed") -> int:
    """A random seed: a non-negative integer."""
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and int(seed) >= 0:
        return int(seed)
    raise ValueError(f"{name} must be a non-negative integer, got {seed!r}")


def check_axis(axis: Any) -> int:
    """Axis name ``"x"|"y"|"z"`` (or 0, 1, 2) -> index."""
    if isinstance(axis, str) and axis.lower() in AXES:
        return AXES[axis.lower()]
    if isinstance(axis, (int, np.integer)) and not isinstance(axis, bool) and 0 <= int(axis) <= 2:
        return int(axis)
    raise ValueError(f"unknown axis {axis!r}: expected 'x', 'y' or 'z'")


def check_points(points: Any) -> np.ndarray:
    """Points as an (N, 3) float64 array; a single (3,) point becomes (1, 3)."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("points must be an (N, 3) array of numbers") from None
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("points contain NaN or inf")
    return arr


# ---------------------------------------------------------------------------
# Boxes
# ---------------------------------------------------------------------------
INF3 = np.full(3, np.inf)


def box_union(boxes: Iterable[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    boxes = list(boxes)
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    return lo, hi


def box_intersection(boxes: Iterable[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Per axis, the overlap of the intervals, or the gap between them when
    they are disjoint.  The gap box keeps the growth property of max() (each
    point's separation from it is at most the largest separation from a
    child), so sub-level boxes of an empty intersection stay valid."""
    boxes = list(boxes)
    top_lo = np.max([b[0] for b in boxes], axis=0)
    low_hi = np.min([b[1] for b in boxes], axis=0)
    return np.minimum(top_lo, low_hi), np.maximum(top_lo, low_hi)


def box_expand(box: tuple[np.ndarray, np.ndarray], d: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = box
    return lo - d, hi + d


# ---------------------------------------------------------------------------
# Evaluators register themselves here (``backends/``); the graph only
# dispatches, so it imports none of them.
# ---------------------------------------------------------------------------
_BACKENDS: dict[str, dict[str, Callable[..., np.ndarray]]] = {}


def register_backend(
    name: str,
    points: Callable[..., np.ndarray],
    grid: Callable[..., np.ndarray] | None = None,
) -> None:
    """Make ``name`` a value of ``backend=`` in :meth:`SDF.evaluate` and
    :meth:`SDF.evaluate_grid`.

    ``points(node, pts, dtype)`` gets validated (N, 3) float64 points (m)
    and ``dtype`` (``"f32"`` or ``"f64"``, a hint the backend may ignore) and
    returns the N values (a pattern's: (N, 2), cell id and wall distance);
    ``evaluate`` widens them to float64.  ``grid(node, lo, hi, shape, dtype,
    out)`` returns the values on the grid as the backend computes them (not
    widened); without it, grids are evaluated as points.  A name registered
    twice raises ValueError."""
    if name in _BACKENDS:
        raise ValueError(f"backend {name!r} is registered already")
    _BACKENDS[name] = {"points": points, **({"grid": grid} if grid is not None else {})}


def _backend(name: str) -> dict[str, Callable[..., np.ndarray]]:
    hit = _BACKENDS.get(name)
    if hit is None:
        raise ValueError(f"unknown backend {name!r}: expected one of {sorted(_BACKENDS)}")
    return hit


# ---------------------------------------------------------------------------
# Nodes
# ---------------------------------------------------------------------------
class Node:
    """Base of SDF nodes and scalar fields (noise).  Immutable and interned.

    Subclasses implement ``exit`` (a leaf may name the instruction it
    ``emits`` instead) and, where they transform their children's input,
    ``enter`` (lowering, see :func:`sdf_fracture.sdf.program.lower`); SDF
    nodes also ``_metadata``, fields ``lipschitz`` and ``amplitude``.
    """

    __slots__ = ("children", "params", "static", "_key", "__weakref__", "_meta", "_program")

    children: tuple[Node, ...]
    params: tuple[float, ...]
    static: tuple[Any, ...]

    def __new__(cls, children: Sequence[Node] = (), params: Sequence[float] = (), static: Sequence[Any] = ()):
        children = tuple(children)
        params = tuple(float(v) for v in params)
        static = tuple(static)
        key = (cls, static, params, tuple(id(c) for c in children))
        hit = _INTERN.get(key)
        if hit is not None:
            return hit
        self = object.__new__(cls)
        self.children = children
        self.params = params
        self.static = static
        self._key = key
        self._meta = None
        self._program = None
        _INTERN[key] = self
        return self

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # construction happens in __new__
        pass

    def __reduce__(self):
        return (_rebuild, (type(self), self.children, self.params, self.static))

    # Lowering ---------------------------------------------------------------
    def enter(self, b: Builder, p: int) -> list[tuple[Node, int]]:
        """The children to lower and the point value each reads (default: all
        of them at this node's point ``p``)."""
        return [(c, p) for c in self.children]

    emits: ClassVar[str | None] = None
    """The instruction a leaf emits: the default :meth:`exit` is
    ``b.emit(emits, [p], self.params)`` (the point, then every parameter, no
    static argument)."""

    def exit(self, b: Builder, p: int, values: list[int]) -> int:
        """Emit this node's instruction(s) given its point ``p`` and its
        children's ``values``; returns the value id of its result."""
        if self.emits is None:
            raise TypeError(f"{type(self).__name__} must implement exit() or name the instruction it emits")
        return b.emit(self.emits, [p], self.params)

    def program(self) -> Program:
        """The lowered program (cached on the node)."""
        if self._program is None:
            from .program import lower

            self._program = lower(self)
        return self._program

    def node_count(self) -> int:
        """Number of distinct nodes in the graph (shared subgraphs counted once)."""
        seen: set[int] = set()
        stack: list[Node] = [self]
        while stack:
            n = stack.pop()
            if id(n) in seen:
                continue
            seen.add(id(n))
            stack.extend(n.children)
        return len(seen)


def _rebuild(cls, children, params, static):
    return cls(children, params, static)


class Field(Node):
    """A scalar field that is not a distance (e.g. noise).

    ``lipschitz`` bounds its gradient; ``amplitude`` bounds ``|value|``.
    """

    __slots__ = ()

    @property
    def lipschitz(self) -> float:
        raise TypeError(f"{type(self).__name__} must implement lipschitz")

    @property
    def amplitude(self) -> float:
        raise TypeError(f"{type(self).__name__} must implement amplitude")

    def __call__(self, points: Any) -> np.ndarray:
        return _backend("numpy")["points"](self, check_points(points), "f64")


class SDF(Node):
    """A signed distance function (or a Lipschitz bound of one).

    Build shapes with the constructors in :mod:`sdf_fracture` and combine them:
    ``a | b`` (union), ``a & b`` (intersection), ``a - b`` (difference), and the
    chained transforms and modifiers below.  Call ``shape(points)`` for float64
    numpy values, ``shape.evaluate(points, backend="taichi")`` for a kernel.
    """

    __slots__ = ()

    # Metadata ------------------------------------------------------------------
    def _metadata(self) -> tuple[bool, float, tuple[np.ndarray, np.ndarray], float]:
        """(exact, lipschitz, bounds, growth) from the children's metadata."""
        raise TypeError(f"{type(self).__name__} must implement _metadata()")

    def _meta_cached(self):
        if self._meta is None:
            # children first, iteratively, so deep graphs never recurse deeply
            order: list[SDF] = []
            stack: list[Node] = [self]
            seen: set[int] = set()
            while stack:
                n = stack.pop()
                if id(n) in seen or not isinstance(n, SDF) or n._meta is not None:
                    continue
                seen.add(id(n))
                order.append(n)
                stack.extend(n.children)
            for n in reversed(order):
                if n._meta is None:
                    exact, lip, box, growth = n._metadata()
                    n._meta = (
                        bool(exact),
                        float(lip),
                        (np.asarray(box[0], float), np.asarray(box[1], float)),
                        float(growth),
                    )
        return self._meta

    @property
    def exact(self) -> bool:
        """True when the value is the exact signed Euclidean distance everywhere."""
        return self._meta_cached()[0]

    @property
    def lipschitz(self) -> float:
        """Lipschitz constant L: ``|f(a) - f(b)| <= L |a - b|``."""
        return self._meta_cached()[1]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Conservative AABB ``(lo, hi)`` of the region ``f < 0`` (metres)."""
        lo, hi = self._meta_cached()[2]
        return lo.copy(), hi.copy()

    @property
    def growth(self) -> float:
        """m with ``f(p) >= m * dist(p, bounds)`` for p outside ``bounds``."""
        return self._meta_cached()[3]

    def sublevel_bounds(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """AABB containing every point with ``f < t`` for ``t >= 0``."""
        return box_expand(self._meta_cached()[2], max(float(t), 0.0) / self.growth)

    @property
    def bounded(self) -> bool:
        lo, hi = self.bounds
        return bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)))

    # Evaluation ----------------------------------------------------------------
    def __call__(self, points: Any) -> np.ndarray:
        """Signed distance at ``points`` (N, 3) with numpy float64 -> (N,)."""
        return _backend("numpy")["points"](self, check_points(points), "f64")

    def evaluate(self, points: Any, backend: str = "numpy", dtype: str = "f32") -> np.ndarray:
        """Evaluate at ``points`` (N, 3).

        Parameters
        ----------
        backend:
            ``"numpy"`` (float64 reference) or ``"taichi"`` (a kernel on the
            arch chosen by :func:`sdf_fracture.init`).
        dtype:
            ``"f32"`` or ``"f64"`` for the Taichi backend.
        """
        fn = _backend(backend)["points"]
        return np.asarray(fn(self, check_points(points), dtype), np.float64)

    def evaluate_grid(
        self,
        lo: Vec3,
        hi: Vec3,
        shape: int | Sequence[int],
        backend: str = "numpy",
        dtype: str = "f32",
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Evaluate on the regular grid of ``shape`` samples spanning [lo, hi]
        (both ends included) -> array of ``shape``; index [i, j, k] is the point
        ``lo + (i, j, k) * (hi - lo) / (shape - 1)``.  ``backend`` as for
        :meth:`evaluate` (the same default: numpy, float64; ``"taichi"`` for
        the compiled kernel, which pays its compile on the first call of a
        structure).  ``out`` is an array of ``shape`` to write into instead
        of allocating one (Taichi: C-contiguous, of ``dtype``)."""
        lo = check_vec3("lo", lo)
        hi = check_vec3("hi", hi)
        raw = np.broadcast_to(np.asarray(shape), (3,))
        if not np.issubdtype(raw.dtype, np.integer):
            raise ValueError(f"grid shape must be integers, got {np.asarray(shape).tolist()}")
        shp = raw.astype(np.int64)
        if np.any(shp < 1):
            raise ValueError(f"grid shape must be >= 1 in every axis, got {shp.tolist()}")
        if np.any(hi < lo):
            raise ValueError(f"grid hi must be >= lo, got lo={lo.tolist()} hi={hi.tolist()}")
        impl = _backend(backend)
        dims = tuple(int(s) for s in shp)
        if "grid" in impl:
            return impl["grid"](self, lo, hi, dims, dtype, out)
        axes = [np.linspace(lo[a], hi[a], dims[a]) for a in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        values = impl["points"](self, pts, dtype).reshape(dims)
        if out is None:
            return values
        if not isinstance(out, np.ndarray) or out.shape != dims:
            raise ValueError(f"out must be an array of shape {dims}, got {getattr(out, 'shape', type(out).__name__)}")
        out[...] = values
        return out

    # The CSG operators (``|``, ``&``, ``-``, :meth:`union`, ...), transforms
    # (:meth:`translate`, :meth:`rotate`, ...) and modifiers (:meth:`round`,
    # :meth:`shell`, ...) are attached by the modules that define them
    # (``csg.py``, ``transforms.py``, ``modifiers.py``) with :func:`sdf_methods`.

    def __repr__(self) -> str:
        return f"<{type(self).__name__} nodes={self.node_count()} L={self.lipschitz:.3g} exact={self.exact}>"


_ATTACHED: set[str] = set()


def sdf_methods(**methods: Callable[..., Any]) -> None:
    """Attach operation functions to :class:`SDF` as methods: after
    ``sdf_methods(translate=translate)``, ``shape.translate(offset)`` calls
    ``translate(shape, offset)``.  Each operation module attaches its own;
    a name the class defines itself raises ValueError."""
    for name, fn in methods.items():
        if name in vars(SDF) and name not in _ATTACHED:
            raise ValueError(f"sdf_methods: SDF.{name} is defined by the class itself")

        def method(self: SDF, *args: Any, _fn: Callable[..., Any] = fn, **kwargs: Any) -> Any:
            return _fn(self, *args, **kwargs)

        target = f"sdf_fracture.{fn.__name__}"
        method.__name__, method.__qualname__ = name, f"SDF.{name}"
        method.__doc__ = f"Method form of :func:`{target}` (the shape is its first argument).\n\n{fn.__doc__ or ''}"
        method.__wrapped__ = fn  # inspect.signature and help show the function's parameters
        setattr(SDF, name, method)
        _ATTACHED.add(name)
