"""Shape generators for conformance tests, fuzzing and benchmarks.

``node_zoo()`` holds one instance of every node type; ``random_shape`` builds
seeded random compositions of bounded depth; ``random_tree`` builds a tree
with a given number of nodes.  Every shape here is valid input: generators
retry an operation whose preconditions (a bounded child for twist, a child
that fits its cell for repeat) do not hold.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import sdf as S
from .sdf.node import SDF
from .sdf.primitives import PRIMITIVES


def node_zoo() -> dict[str, SDF]:
    """One shape per node type and variant, all within about [-2, 2]^3."""
    base = S.box((0.9, 0.7, 0.5)).rotate(0.3, (1, 2, 0.5))
    ball = S.sphere(0.5, center=(0.3, 0.1, 0.0))
    zoo = {name: make() for name, make in PRIMITIVES.items()}
    zoo.update(
        {
            "union": base | ball | S.torus(0.6, 0.15),
            "intersection": base & ball.translate((0.1, 0, 0)),
            "difference": base - ball - S.cylinder(0.15),
            "smooth_union": S.union(base, ball, k=0.2),
            "smooth_intersection": S.intersection(base, S.sphere(0.6), k=0.15),
            "smooth_difference": S.difference(base, ball, k=0.1),
            "translate": ball.translate((0.2, -0.3, 0.4)),
            "rotate_angle": base.rotate(0.7, "x"),
            "rotate_quaternion": base.rotate(quaternion=(0.9, 0.1, 0.3, -0.2)),
            "scale_uniform": base.scale(1.7),
            "scale_axes": S.torus(0.5, 0.2).scale((1.5, 0.7, 1.2)),
            "orient_x": S.capped_cylinder(0.3, 1.0).orient("x"),
            "twist": S.box((0.8, 0.4, 1.4)).twist(1.2),
            "bend": S.box((1.4, 0.3, 0.3)).bend(0.6),
            "repeat_finite": S.sphere(0.2).repeat(0.5, count=(2, 1, 0)),
            "repeat_infinite": S.rounded_box(0.3, 0.05).repeat((0.6, 0.7, 0.8)),
            "round": S.box(0.8).round(0.1),
            "shell": S.sphere(0.8).shell(0.1),
            "displace": S.sphere(0.8).displace(S.noise(0.5, octaves=3, seed=7), 0.05),
            "warp": S.box(1.0).warp(S.noise(0.7, octaves=2, seed=3), 0.08),
            "complement": S.complement(S.capsule((0, 0, -0.5), (0, 0, 0.5), 0.4)),
            "everything": S.everything(),
        }
    )
    # the cell shapes of patterns are SDF nodes too
    from .patterns import bricks, radial, voronoi

    zoo["interval_box"] = bricks(3, 3, (0.6, 0.4)).cell(4)
    zoo["interval_box_unbounded"] = bricks(3, 3, (0.6, 0.4)).cell(0)
    zoo["sector"] = radial(2, [3, 5], radius=1.2, seed=1).cell(2)
    zoo["sector_outer"] = radial(2, [3, 5], radius=1.2, seed=1).cell(7)
    zoo["sector_disc"] = radial(2, [3, 5], radius=1.2, center_radius=0.3, seed=1).cell(0)
    zoo["voronoi_cell"] = voronoi(np.random.default_rng(4).uniform(-1, 1, (30, 3))).cell(3)
    return zoo


def _random_primitive(rng: np.random.Generator, numbers: np.random.Generator | None = None) -> SDF:
    """A random primitive: its kind and axes from ``rng``, its numbers from
    ``numbers`` (default ``rng``: the same draws, in the same order)."""
    u = (rng if numbers is None else numbers).uniform
    kind = rng.integers(0, 10)
    c = u(-0.5, 0.5, 3)
    if kind == 0:
        return S.sphere(u(0.2, 0.9), center=c)
    if kind == 1:
        return S.box(u(0.2, 1.4, 3), center=c)
    if kind == 2:
        size = u(0.3, 1.2, 3)
        return S.rounded_box(size, u(0.0, size.min() / 2))
    if kind == 3:
        return S.cylinder(u(0.1, 0.5), axis="xyz"[rng.integers(0, 3)])
    if kind == 4:
        return S.capped_cylinder(u(0.1, 0.6), u(0.2, 1.5), axis="xyz"[rng.integers(0, 3)])
    if kind == 5:
        return S.capsule(u(-0.6, 0.6, 3), u(-0.6, 0.6, 3), u(0.1, 0.4))
    if kind == 6:
        return S.torus(u(0.3, 0.8), u(0.05, 0.3))
    if kind == 7:
        return S.plane(u(-1, 1, 3) + np.array([0, 0, 1.5]), u(-0.5, 0.5))
    if kind == 8:
        return S.ellipsoid(u(0.2, 0.9, 3))
    return S.cone(u(0.2, 0.7), u(0.3, 1.4), top_radius=u(0.0, 0.2) * rng.integers(0, 2), axis="xyz"[rng.integers(0, 3)])


def _unary(rng: np.random.Generator, numbers: np.random.Generator | None = None) -> list[Callable[[SDF], SDF]]:
    """The unary operations, structure (axes, counts, octaves, noise seeds)
    from ``rng`` and numbers from ``numbers`` (default ``rng``)."""
    u = (rng if numbers is None else numbers).uniform
    return [
        lambda s: s.translate(u(-0.4, 0.4, 3)),
        lambda s: s.rotate(u(-3, 3), u(-1, 1, 3) + 1e-3),
        lambda s: s.scale(u(0.6, 1.4)),
        lambda s: s.scale(u(0.6, 1.4, 3)),
        lambda s: s.orient("xyz"[rng.integers(0, 2)]),
        lambda s: s.twist(u(-1.5, 1.5)),
        lambda s: s.bend(u(-0.8, 0.8)),
        lambda s: s.repeat(float(np.max(s.bounds[1] - s.bounds[0])) * 1.05 + 0.01, count=int(rng.integers(1, 3))),
        lambda s: s.round(u(0.0, 0.15)),
        lambda s: s.shell(u(0.05, 0.3)),
        lambda s: s.displace(
            S.noise(u(0.3, 1.0), octaves=int(rng.integers(1, 4)), seed=int(rng.integers(0, 1000))), u(-0.08, 0.08)
        ),
        lambda s: s.warp(
            S.noise(u(0.4, 1.0), octaves=int(rng.integers(1, 3)), seed=int(rng.integers(0, 1000))), u(0.0, 0.08)
        ),
    ]


def random_shape(rng: np.random.Generator, depth: int = 6, numbers: np.random.Generator | None = None) -> SDF:
    """A random composition of at most ``depth`` levels (seeded by ``rng``).

    ``numbers``: where the numbers (sizes, offsets, angles, blend radii) come
    from, the structure (node kinds, arities, axes, counts) still from
    ``rng``: one ``rng`` state with other ``numbers`` gives the same graph with
    other parameters, which reuses its compiled kernels.  Default ``rng``.
    """
    num = rng if numbers is None else numbers
    if depth <= 1 or rng.random() < 0.2:
        return _random_primitive(rng, numbers)
    for _ in range(20):
        if rng.random() < 0.55:
            n = int(rng.integers(2, 4))
            kids = [random_shape(rng, depth - 1, numbers) for _ in range(n)]
            k = float(num.uniform(0.02, 0.3)) if rng.random() < 0.4 else 0.0
            op = rng.integers(0, 3)
            if op == 0:
                return S.union(*kids, k=k)
            if op == 1:
                return S.intersection(*kids, k=k)
            return S.difference(*kids, k=k)
        child = random_shape(rng, depth - 1, numbers)
        ops = _unary(rng, numbers)
        try:
            return ops[int(rng.integers(0, len(ops)))](child)
        except ValueError:  # e.g. twist of an unbounded child: pick again
            continue
    return _random_primitive(rng, numbers)


def random_tree(rng: np.random.Generator, nodes: int, offset: float = 0.0) -> SDF:
    """A tree of about ``nodes`` distinct nodes: primitives under transforms,
    combined by balanced unions and differences (for compile benchmarks).
    ``offset`` shifts every leaf: the same rng state with another offset gives
    the same structure with other numbers."""
    leaves = []
    count = 0
    while count < nodes:
        leaf = _random_primitive(rng)
        leaf = leaf.translate(rng.uniform(-1, 1, 3) + offset).rotate(
            float(rng.uniform(0, 3)), rng.uniform(-1, 1, 3) + 1e-3
        )
        leaves.append(leaf)
        count = sum(s.node_count() for s in leaves) + len(leaves) // 2
    while len(leaves) > 1:
        nxt = []
        for i in range(0, len(leaves) - 1, 2):
            a, b = leaves[i], leaves[i + 1]
            nxt.append(a | b if (i // 2) % 3 else a - b)
        if len(leaves) % 2:
            nxt.append(leaves[-1])
        leaves = nxt
    return leaves[0]
