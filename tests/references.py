"""Exact polyhedral references (manifold3d) shared by the sampling, meshing
and fracture tests and benchmarks.

The CSG scene is built from tessellated primitives, so its volume error is
O(1/n^2) in the number of circular segments n (measured: -6.97e-5 at 512,
-1.74e-5 at 1024); Richardson extrapolation of two tessellations removes the
leading term (the whole scene then matches the quadrature volume to ~1e-8).
Voronoi cells are convex polytopes cut from a box by bisector planes: exact.
"""

from __future__ import annotations

import numpy as np

try:
    import manifold3d as m3
except ImportError:  # pragma: no cover - tests using it skip
    m3 = None


def csg_scene_manifold(segments: int):
    """``sphere(1) & box(1.5) - (three cylinders r=0.5)`` as a manifold."""
    s = m3.Manifold.sphere(1.0, segments) ^ m3.Manifold.cube((1.5, 1.5, 1.5), True)
    c = m3.Manifold.cylinder(4.0, 0.5, 0.5, segments, True)
    return s - (c + c.rotate((90, 0, 0)) + c.rotate((0, 90, 0)))


def voronoi_cell_manifold(seeds: np.ndarray, i: int, half: float = 1.0):
    """Convex Voronoi cell ``i`` of ``seeds`` clipped to a cube of half-side ``half``."""
    cell = m3.Manifold.cube((2 * half,) * 3, True)
    si = seeds[i]
    for j, sj in enumerate(seeds):
        if j == i:
            continue
        n = si - sj
        length = float(np.linalg.norm(n))
        offset = float((si @ si - sj @ sj) / 2 / length)
        cell = cell.trim_by_plane(tuple(n / length), offset)
    return cell


def fragment_volumes(solid_of_segments, seeds: np.ndarray, segments=(256, 512)) -> np.ndarray:
    """Volumes of ``solid ∩ cell i`` for every Voronoi cell, Richardson
    extrapolated from two tessellations (error ~ 1/n^2)."""
    cells = [voronoi_cell_manifold(seeds, i) for i in range(len(seeds))]
    vols = []
    for n in segments:
        solid = solid_of_segments(n)
        vols.append(np.array([(solid ^ c).volume() for c in cells]))
    n0, n1 = segments
    r = (n1 / n0) ** 2
    return (r * vols[1] - vols[0]) / (r - 1)
