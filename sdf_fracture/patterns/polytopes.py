"""Cells as convex polytopes: half-spaces, vertices and exact moments.

Voronoi cells, slices, bricks and box cells are convex polytopes (hard
intersections of planes, under rigid or uniformly scaled transforms).  Here
they become explicit: the half-spaces of a cell, its vertices once clipped to
a box, and the exact volume, first and second moments of the polytope, which
the renderer (walls of a piece), the exact ray chords of the sampler and its
control variate share.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import HalfspaceIntersection, QhullError

from ..sdf.csg import Intersection
from ..sdf.node import SDF
from ..sdf.primitives import Everything, Plane
from ..sdf.transforms import Rotate, Scale, Translate
from .base import Pattern
from .kinds import IntervalBox
from .voronoi import bisector_planes, padded_walls


def convex_halfspaces(node: SDF) -> np.ndarray | None:
    """Half-spaces ``n . p <= o`` (rows ``(n, o)``, unit n) whose
    intersection is the region ``node < 0``, or None when ``node`` is not
    recognised as a convex polytope (see the module notes)."""
    if isinstance(node, Plane):
        return np.array([node.params], dtype=np.float64)
    if isinstance(node, Everything):
        return np.zeros((0, 4))
    if isinstance(node, IntervalBox):
        lo, hi = np.array(node.params[:3]), np.array(node.params[3:])
        rows = []
        for a in range(3):
            e = np.eye(3)[a]
            if np.isfinite(hi[a]) and hi[a] < 1e29:
                rows.append((*e, hi[a]))
            if np.isfinite(lo[a]) and lo[a] > -1e29:
                rows.append((*(-e), -lo[a]))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)
    if isinstance(node, Intersection) and not node.params:
        parts = [convex_halfspaces(c) for c in node.children]
        return None if any(p is None for p in parts) else np.concatenate(parts)
    if isinstance(node, Translate):
        inner = convex_halfspaces(node.children[0])
        if inner is None:
            return None
        t = np.array(node.params)
        return np.column_stack([inner[:, :3], inner[:, 3] + inner[:, :3] @ t])
    if isinstance(node, Rotate):
        inner = convex_halfspaces(node.children[0])
        if inner is None:
            return None
        return np.column_stack([inner[:, :3] @ node.matrix.T, inner[:, 3]])
    if isinstance(node, Scale):
        s = np.array(node.params)
        inner = convex_halfspaces(node.children[0])
        if inner is None or not np.all(s == s[0]):
            return None
        return np.column_stack([inner[:, :3], inner[:, 3] * s[0]])
    return None


def polytope_balls(verts: list, idx) -> tuple[np.ndarray, np.ndarray]:
    """Centre (vertex mean, (k, 3)) and radius (farthest vertex, (k,)) of the
    polytopes ``verts[c]`` for ``c`` in ``idx``: a ball around each (m)."""
    idx = list(idx)
    if not idx:
        return np.zeros((0, 3)), np.zeros(0)
    v = np.concatenate([verts[c] for c in idx])
    counts = np.array([len(verts[c]) for c in idx])
    owner = np.repeat(np.arange(len(idx)), counts)
    mid = (
        np.stack([np.bincount(owner, weights=v[:, a], minlength=len(idx)) for a in range(3)], axis=1) / counts[:, None]
    )
    rad = np.zeros(len(idx))
    np.maximum.at(rad, owner, np.linalg.norm(v - mid[owner], axis=1))
    return mid, rad


def box_halfspaces(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The six faces of the box ``lo..hi`` as half-space rows ``(n, o)``."""
    return np.concatenate([np.column_stack([np.eye(3), hi]), np.column_stack([-np.eye(3), -lo])])


def cell_halfspaces(pattern: Pattern, c: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Cell ``c``'s half-spaces (rows ``(n, o)``, world metres) and a point
    well inside it: a Voronoi cell's bisector planes straight from the seeds
    (no SDF nodes to build) and its seed; otherwise :func:`convex_halfspaces`
    of the cell (None where it is not a polytope) and no point."""
    found = bisector_planes(pattern)
    if found is None:
        return convex_halfspaces(pattern.cell(c)), None
    seeds, indptr, _, normals, offsets = found
    rows = slice(indptr[c], indptr[c + 1])
    return np.column_stack([normals[rows], offsets[rows]]), seeds[c]


def clip_polytope(
    planes: np.ndarray, lo: np.ndarray, hi: np.ndarray, inside: np.ndarray | None = None, lp: bool = True
) -> tuple[np.ndarray, np.ndarray] | str | None:
    """The polytope ``planes`` ∩ box ``lo..hi``: ``(vertices, active)`` where
    ``active`` flags the planes that carry a face of it, or None when it is
    empty or thinner than 1e-9 of the box.  ``inside``: a point known to lie
    well inside it (a Voronoi cell's seed), which spares the linear program;
    with ``lp=False`` a cell that would need it returns ``"lp"`` instead
    (:func:`clip_polytopes` takes such cells in one batch)."""
    scale = float(np.linalg.norm(hi - lo))
    allp = np.concatenate([planes, box_halfspaces(lo, hi)])
    a = allp[:, :3]
    centre = None
    if inside is not None:
        # the point itself, else points from it (clamped into the box) towards
        # the box's centre: most cells of seeds outside the box need no LP
        mid = (lo + hi) / 2
        near = np.clip(inside, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
        cand = np.vstack([inside, near + np.array([0.0, 0.1, 0.3, 0.6])[:, None] * (mid - near)])
        depth = np.min((allp[:, 3][None, :] - cand @ a.T) / np.linalg.norm(a, axis=1), axis=1)
        best = int(np.argmax(depth))
        if depth[best] > 1e-6 * scale:
            centre = cand[best]
    if centre is None and not lp:
        return "lp"  # no interior point known (see ``lp``)
    if centre is None:
        # Chebyshev centre: maximise r subject to n.x + r |n| <= o
        res = linprog(
            np.r_[0, 0, 0, -1.0],
            A_ub=np.column_stack([a, np.linalg.norm(a, axis=1)]),
            b_ub=allp[:, 3],
            bounds=[(None, None)] * 3 + [(0, None)],
            method="highs",
        )
        if res.status != 0 or res.x[3] <= 1e-9 * scale:
            return None
        centre = res.x[:3]
    got = _intersect(allp, centre, scale)
    return None if got is None else (got[0], got[1][: len(planes)])


def _intersect(allp: np.ndarray, centre: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, which rows carry them) of the half-spaces ``allp``
    (``n . p <= o`` rows) around the interior point ``centre``, by one
    qhull call; None when qhull finds the polytope degenerate.  A row
    carries the polytope when a vertex lies within 1e-7 ``scale`` of it."""
    try:
        hs = HalfspaceIntersection(np.column_stack([allp[:, :3], -allp[:, 3]]), centre)
    except QhullError:
        return None
    v = hs.intersections
    v = v[np.all(np.isfinite(v), axis=1)]
    if len(v) < 4:
        return None
    gap = allp[:, 3][None, :] - v @ allp[:, :3].T
    return v, np.any(np.abs(gap) <= 1e-7 * scale, axis=0)


def polytope_moments(cells: list[tuple[np.ndarray, np.ndarray]], tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Exact moments of convex polytopes given as ``(vertices (k, 3),
    planes (m, 4))`` pairs (``n . p <= o`` rows; vertices on the face of a
    plane lie within ``tol`` of it, in the vertices' units): ``(m, area)``
    with ``m`` (cells, 10) = volume, the integrals of x, y, z, of x^2, y^2,
    z^2 and of xy, xz, yz, about the origin, and ``area`` (cells,) the
    surface areas.  Each face's vertices are ordered by angle and fanned into
    triangles, each triangle makes a tetrahedron with the cell's vertex mean,
    and ``integral x x^T = V / 20 (sum_i v_i v_i^T + s s^T)`` over a
    tetrahedron with vertices v_i summing to s.  All cells in one pass."""
    # every cell's vertices against its own planes at once (padded to the most of each)
    nv = np.array([len(v) for v, _ in cells])
    npl = np.array([len(p) for _, p in cells])
    vv = np.zeros((len(cells), int(nv.max()), 3))
    pp = np.zeros((len(cells), int(npl.max()), 4))
    pp[..., 3] = np.inf  # padding planes: no vertex on them
    vmask = np.arange(vv.shape[1])[None, :] < nv[:, None]
    pmask = np.arange(pp.shape[1])[None, :] < npl[:, None]
    vv[vmask] = np.concatenate([np.asarray(v, np.float64) for v, _ in cells])
    pp[pmask] = np.concatenate([np.asarray(p, np.float64) for _, p in cells])
    gap = np.abs(vv @ pp[..., :3].transpose(0, 2, 1) - pp[:, None, :, 3])  # (cells, k, m)
    ci, i, j = np.nonzero((gap <= tol) & vmask[:, :, None])
    face_start = np.cumsum(npl) - npl
    nface = int(npl.sum())
    v = vv[ci, i]
    f = face_start[ci] + j
    cell_of_face = np.repeat(np.arange(len(cells)), npl)
    normals = np.concatenate([np.asarray(pl, np.float64)[:, :3] for _, pl in cells])
    count = np.bincount(f, minlength=nface)
    centre = np.stack([np.bincount(f, weights=v[:, q], minlength=nface) for q in range(3)], axis=1)
    centre /= np.maximum(count, 1)[:, None]
    # an orthonormal basis of each face's plane
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    r = v - centre[f]
    angle = np.arctan2(np.einsum("ij,ij->i", r, e2[f]), np.einsum("ij,ij->i", r, e1[f]))
    order = np.lexsort((angle, f))
    v, f = v[order], f[order]
    first = np.searchsorted(f, f)  # index of each face's first vertex
    rank = np.arange(len(f)) - first
    fan = (rank >= 1) & (rank <= count[f] - 2)
    k = np.nonzero(fan)[0]
    tri = np.stack([v[first[k]], v[k], v[k + 1]], axis=1)  # (t, 3, 3)
    tcell = cell_of_face[f[k]]
    apex = (vv.sum(axis=1) / nv[:, None])[tcell]
    e = tri - apex[:, None, :]
    vol = np.abs(np.einsum("ij,ij->i", e[:, 0], np.cross(e[:, 1], e[:, 2]))) / 6.0
    tarea = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    tet = np.concatenate([tri, apex[:, None, :]], axis=1)
    s = tet.sum(axis=1)
    # the six distinct entries of sum_i v_i v_i^T + s s^T: xx, yy, zz, xy, xz, yz
    a_, b_ = np.array([0, 1, 2, 0, 0, 1]), np.array([0, 1, 2, 1, 2, 2])
    outer = ((tet[:, :, a_] * tet[:, :, b_]).sum(axis=1) + s[:, a_] * s[:, b_]) * (vol / 20.0)[:, None]
    per_tet = np.column_stack([vol, s * (vol / 4.0)[:, None], outer])
    m = np.stack([np.bincount(tcell, weights=per_tet[:, q], minlength=len(cells)) for q in range(10)], axis=1)
    area = np.bincount(tcell, weights=tarea, minlength=len(cells))
    return m, area


@lru_cache(maxsize=64)
def _triples(m: int) -> np.ndarray:
    """Every triple (i < j < k) of m indices, (C(m, 3), 3)."""
    return np.array(list(combinations(range(m), 3)), np.int64).reshape(-1, 3)


@lru_cache(maxsize=64)
def _pairs(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i < j) of m indices, as two arrays in :func:`_triples`' pair order."""
    a, b = np.triu_indices(m, 1)
    return a.astype(np.int64), b.astype(np.int64)


@lru_cache(maxsize=64)
def _triple_pairs(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every triple (i, j, k) of :func:`_triples`, the index of the pairs
    (i, j), (i, k) and (j, k) among :func:`_pairs`."""
    a, b = _pairs(m)
    index = np.full((m, m), -1, np.int64)
    index[a, b] = np.arange(len(a))
    t = _triples(m)
    return index[t[:, 0], t[:, 1]], index[t[:, 0], t[:, 2]], index[t[:, 1], t[:, 2]]


def clip_polytopes(
    planes: list[np.ndarray], lo: np.ndarray, hi: np.ndarray, tol: float = 1e-9
) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """:func:`clip_polytope` for many cells at once, by vertex enumeration:
    every triple of a cell's planes and the box's faces meets in a point,
    which is a vertex when no plane has it outside (``tol``, relative to the
    box's diagonal).  Per cell ``(vertices, active)`` (vertices may repeat
    where more than three planes meet), or None when it misses the box.
    Cells are grouped by their plane count, so the cost is about the sum of
    their triples: fast for the ten to thirty walls of Voronoi cells, where
    one qhull call per cell costs more than the arithmetic."""
    scale = float(np.linalg.norm(hi - lo))
    box = box_halfspaces(lo, hi)
    out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(planes)
    sizes = np.array([len(p) for p in planes])
    for m in np.unique(sizes):
        cells = np.flatnonzero(sizes == m)
        allp = np.stack([np.concatenate([planes[c], box]) for c in cells])  # (C, M, 4)
        allp[..., :3] /= np.linalg.norm(allp[..., :3], axis=2, keepdims=True)
        t = _triples(m + 6)
        ij, ik, jk = _triple_pairs(m + 6)
        for part in np.array_split(np.arange(len(cells)), max(1, len(cells) * len(t) * (m + 6) // 4_000_000)):
            p = allp[part]
            nrm, off = p[..., :3], p[..., 3]
            # the cross product of every pair of normals once, written out
            # (np.cross on the triples cost most of this)
            a, b = _pairs(m + 6)
            x, y = nrm[:, a], nrm[:, b]
            cross = np.stack(
                [
                    x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1],
                    x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2],
                    x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0],
                ],
                axis=-1,
            )
            c23, c13, c12 = cross[:, jk], cross[:, ik], cross[:, ij]
            det = np.einsum("ckx,ckx->ck", nrm[:, t[:, 0]], c23)
            ok = np.abs(det) > 1e-9
            v = (off[:, t[:, 0], None] * c23 - off[:, t[:, 1], None] * c13 + off[:, t[:, 2], None] * c12) / np.where(
                ok, det, 1.0
            )[..., None]
            slack = v @ nrm.transpose(0, 2, 1) - off[:, None, :]
            ok &= (slack <= tol * scale).all(axis=2)
            for row, c in enumerate(cells[part]):
                keep = np.flatnonzero(ok[row])
                if len(keep) < 4:
                    continue
                vert = v[row, keep]
                if np.ptp(vert, axis=0).min() <= 1e-9 * scale:
                    continue
                on = np.zeros(m + 6, bool)
                on[t[keep].reshape(-1)] = True
                out[c] = (vert, on[:m])
    return out


def pattern_polytopes(pattern: Pattern | None, lo: np.ndarray, hi: np.ndarray) -> tuple[list, list] | None:
    """Every cell of ``pattern`` (one cell, the box, without one) clipped to
    the box ``lo..hi`` (m): per cell its half-spaces (k, 4) (``n . p <= o``,
    the box's faces it reaches included) and its vertices (m), or None where
    the cell misses the box; None when some cell is not a convex polytope.

    A wall with every corner of the box beyond it means the cell misses the
    box (no clipping); one with every corner behind it cuts nothing inside
    it and is dropped (clipping costs about the cube of the walls left).  A
    Voronoi pattern (placed or not) takes those tests, and the search for a
    point inside each cell, for all cells in a few array passes; each cell
    then costs one qhull call.  Cells with no interior point at hand go to
    :func:`clip_polytopes` together.  Arrays are read-only."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    box = box_halfspaces(lo, hi)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    size = float(np.linalg.norm(hi - lo))
    if pattern is None:
        return _read_only([box], [corners])
    n = pattern.n_cells
    planes: list = [None] * n
    verts: list = [None] * n
    later: list[tuple[int, np.ndarray]] = []
    found = bisector_planes(pattern)
    if found is not None:
        for c, pl, centre in _voronoi_walls(found, lo, hi, corners, size):
            if pl is None:
                continue
            if len(pl) == 0:  # the cell holds the whole box
                planes[c], verts[c] = box, corners
                continue
            if centre is None:
                later.append((c, pl))
                continue
            got = _halfspace_vertices(pl, box, centre, size)
            if got is not None:
                planes[c], verts[c] = got
    else:
        for c in range(n):
            pl, seed = cell_halfspaces(pattern, c)
            if pl is None:
                return None
            if len(pl) == 0:  # all of space
                planes[c], verts[c] = box, corners
                continue
            beyond = corners @ pl[:, :3].T - pl[:, 3]
            if np.any((beyond > 1e-12 * size).all(axis=0)):
                continue
            pl = pl[~(beyond <= 1e-12 * size).all(axis=0)]
            if len(pl) == 0:
                planes[c], verts[c] = box, corners
                continue
            got = clip_polytope(pl, lo, hi, seed, lp=False)
            if isinstance(got, str):  # no interior point at hand: by vertex enumeration, below
                later.append((c, pl))
            elif got is not None:
                planes[c], verts[c] = _with_box_faces(pl, got, box, size)
    if later:
        for (c, pl), got in zip(later, clip_polytopes([pl for _, pl in later], lo, hi), strict=True):
            if got is not None:
                planes[c], verts[c] = _with_box_faces(pl, got, box, size)
    return _read_only(planes, verts)


def _read_only(planes: list, verts: list) -> tuple[list, list]:
    for a in planes + verts:
        if a is not None:
            a.setflags(write=False)
    return planes, verts


def _with_box_faces(
    pl: np.ndarray, got: tuple[np.ndarray, np.ndarray], box: np.ndarray, size: float
) -> tuple[np.ndarray, np.ndarray]:
    """(the cell's active walls and the box's faces its vertices reach, the vertices)."""
    v, active = got
    faces = np.any(np.abs(v @ box[:, :3].T - box[:, 3]) <= 1e-7 * size, axis=0)
    return np.concatenate([pl[active], box[faces]]), v


def _voronoi_walls(found: tuple, lo: np.ndarray, hi: np.ndarray, corners: np.ndarray, size: float):
    """Per Voronoi cell ``(c, walls, centre)``: its bisector walls that cut
    inside the box (None where it misses the box) and a point at least
    1e-6 of the box's diagonal inside cell ∩ box (None where none of the
    seed and four points from it towards the box's centre is), as
    :func:`clip_polytope` searches, all cells at once."""
    seeds = found[0]
    n = len(seeds)
    _, nrm, off, valid = padded_walls(found)
    beyond = np.einsum("vx,ckx->ckv", corners, nrm) - off[..., None]  # (n, k, 8)
    miss = (valid & (beyond > 1e-12 * size).all(axis=2)).any(axis=1)
    keep = valid & ~(beyond <= 1e-12 * size).all(axis=2)
    # candidate interior points: the seed, then points from it (clamped into
    # the box) towards the box's centre; the deepest inside all walls and faces
    mid = (lo + hi) / 2
    near = np.clip(seeds, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
    cand = np.concatenate(
        [seeds[:, None], near[:, None] + np.array([0.0, 0.1, 0.3, 0.6])[None, :, None] * (mid - near)[:, None]], axis=1
    )  # (n, 5, 3)
    lengths = np.linalg.norm(nrm, axis=2)
    wall = (off[:, None, :] - np.einsum("cjx,ckx->cjk", cand, nrm)) / np.where(valid, lengths, 1.0)[:, None, :]
    wall = np.where(keep[:, None, :], wall, np.inf).min(axis=2)
    face = np.minimum((hi - cand).min(axis=2), (cand - lo).min(axis=2))
    depth = np.minimum(wall, face)
    best = np.argmax(depth, axis=1)
    ok = depth[np.arange(n), best] > 1e-6 * size
    for c in range(n):
        if miss[c]:
            yield c, None, None
            continue
        pl = np.column_stack([nrm[c, keep[c]], off[c, keep[c]]])
        yield c, pl, cand[c, best[c]] if ok[c] else None


def _halfspace_vertices(
    pl: np.ndarray, box: np.ndarray, centre: np.ndarray, size: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """(walls ``pl`` active on it and the box's faces it reaches, vertices)
    of the polytope ``pl`` ∩ box around the interior point ``centre``; None
    when qhull finds it degenerate."""
    got = _intersect(np.concatenate([pl, box]), centre, size)
    if got is None:
        return None
    v, on = got
    return np.concatenate([pl[on[: len(pl)]], box[on[len(pl) :]]]), v
