"""Taichi kernels of the sparse mesher (see ``surface.py`` for the method).

Storage follows the surface.  The lattice is cut into sub-blocks of 4^3
lattice points; a two-level table (top blocks of 8^3 sub-blocks, then the
sub-blocks of each kept top block) maps a sub-block to its slot, so memory
grows with the number of kept sub-blocks, never with the volume.  A lattice
point ``q`` lives in sub-block ``q // 4`` at local index ``q % 4``; a cell
is named by its lower corner, so cells and points share slots.

Each lattice point carries a label: -1 outside the object, otherwise 0 (one
object) or the id of the pattern cell it lies in (fragments).  An edge
whose ends have different labels is a crossing edge; every kernel below
counts, then writes after a prefix sum, so outputs are exact in size and
identical from run to run whatever the thread schedule.

(No ``from __future__ import annotations`` here: Taichi reads the
``ti.template()`` annotations at compile time.)
"""

from typing import Any

import numpy as np
import taichi as ti

from ..backends.taichi_backend import DTYPES, KERNELS, compiled
from ..sampling.roots import bracketed_root, cell_sampler, sign_sampler
from . import tables

SUB = 4  # lattice points per sub-block side
TOP = 8  # sub-blocks per top-block side
OCTANT_RADIUS = (3**0.5 / 2 + 1) * 1.001  # reach (cells) of an octant's points and their edges
QEF_MARGIN = 1.0  # how far (cells) a dual-contouring vertex may leave its cell
NORMAL_EPS = 0.003  # finite-difference step of crossing normals (cells)
ROOT_TOL = 1e-4  # bracket width of refined crossings (cells)
WALL_NORMAL_TRIES = 3  # one-sided stencils tried for a wall normal (each 4x further back)
QEF_TRUNCATE = 0.001  # quadric eigenvalues below this fraction of the largest are dropped
QEF_TRUNCATE_STEPS = 3  # times the truncation may rise 5x for a point that leaves its cell's margin
COMPLETE_STEPS = 3  # planes ``complete`` may add to a cell's quadric
COMPLETE_MARGIN = 2.0  # how far (cells) ``complete`` may move a vertex out of its cell
COMPLETE_TOL = 0.01  # how far off a wall or the surface (cells) a shared vertex may be
QEF_SLIDE_STEPS = 24  # alternating projections that move a vertex along its feature toward its cell
SMOOTH_TOL = 0.03  # largest lattice second difference (x h |grad f|) where crossings use lattice gradients
CURVED_TOL = 0.15  # the same where third differences show the field curved, not kinked
KINK_TOL = 0.02  # largest lattice third difference (x h |grad f|) of a curved field
SMOOTH_STEP = 0.05  # largest Newton correction (cells) a lattice-gradient crossing may take

I3 = ti.types.vector(3, ti.i32)


def table_arrays() -> dict[str, np.ndarray]:
    """The case tables as flat int32 arrays for the kernels."""
    return dict(
        loop_count=tables.DUAL_LOOP_COUNT.astype(np.int32),
        edge_loop=tables.DUAL_EDGE_LOOP.reshape(-1).astype(np.int32),
        connected=tables.CONNECTED.reshape(-1).astype(np.int32),
        ambiguous=tables.AMBIGUOUS.astype(np.int32),
        tri_count=tables.TRI_COUNT.astype(np.int32),
        tris=tables.TRIS.reshape(-1).astype(np.int32),
        edge_corner=tables.EDGE_CORNERS[:, 0].astype(np.int32).copy(),
    )


@ti.func
def slot(q, top: ti.template(), subs: ti.template(), ntop):
    """Index of lattice point ``q`` in the per-point arrays, -1 if its
    sub-block is not stored."""
    r = -1
    if q[0] >= 0 and q[1] >= 0 and q[2] >= 0:
        b = q // SUB
        tb = b // TOP
        if tb[0] < ntop[0] and tb[1] < ntop[1] and tb[2] < ntop[2]:
            ti_ = top[tb[0], tb[1], tb[2]]
            if ti_ >= 0:
                lb = b - tb * TOP
                s = subs[ti_ * TOP * TOP * TOP + (lb[0] * TOP + lb[1]) * TOP + lb[2]]
                if s >= 0:
                    lq = q - b * SUB
                    r = s * 64 + (lq[0] * SUB + lq[1]) * SUB + lq[2]
    return r


@ti.func
def nslot(t, lq, d, nbr: ti.template()):
    """Index in the per-point arrays of the point at local ``lq`` +
    ``corner(d)`` of kept block ``t``, through ``nbr`` (8 per kept block: the
    slots of the block and its neighbours at +``corner(d)``, -1 where not
    stored); -1 if not stored."""
    p = lq + corner(d)
    carry = ti.cast(p[0] >= SUB, ti.i32) | (ti.cast(p[1] >= SUB, ti.i32) << 1) | (ti.cast(p[2] >= SUB, ti.i32) << 2)
    nb = nbr[t * 8 + carry]
    r = -1
    if nb >= 0:
        lp = p - corner(carry) * SUB
        r = nb * 64 + (lp[0] * SUB + lp[1]) * SUB + lp[2]
    return r


@ti.func
def edge_id(s, a, m_kept, epoint: ti.template(), cases: ti.template()):
    """Index of the crossing edge along axis ``a`` from the point in slot
    ``s`` (-1 if there is none): the point's first edge (``epoint``) plus
    its crossing edges along lower axes (bits 8-10 of ``cases``)."""
    r = -1
    if s >= 0 and s < m_kept * 64:
        eb = ti.cast(cases[s], ti.i32) >> 8
        if (eb >> a) & 1:
            below = eb & ((1 << a) - 1)
            r = epoint[s] + (below & 1) + ((below >> 1) & 1)
    return r


@ti.func
def corner(c):
    return ti.Vector([c & 1, (c >> 1) & 1, (c >> 2) & 1])


@ti.func
def local(k):
    return ti.Vector([k // 16, (k // 4) % 4, k % 4])


@ti.func
def octant(lq):
    """Index (0..7) of the octant of a sub-block that holds local point ``lq``."""
    return (lq[0] >> 1) | ((lq[1] >> 1) << 1) | ((lq[2] >> 1) << 2)


@ti.func
def ring_cell(q, a, r):
    """Lower corner of cell ``r`` (0..3, counter-clockwise seen from +a)
    around the lattice edge along axis ``a`` from point ``q``, and the index
    of that edge among the cell's 12."""
    db = ti.cast((r == 1) or (r == 2), ti.i32)
    dc = ti.cast(r >= 2, ti.i32)
    return q - db * corner(1 << ((a + 1) % 3)) - dc * corner(1 << ((a + 2) % 3)), 4 * a + db + 2 * dc


def _common(dtype: str) -> dict[str, Any]:
    """The kernels that never evaluate the field, one set per dtype."""
    hit = KERNELS.get(("meshing.common", dtype))
    if hit is not None:
        return hit
    F = DTYPES[dtype][0]
    V3 = ti.types.vector(3, F)
    mt = tables.MAX_TRIS

    @ti.func
    def corner_slot(t, k, lq, c: ti.template(), nbr: ti.template()):
        """``nslot`` with a fast path for corners inside the block."""
        r = 0
        if lq[0] < SUB - 1 and lq[1] < SUB - 1 and lq[2] < SUB - 1:
            r = t * 64 + k + ti.static(16 * (c & 1) + 4 * ((c >> 1) & 1) + ((c >> 2) & 1))
        else:
            r = nslot(t, lq, c, nbr)
        return r

    @ti.kernel
    def classify(
        m_kept: ti.i32,
        nbr: ti.types.ndarray(dtype=ti.i32, ndim=1),
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        mc: ti.i32,
        tri_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
        cases: ti.types.ndarray(dtype=ti.i16, ndim=1),
        tris: ti.types.ndarray(dtype=ti.i8, ndim=1),
        counts: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        # per lattice point of a kept block: bits 8-10 of ``cases`` (int16) mark its
        # crossing edges along x, y, z; with ``mc``, bits 0-7 hold the
        # marching-cubes case of the cell at that point (0 where a corner is
        # not sampled) and ``tris`` its triangle count; ``counts`` gets the
        # crossing edges per block
        for t in range(m_kept):
            ne = 0
            for k in range(64):
                lq = local(k)
                l0 = labs[t * 64 + k]
                cfg = 0
                ok = l0 != -2
                if l0 == 0:
                    cfg = 1
                eb = 0
                for c in ti.static(range(1, 8)):
                    if ti.static(c in (1, 2, 4)) or mc:
                        s = corner_slot(t, k, lq, c, nbr)
                        lab = -2
                        if s >= 0:
                            lab = labs[s]
                        if lab == -2:
                            ok = False
                        elif lab == 0:
                            cfg |= 1 << c
                        if ti.static(c in (1, 2, 4)):
                            if lab != -2 and l0 != -2 and lab != l0:
                                eb |= ti.static({1: 1, 2: 2, 4: 4}[c])
                                ne += 1
                if not ok or not mc:
                    cfg = 0
                cases[t * 64 + k] = ti.cast(cfg | (eb << 8), ti.i16)
                if mc:
                    tris[t * 64 + k] = ti.cast(tri_count[cfg], ti.i8)
            counts[t] = ne

    @ti.kernel
    def write_edges(
        blocks: ti.types.ndarray(dtype=I3, ndim=1),
        m_kept: ti.i32,
        nbr: ti.types.ndarray(dtype=ti.i32, ndim=1),
        cases: ti.types.ndarray(dtype=ti.i16, ndim=1),
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        vals: ti.types.ndarray(dtype=F, ndim=1),
        base: ti.types.ndarray(dtype=ti.i32, ndim=1),
        epoint: ti.types.ndarray(dtype=ti.i32, ndim=1),
        eq: ti.types.ndarray(dtype=I3, ndim=1),
        eax: ti.types.ndarray(dtype=ti.i32, ndim=1),
        elab: ti.types.ndarray(dtype=ti.types.vector(2, ti.i32), ndim=1),
        eval_: ti.types.ndarray(dtype=ti.types.vector(2, F), ndim=1),
    ):
        for t in range(m_kept):
            e = base[t]
            for k in range(64):
                i = t * 64 + k
                eb = ti.cast(cases[i], ti.i32) >> 8
                epoint[i] = e
                for a in ti.static(range(3)):
                    if (eb >> a) & 1:
                        j = nslot(t, local(k), 1 << a, nbr)
                        eq[e] = blocks[t] * SUB + local(k)
                        eax[e] = a
                        elab[e] = ti.Vector([labs[i], labs[j]])
                        eval_[e] = ti.Vector([vals[i], vals[j]])
                        e += 1

    @ti.kernel
    def mark_cells(
        eq: ti.types.ndarray(dtype=I3, ndim=1),
        eax: ti.types.ndarray(dtype=ti.i32, ndim=1),
        m_kept: ti.i32,
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        flag: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        # flag[cell] = 1 for the four cells around every crossing edge (all
        # other cells have no crossing edge and make nothing)
        for e in range(eq.shape[0]):
            a = eax[e]
            for r in range(4):
                cq, _ = ring_cell(eq[e], a, r)
                s = slot(cq, top, subs, ntop)
                if s >= 0 and s < m_kept * 64:
                    flag[s] = 1

    @ti.func
    def stored_label(s, labs: ti.template()):
        """Label in slot ``s`` (0 if none) and whether it holds one (``s``
        stored and its point sampled)."""
        lab = 0
        ok = s >= 0
        if ok:
            lab = labs[s]
            ok = lab != -2
        return lab, ok

    @ti.func
    def cell_labels(q, top: ti.template(), subs: ti.template(), ntop, labs: ti.template()):
        """Labels of the 8 corners of the cell at ``q`` (ok False if a corner
        is not stored)."""
        ls = ti.Vector([0] * 8, ti.i32)
        ok = True
        for c in ti.static(range(8)):
            ls[c], ok_c = stored_label(slot(q + corner(c), top, subs, ntop), labs)
            ok = ok and ok_c
        return ls, ok

    @ti.func
    def cell_labels_at(t, k, nbr: ti.template(), labs: ti.template()):
        """``cell_labels`` of the cell at point ``k`` of kept block ``t``,
        through the neighbour table."""
        ls = ti.Vector([0] * 8, ti.i32)
        ok = True
        lq = local(k)
        for c in ti.static(range(8)):
            ls[c], ok_c = stored_label(corner_slot(t, k, lq, c, nbr), labs)
            ok = ok and ok_c
        return ls, ok

    @ti.func
    def config_of(ls, lab):
        cfg = 0
        for c in ti.static(range(8)):
            if ls[c] == lab:
                cfg |= 1 << c
        return cfg

    @ti.func
    def first_of(ls, c):
        """Whether corner c's label is not seen at a lower corner."""
        first = ls[c] >= 0
        for c2 in range(c):
            if ls[c2] == ls[c]:
                first = False
        return first

    @ti.func
    def dual_case(
        q,
        ls,
        lab,
        top: ti.template(),
        subs: ti.template(),
        ntop,
        labs: ti.template(),
        connected: ti.template(),
        ambiguous: ti.template(),
    ):
        """Index into the dual tables for label ``lab`` of the cell at ``q``:
        64 * config + the ambiguous faces that join their inside corners."""
        cfg = config_of(ls, lab)
        join = 0
        amb = ambiguous[cfg]
        if amb != 0:
            for fi in range(6):
                if (amb >> fi) & 1:
                    j = connected[cfg * 6 + fi]
                    if j == 0:
                        nq = q + (2 * (fi % 2) - 1) * corner(1 << (fi // 2))
                        nls, nok = cell_labels(nq, top, subs, ntop, labs)
                        if nok:
                            j = connected[config_of(nls, lab) * 6 + (fi ^ 1)]
                    if j != 0:
                        join |= 1 << fi
        return 64 * cfg + join

    @ti.kernel
    def count_cells(
        blocks: ti.types.ndarray(dtype=I3, ndim=1),
        m_kept: ti.i32,
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        loop_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
        connected: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ambiguous: ti.types.ndarray(dtype=ti.i32, ndim=1),
        flag: ti.types.ndarray(dtype=ti.i32, ndim=1),
        nbr: ti.types.ndarray(dtype=ti.i32, ndim=1),
        counts: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        for t, k in ti.ndrange(m_kept, 64):
            n = 0
            if flag[t * 64 + k]:
                q = blocks[t] * SUB + local(k)
                ls, ok = cell_labels_at(t, k, nbr, labs)
                if ok:
                    for c in range(8):
                        if first_of(ls, c):
                            n += loop_count[dual_case(q, ls, ls[c], top, subs, ntop, labs, connected, ambiguous)]
            counts[t * 64 + k] = n

    @ti.func
    def jacobi3(A):
        """Eigenvalues and eigenvectors (columns) of a symmetric 3x3 matrix by
        cyclic Jacobi rotations (ti.sym_eig returned wrong vectors for
        nearly singular float32 matrices)."""
        V = ti.Matrix.identity(F, 3)
        scale = ti.abs(A[0, 0]) + ti.abs(A[1, 1]) + ti.abs(A[2, 2])
        for _ in range(5):
            if ti.abs(A[0, 1]) + ti.abs(A[0, 2]) + ti.abs(A[1, 2]) <= 1e-7 * scale:
                break  # diagonal to float32 precision
            for pq in ti.static(((0, 1), (0, 2), (1, 2))):
                p = ti.static(pq[0])
                q = ti.static(pq[1])
                r = ti.static(3 - pq[0] - pq[1])
                apq = A[p, q]
                if ti.abs(apq) > 1e-30:
                    # the rotation J (J[p,p] = J[q,q] = c, J[p,q] = s =
                    # -J[q,p]) applied as A <- J^T A J, V <- V J, by its
                    # closed-form updates (Numerical Recipes, 11.1)
                    theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                    t = 1.0 / (ti.abs(theta) + ti.sqrt(theta * theta + 1.0))
                    if theta < 0:
                        t = -t
                    c = 1.0 / ti.sqrt(t * t + 1.0)
                    s = t * c
                    tau = s / (1.0 + c)
                    A[p, p] -= t * apq
                    A[q, q] += t * apq
                    A[p, q] = 0.0
                    A[q, p] = 0.0
                    arp = A[r, p]
                    arq = A[r, q]
                    A[r, p] = arp - s * (arq + tau * arp)
                    A[p, r] = A[r, p]
                    A[r, q] = arq + s * (arp - tau * arq)
                    A[q, r] = A[r, q]
                    for k in ti.static(range(3)):
                        vkp = V[k, p]
                        vkq = V[k, q]
                        V[k, p] = vkp - s * (vkq + tau * vkp)
                        V[k, q] = vkq + s * (vkp - tau * vkq)
        return ti.Vector([A[0, 0], A[1, 1], A[2, 2]]), V

    @ti.func
    def solve(mass, ata, atb, margin):
        """Minimiser (cell units) of the quadric ``ata``, ``atb`` written
        about ``mass``: eigenvalues under ``QEF_TRUNCATE`` of the largest are
        dropped, so a feature line or a flat wall keeps the point nearest the
        mass point; then the point slides along those minimisers toward the
        cell (alternating projections between them and the unit cell: a
        minimiser inside the cell, or the one nearest it), since the nearest
        one can lie past the corner where the feature ends.  A point still
        more than ``margin`` cells out means a direction the crossings barely
        constrain (bad normals where walls crowd into one cell): the
        truncation is raised ``QEF_TRUNCATE_STEPS`` times, 5x each, until the
        point lies within the margin."""
        x = mass
        w, v = jacobi3(ata)
        wmax = ti.max(w[0], w[1], w[2])
        if wmax > 0:
            tol = QEF_TRUNCATE
            for _step in range(QEF_TRUNCATE_STEPS + 1):
                off = ti.Vector([0.0, 0.0, 0.0], F)
                kept = ti.Matrix.zero(F, 3, 3)  # projector onto the constrained directions
                rank = 0
                for i in ti.static(range(3)):
                    if w[i] > tol * wmax:
                        rank += 1
                        col = ti.Vector([v[0, i], v[1, i], v[2, i]])
                        off += col * (col.dot(atb) / w[i])
                        kept += col.outer_product(col)
                x0 = mass + off
                x = x0
                if rank < 3:
                    for _ in range(QEF_SLIDE_STEPS):
                        y = ti.min(ti.max(x, 0.0), 1.0)
                        if (y - x).norm_sqr() == 0.0:
                            break  # inside the cell already
                        x = y - kept @ (y - x0)
                if x.min() >= -margin and x.max() <= 1.0 + margin:
                    break
                tol *= 5.0
        return x

    @ti.func
    def crowded(ls):
        """Whether three or more fragments (labels >= 0) have corners among
        the cell's labels ``ls``: walls crowd in, and bad wall normals make
        barely constrained quadric directions (see ``solve``)."""
        n = 0
        for c in ti.static(range(8)):
            first = ls[c] >= 0
            for c2 in ti.static(range(c)):
                if ls[c2] == ls[c]:
                    first = False
            if first:
                n += 1
        return n >= 3

    @ti.func
    def qef(
        t,
        lq,
        q,
        mask,
        lo,
        h,
        nbr: ti.template(),
        m_kept,
        epoint: ti.template(),
        cases: ti.template(),
        edge_corner: ti.template(),
        xp: ti.template(),
        nrm: ti.template(),
        use_qef,
        missing: ti.template(),
        margin,
    ):
        """Vertex of the cell at ``q`` from its crossing edges in the 12-bit
        ``mask``: the quadric minimiser of their tangent planes (``solve``)
        clamped to ``QEF_MARGIN`` cells about the cell, or the mass point of
        the crossings.  Also returns whether it was clamped and the quadric
        (mass point, A^T A, A^T b in cell units)."""
        cell_lo = lo + ti.cast(q, F) * h
        mass = ti.Vector([0.0, 0.0, 0.0], F)
        cnt = 0
        ata = ti.Matrix.zero(F, 3, 3)
        atb = ti.Vector([0.0, 0.0, 0.0], F)
        for pass_ in range(2):
            for kk in range(12):
                if (mask >> kk) & 1:
                    e = edge_id(nslot(t, lq, edge_corner[kk], nbr), kk // 4, m_kept, epoint, cases)
                    if e < 0:
                        if pass_ == 0:
                            missing[0] += 1
                    else:
                        x = (xp[e] - cell_lo) / h
                        if pass_ == 0:
                            mass += x
                            cnt += 1
                        else:
                            nv = nrm[e]
                            ata += nv.outer_product(nv)
                            atb += nv * nv.dot(x - mass)
            if pass_ == 0:
                if cnt > 0:
                    mass /= cnt
                else:
                    mass = ti.Vector([0.5, 0.5, 0.5], F)
        x = mass
        clamped = False
        if use_qef:
            x = solve(mass, ata, atb, margin)
            xc = ti.min(ti.max(x, -QEF_MARGIN), 1.0 + QEF_MARGIN)
            clamped = (xc - x).norm() > 1e-6
            x = xc
        return cell_lo + x * h, clamped, mass, ata, atb

    @ti.func
    def loop_mask(cfg, loop, edge_loop: ti.template()):
        m = 0
        for kk in range(12):
            if edge_loop[cfg * 12 + kk] == loop:
                m |= 1 << kk
        return m

    @ti.func
    def cut_mask(ls, edge_corner: ti.template()):
        m = 0
        for kk in range(12):
            c0 = edge_corner[kk]
            if ls[c0] != ls[c0 | (1 << (kk // 4))]:
                m |= 1 << kk
        return m

    @ti.kernel
    def write_vertices(
        blocks: ti.types.ndarray(dtype=I3, ndim=1),
        m_kept: ti.i32,
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        epoint: ti.types.ndarray(dtype=ti.i32, ndim=1),
        cases: ti.types.ndarray(dtype=ti.i16, ndim=1),
        xp: ti.types.ndarray(dtype=V3, ndim=1),
        nrm: ti.types.ndarray(dtype=V3, ndim=1),
        lo: V3,
        h: F,
        use_qef: ti.i32,
        per_loop: ti.i32,
        base: ti.types.ndarray(dtype=ti.i32, ndim=1),
        loop_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
        edge_loop: ti.types.ndarray(dtype=ti.i32, ndim=1),
        connected: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ambiguous: ti.types.ndarray(dtype=ti.i32, ndim=1),
        edge_corner: ti.types.ndarray(dtype=ti.i32, ndim=1),
        vpos: ti.types.ndarray(dtype=V3, ndim=1),
        vlab: ti.types.ndarray(dtype=ti.i32, ndim=1),
        vclamp: ti.types.ndarray(dtype=ti.i32, ndim=1),
        nbr: ti.types.ndarray(dtype=ti.i32, ndim=1),
        evtx: ti.types.ndarray(dtype=ti.i32, ndim=1),
        store: ti.i32,
        moments: ti.types.ndarray(dtype=ti.types.vector(12, F), ndim=1),
        stats: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        # stats[0]: lookups that found no data; vclamp: 1 for vertices whose
        # quadric point was clamped in an object-only cell (projected
        # afterwards); with ``store``, 2 for the first vertex of every cell
        # instead (its quadric goes to ``moments`` for ``complete``)
        for t, k in ti.ndrange(m_kept, 64):
            ci = t * 64 + k
            v0 = base[ci]
            if base[ci + 1] > v0:
                lq = local(k)
                q = blocks[t] * SUB + lq
                ls, ok = cell_labels_at(t, k, nbr, labs)
                walls = False
                for c in range(8):
                    if ls[c] >= 0 and ls[c] != ls[0] and ls[0] >= 0:
                        walls = True
                    for c2 in range(c):
                        if ls[c] >= 0 and ls[c2] >= 0 and ls[c] != ls[c2]:
                            walls = True
                v = v0
                margin = ti.select(crowded(ls), ti.cast(QEF_MARGIN, F), ti.cast(1e9, F))
                # fragments share one position per cell (the quadric of every
                # crossing in it); one object gets one per loop
                pos = ti.Vector([0.0, 0.0, 0.0], F)
                clamped = False
                mass = ti.Vector([0.0, 0.0, 0.0], F)
                ata = ti.Matrix.zero(F, 3, 3)
                atb = ti.Vector([0.0, 0.0, 0.0], F)
                # per cube edge and side (4 bits each, 15: none), the local
                # index of the vertex on that side's loop, for write_quads
                ev = ti.Vector([-1, -1, -1], ti.i32)
                for c in range(8):
                    if first_of(ls, c):
                        cfg = dual_case(q, ls, ls[c], top, subs, ntop, labs, connected, ambiguous)
                        for loop in range(loop_count[cfg]):
                            # one qef site (it inlines the quadric solver): per loop, or
                            # once per cell over all its crossings
                            if per_loop or v == v0:
                                mask = cut_mask(ls, edge_corner)
                                if per_loop:
                                    mask = loop_mask(cfg, loop, edge_loop)
                                pos, clamped, mass, ata, atb = qef(
                                    t,
                                    lq,
                                    q,
                                    mask,
                                    lo,
                                    h,
                                    nbr,
                                    m_kept,
                                    epoint,
                                    cases,
                                    edge_corner,
                                    xp,
                                    nrm,
                                    use_qef,
                                    stats,
                                    margin,
                                )
                            for kk in range(12):
                                if edge_loop[cfg * 12 + kk] == loop:
                                    side = ti.select(ls[edge_corner[kk]] == ls[c], 0, 1)
                                    sh = (kk % 4) * 8 + side * 4
                                    w = kk // 4
                                    ev[w] = (ev[w] & ~(15 << sh)) | ((v - v0) << sh)
                            vpos[v] = pos
                            if store and v == v0:
                                # the cell's quadric, for ``complete``
                                moments[v0] = ti.Vector(
                                    [
                                        mass[0],
                                        mass[1],
                                        mass[2],
                                        ata[0, 0],
                                        ata[0, 1],
                                        ata[0, 2],
                                        ata[1, 1],
                                        ata[1, 2],
                                        ata[2, 2],
                                        atb[0],
                                        atb[1],
                                        atb[2],
                                    ]
                                )
                            vlab[v] = ls[c]
                            vclamp[v] = ti.cast(clamped and not walls, ti.i32)
                            if store:
                                vclamp[v] = ti.select(v == v0, 2, 0)
                            v += 1
                for w in ti.static(range(3)):
                    evtx[v0 * 3 + w] = ev[w]

    @ti.kernel
    def write_quads(
        eq: ti.types.ndarray(dtype=I3, ndim=1),
        eax: ti.types.ndarray(dtype=ti.i32, ndim=1),
        elab: ti.types.ndarray(dtype=ti.types.vector(2, ti.i32), ndim=1),
        m_kept: ti.i32,
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        base: ti.types.ndarray(dtype=ti.i32, ndim=1),
        loop_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
        edge_loop: ti.types.ndarray(dtype=ti.i32, ndim=1),
        connected: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ambiguous: ti.types.ndarray(dtype=ti.i32, ndim=1),
        vpos: ti.types.ndarray(dtype=V3, ndim=1),
        evtx: ti.types.ndarray(dtype=ti.i32, ndim=1),
        faces: ti.types.ndarray(dtype=I3, ndim=1),
        missing: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        # faces[4 e + 2 side + j]: triangle j of the quad of edge e seen
        # from its lower (side 0) or upper (side 1) end's fragment
        for e in range(eq.shape[0]):
            a = eax[e]
            q = eq[e]
            for side in range(2):
                lab = elab[e][side]
                quad = ti.Vector([-1, -1, -1, -1], ti.i32)
                if lab >= 0:
                    for r in range(4):
                        cq, kk = ring_cell(q, a, r)
                        sc = slot(cq, top, subs, ntop)
                        vr = -1
                        if sc >= 0 and sc < m_kept * 64:
                            if base[sc + 1] > base[sc]:
                                o = (evtx[base[sc] * 3 + kk // 4] >> ((kk % 4) * 8 + side * 4)) & 15
                                if o != 15:
                                    vr = base[sc] + o
                        quad[r] = vr
                    if quad.min() < 0:
                        missing[0] += 1
                        quad = ti.Vector([-1, -1, -1, -1], ti.i32)
                    elif side == 1:
                        quad = ti.Vector([quad[3], quad[2], quad[1], quad[0]])
                t0 = ti.Vector([-1, -1, -1], ti.i32)
                t1 = ti.Vector([-1, -1, -1], ti.i32)
                if quad[0] >= 0:
                    d02 = (vpos[quad[0]] - vpos[quad[2]]).norm()
                    d13 = (vpos[quad[1]] - vpos[quad[3]]).norm()
                    # ties split on the same diagonal from both sides (side 1 is reversed)
                    if d02 < d13 or (d02 == d13 and side == 0):
                        t0 = ti.Vector([quad[0], quad[1], quad[2]])
                        t1 = ti.Vector([quad[0], quad[2], quad[3]])
                    else:
                        t0 = ti.Vector([quad[0], quad[1], quad[3]])
                        t1 = ti.Vector([quad[1], quad[2], quad[3]])
                faces[4 * e + 2 * side] = t0
                faces[4 * e + 2 * side + 1] = t1

    @ti.kernel
    def write_mc(
        m_kept: ti.i32,
        nbr: ti.types.ndarray(dtype=ti.i32, ndim=1),
        epoint: ti.types.ndarray(dtype=ti.i32, ndim=1),
        cases: ti.types.ndarray(dtype=ti.i16, ndim=1),
        base: ti.types.ndarray(dtype=ti.i32, ndim=1),
        tri_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
        tris: ti.types.ndarray(dtype=ti.i32, ndim=1),
        edge_corner: ti.types.ndarray(dtype=ti.i32, ndim=1),
        faces: ti.types.ndarray(dtype=I3, ndim=1),
        missing: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        for t, k in ti.ndrange(m_kept, 64):
            ci = t * 64 + k
            f0 = base[ci]
            if base[ci + 1] > f0:
                lq = local(k)
                cfg = ti.cast(cases[ci], ti.i32) & 255
                for j in range(tri_count[cfg]):
                    tri = ti.Vector([0, 0, 0], ti.i32)
                    for r in ti.static(range(3)):
                        kk = tris[cfg * 3 * mt + 3 * j + r]
                        tri[r] = edge_id(nslot(t, lq, edge_corner[kk], nbr), kk // 4, m_kept, epoint, cases)
                    if tri.min() < 0:
                        missing[0] += 1
                    faces[f0 + j] = tri

    out = dict(
        classify=classify,
        write_edges=write_edges,
        mark_cells=mark_cells,
        count_cells=count_cells,
        write_vertices=write_vertices,
        write_quads=write_quads,
        write_mc=write_mc,
        funcs=dict(solve=solve, cell_labels=cell_labels, crowded=crowded),
    )
    return KERNELS.put(("meshing.common", dtype), out)


def build(shape, pattern, dtype: str) -> dict[str, Any]:
    """Kernels for one shape structure (and pattern structure, for
    fragments) and dtype, cached: the field-evaluating ones are compiled per
    structure, the rest once per dtype."""
    entry = compiled(shape, dtype)
    pentry = compiled(pattern, dtype) if pattern is not None else None
    key = ("meshing", entry.key, dtype, pentry.key if pentry else None)
    hit = KERNELS.get(key)
    if hit is not None:
        return hit
    F = DTYPES[dtype][0]
    V3 = ti.types.vector(3, F)
    f = entry.func
    has_pattern = pentry is not None
    solve = _common(dtype)["funcs"]["solve"]
    cell_labels = _common(dtype)["funcs"]["cell_labels"]
    crowded = _common(dtype)["funcs"]["crowded"]
    g = pentry.func if has_pattern else f
    root_cell = bracketed_root(cell_sampler(g))
    root_sign = bracketed_root(sign_sampler(f))

    @ti.func
    def unit(a):
        return ti.Vector([ti.cast(a == 0, F), ti.cast(a == 1, F), ti.cast(a == 2, F)])

    @ti.kernel
    def octants(
        blocks: ti.types.ndarray(dtype=I3, ndim=1),
        m_kept: ti.i32,
        lo: V3,
        h: F,
        lip: F,
        plip: F,
        prm: ti.types.ndarray(dtype=F, ndim=1),
        pprm: ti.types.ndarray(dtype=F, ndim=1),
        olab: ti.types.ndarray(dtype=ti.i32, ndim=1),
        oval: ti.types.ndarray(dtype=F, ndim=1),
    ):
        # per octant (2^3 lattice points) of a kept block: the label all its
        # points share where no crossing edge can touch them, else -3.  Its
        # points lie within sqrt(3)/2 h of the centre and their edges within
        # one more h, so |f(centre)| > L * that radius rules out a surface
        # crossing, and a wall distance > L_pattern * radius a wall crossing.
        for t, o in ti.ndrange(m_kept, 8):
            c = lo + (ti.cast(blocks[t] * SUB + 2 * corner(o), F) + 0.5) * h
            radius = OCTANT_RADIUS * h
            v = f(c, prm)
            lab = -3
            if v > lip * radius:
                lab = -1
            elif v < -lip * radius:
                lab = 0
                if ti.static(has_pattern):
                    cc = g(c, pprm)
                    lab = -3
                    if cc[1] > plip * radius:
                        lab = ti.cast(cc[0], ti.i32)
            olab[t * 8 + o] = lab
            oval[t * 8 + o] = v

    @ti.kernel
    def sample(
        blocks: ti.types.ndarray(dtype=I3, ndim=1),
        m_kept: ti.i32,
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        vals: ti.types.ndarray(dtype=F, ndim=1),
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        lo: V3,
        h: F,
        prm: ti.types.ndarray(dtype=F, ndim=1),
        pprm: ti.types.ndarray(dtype=F, ndim=1),
        olab: ti.types.ndarray(dtype=ti.i32, ndim=1),
        oval: ti.types.ndarray(dtype=F, ndim=1),
    ):
        for t, k in ti.ndrange(blocks.shape[0], 64):
            lq = local(k)
            b = blocks[t]
            need = t < m_kept
            i = t * 64 + k
            if need:
                o = octant(lq)
                if olab[t * 8 + o] != -3:
                    # no crossing edge touches this point: its octant's label,
                    # and the centre's value as a stand-in (right sign)
                    need = False
                    labs[i] = olab[t * 8 + o]
                    vals[i] = oval[t * 8 + o]
            else:
                # a ghost block: only points on the faces of kept blocks below it
                for d in ti.static(range(1, 8)):
                    ok = True
                    for a in ti.static(range(3)):
                        if ti.static((d >> a) & 1 == 1):
                            if lq[a] != 0:
                                ok = False
                    if ok:
                        s = slot((b - corner(d)) * SUB, top, subs, ntop)
                        if s >= 0 and s // 64 < m_kept:
                            need = True
            if need:
                p = lo + ti.cast(b * SUB + lq, F) * h
                v = f(p, prm)
                vals[i] = v
                lab = -1
                if v < 0:
                    lab = 0
                    if ti.static(has_pattern):
                        lab = ti.cast(g(p, pprm)[0], ti.i32)
                labs[i] = lab
            elif t >= m_kept:
                labs[i] = -2

    @ti.func
    def tetra(c):
        """Offset ``c`` of the tetrahedral difference stencil (1,-1,-1),
        (-1,-1,1), (-1,1,-1), (1,1,1)."""
        return ti.Vector(
            [
                ti.select(c == 0 or c == 3, 1.0, -1.0),
                ti.select(c >= 2, 1.0, -1.0),
                ti.select(c == 1 or c == 3, 1.0, -1.0),
            ],
            F,
        )

    @ti.func
    def wall_signed(p, pprm: ti.template(), cid):
        r = 0.0 * p[0]
        if ti.static(has_pattern):
            c = g(p, pprm)
            r = ti.select(c[0] == cid, c[1], -c[1])
        return r

    @ti.func
    def sampled(
        q,
        m_kept,
        top: ti.template(),
        subs: ti.template(),
        ntop,
        vals: ti.template(),
        labs: ti.template(),
        olab: ti.template(),
    ):
        """Whether lattice point ``q`` was evaluated (points of skipped
        octants only hold a stand-in), and its value."""
        s = slot(q, top, subs, ntop)
        ok = s >= 0
        v = ti.cast(0.0, F)
        if ok:
            t = s // 64
            if t < m_kept:
                ok = olab[t * 8 + octant(local(s % 64))] == -3
            else:
                ok = labs[s] != -2
            v = vals[s]
        return ok, v

    @ti.func
    def lattice_gradient(
        q,
        fq,
        full,
        m_kept,
        top: ti.template(),
        subs: ti.template(),
        ntop,
        vals: ti.template(),
        labs: ti.template(),
        olab: ti.template(),
    ):
        """Differences of the sampled values about lattice point ``q`` (value
        ``fq``), one point each way along each axis, or with ``full`` two
        (else there is no curvature scaling, and ``sl`` is -1), all times h:

        - ``gc``, the central-difference gradient, and ``sc``, its largest
          second difference over ``|gc|`` (-1 where a neighbour was not
          evaluated), scaled down by ``SMOOTH_TOL / CURVED_TOL`` where the
          third differences show the field curved, not kinked (under
          curvature alone they are smaller by another factor of h / radius);
        - ``gl``, one-sided differences into one octant about ``q`` (per
          axis the side whose own second difference is smaller), and ``sl``,
          the largest second difference there over ``|gl|``: along each
          axis, and across each pair of axes (the octant's face diagonals),
          so a point on a crease whose axes see different pieces is caught
          (-1 where a point was not evaluated).  Near a crease the central
          differences straddle it; the octant on one side need not."""
        # runtime loops over the axes, so the lookups are compiled once
        gc = ti.Vector([0.0, 0.0, 0.0], F)
        gl = ti.Vector([0.0, 0.0, 0.0], F)  # one-sided differences times the side's sign
        sg = ti.Vector([0.0, 0.0, 0.0], F)  # the side of each axis (-1 or 1)
        s2 = 0.0 * fq
        s3 = 0.0 * fq
        s1 = 0.0 * fq
        central = True
        curved = True
        sided = True
        for a in range(3):
            uf = unit(a)
            u = ti.cast(uf, ti.i32)
            ok_m1, vm1 = sampled(q - u, m_kept, top, subs, ntop, vals, labs, olab)
            ok_p1, vp1 = sampled(q + u, m_kept, top, subs, ntop, vals, labs, olab)
            ok_m2 = False
            ok_p2 = False
            vm2 = 0.0 * fq
            vp2 = 0.0 * fq
            if full:
                ok_m2, vm2 = sampled(q - 2 * u, m_kept, top, subs, ntop, vals, labs, olab)
                ok_p2, vp2 = sampled(q + 2 * u, m_kept, top, subs, ntop, vals, labs, olab)
            c2 = vm1 - 2.0 * fq + vp1
            sm = vm2 - 2.0 * vm1 + fq
            sp = fq - 2.0 * vp1 + vp2
            gc += uf * (0.5 * (vp1 - vm1))
            s2 = ti.max(s2, ti.abs(c2))
            s3 = ti.max(s3, ti.max(ti.abs(sp - c2), ti.abs(c2 - sm)))
            central = central and ok_m1 and ok_p1
            curved = curved and ok_m2 and ok_p2
            bm = ok_m1 and ok_m2
            bp = ok_p1 and ok_p2
            if bm and (not bp or ti.abs(sm) <= ti.abs(sp)):
                gl += uf * (fq - vm1)
                sg -= uf
                s1 = ti.max(s1, ti.abs(sm))
            elif bp:
                gl += uf * (vp1 - fq)
                sg += uf
                s1 = ti.max(s1, ti.abs(sp))
            else:
                sided = False
        if sided:
            # the octant's face diagonals: f(q + u_a + u_b) - f(q) must be
            # the sum of the two steps on one linear piece
            for a in range(3):
                both = unit(a) + unit((a + 1) % 3)
                step = both * sg  # the diagonal, signed per axis
                ok_d, vd = sampled(q + ti.cast(step, ti.i32), m_kept, top, subs, ntop, vals, labs, olab)
                if not ok_d:
                    sided = False
                s1 = ti.max(s1, ti.abs(vd - fq - both.dot(sg * gl)))
        nc = gc.norm()
        sc = ti.cast(-1.0, F)
        if central and nc > 0:
            sc = s2 / nc
            if curved and s3 <= KINK_TOL * nc:
                sc *= SMOOTH_TOL / CURVED_TOL
        nl = gl.norm()
        sl = ti.cast(-1.0, F)
        if sided and nl > 0:
            sl = s1 / nl
        return gc, sc, gl, sl

    @ti.func
    def hermite(t, fa, da, fb, db):
        """The cubic on [0, 1] with values ``fa``, ``fb`` and slopes ``da``,
        ``db`` at its ends: its value and slope at ``t``."""
        t2 = t * t
        t3 = t2 * t
        v = (2 * t3 - 3 * t2 + 1) * fa + (t3 - 2 * t2 + t) * da + (3 * t2 - 2 * t3) * fb + (t3 - t2) * db
        s = (6 * t2 - 6 * t) * (fa - fb) + (3 * t2 - 4 * t + 1) * da + (3 * t2 - 2 * t) * db
        return v, s

    @ti.kernel
    def edge_points(
        eq: ti.types.ndarray(dtype=I3, ndim=1),
        eax: ti.types.ndarray(dtype=ti.i32, ndim=1),
        elab: ti.types.ndarray(dtype=ti.types.vector(2, ti.i32), ndim=1),
        eval_: ti.types.ndarray(dtype=ti.types.vector(2, F), ndim=1),
        lo: V3,
        h: F,
        want_normals: ti.template(),  # compiled per value: marching cubes skips the normals' code
        prm: ti.types.ndarray(dtype=F, ndim=1),
        pprm: ti.types.ndarray(dtype=F, ndim=1),
        m_kept: ti.i32,
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        vals: ti.types.ndarray(dtype=F, ndim=1),
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        olab: ti.types.ndarray(dtype=ti.i32, ndim=1),
        xp: ti.types.ndarray(dtype=V3, ndim=1),
        nrm: ti.types.ndarray(dtype=V3, ndim=1),
        evals: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        for e in range(eq.shape[0]):
            d = unit(eax[e])
            p0 = lo + ti.cast(eq[e], F) * h
            lab = elab[e]
            n_eval = 0
            x = p0
            nv = ti.Vector([0.0, 0.0, 0.0], F)
            eps = NORMAL_EPS * h
            surface = lab[0] < 0 or lab[1] < 0
            smooth = False
            if surface and want_normals:
                # where the field is smooth about the edge (all neighbours
                # of both ends evaluated, small second differences), or
                # linear on the same side of a crease at both ends, the
                # lattice's differences give the gradient, a cubic Hermite
                # fit along the edge the crossing, and one evaluation there
                # a Newton correction: one evaluation instead of about
                # seven, the same crossings to well under 1e-3 h
                fa = eval_[e][0]
                fb = eval_[e][1]
                ga = ti.Vector([0.0, 0.0, 0.0], F)
                gb = ti.Vector([0.0, 0.0, 0.0], F)
                la = ti.Vector([0.0, 0.0, 0.0], F)
                lb = ti.Vector([0.0, 0.0, 0.0], F)
                sa = 0.0 * fa
                sb = 0.0 * fa
                ta = 0.0 * fa
                tb = 0.0 * fa
                use = False
                # first the nearest neighbours only; then the points two
                # steps away too (curvature, or one side of a crease).
                # Runtime loops: the lookups are compiled once.
                for full in range(2):
                    if full == 0 or not use:
                        for end in range(2):
                            g_, s_, l_, t_ = lattice_gradient(
                                eq[e] + end * ti.cast(d, ti.i32),
                                ti.select(end == 0, fa, fb),
                                full,
                                m_kept,
                                top,
                                subs,
                                ntop,
                                vals,
                                labs,
                                olab,
                            )
                            if end == 0:
                                ga, sa, la, ta = g_, s_, l_, t_
                            else:
                                gb, sb, lb, tb = g_, s_, l_, t_
                        use = sa >= 0 and sb >= 0 and ti.max(sa, sb) <= SMOOTH_TOL
                if not use and ta >= 0 and tb >= 0 and ti.max(ta, tb) <= SMOOTH_TOL:
                    # one linear piece at both ends, the same one (same
                    # gradient, and the ends' values differ by its step):
                    # the edge lies on it, as the region of one piece of a
                    # CSG of planes is convex
                    lmin = ti.min(la.norm(), lb.norm())
                    if (la - lb).norm() <= SMOOTH_TOL * lmin and ti.abs(
                        fb - fa - 0.5 * (la + lb).dot(d)
                    ) <= SMOOTH_TOL * lmin:
                        ga = la
                        gb = lb
                        use = True
                if use:
                    da = ga.dot(d)
                    db = gb.dot(d)
                    t = fa / (fa - fb)
                    for _ in range(4):
                        pv, pd = hermite(t, fa, da, fb, db)
                        if pd != 0:
                            t = ti.min(ti.max(t - pv / pd, 0.0), 1.0)
                    gt = (1.0 - t) * ga + t * gb
                    slope = gt.dot(d)
                    if ti.abs(slope) > 0.1 * gt.norm():
                        ft = f(p0 + t * h * d, prm)
                        n_eval += 1
                        step = ft / slope
                        t1 = t - step
                        if ti.abs(step) <= SMOOTH_STEP and t1 >= 0 and t1 <= 1:
                            # off the lattice points by as much as a refined crossing
                            t1 = ti.min(ti.max(t1, 0.5 * ROOT_TOL), 1.0 - 0.5 * ROOT_TOL)
                            x = p0 + t1 * h * d
                            nv = gt
                            smooth = True
            if surface and want_normals and not smooth:
                # sharp features need the crossing itself: near an edge of
                # the surface f is piecewise linear along the edge, so one
                # secant step can miss by a good part of a cell
                s_lo, s_hi, s_n = root_sign(
                    p0, d, prm, 0.0 * h, h, eval_[e][0], eval_[e][1], eval_[e][0] < 0, ROOT_TOL * h
                )
                n_eval += s_n
                x = p0 + 0.5 * (s_lo + s_hi) * d
            if surface:
                fa = eval_[e][0]
                fb = eval_[e][1]
                if not want_normals:
                    # linear guess, one evaluation, one secant step
                    t = ti.min(ti.max(fa / (fa - fb), 0.0), 1.0)
                    xt = p0 + t * h * d
                    ft = f(xt, prm)
                    n_eval += 1
                    t_lo, f_lo, t_hi, f_hi = t, ft, 1.0 + 0.0 * t, fb
                    if (ft < 0) != (fa < 0):
                        t_lo, f_lo, t_hi, f_hi = 0.0 * t, fa, t, ft
                    t2 = t
                    if f_lo != f_hi:
                        t2 = t_lo + (t_hi - t_lo) * f_lo / (f_lo - f_hi)
                    # kept off the lattice points, so no two crossings coincide
                    t2 = ti.min(ti.max(t2, t_lo), t_hi)
                    t2 = ti.min(ti.max(t2, 1e-3), 1.0 - 1e-3)
                    x = p0 + t2 * h * d
                if want_normals and not smooth:
                    # tetrahedral differences about the crossing
                    for c in range(4):
                        off = tetra(c)
                        nv += off * f(x + eps * off, prm)
                    n_eval += 4
            else:
                if ti.static(has_pattern):
                    # a wall between two cells: regula falsi on the signed wall distance
                    ca = lab[0]
                    w2 = ti.Vector([0.0, 0.0], F)
                    for end in range(2):
                        w2[end] = wall_signed(p0 + ti.cast(end, F) * h * d, pprm, ca)
                    n_eval += 2
                    a_, b_, nb = root_cell(p0, d, pprm, 0.0 * h, h, w2[0], w2[1], ca, ROOT_TOL * h)
                    n_eval += nb
                    x = p0 + 0.5 * (a_ + b_) * d
                    if want_normals:
                        # one-sided differences: across the wall the signed
                        # distance measures the far cell's nearest wall, which
                        # for a wedge thinner than a cell is another wall.  Try
                        # the first cell's side, then the second's, stepping
                        # back along the edge until the stencil lies inside the
                        # cell and its values fit a plane through the crossing
                        # (else the cell's nearest wall there is another one)
                        found = False
                        for side in range(2):
                            cid = lab[side]
                            sgn = ti.select(side == 0, -1.0, 1.0)
                            back = 2.0 * ti.sqrt(3.0) * eps
                            for _try in range(WALL_NORMAL_TRIES):
                                if not found:
                                    xin = x + sgn * back * d
                                    g4 = ti.Vector([0.0, 0.0, 0.0], F)
                                    mean = 0.0 * h
                                    inside = True
                                    for c in range(4):
                                        off = tetra(c)
                                        val = wall_signed(xin + eps * off, pprm, cid)
                                        if val <= 0:
                                            inside = False
                                        g4 += off * val
                                        mean += 0.25 * val
                                    n_eval += 4
                                    grad = g4 / (4.0 * eps)
                                    pred = grad.dot(xin - x)
                                    if inside and ti.abs(mean - pred) <= 0.1 * ti.abs(pred):
                                        nv = g4
                                        found = True
                                    back *= 4.0
                        if not found:
                            for c in range(4):
                                off = tetra(c)
                                nv += off * wall_signed(x + eps * off, pprm, ca)
                            n_eval += 4
            nn = nv.norm()
            if nn > 0:
                nv = nv / nn
            xp[e] = x
            nrm[e] = nv
            evals[e] = n_eval

    @ti.kernel
    def project(
        vpos: ti.types.ndarray(dtype=V3, ndim=1),
        which: ti.types.ndarray(dtype=ti.i32, ndim=1),
        h: F,
        prm: ti.types.ndarray(dtype=F, ndim=1),
    ):
        # a quadric point outside its cell was clamped back, possibly off the
        # surface by up to a cell: two Newton steps onto the surface
        for i in range(which.shape[0]):
            pos = vpos[which[i]]
            for _ in range(2):
                gv = ti.Vector([0.0, 0.0, 0.0], F)
                for c4 in range(4):
                    off = tetra(c4)
                    gv += off * f(pos + 0.05 * h * off, prm)
                gv = gv / (0.2 * h)
                fv = f(pos, prm)
                g2 = gv.dot(gv)
                if g2 > 0:
                    step = fv * gv / g2
                    if step.norm() < h:
                        pos -= step
            vpos[which[i]] = pos

    @ti.kernel
    def complete(
        cells: ti.types.ndarray(dtype=I3, ndim=1),
        first: ti.types.ndarray(dtype=ti.i32, ndim=1),
        count: ti.types.ndarray(dtype=ti.i32, ndim=1),
        top: ti.types.ndarray(dtype=ti.i32, ndim=3),
        subs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        ntop: I3,
        labs: ti.types.ndarray(dtype=ti.i32, ndim=1),
        moments: ti.types.ndarray(dtype=ti.types.vector(12, F), ndim=1),
        vpos: ti.types.ndarray(dtype=V3, ndim=1),
        lo: V3,
        h: F,
        prm: ti.types.ndarray(dtype=F, ndim=1),
        pprm: ti.types.ndarray(dtype=F, ndim=1),
        evals: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        # A vertex where fragments meet lies on the minimisers of its cell's
        # quadric, but where those form a line (two walls, or a wall and the
        # surface) it can sit past the corner where the feature ends, inside
        # a region (the outside, or a pattern cell, possibly one no corner
        # of the cell samples): then it is off the fragments it belongs to.
        # The plane of that region's nearest boundary joins the quadric and
        # the vertex is solved again, which puts it on the corner.
        for i in range(cells.shape[0]):
            q = cells[i]
            v0 = first[i]
            ls, _ok = cell_labels(q, top, subs, ntop, labs)
            outside = False
            walls = False
            for c8 in ti.static(range(8)):
                if ls[c8] == -1:
                    outside = True
                if ls[c8] >= 0 and ls[c8] != ls[0] and ls[0] >= 0:
                    walls = True
                for c2 in ti.static(range(c8)):
                    if ls[c8] >= 0 and ls[c2] >= 0 and ls[c8] != ls[c2]:
                        walls = True
            mo = moments[v0]
            mass = ti.Vector([mo[0], mo[1], mo[2]])
            ata = ti.Matrix([[mo[3], mo[4], mo[5]], [mo[4], mo[6], mo[7]], [mo[5], mo[7], mo[8]]])
            atb = ti.Vector([mo[9], mo[10], mo[11]])
            cell_lo = lo + ti.cast(q, F) * h
            x = vpos[v0]
            n_eval = 0
            moved = False
            for _ in range(COMPLETE_STEPS):
                # a vertex of two or more fragments must lie on a wall, one
                # of a single fragment inside that fragment's cell; on the
                # surface if its cell has corners outside, else not outside
                # the object.  The worse miss (m) picks the plane: 1 the
                # nearest wall of the pattern cell it lies in, 0 the surface.
                fv = f(x, prm)
                n_eval += 1
                miss = ti.max(fv, 0.0)
                if outside:
                    miss = ti.abs(fv)
                kind = 0
                lab = -1
                if ti.static(has_pattern):
                    c = g(x, pprm)
                    n_eval += 1
                    cid = ti.cast(c[0], ti.i32)
                    known = False
                    for c8 in ti.static(range(8)):
                        if ls[c8] == cid:
                            known = True
                    # inside a pattern cell: fine if the vertex's cell has one
                    # label and it is that one, else off the wall by c[1]
                    if (walls or not known) and c[1] > miss:
                        miss = c[1]
                        kind = 1
                        lab = cid
                if miss > COMPLETE_TOL * h:
                    # that plane, by tetrahedral differences
                    gv = ti.Vector([0.0, 0.0, 0.0], F)
                    eps = NORMAL_EPS * h
                    for c4 in range(4):
                        off = tetra(c4)
                        val = 0.0 * h
                        if kind == 0:
                            val = f(x + eps * off, prm)
                        else:
                            val = wall_signed(x + eps * off, pprm, lab)
                        gv += off * val
                    n_eval += 4
                    gn = gv.norm()
                    if gn > 0:
                        nv = gv / gn
                        dist = fv if kind == 0 else miss  # the quantity's value at x
                        xw = (x - dist * nv - cell_lo) / h
                        ata += nv.outer_product(nv)
                        atb += nv * nv.dot(xw - mass)
                        xs = solve(mass, ata, atb, ti.select(crowded(ls), COMPLETE_MARGIN, 1e9))
                        xs = ti.min(ti.max(xs, -COMPLETE_MARGIN), 1.0 + COMPLETE_MARGIN)
                        x = cell_lo + xs * h
                        moved = True
            if moved:
                for j in range(count[i]):
                    vpos[v0 + j] = x
            evals[i] = n_eval

    out = dict(
        _common(dtype), octants=octants, sample=sample, edge_points=edge_points, project=project, complete=complete
    )
    return KERNELS.put(key, out)
