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


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points on triangles (a, b, c) to points p, all (N, 3) float64
    (Ericson, Real-Time Collision Detection 5.1.5), by brute force."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        out = a + ab * v[:, None] + ac * w[:, None]  # inside the face
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    cases = [
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[:, None]),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * t_bc[:, None]),
    ]
    done = np.zeros(len(p), bool)
    for mask, value in cases:
        m = mask & ~done
        out[m] = value[m]
        done |= m
    return out


def brute_signed_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """float64 signed distance (negative inside) to a closed triangle mesh by
    brute force: the distance to every triangle, the sign from the exact
    winding number (the sum of the triangles' solid angles, van Oosterom and
    Strackee)."""
    tri = vertices[faces]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        q = np.broadcast_to(p, (len(tri), 3))
        near = closest_on_triangles(q, tri[:, 0], tri[:, 1], tri[:, 2])
        dist = np.sqrt(((near - q) ** 2).sum(axis=1)).min()
        r = tri - p
        n = np.linalg.norm(r, axis=2)
        num = np.einsum("ij,ij->i", r[:, 0], np.cross(r[:, 1], r[:, 2]))
        den = (
            n[:, 0] * n[:, 1] * n[:, 2]
            + np.einsum("ij,ij->i", r[:, 0], r[:, 1]) * n[:, 2]
            + np.einsum("ij,ij->i", r[:, 1], r[:, 2]) * n[:, 0]
            + np.einsum("ij,ij->i", r[:, 2], r[:, 0]) * n[:, 1]
        )
        winding = np.arctan2(num, den).sum() / (2 * np.pi)
        out[i] = -dist if winding > 0.5 else dist
    return out
