"""Islands: the connected pieces of each fragment ``object ∩ cell``, from the SDF.

A cell of a pattern can cut a concave object into several pieces, and a
mesh decides their count only to its resolution: marching cubes splits a
piece at a neck thinner than a lattice cell and misses a crumb that falls
between lattice points.  Here connectivity is decided from the fields
themselves, with no mesh, at any meshing resolution and in the real-time
path, by boxes certified with the Lipschitz bounds:

* one field evaluation per box centre ``p`` gives the object's SDF ``s``
  (Lipschitz ``L``), the cell that owns ``p`` and its distance ``w`` to that
  cell's wall (a lower bound for warped patterns);
* a box of half-diagonal ``r`` about ``p`` is *empty* for cell ``c`` when
  ``s >= L r`` (all of it outside the object) or when ``p`` lies in another
  cell with ``w >= r`` (all of it in that cell); its centre is an *interior
  sample* of ``c`` when ``c`` owns ``p`` and ``s < 0``;
* interior samples of one cell in touching boxes are one piece
  (*tentative components*); the non-empty boxes of a cell, touching, make
  the regions where pieces could connect (*possible components*).

Boxes start on a uniform lattice of ``base`` boxes along the object's
longest side and are split in eight only where the answer is in doubt:

* a possible component with no interior sample could hide a crumb: all its
  boxes are split;
* a possible component holding two or more tentative components may join
  them at a neck: each of its boxes takes the nearest piece (breadth first
  through touching boxes) and the boxes where two pieces meet are split.

Two interior samples in touching boxes join when their interior balls
(radius ``-s / L``) overlap, else when the segment between them is probed
inside too (bisected, each probe's ball covering part of it), so a gap
narrower than a box still parts two pieces.  In a convex cell (Voronoi,
placed or not) the segment between two points of the cell stays in it, so
only the object's own field decides: the balls are the object's
(``-s_object / L_object``, larger than the fragment's near a wall) and the
probes evaluate the object alone.  A crumb
that falls between lattice samples is found by the rays: the chords of the
mass-property rays (``segments``) lie inside the fragment, so each is a
chain of interior samples, and the boxes it crosses join along it.

Some cells need no boxes: where the object is hard CSG of analytic
primitives and the cells are convex polytopes (the exact-chord case of
:mod:`.chords`), each primitive that a cell lies wholly inside or outside of
drops out, and a cell left meeting only an intersection of primitives holds a
convex set, one piece (:func:`.chords.cell_shapes`); a cell wholly inside
the object is its polytope, one wholly outside holds nothing.  Only the
other cells are searched.

After ``levels`` splits (boxes ``2^levels`` times smaller than the lattice's)
pieces that still share a possible component are one; what is left in doubt
then is about ``L`` finest boxes wide (1/320 of the object's longest side at
the defaults and ``L = 1``).  With a loose bound (noise displacement:
``L`` of 9 and more) little is certified empty and pieces merge; the
fracture pipeline then takes each cell's pieces from its mesh instead.
Cost: one evaluation per lattice box plus a few per box split, all in
batches; measured in ``benchmarks/bench_speed.py`` (section ``islands``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..patterns.base import Pattern
from ..patterns.polytopes import polytope_balls
from ..patterns.voronoi import bisector_planes, padded_walls
from ..sdf.node import SDF, ArgumentTypeError
from .chords import CONVEX, EMPTY, WHOLE, castable, cell_shapes, leaf_modes
from .mass import cell_polytopes

BASE = 20
"""Lattice boxes along the object's longest side before any split."""
LEVELS = 4
"""Splits at most below the lattice (the finest box is ``2^-LEVELS`` of a lattice box)."""

_CHILDREN = np.array([[(k >> a) & 1 for a in range(3)] for k in range(8)], np.int64)


@dataclass
class Islands:
    """Connected pieces of ``object ∩ cell`` for each cell of a pattern.

    ``counts[c]``: islands of cell ``c`` (0 when the boxes found no interior
    sample: the cell misses the object or holds less than a finest box).
    ``points``, ``half``, ``cell``, ``island``: the interior samples (box
    centres, world m), their boxes' half sides (m), their cell and island
    (0 .. ``counts[cell] - 1``).  ``evaluations``: field evaluations spent.
    ``segment_island``: per cell, the island of each ray segment given (-1
    where none of its points fell in a box), or None.
    """

    counts: np.ndarray
    points: np.ndarray
    half: np.ndarray
    cell: np.ndarray
    island: np.ndarray
    evaluations: int
    segment_island: list[np.ndarray] | None = None

    def label(self, c: int, points: np.ndarray) -> np.ndarray:
        """Island of cell ``c`` nearest to each of ``points`` (N, 3) (by the
        nearest interior sample); -1 for all when the cell has none."""
        pts = np.asarray(points, float).reshape(-1, 3)
        sel = np.flatnonzero(self.cell == c)
        if len(sel) == 0:
            return np.full(len(pts), -1, np.int64)
        if len(pts) == 0:
            return np.zeros(0, np.int64)
        _, k = cKDTree(self.points[sel]).query(pts)
        return self.island[sel][k]

    def bounds(self, c: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Box ``(lo, hi)`` (m) covering the interior samples' boxes of island ``k`` of cell ``c``."""
        sel = (self.cell == c) & (self.island == k)
        if not sel.any():
            raise ValueError(f"cell {c} has no island {k}")
        p, h = self.points[sel], self.half[sel][:, None]
        return (p - h).min(axis=0), (p + h).max(axis=0)

    def volume_estimate(self, c: int) -> np.ndarray:
        """Rough volume (m^3) of each island of cell ``c``: the boxes of its
        interior samples (for shares only; the rays give volumes)."""
        sel = self.cell == c
        out = np.zeros(int(self.counts[c]))
        np.add.at(out, self.island[sel], (2 * self.half[sel]) ** 3)
        return out


class _Cells:
    """Cell SDF values at (point, cell) pairs and the cells that may reach a
    box: bisector planes in one array for Voronoi patterns (placed or not),
    else each cell's own SDF node."""

    def __init__(self, pattern: Pattern):
        self.pattern = pattern
        self.n = pattern.n_cells
        self.lipschitz = float(pattern.lipschitz)
        self.nodes: dict[int, SDF] = {}
        found = bisector_planes(pattern)
        self.voronoi = found is not None
        if self.voronoi:
            # padding walls never the max
            self.nbrs, self.normals, self.offsets, _ = padded_walls(found, pad=1e300)
            self.tree = cKDTree(found[0])

    def values(self, pts: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """SDF of cell ``cells[k]`` at ``pts[k]`` (m; exact inside, a bound outside)."""
        if len(pts) == 0:
            return np.zeros(0)
        if self.voronoi:  # every point against its cell's walls at once (padding walls never the max)
            return (np.einsum("nkx,nx->nk", self.normals[cells], pts) - self.offsets[cells]).max(axis=1)
        out = np.empty(len(pts))
        for c in np.unique(cells):
            sel = cells == c
            node = self.nodes.get(int(c))
            if node is None:
                node = self.nodes[int(c)] = self.pattern.cell(int(c))
            out[sel] = np.asarray(node.evaluate(pts[sel]), np.float64)
        return np.clip(out, -1e30, 1e30)

    def candidates(self, pts: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(point index, cell, cell value) for every cell whose SDF at a box
        centre is below the box's half-diagonal (boxes of half side ``half``)."""
        r = half * math.sqrt(3) * self.lipschitz
        if len(pts) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        if self.voronoi:
            own = self.tree.query(pts)[1]
            # each point against its own cell's walls: the cell's SDF is the
            # largest; a neighbour's SDF is at least minus its shared wall's
            # (the distance to the bisector), which sorts out most pairs
            walls = np.einsum("nkx,nx->nk", self.normals[own], pts) - self.offsets[own]
            val = walls.max(axis=1)
            near = np.flatnonzero(-val < r)
            k = self.nbrs.shape[1]
            pi = np.repeat(near, k)
            pc = self.nbrs[own[near]].reshape(-1)
            ok = (pc >= 0) & (-walls[near].reshape(-1) < r * (1 + 1e-9) + 1e-12)
            pi, pc = pi[ok], pc[ok]
        else:
            # any kind of cell, however thin: each cell's own SDF, first at
            # the centres of blocks of boxes (a block it cannot reach is
            # skipped whole), then at the boxes of the blocks it may reach
            idx, cc, vv = [], [], []
            blk = np.floor((pts - pts.min(axis=0)) / (8 * half)).astype(np.int64)  # 4 boxes a block
            _, inv = np.unique(blk, axis=0, return_inverse=True)
            inv = inv.reshape(-1)
            nb = int(inv.max()) + 1
            lo_b, hi_b = _group_bounds(inv, pts, nb)
            centre = (lo_b + hi_b) / 2
            reach = np.linalg.norm(hi_b - lo_b, axis=1) / 2 + half * math.sqrt(3)
            order = np.argsort(inv, kind="stable")
            starts = np.searchsorted(inv[order], np.arange(nb + 1))
            for c in range(self.n):
                vb = self.values(centre, np.full(nb, c, np.int64))
                near = np.flatnonzero(vb < reach * self.lipschitz)
                if len(near) == 0:
                    continue
                members = np.concatenate([order[starts[b] : starts[b + 1]] for b in near])
                v = self.values(pts[members], np.full(len(members), c, np.int64))
                ok = v < r
                idx.append(members[ok])
                cc.append(np.full(int(ok.sum()), c, np.int64))
                vv.append(v[ok])
            if not idx:
                return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
            return np.concatenate(idx), np.concatenate(cc), np.concatenate(vv)
        pv = self.values(pts[pi], pc)
        close = pv < r
        idx = np.concatenate([np.arange(len(pts)), pi[close]])
        return idx, np.concatenate([own, pc[close]]), np.concatenate([val, pv[close]])


@lru_cache(maxsize=4)
def _lattice(shape: SDF, base: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The lattice of ``base`` boxes along the longest side of
    ``shape.bounds``: box side (m), boxes per axis, lowest corner (m), box
    indices (N, 3), centres (N, 3) and the object's SDF there (read-only;
    cached, as a real-time loop breaks one object many times)."""
    lo, hi = shape.bounds
    h0 = float(np.max(hi - lo)) / base
    dims = np.maximum(np.ceil((hi - lo) / h0 - 1e-9).astype(np.int64), 1)
    origin = (lo + hi) / 2 - dims * h0 / 2
    g = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), -1).reshape(-1, 3)
    pts = origin + (g + 0.5) * h0
    s = np.asarray(shape.evaluate(pts), np.float64)
    for a in (dims, origin, g, pts, s):
        a.setflags(write=False)
    return h0, dims, origin, g, pts, s


def _segment_points(segments: list[np.ndarray | None] | None, spacing: float):
    """Points inside each ray segment (ends excluded), at most ``spacing``
    apart: (points (P, 3), cell (P,), segment (P,), per cell the segments' global ids)."""
    segs = (
        []
        if segments is None
        else [np.zeros((0, 2, 3)) if g is None else np.asarray(g, np.float64).reshape(-1, 2, 3) for g in segments]
    )
    per_cell = np.array([len(g) for g in segs], np.int64)
    starts = np.cumsum(per_cell) - per_cell
    firsts = [np.arange(st, st + k, dtype=np.int64) for st, k in zip(starts.tolist(), per_cell.tolist(), strict=True)]
    total = int(per_cell.sum())
    if total == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), firsts, 0
    seg = np.concatenate(segs)
    seg_cell = np.repeat(np.arange(len(segs)), per_cell)
    a, b = seg[:, 0], seg[:, 1]
    n = np.clip(np.ceil(np.linalg.norm(b - a, axis=1) / spacing), 1, 256).astype(np.int64)
    sid = np.repeat(np.arange(total), n)
    k = np.arange(len(sid)) - np.repeat(np.cumsum(n) - n, n)
    t = ((k + 0.5) / n[sid])[:, None]
    return a[sid] + t * (b - a)[sid], seg_cell[sid], sid, firsts, total


def find_islands(
    shape: SDF,
    pattern: Pattern,
    *,
    cells: np.ndarray | None = None,
    segments: list[np.ndarray | None] | None = None,
    base: int = BASE,
    levels: int = LEVELS,
) -> Islands:
    """The islands of ``shape ∩ cell`` for every cell of ``pattern`` (or only
    those in ``cells``), decided from the fields (module notes).

    ``segments``: per cell, optional ray pieces (M, 2, 3) (world m; the
    ends of chords that lie inside ``shape ∩ cell``, as the mass rays
    record them): each is an interior path, so crumbs the lattice misses
    are found where a ray met them, and each segment gets its island
    (``Islands.segment_island``).  ``base``: lattice boxes along the longest
    side of ``shape.bounds`` (2 to 256); ``levels``: splits at most below them (0 to 8).
    """
    if not isinstance(shape, SDF) or not shape.bounded:
        raise ValueError("find_islands needs an SDF shape with finite bounds")
    if not isinstance(pattern, Pattern):
        raise ArgumentTypeError(f"find_islands: expected a pattern, got {type(pattern).__name__}")
    for name, v, least, most in (("base", base, 2, 256), ("levels", levels, 0, 8)):
        if not isinstance(v, int) or isinstance(v, bool) or not least <= v <= most:
            raise ValueError(f"{name} must be an integer in [{least}, {most}], got {v!r}")
    n_cells = pattern.n_cells
    if segments is not None and len(segments) != n_cells:
        raise ValueError(f"segments: expected one entry per cell ({n_cells}), got {len(segments)}")
    wanted = np.zeros(n_cells, bool)
    if cells is None:
        wanted[:] = True
    else:
        sel = np.asarray(cells)
        if sel.ndim != 1 or (len(sel) and (sel.dtype.kind not in "iu" or sel.min() < 0 or sel.max() >= n_cells)):
            raise ValueError(f"cells must be integer cell indices in [0, {n_cells}), got {cells!r}")
        wanted[sel] = True
    # cells whose answer is certain from the primitives alone: one piece (the
    # whole cell, or a convex part that a ray segment shows is not empty) or none
    known, cell_verts = _known_cells(shape, pattern)
    one = np.zeros(n_cells, bool)
    if known is not None:
        has_seg = np.array([g is not None and len(g) > 0 for g in segments]) if segments is not None else one
        one = wanted & ((known == WHOLE) | ((known == CONVEX) & has_seg))
        wanted &= ~(one | (known == EMPTY))
    # the lattice: the object's SDF at every box centre (the same for every
    # fracture of one object), then the cells that may reach each box
    h0, dims, origin, g, pts, s = _lattice(shape, base)
    unit = h0 / (1 << levels)  # finest box side
    span = int(dims.max()) << levels  # finest boxes along the longest side
    lip = max(float(shape.lipschitz), float(pattern.lipschitz))
    cellf = _Cells(pattern)
    evaluations = 0

    def object_field(pts: np.ndarray, cell: np.ndarray | None = None) -> np.ndarray:
        """The object's SDF alone (``cell`` unused: the same signature as ``field``)."""
        nonlocal evaluations
        evaluations += len(pts)
        return np.asarray(shape.evaluate(pts), np.float64) if len(pts) else np.zeros(0)

    def fields(pts: np.ndarray, cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The object's SDF and the fragment's (``max`` of it and the cell's)."""
        obj = object_field(pts)
        return obj, (np.maximum(obj, cellf.values(pts, cell)) if len(pts) else obj)

    def field(pts: np.ndarray, cell: np.ndarray) -> np.ndarray:
        return fields(pts, cell)[1]

    # what decides whether the segment between two interior samples of a cell
    # lies inside: in a convex cell the object alone (balls and probes)
    convex = cellf.voronoi
    lip_join, join_field = (float(shape.lipschitz), object_field) if convex else (lip, field)

    evaluations += len(pts)
    live = np.flatnonzero(s < lip * h0 * math.sqrt(3) / 2)
    bi, cell, cv = cellf.candidates(pts[live], h0 / 2)
    evaluations += len(cell)
    sel = wanted[cell]
    bi, cell = live[bi[sel]], cell[sel]
    vals = np.maximum(s[bi], cv[sel])
    objv = s[bi].astype(np.float64)  # the object's SDF alone at each box centre
    box_lo = g[bi] * (1 << levels)
    lev = np.zeros(len(cell), np.int64)
    bid = np.arange(len(cell))  # each box's id for as long as it lives (its probes are remembered)
    next_bid = len(cell)

    seg_pts, seg_cell, seg_id, seg_firsts, n_segs = _segment_points(segments, 2 * h0)
    keep_seg = wanted[seg_cell] if len(seg_cell) else np.zeros(0, bool)
    seg_pts, seg_cell, seg_id = seg_pts[keep_seg], seg_cell[keep_seg], seg_id[keep_seg]
    seg_pid = np.arange(len(seg_pts))  # each point's id
    # a probed join between two boxes (or a point and its box) that both
    # live on to the next level decides the same there: remembered
    box_memo, point_memo = _Memo(), _Memo()
    seg_q = np.clip(np.floor((seg_pts - origin) / unit).astype(np.int64), 0, span - 1)
    seg_depth = np.full(len(seg_pts), np.nan)  # radius of a ball inside about each point, when first needed

    # samples of settled possible components: (centre, half side, cell, piece key)
    out_pts, out_half, out_cell, out_key = [], [], [], []
    seg_key = np.full(n_segs, -1, np.int64)
    offset = 0
    for level in range(levels + 1):
        side = (1 << (levels - lev)).astype(np.int64)
        r = side * unit * math.sqrt(3) / 2
        keep = vals < lip * r
        cell, box_lo, lev, vals, objv, side, r, bid = (a[keep] for a in (cell, box_lo, lev, vals, objv, side, r, bid))
        n = len(cell)
        centre = origin + (box_lo + side[:, None] / 2) * unit
        inside = vals < 0
        seg_node = _locate(cell, lev, box_lo, seg_cell, seg_q, levels, span)  # box of each point
        found = seg_node >= 0  # a point in no box stays unlabelled (its box was empty to the bounds)
        seg_pts, seg_cell, seg_id, seg_q, seg_node, seg_depth, seg_pid = (
            x[found] for x in (seg_pts, seg_cell, seg_id, seg_q, seg_node, seg_depth, seg_pid)
        )
        n_pts = len(seg_pts)
        key = np.concatenate([2 * box_lo + side[:, None], (cell * (4 * span + 16))[:, None]], axis=1)
        pairs = _touching(key, lev, levels)
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
        _, possible = connected_components(graph, directed=False)
        # joins: interior samples in touching boxes, the points of one ray
        # segment (its chord lies inside) and the box each point falls in
        a, b = pairs[:, 0], pairs[:, 1]
        # a box whose centre is outside but that a ray segment crosses is an
        # interior sample at its segment's (first) point
        where, depth = centre.copy(), -(objv if convex else vals) / lip_join
        sure = np.zeros(0, bool)
        doubt_p = np.zeros(0, np.int64)
        if n_pts:
            rep = np.full(n, n_pts, np.int64)
            np.minimum.at(rep, seg_node, np.arange(n_pts))
            by_ray = (rep < n_pts) & ~inside
            ri = rep[by_ray]
            todo = ri[np.isnan(seg_depth[ri])]
            seg_depth[todo] = np.maximum(-join_field(seg_pts[todo], seg_cell[todo]) / lip_join, 0.0)
            where[by_ray] = seg_pts[ri]
            depth[by_ray] = seg_depth[ri]
            inside |= by_ray
            # a point joins its box's interior sample only where they are surely
            # connected: on the sample's own chord, inside its ball, their balls
            # overlapping, or the segment between them probed inside (points of
            # two pieces that fall in one box then leave it two pieces, and it is split)
            reach = np.linalg.norm(seg_pts - where[seg_node], axis=1)
            sure = np.where(
                by_ray[seg_node], seg_id == seg_id[np.minimum(rep[seg_node], n_pts - 1)], reach <= depth[seg_node]
            )
            doubt_p = np.flatnonzero(~sure)
        # two interior samples join if their interior balls overlap, else if
        # the segment between them is probed inside (a gap between them is no join)
        both = np.flatnonzero(inside[a] & inside[b])
        gap = np.linalg.norm(where[a[both]] - where[b[both]], axis=1) - depth[a[both]] - depth[b[both]]
        if n_pts:  # two samples on one ray segment are joined by its chord
            sample_seg = np.where(by_ray, seg_id[np.minimum(rep, n_pts - 1)], -1)
            gap[(sample_seg[a[both]] >= 0) & (sample_seg[a[both]] == sample_seg[b[both]])] = 0.0
        doubt = both[gap > 0]
        both = both[gap <= 0]
        # the sure joins first: a doubtful one whose two ends they already connect
        # changes nothing, so only the others are probed (the same components)
        sure_pt = np.flatnonzero(sure)
        edges = [pairs[both], _chain(seg_id) + n, np.stack([sure_pt + n, seg_node[sure_pt]], axis=1)]
        tent = _components(n + n_pts, edges)
        if len(doubt) or len(doubt_p):
            doubt = doubt[tent[a[doubt]] != tent[b[doubt]]]
            doubt_p = doubt_p[tent[doubt_p + n] != tent[seg_node[doubt_p]]]
            if len(doubt_p):
                keys = _Memo.key(seg_pid[doubt_p], bid[seg_node[doubt_p]])
                known, ok = point_memo.get(keys)
                new = doubt_p[~known]
                todo = new[np.isnan(seg_depth[new])]
                seg_depth[todo] = np.maximum(-join_field(seg_pts[todo], seg_cell[todo]) / lip_join, 0.0)
                got = reach[new] <= seg_depth[new] + depth[seg_node[new]]
                far = new[~got]
                if len(far):
                    got[~got] = _joined(
                        join_field,
                        seg_pts[far],
                        where[seg_node[far]],
                        seg_depth[far],
                        depth[seg_node[far]],
                        seg_cell[far],
                        lip_join,
                    )
                ok[~known] = got
                point_memo.put(keys[~known], got)
                doubt_p = doubt_p[ok]
            if len(doubt):
                keys = _Memo.key(bid[a[doubt]], bid[b[doubt]])
                known, ok = box_memo.get(keys)
                new = doubt[~known]
                got = _joined(
                    join_field, where[a[new]], where[b[new]], depth[a[new]], depth[b[new]], cell[a[new]], lip_join
                )
                ok[~known] = got
                box_memo.put(keys[~known], got)
                doubt = doubt[ok]
            if len(doubt) or len(doubt_p):
                tent = _merged(tent, [pairs[doubt], np.stack([doubt_p + n, seg_node[doubt_p]], axis=1)])
        both = np.concatenate([both, doubt])
        if level == levels:
            # what is left in doubt is thinner than a finest box: pieces that
            # still share a possible component are one
            tent = np.concatenate([possible, possible[seg_node]])
            settled = np.ones(n, bool)
        else:
            # pieces (tentative components) in each possible component
            pieces_of = np.zeros(n and possible.max() + 1, np.int64)
            owner = np.concatenate([np.where(inside, possible, -1), possible[seg_node]])
            has = owner >= 0
            if has.any():
                span_t = int(tent.max()) + 1
                pc = np.unique(owner[has] * span_t + tent[has])  # (possible, piece) pairs as one key
                np.add.at(pieces_of, pc // span_t, 1)
            k = pieces_of[possible] if n else np.zeros(0, np.int64)
            split = k == 0  # no interior sample: a crumb could hide there
            multi = k >= 2
            if multi.any():
                # each box's piece (its own, or its points'; two in one box: split it),
                # then the nearest piece of every box, breadth first through
                # touching boxes; split where two pieces meet
                label = np.where(inside, tent[:n], -1)
                lab_p = tent[n:]
                lab_lo = np.full(n, np.iinfo(np.int64).max)
                lab_hi = np.full(n, -1)
                np.minimum.at(lab_lo, seg_node, lab_p)
                np.maximum.at(lab_hi, seg_node, lab_p)
                split |= multi & (lab_hi >= 0) & ((lab_lo != lab_hi) | ((label >= 0) & (lab_hi != label)))
                label = np.where(label >= 0, label, np.where(lab_hi >= 0, lab_lo, -1))
                src_nodes = np.flatnonzero(multi & (label >= 0))
                _, _, src = dijkstra(
                    graph, directed=False, indices=src_nodes, unweighted=True, min_only=True, return_predecessors=True
                )
                near_piece = np.where(src >= 0, label[np.maximum(src, 0)], -1)
                meet = (near_piece[a] != near_piece[b]) & multi[a]
                split[a[meet]] = True
                split[b[meet]] = True
            split &= vals > -lip * r  # never a box wholly inside
            settled = k == 1
            if not split.any():
                settled[:] = True
        # record the samples of settled components
        s_box = settled & inside
        s_pt = settled[seg_node]
        out_pts += [centre[s_box], seg_pts[s_pt]]
        out_half += [side[s_box] * unit / 2, np.zeros(int(s_pt.sum()))]
        out_cell += [cell[s_box], seg_cell[s_pt]]
        out_key += [offset + tent[:n][s_box], offset + tent[n:][s_pt]]
        seg_key[seg_id[s_pt]] = offset + tent[n:][s_pt]
        offset += n + n_pts
        if settled.all():
            break
        # go on with the unsettled boxes only (a component's boxes touch only
        # each other, so settled ones cannot change), splitting some
        active = ~settled
        sp = np.flatnonzero(split & active)
        stay = np.flatnonzero(active & ~split)
        half_side = side[sp] // 2
        child_lo = (box_lo[sp][:, None, :] + _CHILDREN[None] * half_side[:, None, None]).reshape(-1, 3)
        child_lev = np.repeat(lev[sp] + 1, 8)
        child_cell = np.repeat(cell[sp], 8)
        child_centre = origin + (child_lo + (1 << (levels - child_lev))[:, None] / 2) * unit
        cell = np.concatenate([cell[stay], child_cell])
        bid = np.concatenate([bid[stay], next_bid + np.arange(len(child_cell))])
        next_bid += len(child_cell)
        box_lo = np.concatenate([box_lo[stay], child_lo])
        lev = np.concatenate([lev[stay], child_lev])
        child_obj, child_vals = fields(child_centre, child_cell)
        vals = np.concatenate([vals[stay], child_vals])
        objv = np.concatenate([objv[stay], child_obj])
        go = ~s_pt
        seg_pts, seg_cell, seg_id, seg_q, seg_depth, seg_pid = (
            x[go] for x in (seg_pts, seg_cell, seg_id, seg_q, seg_depth, seg_pid)
        )

    # the cells known to be one piece: a sample at each segment's middle (or
    # at the polytope's vertex mean), all one island
    for c in np.flatnonzero(one):
        seg = segments[c] if segments is not None else None
        if seg is not None and len(seg):
            p = np.asarray(seg, np.float64).reshape(-1, 2, 3).mean(axis=1)
            seg_key[seg_firsts[c]] = offset
        else:
            p = cell_verts[c].mean(axis=0, keepdims=True)
        out_pts.append(p)
        out_half.append(np.zeros(len(p)))
        out_cell.append(np.full(len(p), c, np.int64))
        out_key.append(np.full(len(p), offset, np.int64))
        offset += 1

    # islands: the pieces, renumbered 0.. per cell
    pts, half = np.concatenate(out_pts), np.concatenate(out_half)
    cell, key = np.concatenate(out_cell).astype(np.int64), np.concatenate(out_key).astype(np.int64)
    counts = np.zeros(n_cells, np.int64)
    island = np.zeros(len(key), np.int64)
    seg_island_all = np.full(n_segs, -1, np.int64)
    if len(key):
        span_k = int(key.max()) + 1
        ukey, inv = np.unique(cell * span_k + key, return_inverse=True)  # (cell, piece) as one key
        ucell = ukey // span_k
        first = np.searchsorted(ucell, ucell)
        number = np.arange(len(ukey)) - first
        island = number[inv.reshape(-1)]
        np.add.at(counts, ucell, 1)
        has = seg_key >= 0
        if has.any():
            seg_cells = np.concatenate([np.full(len(f), c, np.int64) for c, f in enumerate(seg_firsts)])
            seg_island_all[has] = number[np.searchsorted(ukey, seg_cells[has] * span_k + seg_key[has])]
    return Islands(
        counts,
        pts,
        half,
        cell,
        island,
        evaluations,
        [seg_island_all[f] for f in seg_firsts] if segments is not None else None,
    )


def _known_cells(shape: SDF, pattern: Pattern) -> tuple[np.ndarray | None, list]:
    """Per cell of ``pattern``, what it holds of ``shape`` for certain
    (:func:`.chords.cell_shapes`; a cell that misses the shape's bounds is
    empty) and the cells' polytope vertices, or (None, []) where the shape is
    not cast exactly or some cell is not a convex polytope."""
    if not castable(shape.program()):
        return None, []
    polytopes = cell_polytopes(shape, pattern)
    if polytopes is None:
        return None, []
    verts = polytopes[1]
    known = np.full(pattern.n_cells, EMPTY, np.int64)
    idx = [c for c, v in enumerate(verts) if v is not None]
    if idx:
        mid, rad = polytope_balls(verts, idx)
        known[idx] = cell_shapes(shape.program(), leaf_modes(shape.program(), [verts[c] for c in idx], mid, rad))
    return known, verts


def _locate(cell, lev, box_lo, q_cell, q, levels: int, span: int) -> np.ndarray:
    """Index of the box of cell ``q_cell[k]`` that holds finest-lattice point
    ``q[k]`` among boxes (``cell``, ``lev``, ``box_lo``); -1 where none does."""
    out = np.full(len(q), -1, np.int64)
    if len(q) == 0 or len(cell) == 0:
        return out
    group = cell * (levels + 1) + lev
    ug, gi = np.unique(group, return_inverse=True)
    if len(ug) * float(span) ** 3 >= 2.0**62:
        raise ValueError("find_islands: too many boxes to index; lower base or levels")
    node_key = gi.reshape(-1) * span**3 + (box_lo[:, 0] * span + box_lo[:, 1]) * span + box_lo[:, 2]
    order = np.argsort(node_key)
    sorted_key = node_key[order]
    for lv in np.unique(lev):
        side = 1 << (levels - int(lv))
        g = np.searchsorted(ug, q_cell * (levels + 1) + lv)
        ok = (g < len(ug)) & (ug[np.minimum(g, len(ug) - 1)] == q_cell * (levels + 1) + lv) & (out < 0)
        ql = (q[ok] // side) * side
        key = g[ok] * span**3 + (ql[:, 0] * span + ql[:, 1]) * span + ql[:, 2]
        j = np.searchsorted(sorted_key, key)
        hit = (j < len(sorted_key)) & (sorted_key[np.minimum(j, len(sorted_key) - 1)] == key)
        idx = np.flatnonzero(ok)
        out[idx[hit]] = order[j[hit]]
    return out


BETWEEN_LEVELS = 2
"""Bisections that try to cover the segment between two interior samples
with inside balls before they join (the point halfway alone joined two balls
through a third one lying between them)."""


def _joined(
    field, p: np.ndarray, q: np.ndarray, dp: np.ndarray, dq: np.ndarray, cell: np.ndarray, lip: float
) -> np.ndarray:
    """Per pair of interior samples ``p``, ``q`` (N, 3) with inside balls of
    radius ``dp``, ``dq`` (m), whether the segment between them lies inside
    ``cell``'s piece: its uncovered middle is probed at its midpoint, whose
    ball (``-field / lip``) covers part of it; what is left is bisected up to
    :data:`BETWEEN_LEVELS` times.  A probe outside: no join; all probes
    inside but a gap uncovered: join (as a probe at every step would)."""
    length = np.linalg.norm(q - p, axis=1)
    unit = (q - p) / np.maximum(length, 1e-300)[:, None]
    ok = np.ones(len(p), bool)
    owner = np.arange(len(p))
    lo, hi = dp.copy(), length - dq  # uncovered stretch along each segment (m from p)
    for _ in range(BETWEEN_LEVELS):
        live = (hi > lo) & ok[owner]
        owner, lo, hi = owner[live], lo[live], hi[live]
        if not len(owner):
            break
        mid = (lo + hi) / 2
        f = field(p[owner] + mid[:, None] * unit[owner], cell[owner])
        ok[owner[f >= 0]] = False
        r = np.maximum(-f, 0.0) / lip
        owner = np.concatenate([owner, owner])
        lo, hi = np.concatenate([lo, mid + r]), np.concatenate([mid - r, hi])
    return ok


def _components(size: int, edges: list[np.ndarray]) -> np.ndarray:
    """Connected-component label of each of ``size`` nodes under the union
    of the edge lists (each (E, 2))."""
    j = np.concatenate([e.reshape(-1, 2) for e in edges]).astype(np.int64)
    graph = coo_matrix((np.ones(len(j)), (j[:, 0], j[:, 1])), shape=(size, size)).tocsr()
    return connected_components(graph, directed=False)[1]


class _Memo:
    """Decided joins by an int64 key (two ids): sorted keys and their answers."""

    def __init__(self):
        self.keys = np.zeros(0, np.int64)
        self.vals = np.zeros(0, bool)

    @staticmethod
    def key(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """One key per unordered pair of ids (each below 2^31)."""
        return np.minimum(i, j).astype(np.int64) << 31 | np.maximum(i, j).astype(np.int64)

    def get(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(whether each key is known, its answer where it is)."""
        if len(self.keys) == 0 or len(keys) == 0:
            return np.zeros(len(keys), bool), np.zeros(len(keys), bool)
        j = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        known = self.keys[j] == keys
        return known, known & self.vals[j]

    def put(self, keys: np.ndarray, vals: np.ndarray) -> None:
        if len(keys):
            k = np.concatenate([self.keys, keys])
            order = np.argsort(k, kind="stable")
            self.keys, self.vals = k[order], np.concatenate([self.vals, vals])[order]


def _merged(labels: np.ndarray, edges: list[np.ndarray]) -> np.ndarray:
    """Component labels after adding ``edges`` (each (E, 2)) to the graph
    whose components are ``labels``: the components joined on the graph of
    the labels alone (numbered, like :func:`_components`, by their lowest node)."""
    j = np.concatenate([e.reshape(-1, 2) for e in edges]).astype(np.int64)
    if len(j) == 0:
        return labels
    k = int(labels.max()) + 1
    graph = coo_matrix((np.ones(len(j)), (labels[j[:, 0]], labels[j[:, 1]])), shape=(k, k)).tocsr()
    return connected_components(graph, directed=False)[1][labels]


def _chain(seg_id: np.ndarray) -> np.ndarray:
    """Edges (E, 2) between consecutive points of one ray segment (the chord
    between them lies inside the fragment)."""
    if len(seg_id) < 2:
        return np.zeros((0, 2), np.int64)
    k = np.flatnonzero(seg_id[1:] == seg_id[:-1])
    return np.stack([k, k + 1], axis=1)


def _touching(key: np.ndarray, lev: np.ndarray, levels: int) -> np.ndarray:
    """Pairs (E, 2) of touching boxes of the same cell.  ``key``: (N, 4)
    integer centres in half finest units and the cell times a stride larger
    than any reach; ``lev``: each box's level (side ``2^(levels - lev)``
    finest units).  Closed boxes touch when their centres are at most the
    sum of their half sides apart along every axis."""
    pairs = []
    present = [int(v) for v in np.unique(lev)]
    idx = {v: np.flatnonzero(lev == v) for v in present}
    trees = {v: cKDTree(key[i].astype(np.float64)) for v, i in idx.items()} if len(present) > 1 else {}
    for a_i, a in enumerate(present):
        for b in present[a_i:]:
            ia, ib = idx[a], idx[b]
            reach = float((1 << (levels - a)) + (1 << (levels - b))) + 0.5
            if a == b:
                pairs.append(ia[_same_level_pairs(key[ia], 1 << (levels - a))])
            else:
                m = trees[a].sparse_distance_matrix(trees[b], reach, p=np.inf, output_type="ndarray")
                if len(m):
                    pairs.append(np.stack([ia[m["i"]], ib[m["j"]]], axis=1))
    if not pairs:
        return np.zeros((0, 2), np.int64)
    return np.concatenate(pairs).astype(np.int64).reshape(-1, 2)


def _group_bounds(group: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per group ``0 .. n-1`` the least and greatest of ``values`` (N, 3)
    rows, column by column (``np.minimum.at`` on 1-D arrays is some 5x
    faster than on rows).  A group without rows gets the dtype's extremes."""
    big = np.inf if values.dtype.kind == "f" else np.iinfo(values.dtype).max
    lo = np.empty((n, 3), values.dtype)
    hi = np.empty((n, 3), values.dtype)
    for k in range(3):
        a = np.full(n, big, values.dtype)
        b = np.full(n, -big, values.dtype)
        np.minimum.at(a, group, values[:, k])
        np.maximum.at(b, group, values[:, k])
        lo[:, k], hi[:, k] = a, b
    return lo, hi


_FORWARD = np.array([o for o in np.ndindex(3, 3, 3) if o > (1, 1, 1)], np.int64) - 1  # 13 of the 26 neighbours


DENSE_PAIRS = 64
"""Table entries per box that :func:`_same_level_pairs` fills at most (over
the boxes' cells' own bounding boxes) to find neighbours by one gather each;
beyond that (a cell's boxes far apart) it searches sorted codes instead."""


def _same_level_pairs(key: np.ndarray, side: int) -> np.ndarray:
    """Touching pairs (E, 2) among boxes of one size (``side`` finest units;
    ``key`` as :func:`_touching`'s).  Each box's lattice position is coded in
    a table over its cell's own bounding box of positions, padded by one (so
    a neighbour's position never falls in another cell's part), and each of
    the 13 forward neighbours is one gather; where that table would hold
    more than :data:`DENSE_PAIRS` entries a box (boxes of one cell far
    apart), the codes are sorted and searched."""
    if len(key) < 2:
        return np.zeros((0, 2), np.int64)
    ijk = (key[:, :3] - side) // (2 * side)
    _, cell = np.unique(key[:, 3], return_inverse=True)
    cell = cell.reshape(-1)
    n_cells = int(cell.max()) + 1
    lo, hi = _group_bounds(cell, ijk, n_cells)
    dims = hi - lo + 3  # one free position each side
    size = np.prod(dims.astype(np.float64), axis=1)  # float: no overflow for cells far apart
    if size.sum() <= max(DENSE_PAIRS * len(key), 1 << 16):
        size = size.astype(np.int64)
        start = np.concatenate([[0], np.cumsum(size)[:-1]])
        d = dims[cell]
        loc = ijk - lo[cell] + 1
        code = start[cell] + (loc[:, 0] * d[:, 1] + loc[:, 1]) * d[:, 2] + loc[:, 2]
        table = np.full(int(size.sum()), -1, np.int32)
        table[code] = np.arange(len(code))
        # (13, N): each box's neighbour positions in its own cell's table
        delta = (_FORWARD[:, 0, None] * d[None, :, 1] + _FORWARD[:, 1, None]) * d[None, :, 2] + _FORWARD[:, 2, None]
        nb = table[code[None, :] + delta]
        o, i = np.nonzero(nb >= 0)
        return np.stack([i, nb[o, i].astype(np.int64)], axis=1)
    # sparse: one code per (cell, position) over the lattice all the cells share
    ijk = ijk - ijk.min(axis=0) + 1
    gd = ijk.max(axis=0) + 2
    code = ((cell * gd[0] + ijk[:, 0]) * gd[1] + ijk[:, 1]) * gd[2] + ijk[:, 2]
    order = np.argsort(code)
    sorted_code = code[order]
    out = []
    for delta in (_FORWARD[:, 0] * gd[1] + _FORWARD[:, 1]) * gd[2] + _FORWARD[:, 2]:
        want = code + delta
        j = np.minimum(np.searchsorted(sorted_code, want), len(code) - 1)
        hit = sorted_code[j] == want
        out.append(np.stack([np.flatnonzero(hit), order[j[hit]]], axis=1))
    return np.concatenate(out)
