"""Adaptive refinement where fragments crowd into a lattice cell.

Fragment meshing places one vertex per lattice cell (``fragments.py``).
Where four or five pattern cells meet within a lattice cell or two (two or
more Voronoi vertices closer than a cell, or one beside a corner of the
object), no single point per cell lies on all the walls, and the vertex sits
a good part of a cell off some fragment.  Such cells are refined:

1. Problem cells: three or more fragments and a wall plane of the cell
   more than ``REFINE_TOL`` cells from its vertex (``SURFACE_TOL`` for the
   object's surface planes), or three or more labels (the outside counts)
   and a copy of the vertex more than ``REFINE_TOL`` from its own
   fragment's pattern cell (none of 14 probes about it lands there).  Cells where the
   object's surface is curved (two of its normals in the cell more than
   ``CURVED`` apart, short of a crease) are left alone: no point per leaf
   makes a curved surface exact, and refining them cost 10-40x the lattice
   mesh for a 1e-5 change in volume.  Each problem cell, with its 26
   neighbours, joins a region (regions are 26-connected).
2. Octree: the region's lattice cells are its first leaves.  A leaf splits
   in eight, down to ``h / 2**MAX_LEVEL``, where its corners, edge and face
   midpoints and centre show three or more labels (a feature line or corner
   its one vertex would have to hold), where one of its edges crosses a
   wall of a cell neither end is in, or where step 4 asks.  Labels come from
   the lattice at lattice points (so the region meets the rest exactly) and
   from float64 evaluations elsewhere; each leaf edge between two labels
   gets a crossing (Illinois regula falsi on the object's distance or the
   signed wall distance) and a normal (central differences), and each leaf
   one point, the quadric minimiser of its own edges' crossings (Ju et al.,
   "Dual contouring of Hermite data", 2002), clamped to the leaf.
3. Polygons: every minimal edge (a leaf edge no smaller leaf splits)
   between two labels gives the polygon of the leaves around it, a quad or,
   where two of them are one bigger leaf or one unrefined cell outside the
   region, a triangle, wound from each labelled end as ``kernels.write_quads``
   winds the lattice's.  Each leaf has one vertex copy per label and
   marching-cubes loop (``tables.DUAL_EDGE_LOOP``, ambiguous faces joined as
   in ``kernels.dual_case``), so meshes stay manifold.  Quads split on the
   diagonal whose smaller triangle is larger, decided once for both sides.
   At the border the unrefined cells keep their vertices, and the lattice
   edges that touched the region give way to their segments: this is dual
   contouring of the fine lattice with each unrefined cell's vertices
   merged, so every fragment stays closed.
4. Checks: a bigger leaf serving a label it cannot tell apart (the label
   across the edge is not at its corners, or its label has several loops)
   splits; an unrefined cell without a vertex of a fragment that needs one,
   or whose border edge would be crossed twice, joins the region.  All
   regions are built as one octree (a build costs per numpy call more than
   per cell), round after round until none grows or splits (a cell's leaves
   depend on that cell alone, so those of unchanged cells are kept); a region still
   unsettled after ``ROUNDS`` rounds, or past ``MAX_REGION_CELLS`` cells,
   is given up.  A region is kept only if, after the swap, every edge at the
   vertices it touches is used once each way by its fragment and no new
   triangle is degenerate; otherwise the lattice mesh stays.  A polygon
   whose points all lie on one feature line (an edge running beside the
   line, each leaf about it holding it) would have no area: its leaves'
   points move ``NUDGE`` of the way to their leaves' centres (1e-3 of a
   leaf, well below the 0.05 h the polytopes are met to).

Refinement runs before the junction splits of ``junctions.py``, which then
leave refined cells alone.
"""

from __future__ import annotations

import logging

import numpy as np

from . import tables
from .kernels import SUB
from .lattice_mesh import LatticeMesh

REFINE_TOL = 0.02  # crossing-plane residual (cells) above which a crowded cell is refined
SURFACE_TOL = 0.1  # the same for planes of the object's surface, which may be curved
NUDGE = 1e-3  # of the way to its leaf's centre a point of a polygon with no area moves
FLAT = 1e-5  # (cells) polygons whose triangles' doubled areas are all below FLAT**2 h^2 have none
MAX_LEVEL = 4  # leaves down to h / 16
ROUNDS = 8  # rounds of growth and forced splits before an unsettled region is given up
ROOT_STEPS = 30  # regula falsi steps (Illinois) for a leaf crossing
MAX_REGION_CELLS = 256  # a region growing past this many cells is left to the lattice mesh
TRUNCATE = 1e-3  # quadric eigenvalues below this fraction of the largest are dropped
CURVED = 1e-5  # 1 - cos of the angle between two surface normals of a cell (up to
# CREASE) above which its surface counts as curved and the cell is left alone
CREASE = 0.9  # cos of the angle past which two normals are a crease (sharp edge)

_log = logging.getLogger(__name__)
_BITS = 20
_MASK = (1 << _BITS) - 1
_C8 = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], np.int64)
# the six axis directions and the eight diagonals (unit)
_PROBES = np.concatenate(
    [np.eye(3), -np.eye(3), np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) / 3**0.5]
)
_C27 = np.array([[i, j, k] for i in range(3) for j in range(3) for k in range(3)], np.int64)
_N26 = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], np.int64)
# the 12 edges of a cell: (axis, offset of the lower end)
_EDGES = [
    (a, o)
    for a in range(3)
    for o in [
        np.eye(3, dtype=np.int64)[(a + 1) % 3] * i + np.eye(3, dtype=np.int64)[(a + 2) % 3] * j
        for j in (0, 1)
        for i in (0, 1)
    ]
]


def _key(p: np.ndarray, level: np.ndarray | int = 0) -> np.ndarray:
    """One int64 per row of non-negative integer coordinates (and a level)."""
    p = p.astype(np.int64)
    return (np.asarray(level, np.int64) << 60) | (p[..., 0] << (2 * _BITS)) | (p[..., 1] << _BITS) | p[..., 2]


def _unkey(k: np.ndarray) -> np.ndarray:
    return np.stack([(k >> (2 * _BITS)) & _MASK, (k >> _BITS) & _MASK, k & _MASK], -1)


class _Field:
    """Labels, values and wall distances of the object and pattern at fine
    lattice points (integer coordinates in units of h / 2**MAX_LEVEL, local
    frame), cached; lattice points take the lattice's labels."""

    def __init__(self, lat) -> None:
        self.lat = lat
        self.s = 1 << MAX_LEVEL
        self.keys = np.zeros(0, np.int64)
        self.labs = np.zeros(0, np.int64)
        self.evaluations = 0
        self.pattern_evaluations = 0
        self.ckeys = np.zeros(0, np.int64)  # crossings computed so far, by edge
        self.cx = np.zeros((0, 3))
        self.cn = np.zeros((0, 3))
        self.cc = np.zeros(0, bool)
        a = lat.arrays
        blocks = a["blocks"].astype(np.int64)
        self.bkeys = _key(blocks)
        self.border = np.argsort(self.bkeys)
        self.bsorted = self.bkeys[self.border]

    def pos(self, p: np.ndarray) -> np.ndarray:
        """Local positions (metres) of fine points ``p``."""
        return self.lat.lo + p.astype(np.float64) * (self.lat.h / self.s)

    def sdf(self, x: np.ndarray) -> np.ndarray:
        self.evaluations += len(x)
        return np.asarray(self.lat.shape(x), np.float64).reshape(-1)

    def cells(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.pattern_evaluations += len(x)
        return self.lat.pattern.evaluate(x)

    def _lattice_labels(self, q: np.ndarray) -> np.ndarray:
        """The lattice's labels at lattice points ``q`` (-2 where it has none)."""
        b = q // SUB
        lq = q - b * SUB
        i = np.searchsorted(self.bsorted, _key(b))
        i = np.minimum(i, len(self.bsorted) - 1)
        ok = self.bsorted[i] == _key(b)
        out = np.full(len(q), -2, np.int64)
        slot = self.border[i[ok]]
        out[ok] = self.lat.arrays["labs"][slot * 64 + lq[ok, 0] * 16 + lq[ok, 1] * 4 + lq[ok, 2]]
        return out

    def labels(self, p: np.ndarray) -> np.ndarray:
        """Labels (-1 outside the object, else the pattern cell) at fine points ``p`` (N, 3)."""
        k = _key(p)
        uk, inv = np.unique(k, return_inverse=True)
        i = np.searchsorted(self.keys, uk)
        known = np.zeros(len(uk), bool)
        if len(self.keys):
            known = (i < len(self.keys)) & (self.keys[np.minimum(i, len(self.keys) - 1)] == uk)
        new = uk[~known]
        if len(new):
            pn = _unkey(new)
            lab = np.full(len(new), -2, np.int64)
            on = np.all(pn % self.s == 0, axis=1)
            if on.any():
                lab[on] = self._lattice_labels(pn[on] // self.s)
            todo = np.flatnonzero(lab == -2)
            if len(todo):
                x = self.pos(pn[todo])
                inside = self.sdf(x) < 0
                ids = np.full(len(todo), -1, np.int64)
                if inside.any():
                    ids[inside] = self.cells(x[inside])[0]
                lab[todo] = ids
            at = np.searchsorted(self.keys, new)  # new is sorted: merge, no re-sort
            self.keys = np.insert(self.keys, at, new)
            self.labs = np.insert(self.labs, at, lab)
            i = np.searchsorted(self.keys, uk)
        return self.labs[i][inv]

    def labels_at(self, x: np.ndarray) -> np.ndarray:
        """Labels at arbitrary local points ``x`` (not cached)."""
        inside = self.sdf(x) < 0
        ids = np.full(len(x), -1, np.int64)
        if inside.any():
            ids[inside] = self.cells(x[inside])[0]
        return ids

    def signed(self, x: np.ndarray, cid: np.ndarray | None) -> np.ndarray:
        """The object's distance (``cid`` None), else the wall distance signed
        positive inside cell ``cid`` (per point)."""
        if cid is None:
            return self.sdf(x)
        ids, wall = self.cells(x)
        return np.where(ids == cid, wall, -wall)

    def cached_crossings(self, p0: np.ndarray, p1: np.ndarray, la: np.ndarray, lb: np.ndarray):
        """``crossings``, each edge computed once per call of ``refine_crowded``."""
        d = p1 - p0
        axis = np.argmax(d, axis=1)
        size = d.max(axis=1)
        k = ((((p0[:, 0] << 18) | p0[:, 1]) << 18 | p0[:, 2]) << 3 | axis) << 5 | np.log2(size).astype(np.int64)
        out_x = np.empty((len(k), 3))
        out_n = np.empty((len(k), 3))
        out_c = np.empty(len(k), bool)
        ck = self.ckeys
        i = np.searchsorted(ck, k)
        known = np.zeros(len(k), bool)
        if len(ck):
            ic = np.minimum(i, len(ck) - 1)
            known = ck[ic] == k
            out_x[known], out_n[known], out_c[known] = self.cx[ic[known]], self.cn[ic[known]], self.cc[ic[known]]
        new = np.flatnonzero(~known)
        if len(new):
            x, n, c = self.crossings(p0[new], p1[new], la[new], lb[new])
            out_x[new], out_n[new], out_c[new] = x, n, c
            kn = k[new]
            o = np.argsort(kn)
            at = np.searchsorted(ck, kn[o])
            self.ckeys = np.insert(ck, at, kn[o])
            self.cx = np.insert(self.cx, at, x[o], axis=0)
            self.cn = np.insert(self.cn, at, n[o], axis=0)
            self.cc = np.insert(self.cc, at, c[o])
        return out_x, out_n, out_c

    def crossings(self, p0: np.ndarray, p1: np.ndarray, la: np.ndarray, lb: np.ndarray):
        """Crossing points, unit normals (local frame) and cleanliness of the
        edges from fine points ``p0`` to ``p1`` (one length) with end labels
        ``la`` != ``lb``.  An edge is clean if the labels just before and
        after its crossing are its ends' (no cell hides between them)."""
        x0, x1 = self.pos(p0), self.pos(p1)
        xs = np.empty_like(x0)
        ns = np.empty_like(x0)
        clean = np.ones(len(x0), bool)
        surf = (la < 0) | (lb < 0)
        length = float(np.linalg.norm(x1[0] - x0[0])) if len(x0) else 0.0
        for sel, wall in ((np.flatnonzero(surf), False), (np.flatnonzero(~surf), True)):
            if not len(sel):
                continue
            cid = la[sel] if wall else None

            def g(x, idx, reps=1, cid=cid):
                return self.signed(x, None if cid is None else np.tile(cid[idx], reps))

            a, b = x0[sel], x1[sel]
            m = len(sel)
            every = np.arange(m)
            # +1 where the lower end's side has positive values
            sa = np.ones(m) if wall else np.where(la[sel] < 0, 1.0, -1.0)
            gab = g(np.concatenate([a, b]), every, 2)
            # the labels say which side each end is on; a value of the wrong
            # sign (a point on the surface in float64) counts as zero
            ga = np.where(gab[:m] * sa > 0, gab[:m], 0.0)
            gb = np.where(gab[m:] * sa < 0, gab[m:], 0.0)
            ta, tb = np.zeros(m), np.ones(m)
            last = np.zeros(m, np.int64)
            best_t = np.full(m, 0.5)
            best_g = np.full(m, np.inf)
            d = b - a
            act = every
            for _ in range(ROOT_STEPS):
                den = ga[act] - gb[act]
                mid = 0.5 * (ta[act] + tb[act])
                t = np.where(den != 0, ta[act] + (tb[act] - ta[act]) * ga[act] / np.where(den != 0, den, 1.0), mid)
                t = np.clip(t, ta[act], tb[act])
                gt = g(a[act] + t[:, None] * d[act], act)
                better = np.abs(gt) < best_g[act]
                best_t[act] = np.where(better, t, best_t[act])
                best_g[act] = np.where(better, np.abs(gt), best_g[act])
                pos = gt * sa[act] > 0
                # Illinois: halve the value of the end kept twice in a row
                ga[act] = np.where(pos, gt, np.where(last[act] == -1, 0.5 * ga[act], ga[act]))
                gb[act] = np.where(pos, np.where(last[act] == 1, 0.5 * gb[act], gb[act]), gt)
                last[act] = np.where(pos, 1, -1)
                ta[act] = np.where(pos, t, ta[act])
                tb[act] = np.where(pos, tb[act], t)
                act = act[(tb[act] - ta[act] > 1e-7) & (best_g[act] > 1e-7 * length)]
                if not len(act):
                    break
            x = a + best_t[:, None] * d
            # the plane's normal (its sign does not matter to the quadric),
            # central differences in one evaluation
            eps = 1e-3 * length
            off = np.concatenate([np.eye(3), -np.eye(3)]) * eps
            gv = g((x[None] + off[:, None, :]).reshape(-1, 3), every, 6).reshape(6, m)
            grad = (gv[:3] - gv[3:]).T
            nn = np.linalg.norm(grad, axis=1)
            grad = np.where(nn[:, None] > 0, grad / np.where(nn > 0, nn, 1.0)[:, None], 0.0)
            xs[sel] = x
            ns[sel] = grad
            step = 1e-3 * d
            around = self.labels_at(np.concatenate([x - step, x + step]))
            clean[sel] = (around[:m] == la[sel]) & (around[m:] == lb[sel])
        return xs, ns, clean


def _qef(x: np.ndarray, n: np.ndarray, owner: np.ndarray, count: int, lo: np.ndarray, size: float):
    """Quadric point per leaf (``owner`` of each plane, leaves 0..count-1 with
    lower corners ``lo`` (count, 3) and side ``size``), clamped to the leaf:
    the minimum-norm offset from the planes' mass point, eigenvalues under
    ``TRUNCATE`` of the largest dropped (a leaf without planes: its centre)."""
    mass = np.zeros((count, 3))
    num = np.bincount(owner, minlength=count).astype(np.float64)
    for k in range(3):
        mass[:, k] = np.bincount(owner, x[:, k], minlength=count)
    has = num > 0
    mass[has] /= num[has, None]
    mass[~has] = lo[~has] + 0.5 * size
    ata = np.zeros((count, 3, 3))
    atb = np.zeros((count, 3))
    r = np.einsum("ij,ij->i", n, x - mass[owner])
    for i in range(3):
        atb[:, i] = np.bincount(owner, n[:, i] * r, minlength=count)
        for j in range(3):
            ata[:, i, j] = np.bincount(owner, n[:, i] * n[:, j], minlength=count)
    w, v = np.linalg.eigh(ata)
    keep = w > TRUNCATE * np.maximum(w[:, -1:], 1e-300)
    inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    coef = np.einsum("mji,mj->mi", v, atb) * inv
    p = mass + np.einsum("mij,mj->mi", v, coef)
    return np.clip(p, lo, lo + size)


class _Region:
    """The octree of one region and its polygons."""

    def __init__(self, fld: _Field, cells: np.ndarray) -> None:
        self.fld = fld
        self.cells = cells  # (k, 3) lattice cells
        self.ckeys = np.sort(_key(cells))
        self.forced = np.zeros(0, np.int64)  # keys of leaves that must split

    def in_region(self, coarse: np.ndarray) -> np.ndarray:
        k = _key(coarse)
        i = np.minimum(np.searchsorted(self.ckeys, k), len(self.ckeys) - 1)
        return self.ckeys[i] == k

    def build(self, prev: _Region | None = None):
        """Leaves (level, coords, vertex, corner labels) of the region.  With
        ``prev`` (the previous round's region), the leaves of its cells that
        neither left nor gained a forced split are kept, not built again: a
        cell's leaves depend on that cell alone."""
        fld, L = self.fld, MAX_LEVEL
        h = fld.lat.h
        cur = self.cells.copy()
        out_l, out_c, out_v, out_lab = [], [], [], []
        if prev is not None:
            fk = np.setxor1d(self.forced, prev.forced)
            touched = _key(_unkey(fk) >> (fk >> 60)[:, None]) if len(fk) else np.zeros(0, np.int64)
            ck = _key(cur)
            dirty = ~np.isin(ck, prev.ckeys) | np.isin(ck, touched)
            owner = _key(prev.coord >> prev.level[:, None])
            keep = np.isin(owner, ck[~dirty])
            out_l.append(prev.level[keep])
            out_c.append(prev.coord[keep])
            out_v.append(prev.vert[keep])
            out_lab.append(prev.clabs[keep])
            cur = cur[dirty]
        for level in range(L + 1):
            if not len(cur):
                break
            size_f = 1 << (L - level)  # fine units per leaf side
            corners = (cur[:, None, :] + _C8[None]) * size_f  # (m, 8, 3) fine
            labs = fld.labels(corners.reshape(-1, 3)).reshape(-1, 8)
            # the leaves' edges between labels
            pa, pb, owner, la, lb = [], [], [], [], []
            for a, o in _EDGES:
                i0 = int(np.flatnonzero((_C8 == o).all(1))[0])
                i1 = int(np.flatnonzero((_C8 == o + np.eye(3, dtype=np.int64)[a]).all(1))[0])
                diff = np.flatnonzero(labs[:, i0] != labs[:, i1])
                pa.append(corners[diff, i0])
                pb.append(corners[diff, i1])
                owner.append(diff)
                la.append(labs[diff, i0])
                lb.append(labs[diff, i1])
            pa, pb = np.concatenate(pa), np.concatenate(pb)
            owner, la, lb = np.concatenate(owner), np.concatenate(la), np.concatenate(lb)
            # one crossing per distinct edge
            ek = np.stack([_key(pa), _key(pb)], 1)
            uk, first, inv = np.unique(ek, axis=0, return_index=True, return_inverse=True)
            inv = inv.reshape(-1)
            xs, ns, clean = fld.cached_crossings(pa[first], pb[first], la[first], lb[first])
            hidden = np.zeros(len(cur), bool)
            hidden[owner[~clean[inv]]] = True
            lo = fld.pos(cur * size_f)
            vert = _qef(xs[inv], ns[inv], owner, len(cur), lo, h / (1 << level))
            if level < L:
                # three or more labels among the leaf's corners, edge and face
                # midpoints and centre: a feature line or corner that this
                # leaf's one vertex would hold
                pts27 = (cur[:, None, :] * 2 + _C27[None]) * (size_f // 2)
                l27 = np.sort(fld.labels(pts27.reshape(-1, 3)).reshape(-1, 27), axis=1)
                nlab = 1 + (l27[:, 1:] != l27[:, :-1]).sum(1)
                split = (nlab >= 3) | hidden | np.isin(_key(cur, level), self.forced)
            else:
                split = np.zeros(len(cur), bool)
            keep = ~split
            out_l.append(np.full(int(keep.sum()), level))
            out_c.append(cur[keep])
            out_v.append(vert[keep])
            out_lab.append(labs[keep])
            cur = (cur[split][:, None, :] * 2 + _C8[None]).reshape(-1, 3)
        self.level = np.concatenate(out_l)
        self.coord = np.concatenate(out_c)
        self.vert = np.concatenate(out_v)
        self.clabs = np.concatenate(out_lab)
        self.lkeys = _key(self.coord, self.level)
        order = np.argsort(self.lkeys)
        self.lsorted = self.lkeys[order]
        self.lorder = order

    def _leaf_at(self, level: int, c: np.ndarray) -> np.ndarray:
        """Leaf index containing cell ``c`` (M, 3) of ``level``: >= 0 a leaf
        of the region, -1 outside the region, -2 split finer than ``level``."""
        out = np.full(len(c), -2, np.int64)
        inside = self.in_region(c >> level)
        out[~inside] = -1
        todo = np.flatnonzero(inside)
        for lv in range(level, -1, -1):
            if not len(todo):
                break
            k = _key(c[todo] >> (level - lv), lv)
            i = np.minimum(np.searchsorted(self.lsorted, k), len(self.lsorted) - 1)
            hit = self.lsorted[i] == k
            out[todo[hit]] = self.lorder[i[hit]]
            todo = todo[~hit]
        return out

    def join(self, leaf: np.ndarray, label: np.ndarray, cfg: np.ndarray) -> np.ndarray:
        """Per (``leaf``, ``label``, config ``cfg``), the bits of the
        ambiguous faces of the label's corners that join their two corners:
        when either leaf beside the face connects them (``tables.CONNECTED``),
        as ``kernels.dual_case``."""
        join = np.zeros(len(leaf), np.int64)
        amb = tables.AMBIGUOUS[cfg].astype(np.int64)
        eye = np.eye(3, dtype=np.int64)
        for fi in range(6):
            j = ((amb >> fi) & 1).astype(bool) & (tables.CONNECTED[cfg, fi] != 0)
            ask = np.flatnonzero(((amb >> fi) & 1).astype(bool) & ~j)
            for lv in np.unique(self.level[leaf[ask]]).tolist():
                at = ask[self.level[leaf[ask]] == lv]
                nc = self.coord[leaf[at]] + (2 * (fi % 2) - 1) * eye[fi // 2]
                nb = self._leaf_at(lv, nc)
                ok = nb >= 0
                ok[ok] = self.level[nb[ok]] == lv
                at, nb = at[ok], nb[ok]
                ncfg = ((self.clabs[nb] == label[at, None]) * _BIT).sum(1)
                j[at] = tables.CONNECTED[ncfg, fi ^ 1] != 0
            join |= j.astype(np.int64) << fi
        return join

    def polygons(self):
        """The polygons of the minimal edges between two labels: per edge, the
        leaves around it in ``kernels.ring_cell`` order (P, 4) as leaf
        indices, or -1 - i for the unrefined lattice cell ``outside[i]``
        (O, 3); and the labels at its ends (P, 2)."""
        fld, L = self.fld, MAX_LEVEL
        reps, labs2, outside, info = [], [], [], []
        eye = np.eye(3, dtype=np.int64)
        for level in np.unique(self.level).tolist():
            c = self.coord[self.level == level]
            size_f = 1 << (L - level)
            # the 12 edges of every leaf of this level at once: lower end p
            # (level units), axis, and the four cells about it
            ps, rings, axes = [], [], []
            for a, o in _EDGES:
                eb, ec = eye[(a + 1) % 3], eye[(a + 2) % 3]
                p = c + o
                ps.append(p)
                rings.append(np.stack([p, p - eb, p - eb - ec, p - ec], 1))  # ring_cell order
                axes.append(np.full(len(p), a))
            p, ring, ax = np.concatenate(ps), np.concatenate(rings), np.concatenate(axes)
            # each edge once, where it first came
            first = np.sort(np.unique(_key(p, level) * 3 + ax, return_index=True)[1])
            p, ring, ax = p[first], ring[first], ax[first]
            leaf = self._leaf_at(level, ring.reshape(-1, 3)).reshape(-1, 4)
            ok = ~(leaf == -2).any(1)  # a smaller leaf about it: not minimal
            p, ring, leaf, ax = p[ok], ring[ok], leaf[ok], ax[ok]
            ends = np.stack([p, p + eye[ax]], 1) * size_f
            lab = fld.labels(ends.reshape(-1, 3)).reshape(-1, 2)
            cross = lab[:, 0] != lab[:, 1]
            ring, leaf, lab, p, ax = ring[cross], leaf[cross], lab[cross], p[cross], ax[cross]
            outer = leaf == -1
            codes = leaf.copy()
            if outer.any():
                base = sum(len(o) for o in outside)
                codes[outer] = -1 - (base + np.arange(int(outer.sum())))
                outside.append(ring[outer] >> level)
            reps.append(codes)
            labs2.append(lab)
            info.append(np.concatenate([np.full((len(codes), 1), level), p, ax[:, None]], 1))
        if not reps:
            return np.zeros((0, 4), np.int64), np.zeros((0, 3), np.int64), np.zeros((0, 2), np.int64)
        self.info = np.concatenate(info)
        return (
            np.concatenate(reps),
            np.concatenate(outside) if outside else np.zeros((0, 3), np.int64),
            np.concatenate(labs2),
        )


def refine_crowded(lat, mesh: LatticeMesh) -> tuple[LatticeMesh, int, tuple[int, int]]:
    """Refine the problem cells of a fragment mesh (module notes).

    ``mesh``: positions in the lattice's local frame, ``vcell`` (V, 3) the
    lattice cell of each vertex.  Returns the new mesh (new faces have
    ``fedge`` -1, new vertices ``vcell`` (-1, -1, -1)), the number of
    regions refined and the evaluations spent (object, pattern).
    """
    vpos, vlab, faces, flab, other, fedge, vcell = mesh.arrays()
    a = lat.arrays
    xp, nrm = a["xp"].astype(np.float64), a["nrm"].astype(np.float64)
    h = lat.h
    corner_v = faces.reshape(-1)
    corner_e = np.repeat(fedge, 3)
    resid = np.abs(np.einsum("ij,ij->i", nrm[corner_e], vpos[corner_v] - xp[corner_e]))
    ckey = _key(vcell)
    pairs = np.unique(np.stack([ckey, vlab.astype(np.int64)], 1), axis=0)
    ucell, nfrag = np.unique(pairs[:, 0], return_counts=True)
    crowded = ucell[nfrag >= 3]
    # problem cells: three or more fragments and a crossing plane far from
    # the vertex (object surface planes count from SURFACE_TOL), or three or
    # more labels (the outside counts) and a copy of the vertex off its
    # fragment; cells where the surface is curved are left out
    elab = a["elab"]
    on_wall = (elab[corner_e, 0] >= 0) & (elab[corner_e, 1] >= 0)
    far = np.unique(ckey[corner_v[resid > np.where(on_wall, REFINE_TOL, SURFACE_TOL) * h]])
    far = far[np.isin(far, crowded)]
    surface = np.unique(ckey[corner_v[~on_wall]])
    nlab = nfrag + np.isin(ucell, surface)
    # the curvature test only where a cell could be a problem (three labels)
    sc = ckey[corner_v[~on_wall]]
    maybe = np.isin(sc, ucell[nlab >= 3])
    curved = _curved_cells(sc[maybe], corner_e[~on_wall][maybe], nrm)
    far = far[~np.isin(far, curved)]
    nlab[np.isin(ucell, curved)] = 0
    at = np.flatnonzero(np.isin(ckey, ucell[nlab >= 3]) & (vlab >= 0))
    fld = _Field(lat)
    ids, wall = fld.cells(vpos[at]) if len(at) else (np.zeros(0, np.int64), np.zeros(0))
    out = at[ids != vlab[at]]
    if len(out):
        # none of the probes about it lands in its own fragment's cell
        probes = (vpos[out][:, None, :] + REFINE_TOL * h * _PROBES[None]).reshape(-1, 3)
        pid = fld.cells(probes)[0].reshape(len(out), -1)
        out = out[~(pid == vlab[out][:, None]).any(1)]
    astray = np.unique(ckey[out])
    _log.debug("problem cells: %d far, %d astray", len(far), len(astray))
    bad = np.union1d(far, astray)
    if not len(bad):
        return mesh, 0, (fld.evaluations, fld.pattern_evaluations)
    # vertex copies by (cell, label)
    vk = np.stack([ckey, vlab.astype(np.int64)], 1)
    vorder = np.lexsort((vk[:, 1], vk[:, 0]))
    vs = vk[vorder]

    # combined key lookup: cell key and label in one sortable structure
    comb_cell = vs[:, 0]
    comb_lab = vs[:, 1]

    def find(cells_k: np.ndarray, labels: np.ndarray) -> np.ndarray:
        out = np.full(len(cells_k), -1, np.int64)
        lo_ = np.searchsorted(comb_cell, cells_k, side="left")
        hi_ = np.searchsorted(comb_cell, cells_k, side="right")
        for i in range(len(cells_k)):
            seg = slice(lo_[i], hi_[i])
            hit = np.flatnonzero(comb_lab[seg] == labels[i])
            if len(hit) == 1:
                out[i] = vorder[lo_[i] + hit[0]]
            elif len(hit) > 1:
                out[i] = -2
        return out

    # regions: the bad cells and their 26 neighbours, 26-connected
    bc = _unkey(bad)
    grown = np.unique((bc[:, None, :] + _N26[None]).reshape(-1, 3), axis=0)
    grown = grown[np.all(grown >= 0, axis=1)]
    regions = _components(grown)
    # lattice edges -> their four ring cells (for removal)
    eq, eax = a["eq"].astype(np.int64), a["eax"].astype(np.int64)
    used_e = np.unique(fedge[fedge >= 0])
    eye = np.eye(3, dtype=np.int64)
    ring_e = np.stack(
        [
            eq[used_e],
            eq[used_e] - eye[(eax[used_e] + 1) % 3],
            eq[used_e] - eye[(eax[used_e] + 1) % 3] - eye[(eax[used_e] + 2) % 3],
            eq[used_e] - eye[(eax[used_e] + 2) % 3],
        ],
        1,
    )
    ring_k = _key(ring_e)
    dead_e = np.zeros(0, np.int64)
    new_faces, new_flab, new_other, new_pos, new_lab = [], [], [], [], []
    nv0 = len(vpos)
    done = 0
    # all regions in one octree (a build costs per call more than per
    # cell), then checked and kept one by one
    res = _try_region(fld, np.concatenate(regions), find, vpos)
    for rcells, tri, tlab, toth, pos, plab in _parts(res, nv0) if res is not None else ():
        base = nv0 + sum(len(p) for p in new_pos)
        tri = np.where(tri < 0, base - 1 - tri, tri)
        rk = np.sort(_key(rcells))
        kill = used_e[np.isin(ring_k, rk).any(1)]
        kill_faces = np.isin(fedge, kill)
        if not _closed(
            faces, flab, kill_faces | np.isin(fedge, dead_e), tri, tlab, vpos, pos, new_faces, new_flab, new_pos, h
        ):
            _log.debug("region of %d cells: not closed", len(rcells))
            continue
        dead_e = np.concatenate([dead_e, kill])
        new_faces.append(tri)
        new_flab.append(tlab)
        new_other.append(toth)
        new_pos.append(pos)
        new_lab.append(plab)
        done += 1
    if not done:
        return mesh, 0, (fld.evaluations, fld.pattern_evaluations)
    keep = ~np.isin(fedge, dead_e)
    faces = np.concatenate([faces[keep]] + new_faces)
    flab = np.concatenate([flab[keep]] + [t.astype(flab.dtype) for t in new_flab])
    other = np.concatenate([other[keep]] + [t.astype(other.dtype) for t in new_other])
    fedge = np.concatenate([fedge[keep]] + [np.full(len(t), -1, fedge.dtype) for t in new_faces])
    vpos = np.concatenate([vpos] + new_pos)
    vlab = np.concatenate([vlab] + [p.astype(vlab.dtype) for p in new_lab])
    vcell = np.concatenate([vcell] + [np.full((len(p), 3), -1, vcell.dtype) for p in new_pos])
    # drop the vertices no face uses any more
    used = np.zeros(len(vpos), bool)
    used[faces.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    faces = remap[faces].astype(faces.dtype)
    out = LatticeMesh(vpos[used], vlab[used], faces, flab, other, fedge, vcell[used])
    return out, done, (fld.evaluations, fld.pattern_evaluations)


def _curved_cells(cell: np.ndarray, edge: np.ndarray, nrm: np.ndarray) -> np.ndarray:
    """Keys of the cells whose object-surface crossings (``cell`` key and
    lattice ``edge`` of each) have two normals more than ``CURVED`` apart
    but less than a crease: a curved surface no refinement can make exact."""
    pair = np.unique(np.stack([cell, edge], 1), axis=0)
    if not len(pair):
        return np.zeros(0, np.int64)
    ucell, start, count = np.unique(pair[:, 0], return_index=True, return_counts=True)
    k = int(count.max())
    slot = np.arange(len(pair)) - np.repeat(start, count)
    n = np.full((len(ucell), k, 3), np.nan)
    n[np.repeat(np.arange(len(ucell)), count), slot] = nrm[pair[:, 1]]
    cos = np.einsum("cid,cjd->cij", n, n)
    with np.errstate(invalid="ignore"):
        bent = (cos > CREASE) & (cos < 1 - CURVED)
    return ucell[bent.any((1, 2))]


def _components(cells: np.ndarray) -> list[np.ndarray]:
    """26-connected components of a set of cells."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    k = _key(cells)
    order = np.argsort(k)
    ks = k[order]
    rows, cols = [], []
    for d in _N26:
        nk = _key(cells + d) if (cells + d).min() >= 0 else None
        if nk is None:
            ok = np.all(cells + d >= 0, axis=1)
            nk = np.full(len(cells), -1, np.int64)
            nk[ok] = _key((cells + d)[ok])
        i = np.minimum(np.searchsorted(ks, nk), len(ks) - 1)
        hit = ks[i] == nk
        rows.append(np.flatnonzero(hit))
        cols.append(order[i[hit]])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(cells), len(cells)))
    n, comp = connected_components(g, directed=False)
    return [cells[comp == c] for c in range(n)]


def _parts(res, vbase):
    """The triangles and vertices of each 26-connected region of a
    :func:`_try_region` result, new vertices numbered ``-1 - i`` (``i``
    into the region's own ``pos``)."""
    rcells, tri, tlab, toth, pos, plab, pcell, tcell = res
    comps = _components(rcells)
    ck = np.concatenate([_key(c) for c in comps])
    cid = np.repeat(np.arange(len(comps)), [len(c) for c in comps])
    order = np.argsort(ck)
    vcomp = cid[order[np.searchsorted(ck[order], _key(pcell))]]
    tcomp = cid[order[np.searchsorted(ck[order], _key(tcell))]]
    for c, cells in enumerate(comps):
        vsel = np.flatnonzero(vcomp == c)
        local = np.full(len(pos), -1, np.int64)
        local[vsel] = np.arange(len(vsel))
        ts = tcomp == c
        t = tri[ts]
        t = np.where(t >= vbase, -1 - local[np.maximum(t - vbase, 0)], t)
        yield cells, t, tlab[ts], toth[ts], pos[vsel], plab[vsel]


def _without(cells: np.ndarray, near: np.ndarray, why: str) -> np.ndarray:
    """``cells`` less its 26-connected regions that hold or touch a cell of
    ``near`` (an unsettled region, given up to the lattice mesh)."""
    comps = _components(cells)
    ring = _key((near[:, None, :] + _N26[None]).reshape(-1, 3)) if len(near) else np.zeros(0, np.int64)
    ring = np.union1d(ring, _key(near))
    hit = [bool(np.isin(_key(c), ring).any()) for c in comps]
    for c in (c for c, x in zip(comps, hit, strict=True) if x):
        _log.debug("region of %d cells: %s", len(c), why)
    keep = [c for c, x in zip(comps, hit, strict=True) if not x]
    return np.concatenate(keep) if keep else np.zeros((0, 3), np.int64)


def _try_region(fld, cells, find, vpos):
    """Octree and triangles of one or more regions, grown where an unrefined
    cell lacks a vertex and split where a leaf must; the regions that have
    not settled after ``ROUNDS`` rounds, or grow past
    ``MAX_REGION_CELLS``, are left out.  None if nothing is left.  New
    vertices are numbered from ``len(vpos)``."""
    forced = np.zeros(0, np.int64)
    vbase = len(vpos)
    cells = np.unique(cells, axis=0)
    prev = None
    # after ROUNDS rounds, unsettled regions are dropped (a few more rounds
    # let the rest come out)
    for step in range(ROUNDS + 3):
        if len(cells) > MAX_REGION_CELLS:
            big = [c for c in _components(cells) if len(c) > MAX_REGION_CELLS]
            if big:
                cells = _without(cells, np.concatenate(big), "too big")
        if not len(cells):
            return None
        reg = _Region(fld, cells)
        reg.forced = forced
        reg.build(prev)
        prev = reg
        codes, outside, lab = reg.polygons()
        if not len(codes):
            _log.debug("no polygons")
            return None
        # resolve the unrefined cells' copies per side's label
        need_cells, need_lab, slots = [], [], []
        for side in range(2):
            ls = lab[:, side]
            for r in range(4):
                o = codes[:, r] < 0
                o &= ls >= 0
                if o.any():
                    oi = -1 - codes[o, r]
                    need_cells.append(_key(outside[oi]))
                    need_lab.append(ls[o])
                    slots.append((side, r, np.flatnonzero(o)))
        grow = []
        # a lattice edge on the border crossed more than once would give the
        # edge between its unrefined cells to several triangles: take them in
        out = codes < 0
        okeys = np.where(out, _key(outside[np.where(out, -1 - codes, 0)]), -1)
        okeys = np.sort(okeys, axis=1)
        distinct = ((okeys[:, 1:] != okeys[:, :-1]) & (okeys[:, 1:] >= 0)).sum(1) + (okeys[:, 0] >= 0)
        multi = np.flatnonzero(distinct >= 2)
        if len(multi):
            _, inv_m, cnt = np.unique(okeys[multi], axis=0, return_inverse=True, return_counts=True)
            rep = multi[cnt[inv_m.reshape(-1)] > 1]
            if len(rep):
                grow.append(outside[(-1 - codes[rep])[out[rep]]])
        resolved = {}
        for (side, r, rows), ck, lb in zip(slots, need_cells, need_lab, strict=True):
            v = find(ck, lb)
            bad = v < 0
            if bad.any():
                grow.append(_unkey(ck[bad]))
            resolved[(side, r)] = (rows, v)
        # leaves that must split (found whether or not some region also
        # grows: regions settle side by side)
        split = _triangles(reg, codes, lab, resolved, vpos, vbase, splits_only=True)
        if len(split):
            _log.debug("%d leaves must split", len(split))
            if step < ROUNDS:
                forced = np.union1d(forced, split)
            else:
                cells = _without(cells, _unkey(split) >> (split >> 60)[:, None], "still splitting")
        if grow:
            g = np.concatenate(grow)
            _log.debug("regions of %d cells grow by %d", len(cells), len(g))
            if step < ROUNDS:
                cells = np.unique(np.concatenate([cells, g]), axis=0)
            else:
                cells = _without(cells, g, "still growing")
        if grow or len(split):
            continue
        return _triangles(reg, codes, lab, resolved, vpos, vbase)
    return None


_RDB = np.array([0, 1, 1, 0])  # ring cell r's offset (b, c) below the edge: kernels.ring_cell
_RDC = np.array([0, 0, 1, 1])
_BIT = 1 << np.arange(8)


def _triangles(reg, codes, lab, resolved, vpos, vbase, splits_only=False):
    """Triangles of the region's polygons with the winding of
    ``kernels.write_quads``: one vertex per (leaf, label, marching-cubes
    loop), at the leaf's point.  With ``splits_only``, the keys of the
    bigger leaves that serve a label they cannot tell apart (which must
    split) instead."""
    P = len(codes)
    ids = np.full((2, P, 4), -1, np.int64)
    keys, slots, need = [], [], []
    for side in range(2):
        for r in range(4):
            rows = np.flatnonzero((lab[:, side] >= 0) & (codes[:, r] >= 0))
            if not len(rows):
                continue
            leaf = codes[rows, r]
            ls = lab[rows, side]
            cfg = ((reg.clabs[leaf] == ls[:, None]) * _BIT).sum(1)
            own = reg.level[leaf] == reg.info[rows, 0]
            # the edge is one of the leaf's own: its loop there
            kk = 4 * reg.info[rows, 4] + _RDB[r] + 2 * _RDC[r]
            join = np.zeros(len(rows), np.int64)
            amb = np.flatnonzero(own & (tables.AMBIGUOUS[cfg] != 0)) if not splits_only else []
            if len(amb):
                join[amb] = reg.join(leaf[amb], ls[amb], cfg[amb])
            loop = tables.DUAL_EDGE_LOOP[64 * cfg + join, kk].astype(np.int64)
            # a smaller leaf's edge on this leaf's side: the label's one loop
            # here; a leaf with several, or that does not see the label across
            # the edge, must split
            count = tables.DUAL_LOOP_COUNT[64 * cfg]
            sees = (reg.clabs[leaf] == lab[rows, 1 - side][:, None]).any(1)
            bad = ~own & ((count != 1) | ~sees) & (reg.level[leaf] < MAX_LEVEL)
            need.append(reg.lkeys[leaf[bad]])
            loop = np.where(own, loop, np.where(count == 1, 0, -1))
            keys.append(np.stack([leaf, ls, loop], 1))
            slots.append((side, r, rows))
        for r in range(4):
            got = resolved.get((side, r))
            if got is not None:
                ids[side, got[0], r] = got[1]
    if splits_only:
        return np.unique(np.concatenate(need)) if need else np.zeros(0, np.int64)
    if not keys:
        return None
    uk, inv = np.unique(np.concatenate(keys), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    at = 0
    for side, r, rows in slots:
        ids[side, rows, r] = vbase + inv[at : at + len(rows)]
        at += len(rows)
    new_pos = reg.vert[uk[:, 0]]
    allpos = np.concatenate([vpos, new_pos])
    # a polygon whose points all lie on one feature line (an edge running
    # beside it, every leaf about it holding the line) has no area either
    # way: its leaves' points move NUDGE of the way to their leaves' centres
    flat = []
    for side in range(2):
        q = ids[side, lab[:, side] >= 0]
        q = q[(q >= 0).all(1)]
        pr = allpos[np.where(q >= vbase, q - vbase + len(vpos), q)]
        big = np.maximum(_areas(pr[:, 0], pr[:, 1], pr[:, 2]), _areas(pr[:, 0], pr[:, 2], pr[:, 3]))
        big = np.maximum(big, np.maximum(_areas(pr[:, 0], pr[:, 1], pr[:, 3]), _areas(pr[:, 1], pr[:, 2], pr[:, 3])))
        flat.append(q[big <= (FLAT * reg.fld.lat.h) ** 2].reshape(-1))
    flat = np.concatenate(flat)
    flat = np.unique(flat[flat >= vbase]) - vbase
    if len(flat):
        leaf = uk[flat, 0]
        lv = reg.level[leaf]
        centre = reg.fld.lat.lo + (reg.coord[leaf] + 0.5) * (reg.fld.lat.h / (1 << lv))[:, None]
        new_pos[flat] += NUDGE * (centre - new_pos[flat])
        allpos = np.concatenate([vpos, new_pos])
    tri, tlab, toth, tpoly = [], [], [], []
    for side in range(2):
        rows = np.flatnonzero(lab[:, side] >= 0)
        q = ids[side, rows]
        # merge repeated vertices (a bigger leaf or one unrefined cell twice)
        dup = q == np.roll(q, 1, axis=1)
        nd = 4 - dup.sum(1)
        q4 = q[nd == 4]
        pr = allpos[np.where(q4 >= vbase, q4 - vbase + len(vpos), q4)]
        # the diagonal whose smaller triangle is the larger (no sliver along
        # a feature line), decided in ring order so both sides agree
        a02 = np.minimum(_areas(pr[:, 0], pr[:, 1], pr[:, 2]), _areas(pr[:, 0], pr[:, 2], pr[:, 3]))
        a13 = np.minimum(_areas(pr[:, 0], pr[:, 1], pr[:, 3]), _areas(pr[:, 1], pr[:, 2], pr[:, 3]))
        d02 = a02 >= a13
        split02 = np.stack([q4[:, [0, 1, 2]], q4[:, [0, 2, 3]]], 1)
        split13 = np.stack([q4[:, [0, 1, 3]], q4[:, [1, 2, 3]]], 1)
        t4 = np.where(d02[:, None, None], split02, split13).reshape(-1, 3)
        t3 = q[nd == 3][~dup[nd == 3]].reshape(-1, 3)
        t = np.concatenate([t3, t4])
        if side == 1:
            t = t[:, ::-1]  # the far side's fragment: wound the other way
        rr = np.concatenate([rows[nd == 3], np.repeat(rows[nd == 4], 2)])
        tpoly.append(rr)
        tri.append(t)
        tlab.append(lab[rr, side])
        toth.append(lab[rr, 1 - side])
    tri = np.concatenate(tri)
    if not len(tri):
        return None
    # the lattice cell of each new vertex and of a leaf about each triangle's edge
    pcell = reg.coord[uk[:, 0]] >> reg.level[uk[:, 0], None]
    tpoly = np.concatenate(tpoly)
    leaf = codes[tpoly, np.argmax(codes[tpoly] >= 0, axis=1)]
    tcell = reg.coord[leaf] >> reg.level[leaf, None]
    return reg.cells, tri, np.concatenate(tlab), np.concatenate(toth), new_pos, uk[:, 1], pcell, tcell


def _areas(a, b, c) -> np.ndarray:
    return np.linalg.norm(np.cross(b - a, c - a), axis=-1)


def _closed(faces, flab, removed, tri, tlab, vpos, pos, prev_faces, prev_flab, prev_pos, h) -> bool:
    """Whether swapping the ``removed`` faces for ``tri`` keeps every edge at
    the vertices it touches used once each way by its fragment, with no
    degenerate new triangle."""
    allpos = np.concatenate([vpos, *prev_pos, pos])
    if not len(tri):
        return False
    t = allpos[tri]
    if _areas(t[:, 0], t[:, 1], t[:, 2]).min() <= (1e-6 * h) ** 2:
        _log.debug("degenerate triangles")
        return False
    touched = np.unique(np.concatenate([tri.reshape(-1), faces[removed].reshape(-1)]))
    kept = faces[~removed]
    near = np.isin(kept, touched).any(1)
    fs = np.concatenate([kept[near].astype(np.int64), *prev_faces, tri])
    fl = np.concatenate([flab[~removed][near].astype(np.int64), *prev_flab, tlab]).astype(np.int64)
    # directed edges with an end among the touched vertices, one key each
    u = fs.reshape(-1)
    v = np.roll(fs, -1, axis=1).reshape(-1)
    lab = np.repeat(fl, 3) + 1
    sel = np.isin(u, touched) | np.isin(v, touched)
    u, v, lab = u[sel], v[sel], lab[sel]
    nv = len(allpos)
    if (int(lab.max()) + 1) * nv * nv >= 2**62:
        raise MemoryError("refine: too many vertices to key their edges")
    fwd = np.sort((lab * nv + u) * nv + v)
    if (np.diff(fwd) == 0).any():
        _log.debug("an edge used twice the same way")
        return False
    back = np.sort((lab * nv + v) * nv + u)
    ok = np.array_equal(fwd, back)
    if not ok:
        _log.debug("an edge used one way only")
    return ok
