"""Adaptive refinement where fragments crowd into a lattice cell.

Fragment meshing places one vertex per lattice cell (``fragments.py``).
Where four or five pattern cells meet within a lattice cell or two (two or
more Voronoi vertices closer than a cell, or one beside a corner of the
object), no single point per cell lies on all the walls, and the vertex sits
a good part of a cell off some fragment.  Such cells are refined:

1. Problem cells: three or more fragments, and a crossing plane of the cell
   more than ``REFINE_TOL`` cells from its vertex.  Each, with its 26
   neighbours, joins a region (regions are 26-connected).
2. Octree: every cell of a region splits in eight; a leaf with three or more
   labels at its corners whose quadric vertex stays more than ``LEAF_TOL``
   leaf sizes off one of its crossing planes splits again, down to
   ``h / 2**MAX_LEVEL``.  Corner labels come from the lattice at lattice
   points (so the region meets the rest exactly) and from fresh evaluations
   elsewhere (float64); each leaf edge between two labels gets a crossing
   (regula falsi on the object's distance or the signed wall distance) and a
   normal (central differences), and each leaf one vertex from the quadric
   of its own edges' crossings (Ju et al., "Dual contouring of Hermite
   data", 2002), clamped to the leaf.
3. Polygons: every minimal edge (an edge of a leaf not split by a smaller
   leaf) between two labels gives one polygon of the leaves around it, a
   quad or, where two of them are one bigger leaf or one unrefined cell
   outside the region, a triangle; seen from each labelled end with the
   same winding rule as the lattice (``kernels.write_quads``).  At the
   region's border the unrefined cells keep their vertices, and the lattice
   edges that touched the region give way to their segments.  This is the
   dual contouring of the fine lattice with the vertices of each unrefined
   cell merged, so every fragment stays closed.
4. Checks: where an unrefined cell has no vertex of a fragment that needs
   one, it joins the region (up to ``GROW_STEPS`` times).  A region is kept
   only if, after the swap, every edge at its vertices is used once each way
   by its fragment and no new triangle is degenerate; otherwise the lattice
   mesh stays there.
"""

from __future__ import annotations

import numpy as np

from . import tables
from .kernels import SUB

REFINE_TOL = 0.02  # crossing-plane residual (cells) above which a crowded cell is refined
LEAF_TOL = 0.01  # the same (leaf sizes) above which a crowded leaf splits again
MAX_LEVEL = 4  # leaves down to h / 16
SPLIT_ON_RESIDUAL = False
GROW_STEPS = 4  # times a region may take in a neighbour that lacks a vertex
ROOT_STEPS = 30  # regula falsi steps (Illinois) for a leaf crossing
MAX_REGION_CELLS = 512  # a region growing past this many cells is left to the lattice mesh
TRUNCATE = 1e-3  # quadric eigenvalues below this fraction of the largest are dropped

_BITS = 20
_MASK = (1 << _BITS) - 1
_C8 = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], np.int64)
_C27 = np.array([[i, j, k] for i in range(3) for j in range(3) for k in range(3)], np.int64)
_N26 = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], np.int64)
# the 12 edges of a cell: (axis, offset of the lower end)
_EDGES = [(a, o) for a in range(3) for o in
          [np.eye(3, dtype=np.int64)[(a + 1) % 3] * i + np.eye(3, dtype=np.int64)[(a + 2) % 3] * j
           for j in (0, 1) for i in (0, 1)]]  # fmt: skip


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
            keys = np.concatenate([self.keys, new])
            labs = np.concatenate([self.labs, lab])
            order = np.argsort(keys)
            self.keys, self.labs = keys[order], labs[order]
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

    def crossings(self, p0: np.ndarray, p1: np.ndarray, la: np.ndarray, lb: np.ndarray):
        """Crossing points and unit normals (local frame) of the edges from
        fine points ``p0`` to ``p1`` with end labels ``la`` != ``lb``."""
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

            def g(x, cid=cid):
                return self.signed(x, cid)

            a, b = x0[sel], x1[sel]
            # +1 where the lower end's side has positive values
            sa = np.ones(len(sel)) if wall else np.where(la[sel] < 0, 1.0, -1.0)
            ga, gb = g(a), g(b)
            # the labels say which side each end is on; a value of the wrong
            # sign (a point on the surface in float64) counts as zero
            ga = np.where(ga * sa > 0, ga, 0.0)
            gb = np.where(gb * sa < 0, gb, 0.0)
            ta, tb = np.zeros(len(sel)), np.ones(len(sel))
            last = np.zeros(len(sel), np.int64)
            best_t = np.full(len(sel), 0.5)
            best_g = np.full(len(sel), np.inf)
            d = b - a
            for _ in range(ROOT_STEPS):
                den = ga - gb
                t = np.where(den != 0, ta + (tb - ta) * ga / np.where(den != 0, den, 1.0), 0.5 * (ta + tb))
                t = np.clip(t, ta, tb)
                gt = g(a + t[:, None] * d)
                better = np.abs(gt) < best_g
                best_t = np.where(better, t, best_t)
                best_g = np.where(better, np.abs(gt), best_g)
                pos = gt * sa > 0
                # Illinois: halve the value of the end kept twice in a row
                ga = np.where(pos, gt, np.where(last == -1, 0.5 * ga, ga))
                gb = np.where(pos, np.where(last == 1, 0.5 * gb, gb), gt)
                last = np.where(pos, 1, -1)
                ta = np.where(pos, t, ta)
                tb = np.where(pos, tb, t)
                if np.all((tb - ta <= 1e-7) | (best_g <= 1e-9 * length)):
                    break
            x = a + best_t[:, None] * d
            # the plane's normal (its sign does not matter to the quadric)
            eps = 1e-3 * length
            grad = np.zeros_like(x)
            for k in range(3):
                off = np.zeros(3)
                off[k] = eps
                grad[:, k] = g(x + off) - g(x - off)
            nn = np.linalg.norm(grad, axis=1)
            grad = np.where(nn[:, None] > 0, grad / np.where(nn > 0, nn, 1.0)[:, None], 0.0)
            xs[sel] = x
            ns[sel] = grad
            # a crossing of some other cell's wall (a cell hiding between the
            # ends): the labels just before and after it are not the ends'
            step = 1e-3 * d
            before = self.labels_at(x - step)
            after = self.labels_at(x + step)
            clean[sel] = (before == la[sel]) & (after == lb[sel])
        return xs, ns, clean


def _qef(x: np.ndarray, n: np.ndarray, owner: np.ndarray, count: int, lo: np.ndarray, size: float):
    """Quadric point per leaf (``owner`` of each plane, leaves 0..count-1 with
    lower corners ``lo`` (count, 3) and side ``size``), clamped to the leaf,
    and the largest plane residual there."""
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
    p = np.clip(p, lo, lo + size)
    res = np.zeros(count)
    np.maximum.at(res, owner, np.abs(np.einsum("ij,ij->i", n, p[owner] - x)))
    return p, res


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

    def build(self):
        """Leaves (level, coords, vertex) of the region."""
        fld, L = self.fld, MAX_LEVEL
        h = fld.lat.h
        cur = (self.cells[:, None, :] * 2 + _C8[None]).reshape(-1, 3)
        out_l, out_c, out_v, out_lab = [], [], [], []
        for level in range(1, L + 1):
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
            xs, ns, clean = fld.crossings(pa[first], pb[first], la[first], lb[first])
            hidden = np.zeros(len(cur), bool)
            hidden[owner[~clean[inv]]] = True
            lo = fld.pos(cur * size_f)
            vert, res = _qef(xs[inv], ns[inv], owner, len(cur), lo, h / (1 << level))
            if level < L:
                # three or more labels among the leaf's corners, edge and face
                # midpoints and centre: a feature line or corner that this
                # leaf's one vertex would hold
                pts27 = (cur[:, None, :] * 2 + _C27[None]) * (size_f // 2)
                l27 = np.sort(fld.labels(pts27.reshape(-1, 3)).reshape(-1, 27), axis=1)
                nlab = 1 + (l27[:, 1:] != l27[:, :-1]).sum(1)
                split = (nlab >= 3) & (res > LEAF_TOL * h / (1 << level)) if SPLIT_ON_RESIDUAL else nlab >= 3
                split |= np.isin(_key(cur, level), self.forced) | hidden
            else:
                split = np.zeros(len(cur), bool)
            keep = ~split
            out_l.append(np.full(int(keep.sum()), level))
            out_c.append(cur[keep])
            out_v.append(vert[keep])
            out_lab.append(labs[keep])
            cur = (cur[split][:, None, :] * 2 + _C8[None]).reshape(-1, 3)
            if not len(cur):
                break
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
        for lv in range(level, 0, -1):
            if not len(todo):
                break
            k = _key(c[todo] >> (level - lv), lv)
            i = np.minimum(np.searchsorted(self.lsorted, k), len(self.lsorted) - 1)
            hit = self.lsorted[i] == k
            out[todo[hit]] = self.lorder[i[hit]]
            todo = todo[~hit]
        return out

    def loop(self, leaf: int, label: int, kk: int) -> int:
        """The marching-cubes loop (``tables.DUAL_EDGE_LOOP``) of ``label``'s
        corners in ``leaf`` that holds cube edge ``kk``: ambiguous faces join
        their corners when either leaf beside them connects them."""
        cfg = int(np.dot(self.clabs[leaf] == label, 1 << np.arange(8)))
        join = 0
        amb = int(tables.AMBIGUOUS[cfg])
        for fi in range(6):
            if not (amb >> fi) & 1:
                continue
            j = int(tables.CONNECTED[cfg, fi])
            if not j:
                lv = int(self.level[leaf])
                nc = self.coord[leaf] + (2 * (fi % 2) - 1) * np.eye(3, dtype=np.int64)[fi // 2]
                nb = int(self._leaf_at(lv, nc[None])[0])
                if nb >= 0 and self.level[nb] == lv:
                    ncfg = int(np.dot(self.clabs[nb] == label, 1 << np.arange(8)))
                    j = int(tables.CONNECTED[ncfg, fi ^ 1])
            if j:
                join |= 1 << fi
        return int(tables.DUAL_EDGE_LOOP[64 * cfg + join, kk])

    def polygons(self):
        """The polygons of the minimal edges between two labels: per edge, the
        leaves around it in ``kernels.ring_cell`` order (P, 4) as leaf
        indices, or -1 - i for the unrefined lattice cell ``outside[i]``
        (O, 3); and the labels at its ends (P, 2)."""
        fld, L = self.fld, MAX_LEVEL
        reps, labs2, outside, info = [], [], [], []
        seen = set()
        for level in np.unique(self.level).tolist():
            sel = np.flatnonzero(self.level == level)
            c = self.coord[sel]
            size_f = 1 << (L - level)
            for a, o in _EDGES:
                b_, c_ = (a + 1) % 3, (a + 2) % 3
                eb = np.eye(3, dtype=np.int64)[b_]
                ec = np.eye(3, dtype=np.int64)[c_]
                p = c + o  # lower end, level units
                ring = np.stack([p, p - eb, p - eb - ec, p - ec], 1)  # ring_cell order
                leaf = self._leaf_at(level, ring.reshape(-1, 3)).reshape(-1, 4)
                ok = ~(leaf == -2).any(1)
                if not ok.any():
                    continue
                p, ring, leaf = p[ok], ring[ok], leaf[ok]
                ek = _key(p, level) * 3 + a
                new = np.array([k not in seen for k in ek.tolist()])
                seen.update(ek[new].tolist())
                p, ring, leaf = p[new], ring[new], leaf[new]
                ends = np.stack([p, p + np.eye(3, dtype=np.int64)[a]], 1) * size_f
                lab = fld.labels(ends.reshape(-1, 3)).reshape(-1, 2)
                cross = lab[:, 0] != lab[:, 1]
                ring, leaf, lab = ring[cross], leaf[cross], lab[cross]
                outer = leaf == -1
                codes = leaf.copy()
                if outer.any():
                    cells = ring[outer] >> level
                    base = sum(len(o) for o in outside)
                    codes[outer] = -1 - (base + np.arange(int(outer.sum())))
                    outside.append(cells)
                reps.append(codes)
                labs2.append(lab)
                info.append(np.concatenate([np.full((len(codes), 1), level), p[cross], np.full((len(codes), 1), a)], 1))
        if not reps:
            return np.zeros((0, 4), np.int64), np.zeros((0, 3), np.int64), np.zeros((0, 2), np.int64)
        self.info = np.concatenate(info)
        return np.concatenate(reps), np.concatenate(outside) if outside else np.zeros((0, 3), np.int64), \
            np.concatenate(labs2)


def refine_crowded(lat, vpos, vlab, faces, flab, other, fedge, vcell):
    """Refine the problem cells of a fragment mesh (module notes).

    ``vpos`` (V, 3) local positions, ``vlab`` (V,), ``faces`` (F, 3),
    ``flab`` / ``other`` (F,), ``fedge`` (F,) the lattice crossing edge of
    each face, ``vcell`` (V, 3) the lattice cell of each vertex.  Returns
    the new arrays (new faces have ``fedge`` -1, new vertices ``vcell``
    (-1, -1, -1)), the number of regions refined and the evaluations spent
    (object, pattern).
    """
    a = lat.arrays
    xp, nrm = a["xp"].astype(np.float64), a["nrm"].astype(np.float64)
    h = lat.h
    corner_v = faces.reshape(-1)
    corner_e = np.repeat(fedge, 3)
    resid = np.abs(np.einsum("ij,ij->i", nrm[corner_e], vpos[corner_v] - xp[corner_e]))
    ckey = _key(vcell)
    # problem cells: three or more fragments and a far crossing plane
    bad = np.unique(ckey[corner_v[resid > REFINE_TOL * h]])
    if not len(bad):
        return vpos, vlab, faces, flab, other, fedge, vcell, 0, (0, 0)
    pairs = np.unique(np.stack([ckey, vlab.astype(np.int64)], 1), axis=0)
    ucell, nfrag = np.unique(pairs[:, 0], return_counts=True)
    crowded = ucell[nfrag >= 3]
    bad = bad[np.isin(bad, crowded)]
    if not len(bad):
        return vpos, vlab, faces, flab, other, fedge, vcell, 0, (0, 0)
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
    fld = _Field(lat)
    # lattice edges -> their four ring cells (for removal)
    eq, eax = a["eq"].astype(np.int64), a["eax"].astype(np.int64)
    used_e = np.unique(fedge[fedge >= 0])
    eye = np.eye(3, dtype=np.int64)
    ring_e = np.stack([eq[used_e], eq[used_e] - eye[(eax[used_e] + 1) % 3],
                       eq[used_e] - eye[(eax[used_e] + 1) % 3] - eye[(eax[used_e] + 2) % 3],
                       eq[used_e] - eye[(eax[used_e] + 2) % 3]], 1)  # fmt: skip
    ring_k = _key(ring_e)
    taken = np.zeros(0, np.int64)  # cells of accepted regions
    dead_e = np.zeros(0, np.int64)
    new_faces, new_flab, new_other, new_pos, new_lab = [], [], [], [], []
    nv0 = len(vpos)
    done = 0
    for cells in regions:
        res = _try_region(fld, cells, find, taken, vpos, nv0 + sum(len(p) for p in new_pos))
        if res is None:
            _debug("region failed", len(cells))
            continue
        rcells, tri, tlab, toth, pos, plab = res
        rk = np.sort(_key(rcells))
        kill = used_e[np.isin(ring_k, rk).any(1)]
        kill_faces = np.isin(fedge, kill)
        if not _closed(faces, flab, kill_faces | np.isin(fedge, dead_e), tri, tlab, vpos, pos, new_faces,
                       new_flab, new_pos, h):
            _debug("region not closed", len(rcells))
            continue
        taken = np.concatenate([taken, rk])
        dead_e = np.concatenate([dead_e, kill])
        new_faces.append(tri)
        new_flab.append(tlab)
        new_other.append(toth)
        new_pos.append(pos)
        new_lab.append(plab)
        done += 1
    if not done:
        return vpos, vlab, faces, flab, other, fedge, vcell, 0, (fld.evaluations, fld.pattern_evaluations)
    keep = ~np.isin(fedge, dead_e)
    faces = np.concatenate([faces[keep]] + new_faces)
    flab = np.concatenate([flab[keep]] + [t.astype(flab.dtype) for t in new_flab])
    other = np.concatenate([other[keep]] + [t.astype(other.dtype) for t in new_other])
    fedge = np.concatenate([fedge[keep]] + [np.full(len(t), -1, fedge.dtype) for t in new_faces])
    vpos = np.concatenate([vpos] + new_pos)
    vlab = np.concatenate([vlab] + [p.astype(vlab.dtype) for p in new_lab])
    vcell = np.concatenate([vcell] + [np.full((len(p), 3), -1, vcell.dtype) for p in new_pos])
    import os
    if os.environ.get("REFINE_DEBUG"):
        np.save("/tmp/refine_new.npy", np.concatenate(new_pos) + 0)
        np.save("/tmp/refine_lo.npy", lat.lo)
    # drop the vertices no face uses any more
    used = np.zeros(len(vpos), bool)
    used[faces.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    faces = remap[faces].astype(faces.dtype)
    return (vpos[used], vlab[used], faces, flab, other, fedge, vcell[used], done,
            (fld.evaluations, fld.pattern_evaluations))


def _debug(*a):
    import os
    if os.environ.get("REFINE_DEBUG"):
        print("refine:", *a)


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


def _try_region(fld, cells, find, taken, vpos, vbase):
    """Octree and triangles of one region, grown where an unrefined cell
    lacks a vertex; None if it cannot be made."""
    forced = np.zeros(0, np.int64)
    for _ in range(GROW_STEPS + MAX_LEVEL + 1):
        if len(cells) > MAX_REGION_CELLS or np.isin(_key(cells), taken).any():
            _debug("too big or overlapping", len(cells))
            return None
        reg = _Region(fld, cells)
        reg.forced = forced
        reg.build()
        codes, outside, lab = reg.polygons()
        if not len(codes):
            _debug("no polygons")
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
        if grow:
            _debug("grow", len(cells), sum(len(g) for g in grow))
            cells = np.unique(np.concatenate([cells] + grow), axis=0)
            continue
        out = _triangles(reg, codes, lab, resolved, vpos, vbase)
        _DBG.setdefault("regs", []).append(reg) if False else None
        _REGS.append(reg)
        if out is not None and isinstance(out[0], str):
            _debug("split", len(out[1]))
            forced = np.union1d(forced, out[1])
            continue
        return out
    return None


_DBG: dict = {}
_REGS: list = []


def _triangles(reg, codes, lab, resolved, vpos, vbase):
    """Triangles of the region's polygons with the winding of
    ``kernels.write_quads``; new vertices are one copy per (leaf, label)."""
    P = len(codes)
    need: list[int] = []
    _DBG.clear()
    _DBG.update(reg=reg, codes=codes, lab=lab, vbase=vbase)
    tri, tlab, toth = [], [], []
    new_pos, new_lab = [], []
    copy: dict[tuple[int, int], int] = {}
    for side in range(2):
        ls = lab[:, side]
        rows = np.flatnonzero(ls >= 0)
        ids = np.full((P, 4), -1, np.int64)
        for r in range(4):
            leaf = codes[:, r] >= 0
            sel = rows[leaf[rows]]
            for i in sel.tolist():
                leaf = int(codes[i, r])
                if reg.level[leaf] == reg.info[i, 0]:
                    # the edge is one of the leaf's own: its loop there
                    a = int(reg.info[i, 4])
                    loop = reg.loop(leaf, int(ls[i]), 4 * a + int(r in (1, 2)) + 2 * int(r >= 2))
                else:
                    # a smaller leaf's edge on this leaf's side: the label's
                    # one loop here; a leaf that has several, or none (a
                    # label its corners do not see), must split
                    cfg = int(np.dot(reg.clabs[leaf] == ls[i], 1 << np.arange(8)))
                    count = int(tables.DUAL_LOOP_COUNT[64 * cfg])
                    sees = (reg.clabs[leaf] == lab[i, 1 - side]).any()
                    if (count != 1 or not sees) and reg.level[leaf] < MAX_LEVEL:
                        need.append(int(reg.lkeys[leaf]))
                    loop = 0 if count == 1 else -1
                key = (leaf, int(ls[i]), loop)
                v = copy.get(key)
                if v is None:
                    v = vbase + len(new_pos)
                    copy[key] = v
                    new_pos.append(reg.vert[leaf])
                    new_lab.append(key[1])
                ids[i, r] = v
            got = resolved.get((side, r))
            if got is not None:
                ids[got[0], r] = got[1]
        for i in rows.tolist():
            q = ids[i].tolist()
            if side == 1:
                q = q[::-1]
            # merge repeated vertices (a bigger leaf or one unrefined cell twice)
            ring = [v for j, v in enumerate(q) if v != q[j - 1]]
            if len(ring) < 3:
                continue
            def at(v):
                return vpos[v] if v < vbase else new_pos[v - vbase]
            if len(ring) == 3:
                ts = [ring]
            else:
                # the diagonal whose smaller triangle is the larger (no
                # sliver along a feature line); the same from both sides
                pr = [at(v) for v in ring]
                a02 = min(_area(pr[0], pr[1], pr[2]), _area(pr[0], pr[2], pr[3]))
                a13 = min(_area(pr[0], pr[1], pr[3]), _area(pr[1], pr[2], pr[3]))
                if a02 > a13 or (a02 == a13 and side == 0):
                    ts = [[ring[0], ring[1], ring[2]], [ring[0], ring[2], ring[3]]]
                else:
                    ts = [[ring[0], ring[1], ring[3]], [ring[1], ring[2], ring[3]]]
            for t in ts:
                _DBG.setdefault("tp", []).append((i, side))
                tri.append(t)
                tlab.append(int(ls[i]))
                toth.append(int(lab[i, 1 - side]))
    if need:
        return ("split", np.unique(np.array(need, np.int64)))
    _DBG["copy"] = {v: k for k, v in copy.items()}
    _DBG["tri"] = np.array(tri)
    if not tri:
        return None
    pos = np.array(new_pos, np.float64).reshape(-1, 3)
    return (reg.cells, np.array(tri, np.int64), np.array(tlab, np.int64), np.array(toth, np.int64), pos,
            np.array(new_lab, np.int64))


def _explain(e):
    import os
    if not os.environ.get("REFINE_DEBUG"):
        return
    lab, u, v = e.tolist()
    T = _DBG["tri"]
    reg = _DBG["reg"]
    for ti in np.flatnonzero((T == u).any(1) & (T == v).any(1)):
        i, side = _DBG["tp"][ti]
        print("  tri", T[ti].tolist(), "poly", reg.info[i].tolist(), "side", side, "codes", _DBG["codes"][i].tolist(),
              "labs", _DBG["lab"][i].tolist())
    for w in (u, v):
        k = _DBG["copy"].get(w)
        if k is not None:
            print("  vertex", w, "leaf", k[0], "level", reg.level[k[0]], reg.coord[k[0]].tolist(), "label", k[1])
        else:
            print("  vertex", w, "old")


def _area(a, b, c) -> float:
    return float(np.linalg.norm(np.cross(b - a, c - a)))


def _closed(faces, flab, removed, tri, tlab, vpos, pos, prev_faces, prev_flab, prev_pos, h) -> bool:
    """Whether swapping ``removed`` faces for ``tri`` keeps every edge at the
    touched vertices used once each way by its fragment, with no degenerate
    new triangle."""
    allpos = np.concatenate([vpos, *prev_pos, pos])
    t = allpos[tri]
    area = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    if not len(tri) or area.min() <= (1e-6 * h) ** 2:
        _debug("degenerate", int((area <= (1e-6 * h) ** 2).sum()), "of", len(tri))
        for i in np.flatnonzero(area <= (1e-6 * h) ** 2)[:2]:
            _debug(tri[i].tolist(), len(vpos), (t[i] / h).round(4).tolist())
            j, side = _DBG["tp"][i]
            reg = _DBG["reg"]
            cod = _DBG["codes"][j]
            _debug("  poly", reg.info[j].tolist(), "side", side, "codes", cod.tolist(), "labs", _DBG["lab"][j].tolist(),
                   "levels", [int(reg.level[c]) if c >= 0 else -1 for c in cod])
            for c in cod:
                if c >= 0:
                    _debug("    leaf", int(c), reg.coord[c].tolist(), reg.clabs[c].tolist(), (reg.vert[c] / h).round(4).tolist())
        return False
    touched = np.unique(np.concatenate([tri.reshape(-1), faces[removed].reshape(-1)]))
    kept = faces[~removed]
    kept_lab = flab[~removed]
    near = np.isin(kept, touched).any(1)
    fs = np.concatenate([kept[near]] + prev_faces + [tri])
    fl = np.concatenate([kept_lab[near].astype(np.int64)] + [p.astype(np.int64) for p in prev_flab]
                        + [tlab.astype(np.int64)])  # fmt: skip
    # directed edges with an end among the touched vertices
    u = fs.reshape(-1)
    v = np.roll(fs, -1, axis=1).reshape(-1)
    lab = np.repeat(fl, 3)
    sel = np.isin(u, touched) | np.isin(v, touched)
    u, v, lab = u[sel], v[sel], lab[sel]
    d = np.stack([lab, u, v], 1)
    r = np.stack([lab, v, u], 1)
    ud, cnt = np.unique(d, axis=0, return_counts=True)
    if (cnt != 1).any():
        _debug("repeated directed edges", int((cnt != 1).sum()), ud[cnt != 1][:5].tolist(), len(vpos))
        _explain(ud[cnt != 1][0])
        return False
    # every directed edge has its reverse
    both = np.concatenate([ud, np.unique(r, axis=0)])
    ub, c2 = np.unique(both, axis=0, return_counts=True)
    if not (c2 == 2).all():
        _debug("unpaired edges", int((c2 != 2).sum()), ub[c2 != 2][:6].tolist(), len(vpos))
    return bool((c2 == 2).all())
