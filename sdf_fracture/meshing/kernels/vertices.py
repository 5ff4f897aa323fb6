"""Dual vertices and faces: each cell's vertices from its crossings' quadric
(a truncated eigen-solve, ``qef``), then the quads around every crossing
edge (``write_quads``) or marching-cubes triangles (``write_mc``), one set
per dtype.
"""

# (No ``from __future__ import annotations`` here: Taichi reads the
# ``ti.template()`` annotations at compile time.)

from typing import Any

from ..._taichi import ti
from ..._ti_math import dot3, norm3, norm_sqr3, outer3
from ...backends.taichi_backend import DTYPES, KERNELS
from .. import tables
from .storage import (
    I3,
    QEF_MARGIN,
    QEF_SLIDE_STEPS,
    QEF_TRUNCATE,
    QEF_TRUNCATE_STEPS,
    SUB,
    edge_id,
    local,
    nslot,
    ring_cell,
    slot,
)
from .topology import topology_kernels


def vertex_kernels(dtype: str) -> dict[str, Any]:
    """The vertex and face kernels for ``dtype`` (cached per Taichi
    initialisation), with the helpers the crossing stage inlines
    (``funcs``: solve, crowded)."""
    hit = KERNELS.get(("meshing.vertices", dtype))
    if hit is not None:
        return hit
    F = DTYPES[dtype][0]
    V3 = ti.types.vector(3, F)
    mt = tables.MAX_TRIS
    topo = topology_kernels(dtype)["funcs"]
    cell_labels_at, dual_case, first_of = topo["cell_labels_at"], topo["dual_case"], topo["first_of"]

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
            for pq in range(3):  # runtime: the rotation's code is compiled once
                p = ti.select(pq == 2, 1, 0)
                q = ti.select(pq == 0, 1, 2)
                r = 3 - p - q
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
                for i in range(3):  # runtime: compiled once
                    if w[i] > tol * wmax:
                        rank += 1
                        col = ti.Vector([v[0, i], v[1, i], v[2, i]])
                        off += col * (dot3(col, atb) / w[i])
                        kept += outer3(col, col)
                x0 = mass + off
                x = x0
                if rank < 3:
                    for _ in range(QEF_SLIDE_STEPS):
                        y = ti.min(ti.max(x, 0.0), 1.0)
                        if norm_sqr3(y - x) == 0.0:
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
        for c in range(8):
            first = ls[c] >= 0
            for c2 in range(c):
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
                            ata += outer3(nv, nv)
                            atb += nv * dot3(nv, x - mass)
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
            clamped = norm3(xc - x) > 1e-6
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
                    d02 = norm3(vpos[quad[0]] - vpos[quad[2]])
                    d13 = norm3(vpos[quad[1]] - vpos[quad[3]])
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
        write_vertices=write_vertices,
        write_quads=write_quads,
        write_mc=write_mc,
        funcs=dict(solve=solve, crowded=crowded),
    )
    return KERNELS.put(("meshing.vertices", dtype), out)
