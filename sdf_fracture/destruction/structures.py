"""Pre-fractured structures for demos, tests and benchmarks.

Each is an SDF object standing on the ground (z = 0, metres) cut by a
pattern into chunks (``sf.fracture(..., meshes=True)``), with the material
and anchors it is meant for: a brick wall (concrete, anchored to the
ground), a pillar (concrete, Voronoi chunks, anchored), a tower of two
posts and a lintel (masonry: its mortar is weak in tension, so a cantilever
breaks under its own weight), and a vase (ceramic, free: it is dropped).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

STRUCTURE_RESOLUTION = 32
"""Meshing cells along a structure's longest side (its chunks are coarse)."""


@dataclass(frozen=True)
class Structure:
    """A pre-fractured object: its ``fracture``, the ``material`` preset it
    is meant for and its ``anchors`` (:class:`DestructionWorld`'s)."""

    name: str
    fracture: Any
    material: str
    anchors: Any


def _voronoi(lo: tuple[float, ...], hi: tuple[float, ...], n: int, seed: int):
    from ..patterns.voronoi import voronoi

    rng = np.random.default_rng(seed)
    return voronoi(rng.uniform(lo, hi, size=(n, 3)))


def structure(name: str, resolution: int = STRUCTURE_RESOLUTION, seed: int = 0) -> Structure:
    """One of :data:`STRUCTURES` by ``name``, fractured at ``resolution``
    (the Voronoi seeds drawn from ``seed``)."""
    from .. import sdf
    from ..fracture.pipeline import fracture
    from ..patterns.kinds import bricks

    if name not in STRUCTURES:
        raise ValueError(f"unknown structure {name!r}; structures: {', '.join(STRUCTURES)}")
    if name == "wall":  # 1.2 m x 0.2 m x 0.8 m, 5 rows of 4 staggered bricks
        shape = sdf.translate(sdf.box((1.2, 0.2, 0.8)), (0.0, 0.0, 0.4))
        pattern = bricks(5, 4, size=(0.3, 0.16)).placed(at=(0.0, 0.0, 0.4), normal=(0.0, 0.0, 1.0))
        return Structure(name, fracture(shape, pattern, None, resolution=resolution, rtol=3e-3), "concrete", "ground")
    if name == "pillar":  # 0.3 m x 0.3 m x 1.5 m, 24 Voronoi chunks
        shape = sdf.translate(sdf.box((0.3, 0.3, 1.5)), (0.0, 0.0, 0.75))
        pattern = _voronoi((-0.15, -0.15, 0.0), (0.15, 0.15, 1.5), 24, seed + 2)
        return Structure(name, fracture(shape, pattern, None, resolution=resolution, rtol=3e-3), "concrete", "ground")
    if name == "tower":  # two 1.2 m pillars and a lintel, 40 Voronoi chunks
        post = sdf.box((0.25, 0.25, 1.2))
        shape = (
            sdf.translate(post, (-0.4, 0.0, 0.6))
            | sdf.translate(post, (0.4, 0.0, 0.6))
            | sdf.translate(sdf.box((1.1, 0.25, 0.25)), (0.0, 0.0, 1.325))
        )
        pattern = _voronoi((-0.55, -0.125, 0.0), (0.55, 0.125, 1.45), 40, seed + 3)
        return Structure(name, fracture(shape, pattern, None, resolution=resolution, rtol=3e-3), "masonry", "ground")
    # vase: a 0.3 m ceramic cup, 1.5 cm walls, 16 Voronoi chunks
    outer = sdf.capped_cylinder(0.1, 0.3)
    shape = sdf.translate(outer - sdf.translate(sdf.capped_cylinder(0.085, 0.3), (0.0, 0.0, 0.02)), (0.0, 0.0, 0.15))
    pattern = _voronoi((-0.1, -0.1, 0.0), (0.1, 0.1, 0.3), 16, seed + 1)
    return Structure(name, fracture(shape, pattern, None, resolution=resolution, rtol=3e-3), "ceramic", None)


STRUCTURES = ("wall", "pillar", "tower", "vase")
"""Names :func:`structure` knows."""


__all__ = ["STRUCTURES", "STRUCTURE_RESOLUTION", "Structure", "structure"]
