"""The sparse lattice shared by object and fragment meshing.

Steps (each a Taichi kernel from ``kernels/`` but the culling, which is
three small evaluations):

1. Cull: blocks of 32 cells, then 8, then sub-blocks of 4, are kept only
   where ``|f(centre)| <= L * half-diagonal`` (L: the shape's Lipschitz
   bound), so no block that can hold surface is dropped.
2. Sample every lattice point of the kept sub-blocks once, plus the points
   on their upper faces that belong to culled neighbours ("ghosts"); a
   point inside the object also gets its pattern cell (fragments).  Each
   kept sub-block gets the slots of its seven upper neighbours, so the
   kernels below reach a cell's corners without a table lookup.
3. Classify: per lattice point, its crossing edges along x, y, z (ends of
   different labels) and, for marching cubes, the case of the cell at it.
   Crossing edges then get a crossing point (surface: linear guess, one
   evaluation and a secant step; wall between two cells: regula falsi on the
   signed wall distance) and, for dual methods, a normal.  Dual contouring
   refines surface crossings: where the sampled lattice values show the
   field smooth about the edge (or linear on one side of a crease at both
   ends), their differences give the gradient, a cubic Hermite fit the
   crossing and one evaluation a Newton correction; elsewhere regula falsi
   to 1e-4 h and tetrahedral differences.
4. Cells: marching cubes writes each cell's triangles from its case; dual
   methods take, per cell and per label present, the marching-cubes loops
   of that label's corners (``tables.py``) and place one vertex per loop.

Everything happens in a frame centred on the bounds, so float32 keeps its
precision far from the origin.  Working arrays come from a per-thread
scratch pool (``_Scratch``), reused from one call to the next.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._memory import check_budget
from ..backends.taichi_backend import DTYPES, compiled, evaluate_taichi
from ..patterns.base import Pattern
from ..sdf.node import SDF
from . import kernels
from .kernels import SUB, TOP

_TOPCELLS = SUB * TOP  # cells per top block side (32)
_DENSE_BLOCKS = 2**25  # up to this many sub-blocks, a dense slot table replaces sorting


class _Scratch(threading.local):
    """Per-thread scratch arrays reused from one meshing call to the next.

    A mesh at resolution 256 needs about 100 MB of working arrays; fresh ones
    are paged in on first touch, which is slow on these machines.  Arrays are reused by name while
    the pool stays under ``LIMIT`` bytes (larger requests allocate fresh), and
    nothing returned to the caller lives here: results are copied out.
    """

    LIMIT = 512 * 2**20

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: int | tuple, dtype, fill: float | None = None) -> np.ndarray:
        shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
        size = int(np.prod(shape))
        dtype = np.dtype(dtype)
        nbytes = size * dtype.itemsize
        old = self.arrays.get(name)
        if old is None or old.nbytes < nbytes:
            used = sum(a.nbytes for k, a in self.arrays.items() if k != name)
            if used + nbytes > self.LIMIT:
                self.arrays.pop(name, None)
                out = np.empty(shape, dtype)
                if fill is not None:
                    out.fill(fill)
                return out
            old = np.empty(max(nbytes, 1), np.uint8)
            self.arrays[name] = old
        out = old[:nbytes].view(dtype).reshape(shape)
        if fill is not None:
            out.fill(fill)
        return out


_SCRATCH = _Scratch()


def _exclusive_cumsum(counts: np.ndarray, name: str = "cumsum") -> np.ndarray:
    """Exclusive prefix sum of non-negative counts, int32 (a scratch array:
    use it before the next call with the same ``name``)."""
    if int(counts.sum(dtype=np.int64)) >= 2**31:
        raise MemoryError("mesh: more than 2^31 elements; lower the resolution")
    out = _SCRATCH.get(name, len(counts) + 1, np.int32)
    out[0] = 0
    np.cumsum(counts, dtype=np.int32, out=out[1:])
    return out


CULL_SHARE = {32: 0.5 * 64, 8: 0.6 * 4}
"""Least sub-blocks a kept block of 32 (of 8) cells holds at the end, per
block: measured 0.69-1.69 x 64 (0.67-1.22 x 4) on the CSG scene, a sphere, a
box and a 2 cm shell at 256 and 1024, objects and fragments."""
BLOCK_BYTES = {"object": 5 * 1024, "fragments": 24 * 1024}
"""Peak bytes a kept sub-block costs the meshing, about a quarter over what
``python benchmarks/bench_meshing.py --block-bytes`` measured on the CSG
scene at 128 to 512 cells (tracemalloc: numpy's and Python's allocations):
3,882-4,067 bytes for an object's mesh, 17,310-19,291 for 32 fragments
(``tests/meshing/test_sparse.py`` checks the fragments' at 128).  Small
lattices cost more a block (fixed tables), but little in all."""


@dataclass
class Lattice:
    """A culled, sampled lattice with its crossing edges (local frame)."""

    shape: SDF  # in the local frame
    pattern: Pattern | None
    lo: np.ndarray  # local position of lattice point 0 (metres)
    h: float  # cell size (metres)
    n: np.ndarray  # cells per axis (lattice points 0..n)
    dtype: str
    evaluations: int = 0
    pattern_evaluations: int = 0
    k: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)

    # -- 1. culling ---------------------------------------------------------
    def _eval(self, pts: np.ndarray) -> np.ndarray:
        self.evaluations += len(pts)
        if not len(pts):
            return np.zeros(0)
        return evaluate_taichi(self.shape, pts, self.dtype).astype(np.float64)

    def _keep(self, centres: np.ndarray, half: float) -> np.ndarray:
        """Blocks of half-diagonal ``half`` about ``centres`` that may hold the
        object's surface or, inside the object, a wall of the pattern."""
        r = half * 1.001 + 1e-6 * self.h
        f = self._eval(centres)
        keep = np.abs(f) <= self.shape.lipschitz * r
        if self.pattern is not None:
            cand = np.flatnonzero(~keep & (f < 0))
            if len(cand):
                self.pattern_evaluations += len(cand)
                wall = evaluate_taichi(self.pattern, centres[cand], self.dtype)[:, 1].astype(np.float64)
                keep[cand[wall <= self.pattern.lipschitz * r]] = True
        return keep

    def cull(self, within: Callable[[np.ndarray, float], np.ndarray] | None = None) -> np.ndarray:
        """Integer coordinates (M, 3) of the sub-blocks that may hold surface
        (or, for fragments, cell walls inside the object).  ``within``
        (block centres (K, 3) local m, half-diagonal m -> bool (K,)) keeps
        only the blocks it accepts at every level (a region of the lattice;
        it must accept every block that meets the region)."""
        n = self.n
        size = _TOPCELLS
        nb = -(-n // size)
        cur = np.stack(np.meshgrid(*(np.arange(k) for k in nb), indexing="ij"), -1).reshape(-1, 3).astype(np.int32)
        cur = self._cull_level(cur, size, within)
        self._check_memory(len(cur), size)
        # blocks of 32 cells, then 8, then the sub-blocks of 4
        for child in (2 * SUB, SUB):
            f = size // child
            off = np.stack(np.meshgrid(*(np.arange(f, dtype=np.int32),) * 3, indexing="ij"), -1).reshape(-1, 3)
            cur = (cur[:, None, :] * f + off[None]).reshape(-1, 3)
            cur = cur[np.all(cur * child < n, axis=1)]
            size = child
            cur = self._cull_level(cur, size, within)
            if size > SUB:
                self._check_memory(len(cur), size)
        return np.ascontiguousarray(cur, np.int32)

    def _cull_level(
        self, cur: np.ndarray, size: int, within: Callable[[np.ndarray, float], np.ndarray] | None
    ) -> np.ndarray:
        """The blocks ``cur`` of ``size`` cells that may hold surface or walls (and lie ``within``)."""
        centres = self.lo + (cur + 0.5) * size * self.h
        half = math.sqrt(3) * size * self.h / 2
        if within is not None and len(cur):
            inside = within(centres, half)
            cur, centres = cur[inside], centres[inside]
        return cur[self._keep(centres, half)]

    def _check_memory(self, kept: int, size: int) -> None:
        """Refuse a lattice that will not fit as soon as a culling level
        shows it: ``kept`` blocks of ``size`` cells hold at least
        ``CULL_SHARE[size]`` sub-blocks each at the end (the surface's
        share, the least measured over four shapes at 256 and 1024), so the
        finer levels are never allocated for a hopeless request; the
        sub-blocks' own count decides at the end (:meth:`sample`)."""
        least = kept * CULL_SHARE.get(size, 1.0)
        res = int(round(float(np.max(self.n)) - 3))
        check_budget(
            self.memory_need(least),
            f"meshing {'fragments' if self.pattern is not None else 'an object'} at about {res} cells along "
            f"the longest side (at least {int(least):,} sub-blocks near the surface, from {kept:,} blocks of "
            f"{size} cells)",
            "lower the resolution to about {scaled} (the need grows with its square)",
            scale=res,
        )

    # -- 2. tables and samples ----------------------------------------------
    def memory_need(self, kept: int) -> float:
        """Bytes the meshing of ``kept`` sub-blocks allocates at its peak
        (``BLOCK_BYTES`` each)."""
        return float(kept) * (BLOCK_BYTES["fragments"] if self.pattern is not None else BLOCK_BYTES["object"])

    def sample(self, kept: np.ndarray) -> None:
        m = len(kept)
        self._check_memory(m, SUB)
        nsub = self.n // SUB + 1
        stride = np.array([nsub[1] * nsub[2], nsub[2], 1], np.int64)
        kkeys = kept.astype(np.int64) @ stride
        d8 = np.array([[d & 1, (d >> 1) & 1, (d >> 2) & 1] for d in range(8)], np.int64)
        # kept blocks stop one short of the last sub-block on every axis, so
        # key + corner offset never wraps
        cand = kkeys[:, None] + (d8 @ stride)[None]
        total = int(np.prod(nsub))
        if total <= _DENSE_BLOCKS:
            # a dense table of sub-block slots: kept, then the ghosts (culled
            # neighbours above kept ones) in key order
            grid = _SCRATCH.get("grid", total, np.int32, -1)
            grid[kkeys] = np.arange(m, dtype=np.int32)
            g = cand[:, 1:].ravel()
            grid[g[grid[g] < 0]] = -3
            ghosts_k = np.flatnonzero(grid == -3)
            grid[ghosts_k] = m + np.arange(len(ghosts_k), dtype=np.int32)
            nbr = np.ascontiguousarray(grid[cand].ravel())
        else:
            ckeys = np.unique(cand[:, 1:].ravel())
            ghosts_k = ckeys[~np.isin(ckeys, kkeys, assume_unique=True)]
            nbr = None
        ghosts = np.stack([ghosts_k // stride[0], (ghosts_k // stride[1]) % nsub[1], ghosts_k % nsub[2]], 1)
        blocks = np.ascontiguousarray(np.concatenate([kept, ghosts.astype(np.int32)]), np.int32)
        # the two-level table (top blocks of TOP^3 sub-blocks) for lookups by
        # lattice coordinates
        ntop = self.n // _TOPCELLS + 1
        tb = (blocks // TOP).astype(np.int64)
        tstride = np.array([ntop[1] * ntop[2], ntop[2], 1], np.int64)
        bkeys = tb @ tstride
        top = np.full(tuple(int(x) for x in ntop), -1, np.int32)
        flat = top.reshape(-1)
        flat[bkeys] = 0
        tkeys = np.flatnonzero(flat == 0)
        flat[tkeys] = np.arange(len(tkeys), dtype=np.int32)
        tinv = flat[bkeys].astype(np.int64)
        subs = np.full(len(tkeys) * TOP**3, -1, np.int32)
        lb = blocks - tb * TOP
        subs[tinv * TOP**3 + (lb[:, 0] * TOP + lb[:, 1]) * TOP + lb[:, 2]] = np.arange(len(blocks), dtype=np.int32)
        if nbr is None:
            # the slots of each kept block's neighbours at +corner(d), d = 0..7
            nb = (kept[:, None, :].astype(np.int64) + d8[None]).reshape(-1, 3)
            ntb = nb // TOP
            tslot = flat[ntb @ tstride].astype(np.int64)
            nbr = np.full(len(nb), -1, np.int32)
            ok = tslot >= 0
            nlb = nb[ok] - ntb[ok] * TOP
            nbr[ok] = subs[tslot[ok] * TOP**3 + (nlb[:, 0] * TOP + nlb[:, 1]) * TOP + nlb[:, 2]]
        F = DTYPES[self.dtype][1]
        vals = _SCRATCH.get("vals", len(blocks) * 64, F)
        labs = _SCRATCH.get("labs", len(blocks) * 64, np.int32)
        self.k = kernels.build(self.shape, self.pattern, self.dtype)
        self.prm = self._params()
        olab = _SCRATCH.get("olab", max(m, 1) * 8, np.int32)
        oval = _SCRATCH.get("oval", max(m, 1) * 8, F)
        plip = self.pattern.lipschitz if self.pattern is not None else 1.0
        self.k["sample"](
            blocks,
            m,
            top,
            subs,
            ntop.astype(np.int32),
            vals,
            labs,
            self.lo.astype(F),
            F(self.h),
            F(self.shape.lipschitz),
            F(plip),
            *self.prm,
            olab,
            oval,
        )
        skipped = olab[: m * 8] != -3
        inside = oval[: m * 8] < 0
        # octant centres, then every point sampled but those of skipped octants
        self.evaluations += 8 * m + int(np.count_nonzero(labs != -2)) - 8 * int(np.count_nonzero(skipped))
        if self.pattern is not None:
            lip_r = self.shape.lipschitz * kernels.OCTANT_RADIUS * self.h
            self.pattern_evaluations += int(np.count_nonzero(oval[: m * 8] < -lip_r))
            self.pattern_evaluations += int(np.count_nonzero(labs >= 0)) - 8 * int(np.count_nonzero(skipped & inside))
        self.arrays.update(
            blocks=blocks, m=m, top=top, subs=subs, ntop=ntop.astype(np.int32), vals=vals, labs=labs, nbr=nbr, olab=olab
        )

    def _params(self) -> tuple[np.ndarray, np.ndarray]:
        """Parameter arrays of the shape and the pattern (a dummy without one)."""
        F = DTYPES[self.dtype][1]
        prm = compiled(self.shape, self.dtype).params(self.shape.program())
        if self.pattern is not None:
            pprm = compiled(self.pattern, self.dtype).params(self.pattern.program())
        else:
            pprm = np.zeros(1, F)
        return prm, pprm

    def _grid(self) -> tuple:
        a = self.arrays
        return a["blocks"], a["m"], a["top"], a["subs"], a["ntop"]

    # -- 3. crossing edges --------------------------------------------------
    def edges(self, normals: bool, mc: bool = False) -> None:
        """Crossing edges, with normals for dual contouring; ``mc`` also
        classifies every cell for marching cubes."""
        a = self.arrays
        blocks, m = a["blocks"], a["m"]
        t = kernels.table_arrays()
        counts = np.zeros(max(m, 1), np.int32)[:m]
        cases = _SCRATCH.get("cases", m * 64, np.int16)
        tris = _SCRATCH.get("tris", m * 64 if mc else 1, np.int8)
        if m:
            self.k["classify"](m, a["nbr"], a["labs"], int(mc), t["tri_count"], cases, tris, counts)
        a.update(cases=cases, tris=tris)
        base = _exclusive_cumsum(counts, "edge_base")
        e = int(base[-1])
        F = DTYPES[self.dtype][1]
        epoint = _SCRATCH.get("epoint", m * 64, np.int32)
        eq = _SCRATCH.get("eq", (e, 3), np.int32)
        eax = _SCRATCH.get("eax", e, np.int32)
        elab = _SCRATCH.get("elab", (e, 2), np.int32)
        ev = _SCRATCH.get("ev", (e, 2), F)
        xp = _SCRATCH.get("xp", (e, 3), F)
        nrm = _SCRATCH.get("nrm", (e, 3), F)
        evals = _SCRATCH.get("evals", e, np.int32)
        if e:  # no crossing edge: nothing reads ``epoint``
            self.k["edge_points"](
                blocks,
                a["nbr"],
                cases,
                base[:-1].copy(),
                epoint,
                eq,
                eax,
                elab,
                ev,
                self.lo.astype(F),
                F(self.h),
                int(normals),
                *self.prm,
                m,
                a["top"],
                a["subs"],
                a["ntop"],
                a["vals"],
                a["labs"],
                a["olab"],
                xp,
                nrm,
                evals,
            )
        wall = (elab[:, 0] >= 0) & (elab[:, 1] >= 0)
        self.evaluations += int(evals[~wall].sum())
        self.pattern_evaluations += int(evals[wall].sum())
        a.update(epoint=epoint, eq=eq, eax=eax, elab=elab, xp=xp, nrm=nrm, edge_evals=evals)

    # -- 4. cells -----------------------------------------------------------
    def _cell_base(self) -> np.ndarray:
        """Exclusive prefix sum over the kept cells of the dual vertices each
        makes.  Only cells around a crossing edge are visited."""
        a = self.arrays
        blocks, m, top, subs, ntop = self._grid()
        t = kernels.table_arrays()
        counts = np.zeros(m * 64, np.int32)
        if m and len(a["eq"]):
            flag = np.zeros(m * 64, np.int32)
            self.k["count_cells"](
                a["eq"],
                a["eax"],
                blocks,
                m,
                top,
                subs,
                ntop,
                a["labs"],
                t["loop_count"],
                t["connected"],
                t["ambiguous"],
                flag,
                a["nbr"],
                counts,
            )
        return _exclusive_cumsum(counts, "cell_base")

    def dual(self, use_qef: bool, per_loop: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """Dual mesh: vertex positions (local), vertex labels, faces (4 per
        crossing edge: two triangles for each side that has a label, -1
        rows where none) and the count of lookups that found no data."""
        a = self.arrays
        blocks, m, top, subs, ntop = self._grid()
        t = kernels.table_arrays()
        F = DTYPES[self.dtype][1]
        missing = np.zeros(1, np.int32)
        stats = np.zeros(2, np.int32)
        base = self._cell_base()
        nv = int(base[-1])
        vpos = np.empty((nv, 3), F)
        vlab = np.empty(nv, np.int32)
        vclamp = np.zeros(nv, np.int32)
        evtx = np.full(max(nv, 1) * 3, -1, np.int32)  # per cell: its vertex on each cube edge's sides
        store = use_qef and not per_loop and self.pattern is not None
        moments = np.zeros((nv if store else 1, 12), F)
        e = len(a["eq"])
        faces = np.empty((4 * e, 3), np.int32)
        if nv:
            self.k["write_vertices"](
                blocks,
                m,
                top,
                subs,
                ntop,
                a["labs"],
                a["epoint"],
                a["cases"],
                a["xp"],
                a["nrm"],
                self.lo.astype(F),
                F(self.h),
                int(use_qef),
                int(per_loop),
                base,
                t["loop_count"],
                t["edge_loop"],
                t["connected"],
                t["ambiguous"],
                t["edge_corner"],
                vpos,
                vlab,
                vclamp,
                a["nbr"],
                evtx,
                int(store),
                moments,
                stats,
            )
            missing[0] += stats[0]
            first = np.flatnonzero(vclamp == 2).astype(np.int32)
            if len(first):
                ci = np.searchsorted(base, first, side="right") - 1
                cells = (blocks[ci // 64] * SUB + np.stack([ci % 64 // 16, ci % 16 // 4, ci % 4], 1)).astype(np.int32)
                count = (base[ci + 1] - base[ci]).astype(np.int32)
                evals = np.zeros(len(first), np.int32)
                self.k["complete"](
                    cells,
                    first,
                    count,
                    top,
                    subs,
                    ntop,
                    a["labs"],
                    moments,
                    vpos,
                    self.lo.astype(F),
                    F(self.h),
                    *self.prm,
                    evals,
                )
                self.pattern_evaluations += int(evals.sum())
            which = np.flatnonzero(vclamp == 1).astype(np.int32)
            if len(which):
                self.k["project"](vpos, which, F(self.h), self.prm[0])
                self.evaluations += 10 * len(which)
        if e:
            self.k["write_quads"](
                a["eq"],
                a["eax"],
                a["elab"],
                m,
                top,
                subs,
                ntop,
                a["labs"],
                base,
                t["loop_count"],
                t["edge_loop"],
                t["connected"],
                t["ambiguous"],
                vpos,
                evtx,
                faces,
                missing,
            )
        a["vbase"] = base
        return vpos, vlab, faces, a["elab"], int(missing[0])

    def marching_cubes(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Marching cubes: vertices are the crossing points (local), faces
        index them."""
        a = self.arrays
        blocks, m, top, subs, ntop = self._grid()
        t = kernels.table_arrays()
        missing = np.zeros(1, np.int32)
        if not (m and len(a["eq"])):
            return a["xp"], np.zeros((0, 3), np.int32), 0
        base = _exclusive_cumsum(a["tris"], "tri_base")
        faces = _SCRATCH.get("faces", (int(base[-1]), 3), np.int32)
        if len(faces):
            self.k["write_mc"](
                m, a["nbr"], a["epoint"], a["cases"], base, t["tri_count"], t["tris"], t["edge_corner"], faces, missing
            )
        return a["xp"], faces, int(missing[0])
