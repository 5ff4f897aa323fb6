"""How the sparse lattice is stored, and its constants (see the package notes).

The lattice is cut into sub-blocks of 4^3 lattice points; a two-level table
(top blocks of 8^3 sub-blocks, then the sub-blocks of each kept top block)
maps a sub-block to its slot.  The ``ti.func`` helpers here find a lattice
point's slot (:func:`slot`), a neighbour's (:func:`nslot`), a crossing
edge's output index (:func:`edge_id`), a cell's corners and the four cells
around an edge (:func:`ring_cell`).
"""

# (No ``from __future__ import annotations`` here: Taichi reads the
# ``ti.template()`` annotations at compile time.)

import numpy as np

from ..._taichi import ti
from .. import tables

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
