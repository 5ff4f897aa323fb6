"""Seed generators for Voronoi patterns.  Same arguments and seed, same seeds,
bit for bit (numpy's PCG64 generator)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..sdf.node import SDF, ArgumentTypeError, Vec3, check_scalar, check_seed, check_vec3


def _n(count) -> int:
    if not isinstance(count, (int, np.integer)) or isinstance(count, bool) or count < 1:
        raise ValueError(f"count must be a positive integer, got {count!r}")
    return int(count)


def uniform_seeds(count: int, lo: Vec3, hi: Vec3, seed: int = 0) -> np.ndarray:
    """``count`` seeds uniform in the box [lo, hi] (metres)."""
    n = _n(count)
    a = check_vec3("lo", lo)
    b = check_vec3("hi", hi)
    if np.any(b < a):
        raise ValueError(f"hi must be >= lo, got lo={a.tolist()} hi={b.tolist()}")
    return np.random.default_rng(check_seed(seed)).uniform(a, b, (n, 3))


def seeds_in(region: SDF, count: int, seed: int = 0, max_tries: int = 200) -> np.ndarray:
    """``count`` seeds uniform inside ``region`` (an SDF with finite bounds),
    by rejection sampling in its bounding box."""
    n = _n(count)
    if not isinstance(region, SDF):
        raise ArgumentTypeError(f"region must be an SDF, got {type(region).__name__}")
    if not region.bounded:
        raise ValueError("seeds_in needs a region with finite bounds")
    lo, hi = region.bounds
    rng = np.random.default_rng(check_seed(seed))
    out: list[np.ndarray] = []
    have = 0
    for _ in range(max_tries):
        cand = rng.uniform(lo, hi, (max(4 * (n - have), 1024), 3))
        inside = cand[region(cand) < 0]
        out.append(inside)
        have += len(inside)
        if have >= n:
            return np.concatenate(out)[:n]
    raise ValueError(f"seeds_in: only {have} of {count} seeds landed inside the region (is it nearly empty?)")


def impact_seeds(
    count: int,
    radius: float,
    center: Vec3 = (0.0, 0.0, 0.0),
    falloff: float = 2.0,
    inner_radius: float = 0.05,
    seed: int = 0,
) -> np.ndarray:
    """Seeds around an impact at ``center``: density is flat within
    ``inner_radius`` and falls as ``(inner_radius / r) ** falloff`` out to
    ``radius`` (metres), so fragments are small near the impact and large far
    away.  ``falloff = 0`` is uniform in the ball."""
    n = _n(count)
    rad = check_scalar("radius", radius, positive=True)
    r0 = check_scalar("inner_radius", inner_radius, positive=True)
    if r0 >= rad:
        raise ValueError(f"inner_radius {r0} must be below radius {rad}")
    fo = check_scalar("falloff", falloff, nonneg=True)
    c = check_vec3("center", center)
    rng = np.random.default_rng(check_seed(seed))
    # inverse CDF of r^2 * density(r), tabulated finely
    r = np.linspace(0.0, rad, 20001)
    dens = np.where(r < r0, 1.0, (r0 / np.maximum(r, r0)) ** fo) * r * r
    cdf = np.concatenate([[0.0], np.cumsum((dens[1:] + dens[:-1]) / 2)])
    cdf /= cdf[-1]
    radii = np.interp(rng.uniform(0, 1, n), cdf, r)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return c + d * radii[:, None]


def clustered_seeds(
    clusters: int,
    per_cluster: int,
    lo: Vec3,
    hi: Vec3,
    spread: float,
    seed: int = 0,
) -> np.ndarray:
    """``clusters`` centres uniform in [lo, hi], each with ``per_cluster``
    sub-seeds scattered normally with standard deviation ``spread`` (metres)
    around it: clustered Voronoi, chunks made of smaller chips."""
    k = _n(clusters)
    m = _n(per_cluster)
    s = check_scalar("spread", spread, nonneg=True)
    centres = uniform_seeds(k, lo, hi, seed)
    rng = np.random.default_rng([check_seed(seed), 1])
    return (centres[:, None, :] + rng.normal(scale=s, size=(k, m, 3))).reshape(-1, 3)


def seeds_meeting_box(seeds: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Indices of the ``seeds`` (n, 3) whose Voronoi cells can meet the box
    ``[lo, hi]`` (m): a seed farther from the box than the nearest-seed
    distance reaches anywhere in it is out (the distance is 1-Lipschitz, so
    a 12^3 grid of probes bounds it), and so is one that, against any of
    the eight seeds nearest the box's centre, has every corner of the box
    on that seed's side.  Every cell that meets the box is kept (a few that
    miss it may be)."""
    seeds = np.asarray(seeds, np.float64)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    tree = cKDTree(seeds)
    k = 12
    axes = [np.linspace(a, b, k) for a, b in zip(lo, hi, strict=True)]
    probe = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    spacing = (hi - lo) / (k - 1)
    cover = float(tree.query(probe)[0].max() + 0.5 * np.linalg.norm(spacing))
    gap = np.linalg.norm(np.maximum(np.maximum(lo - seeds, seeds - hi), 0.0), axis=1)
    keep = np.flatnonzero(gap <= cover)
    # the half-space of points nearer seed i than witness w must hold a corner
    corners = np.array([[(lo, hi)[(i >> a) & 1][a] for a in range(3)] for i in range(8)])
    witnesses = tree.query((lo + hi) / 2, k=min(8, len(seeds)))[1]
    for w in np.atleast_1d(witnesses):
        sw = seeds[w]
        si = seeds[keep]
        # |x - si|^2 <= |x - sw|^2  <=>  2 x.(sw - si) <= |sw|^2 - |si|^2
        lhs = 2.0 * corners @ (sw - si).T  # (8, k)
        rhs = sw @ sw - np.einsum("ij,ij->i", si, si)
        keep = keep[np.any(lhs <= rhs[None] + 1e-12 * (1 + np.abs(rhs[None])), axis=0)]
    return keep
