"""Constructive solid geometry: union, intersection, difference, hard or smooth.

n-ary nodes stay flat (``a | b | c`` is one node with three children) and
lower to a chain of binary instructions.  Smooth blends use the quadratic
polynomial smooth minimum (Quilez): ``smin(a, b, k) = min(a, b) - h^2 k / 4``
with ``h = max(k - |a - b|, 0) / k``; it never exceeds ``min(a, b)``, is at most
``k / 4`` below it, and its Lipschitz constant is at most ``max(La, Lb)``.

min() unions are exact outside and only bounds inside, so CSG nodes report
``exact = False``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._taichi import ti
from .node import SDF, ArgumentTypeError, box_expand, box_intersection, box_union, check_scalar, sdf_methods
from .program import SCALAR, Builder, instruction


def _np_min(a, b):
    return np.minimum(a, b)


def _np_max(a, b):
    return np.maximum(a, b)


def _np_sub(a, b):
    return np.maximum(a, -b)


def _np_smin(a, b, k):
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _np_smax(a, b, k):
    return -_np_smin(-a, -b, k)


def _np_ssub(a, b, k):
    return -_np_smin(-a, b, k)


@ti.func
def ti_min(a, b):
    return ti.min(a, b)


@ti.func
def ti_max(a, b):
    return ti.max(a, b)


@ti.func
def ti_sub(a, b):
    return ti.max(a, -b)


@ti.func
def ti_smin(a, b, k):
    h = ti.max(k - ti.abs(a - b), 0.0) / k
    return ti.min(a, b) - h * h * k * 0.25


@ti.func
def ti_smax(a, b, k):
    return -ti_smin(-a, -b, k)


@ti.func
def ti_ssub(a, b, k):
    return -ti_smin(-a, b, k)


def _np_neg(d):
    return -d


@ti.func
def ti_neg(d):
    return -d


instruction("neg", args=[SCALAR], numpy=_np_neg, taichi=ti_neg, glsl="fNegate")
instruction("min", args=[SCALAR, SCALAR], numpy=_np_min, taichi=ti_min, glsl="fOpUnion")
instruction("max", args=[SCALAR, SCALAR], numpy=_np_max, taichi=ti_max, glsl="fOpIntersection")
instruction("sub", args=[SCALAR, SCALAR], numpy=_np_sub, taichi=ti_sub, glsl="fOpDifference")
instruction("smin", args=[SCALAR, SCALAR], params=[1], numpy=_np_smin, taichi=ti_smin, glsl="fOpUnionSmooth")
instruction("smax", args=[SCALAR, SCALAR], params=[1], numpy=_np_smax, taichi=ti_smax, glsl="fOpIntersectionSmooth")
instruction("ssub", args=[SCALAR, SCALAR], params=[1], numpy=_np_ssub, taichi=ti_ssub, glsl="fOpDifferenceSmooth")


def _fold(b: Builder, name: str, values: list[int], params: tuple[float, ...]) -> int:
    acc = values[0]
    for v in values[1:]:
        acc = b.emit(name, [acc, v], params)
    return acc


class Union(SDF):
    """min over children (params: () hard, (k,) smooth)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return _fold(b, "smin" if self.params else "min", values, self.params)

    def _metadata(self):
        kids = self.children
        lip = max(c.lipschitz for c in kids)
        growth = min(c.growth for c in kids)
        box = box_union(c.bounds for c in kids)
        if self.params:  # each fold step lowers the value by at most k/4
            box = box_expand(box, (len(kids) - 1) * self.params[0] * 0.25 / growth)
        return False, lip, box, growth


class Intersection(SDF):
    """max over children (params: () hard, (k,) smooth)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return _fold(b, "smax" if self.params else "max", values, self.params)

    def _metadata(self):
        kids = self.children
        lip = max(c.lipschitz for c in kids)
        # dist(p, A1 & ... & An)^2 <= sum over axes of the largest separation,
        # which at most min(n, 3) children supply: max_i d_i >= dist / sqrt(.)
        growth = min(c.growth for c in kids) / math.sqrt(min(len(kids), 3))
        return False, lip, box_intersection(c.bounds for c in kids), growth


class Difference(SDF):
    """First child minus the others: max(a, -b, -c, ...)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return _fold(b, "ssub" if self.params else "sub", values, self.params)

    def _metadata(self):
        a = self.children[0]
        lip = max(c.lipschitz for c in self.children)
        return False, lip, a.bounds, a.growth


def _shapes(name: str, shapes: tuple[Any, ...]) -> list[SDF]:
    if len(shapes) == 1 and isinstance(shapes[0], (list, tuple)):
        shapes = tuple(shapes[0])
    if not shapes:
        raise ValueError(f"{name} needs at least one shape")
    for i, s in enumerate(shapes):
        if not isinstance(s, SDF):
            raise ArgumentTypeError(f"{name}: argument {i + 1} is {type(s).__name__}, expected an SDF shape")
    return list(shapes)


def _k(k: float) -> tuple[float, ...]:
    kv = check_scalar("k", k, nonneg=True)
    return (kv,) if kv > 0 else ()


def _dedup(shapes: list[SDF]) -> list[SDF]:
    seen: set[int] = set()
    out = []
    for s in shapes:
        if id(s) not in seen:
            seen.add(id(s))
            out.append(s)
    return out


def union(*shapes: SDF, k: float = 0.0) -> SDF:
    """Union of ``shapes``; ``k > 0`` (metres) blends them smoothly over a band
    of width about k.  Hard unions of unions stay one flat node."""
    kids = _shapes("union", shapes)
    params = _k(k)
    if not params:
        flat: list[SDF] = []
        for s in kids:
            flat.extend(s.children if isinstance(s, Union) and not s.params else [s])
        kids = _dedup(flat)
    if len(kids) == 1:
        return kids[0]
    return Union(kids, params)


def intersection(*shapes: SDF, k: float = 0.0) -> SDF:
    """Intersection of ``shapes``; ``k > 0`` blends smoothly."""
    kids = _shapes("intersection", shapes)
    params = _k(k)
    if not params:
        flat: list[SDF] = []
        for s in kids:
            flat.extend(s.children if isinstance(s, Intersection) and not s.params else [s])
        kids = _dedup(flat)
    if len(kids) == 1:
        return kids[0]
    return Intersection(kids, params)


def difference(a: SDF, *others: SDF, k: float = 0.0) -> SDF:
    """``a`` minus every shape in ``others``; ``k > 0`` blends smoothly."""
    kids = _shapes("difference", (a, *others))
    params = _k(k)
    if len(kids) == 1:
        return kids[0]
    if not params:
        head = kids[0]
        rest = kids[1:]
        if isinstance(head, Difference) and not head.params:  # (a - b) - c == a - b - c
            rest = list(head.children[1:]) + rest
            head = head.children[0]
        kids = [head, *_dedup(rest)]
    return Difference(kids, params)


class Complement(SDF):
    """-child: everything outside the child."""

    __slots__ = ()

    def exit(self, b, p, values):
        return b.emit("neg", values)

    def _metadata(self):
        c = self.children[0]
        return c.exact, c.lipschitz, (np.full(3, -np.inf), np.full(3, np.inf)), 1.0


def complement(shape: SDF) -> SDF:
    """Everything outside ``shape`` (the SDF negated).  Exact when ``shape`` is."""
    (s,) = _shapes("complement", (shape,))
    return s.children[0] if isinstance(s, Complement) else Complement((s,))


def _not_a_shape(shape: SDF, other: Any) -> SDF:
    """``other | shape`` (or ``&``, ``-``) with ``other`` no SDF."""
    raise ArgumentTypeError(f"CSG needs an SDF shape on both sides, got {type(other).__name__}")


# ``a | b``, ``a & b``, ``a - b`` and ``a.union(b, c, k=...)``
sdf_methods(
    __or__=union,
    __and__=intersection,
    __sub__=difference,
    union=union,
    intersection=intersection,
    difference=difference,
    __ror__=_not_a_shape,
    __rand__=_not_a_shape,
    __rsub__=_not_a_shape,
)
