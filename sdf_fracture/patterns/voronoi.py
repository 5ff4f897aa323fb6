"""Voronoi patterns from artist-placed or generated seeds.

Cell i holds the points nearest to seed i.  Queries walk the Delaunay graph
from a coarse grid's seed (Taichi, GLSL) or use a KD-tree (numpy float64, the
reference), so the cost per point stays nearly flat from 1 to 100,000 seeds.
``cell(i)`` is the intersection of the half-spaces bounded by the bisector
planes with i's Delaunay neighbours: exact inside (the cell is convex), a
1-Lipschitz bound outside.

Degenerate input: duplicate (and near-duplicate, closer than 1e-6 of the
seeds' extent, which float32 kernels could not tell apart) seeds are merged
with a warning, keeping the first; coplanar
and collinear seeds give prism and slab cells (neighbours from a 2-D or 1-D
triangulation); one seed is one cell holding all of space (its wall distance
is ``NO_WALL``).  NaN or infinite seeds raise ValueError.
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.spatial import Delaunay, QhullError, cKDTree

from ..sdf.csg import intersection
from ..sdf.node import SDF
from ..sdf.primitives import everything, plane
from .base import Pattern, Placed
from .cells import voronoi_table


class Voronoi(Pattern):
    """params: the seeds, flattened (x0, y0, z0, x1, ...)."""

    __slots__ = ()
    kind = "voronoi"

    @property
    def seeds(self) -> np.ndarray:
        """Seed positions (n, 3), metres; seed i owns cell i."""
        return np.array(self.params).reshape(-1, 3)

    @property
    def n_cells(self) -> int:
        return len(self.params) // 3

    def world_seeds(self) -> np.ndarray:
        return self.seeds

    def with_seeds(self, seeds: np.ndarray) -> Pattern:
        return voronoi(seeds)

    def exit(self, b, p, values):
        indptr, indices = _neighbor_graph(self)
        table = voronoi_table(self.seeds, indptr, indices)
        if len(table) >= 1 << 24:  # float32 kernels index the table exactly only below 2^24
            raise ValueError(
                f"{self.n_cells} seeds need a {len(table)}-entry table; the limit is 2^24 (about 1M seeds)"
            )
        return b.emit("voronoi", [p], (), table=table)

    def neighbors(self, i: int) -> np.ndarray:
        """Indices of the seeds whose bisector planes can bound cell ``i``
        (its Delaunay neighbours: a superset of the Voronoi neighbours)."""
        indptr, indices = _neighbor_graph(self)
        return indices[indptr[i] : indptr[i + 1]]

    def cell(self, i: int) -> SDF:
        i = self._check_cell(i)
        seeds = self.seeds
        if len(seeds) == 1:
            return everything()
        s = seeds[i]
        planes = []
        for j in self.neighbors(i):
            e = seeds[j] - s
            n = e / np.linalg.norm(e)
            planes.append(plane(n, float(n @ (seeds[j] + s) / 2)))
        return intersection(*planes)


@lru_cache(maxsize=8)
def _neighbor_graph(pattern: Voronoi) -> tuple[np.ndarray, np.ndarray]:
    seeds = pattern.seeds
    n = len(seeds)
    if n == 1:
        return np.zeros(2, np.int64), np.zeros(0, np.int64)
    if n <= 48:  # all pairs: cheap, and immune to every degeneracy
        indices = np.array([j for i in range(n) for j in range(n) if j != i], dtype=np.int64)
        return np.arange(0, n * (n - 1) + 1, n - 1, dtype=np.int64), indices
    centred = seeds - seeds.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    pairs: list[np.ndarray] = []
    if rank >= 3:
        try:
            indptr, indices = Delaunay(centred).vertex_neighbor_vertices
            pairs = [indices[indptr[i] : indptr[i + 1]] for i in range(n)]
        except QhullError:
            rank = 2
    if rank == 2 and not pairs:
        indptr, indices = Delaunay(centred @ vt[:2].T).vertex_neighbor_vertices
        pairs = [indices[indptr[i] : indptr[i + 1]] for i in range(n)]
    if rank <= 1:
        order = np.argsort(centred @ vt[0])
        pairs = [np.array([], dtype=np.int64) for _ in range(n)]
        for a, b in zip(order[:-1], order[1:], strict=True):
            pairs[a] = np.append(pairs[a], b)
            pairs[b] = np.append(pairs[b], a)
    # a seed qhull dropped as coplanar gets its 64 nearest seeds instead
    tree = None
    for i in range(n):
        if len(pairs[i]) == 0:
            tree = tree or cKDTree(seeds)
            _, idx = tree.query(seeds[i], k=min(65, n))
            pairs[i] = np.asarray(idx[1:], dtype=np.int64)
    indptr = np.concatenate([[0], np.cumsum([len(x) for x in pairs])]).astype(np.int64)
    return indptr, np.concatenate(pairs).astype(np.int64)


def clean_seeds(seeds, *, name: str = "seeds") -> np.ndarray:
    """Validate seeds (n, 3) and merge duplicates (warning), keeping order."""
    try:
        arr = np.asarray(seeds, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (n, 3) array of numbers") from None
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if len(arr) == 0:
        raise ValueError(f"{name} must hold at least one seed")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        raise ValueError(f"{name} contain NaN or inf (first at index {int(np.flatnonzero(bad)[0])})")
    extent = float(np.max(arr.max(axis=0) - arr.min(axis=0)))
    # float32 kernels resolve about 6e-8 of the extent: merge well above that
    tol = max(1e-6 * extent, 1e-300)
    pairs = cKDTree(arr).query_pairs(tol, output_type="ndarray")
    if len(pairs):
        drop = np.zeros(len(arr), bool)
        keep_first = np.sort(pairs, axis=1)
        drop[keep_first[:, 1]] = True
        warnings.warn(f"{int(drop.sum())} duplicate {name} merged (closer than {tol:.3g} m)", stacklevel=3)
        arr = arr[~drop]
    return arr


def voronoi(seeds) -> Voronoi:
    """Voronoi pattern of ``seeds`` (n, 3) in metres (1 to 100,000 or more).
    Duplicates are merged with a warning; cell i is the cell of the i-th
    remaining seed."""
    return Voronoi((), tuple(clean_seeds(seeds).reshape(-1)))


def voronoi_seeds(pattern: Pattern) -> tuple[np.ndarray, Any] | None:
    """World seeds of a Voronoi pattern, placed or not, and a function that
    rebuilds the same placement around other world seeds
    (:meth:`Pattern.with_seeds`); None for other kinds."""
    if isinstance(pattern, Voronoi) or (isinstance(pattern, Placed) and isinstance(pattern.children[0], Voronoi)):
        return pattern.world_seeds(), pattern.with_seeds
    return None


@lru_cache(maxsize=8)
def bisector_planes(pattern: Pattern) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The half-spaces of every cell of a Voronoi pattern, placed or not:
    world seeds (n, 3), CSR row starts (n + 1,), and per row the neighbour
    (m,), a unit normal (m, 3) and an offset (m,) (m), so that cell ``i`` is
    ``{p : normal . p <= offset}`` over rows ``indptr[i]:indptr[i + 1]``
    (its Delaunay neighbours' bisector planes, as :meth:`Voronoi.cell`).  None for other
    kinds and for a single seed.  Read-only; cached per pattern."""
    found = voronoi_seeds(pattern)
    if found is None or pattern.n_cells < 2:
        return None
    seeds = found[0]
    inner = pattern if isinstance(pattern, Voronoi) else pattern.children[0]
    indptr, indices = _neighbor_graph(inner)
    row = np.repeat(np.arange(len(seeds)), np.diff(indptr))
    e = seeds[indices] - seeds[row]
    normals = e / np.linalg.norm(e, axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", normals, (seeds[indices] + seeds[row]) / 2)
    for a in (seeds, normals, offsets):
        a.setflags(write=False)
    return seeds, indptr, indices, normals, offsets


def padded_walls(found: tuple, pad: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`bisector_planes`' rows as padded arrays, one row a cell:
    neighbour (n, k) (-1 padding), unit normal (n, k, 3) (zero padding),
    offset (n, k) (``pad`` padding) and which entries are walls (n, k)."""
    seeds, indptr, indices, normals, offsets = found
    n = len(seeds)
    counts = np.diff(indptr)
    k = max(int(counts.max()), 1)
    row = np.repeat(np.arange(n), counts)
    col = np.arange(len(normals)) - indptr[row]
    nbrs = np.full((n, k), -1, np.int64)
    nrm = np.zeros((n, k, 3))
    off = np.full((n, k), float(pad))
    valid = np.zeros((n, k), bool)
    nbrs[row, col], nrm[row, col], off[row, col], valid[row, col] = indices, normals, offsets, True
    return nbrs, nrm, off, valid


def cull_cells(pattern: Pattern, lo: np.ndarray, hi: np.ndarray) -> tuple[Pattern, np.ndarray]:
    """The pattern reduced to the cells that can meet the box ``[lo, hi]``,
    and the original id of each kept cell (:meth:`Pattern.cull`).  Exact
    for Voronoi patterns, placed or not (the partition inside the box is
    unchanged); other kinds are returned whole."""
    return pattern.cull(lo, hi)
