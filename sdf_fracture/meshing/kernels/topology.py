"""Labels, crossing edges and dual-contouring cases: the kernels that read the
lattice's labels but never evaluate the field, one set per dtype.

``classify`` keeps the sub-blocks the surface can reach and counts their
crossing edges (``crossings.edge_points`` writes them after a prefix sum),
``count_cells`` flags the cells around them and counts each such
cell's dual vertices from its case (``dual_case``: the corners' labels, the
table's loops) so that ``vertices.py`` writes them in one pass.
"""

# (No ``from __future__ import annotations`` here: Taichi reads the
# ``ti.template()`` annotations at compile time.)

from typing import Any

from ..._taichi import ti
from ...backends.taichi_backend import KERNELS
from .storage import I3, SUB, corner, local, nslot, ring_cell, slot


def topology_kernels(dtype: str) -> dict[str, Any]:
    """The label and case kernels for ``dtype`` (cached per Taichi
    initialisation), with the ``ti.func`` helpers other stages inline
    (``funcs``: cell_labels, cell_labels_at, dual_case, first_of)."""
    hit = KERNELS.get(("meshing.topology", dtype))
    if hit is not None:
        return hit

    @ti.func
    def corner_slot_at(t, k, lq, c, nbr: ti.template()):
        """``nslot`` of corner ``c`` with a fast path for corners inside the block."""
        r = 0
        if lq[0] < SUB - 1 and lq[1] < SUB - 1 and lq[2] < SUB - 1:
            r = t * 64 + k + 16 * (c & 1) + 4 * ((c >> 1) & 1) + ((c >> 2) & 1)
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
                for c in range(1, 8):  # runtime: the lookup compiled once
                    axis = c == 1 or c == 2 or c == 4  # the corner along an axis: its edge's bit is c
                    if axis or mc:
                        s = corner_slot_at(t, k, lq, c, nbr)
                        lab = -2
                        if s >= 0:
                            lab = labs[s]
                        if lab == -2:
                            ok = False
                        elif lab == 0:
                            cfg |= 1 << c
                        if axis and lab != -2 and l0 != -2 and lab != l0:
                            eb |= c
                            ne += 1
                if not ok or not mc:
                    cfg = 0
                cases[t * 64 + k] = ti.cast(cfg | (eb << 8), ti.i16)
                if mc:
                    tris[t * 64 + k] = ti.cast(tri_count[cfg], ti.i8)
            counts[t] = ne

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
        for c in range(8):  # runtime loops here and below: each lookup compiled once
            lab, ok_c = stored_label(slot(q + corner(c), top, subs, ntop), labs)
            ls[c] = lab
            ok = ok and ok_c
        return ls, ok

    @ti.func
    def cell_labels_at(t, k, nbr: ti.template(), labs: ti.template()):
        """``cell_labels`` of the cell at point ``k`` of kept block ``t``,
        through the neighbour table."""
        ls = ti.Vector([0] * 8, ti.i32)
        ok = True
        lq = local(k)
        for c in range(8):
            lab, ok_c = stored_label(corner_slot_at(t, k, lq, c, nbr), labs)
            ls[c] = lab
            ok = ok and ok_c
        return ls, ok

    @ti.func
    def config_of(ls, lab):
        cfg = 0
        for c in range(8):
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
        eq: ti.types.ndarray(dtype=I3, ndim=1),
        eax: ti.types.ndarray(dtype=ti.i32, ndim=1),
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
        # first flag[cell] = 1 for the four cells around every crossing edge
        # (all other cells have no crossing edge and make nothing); the loops
        # run one after the other (one kernel: one compile, one cache load)
        for e in range(eq.shape[0]):
            a = eax[e]
            for r in range(4):
                cq, _ = ring_cell(eq[e], a, r)
                s = slot(cq, top, subs, ntop)
                if s >= 0 and s < m_kept * 64:
                    flag[s] = 1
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

    out = dict(
        classify=classify,
        count_cells=count_cells,
        funcs=dict(cell_labels=cell_labels, cell_labels_at=cell_labels_at, dual_case=dual_case, first_of=first_of),
    )
    return KERNELS.put(("meshing.topology", dtype), out)
