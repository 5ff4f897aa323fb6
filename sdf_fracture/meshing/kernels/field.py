"""The field on the lattice: which octants the surface can reach, then the
object's distance and the pattern's cell at every kept lattice point they
leave in doubt (both in ``sample``), and the lattice gradients that smooth crossings
use (``lattice_gradient``), compiled per shape and pattern structure.
"""

# (No ``from __future__ import annotations`` here: Taichi reads the
# ``ti.template()`` annotations at compile time.)

from typing import Any

from ..._taichi import ti
from ..._ti_math import dot3, norm3
from ...backends.taichi_backend import DTYPES
from .storage import CURVED_TOL, I3, KINK_TOL, OCTANT_RADIUS, SMOOTH_TOL, SUB, corner, local, octant, slot


def field_kernels(f: Any, g: Any, has_pattern: bool, dtype: str) -> dict[str, Any]:
    """The sampling kernels for the object's ``ti.func`` ``f`` and the
    pattern's ``g`` (``f`` again without a pattern), with the helpers the
    crossing stage inlines (``funcs``: unit, sampled, lattice_gradient)."""
    F = DTYPES[dtype][0]
    V3 = ti.types.vector(3, F)

    @ti.func
    def unit(a):
        return ti.Vector([ti.cast(a == 0, F), ti.cast(a == 1, F), ti.cast(a == 2, F)])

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
        # then every point those octants leave in doubt (the loops run one
        # after the other; one kernel: one compile, one cache load)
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
                for d in range(1, 8):  # runtime: the lookup compiled once
                    ok = True
                    for a in range(3):
                        if (d >> a) & 1 == 1 and lq[a] != 0:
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
                s1 = ti.max(s1, ti.abs(vd - fq - dot3(both, sg * gl)))
        nc = norm3(gc)
        sc = ti.cast(-1.0, F)
        if central and nc > 0:
            sc = s2 / nc
            if curved and s3 <= KINK_TOL * nc:
                sc *= SMOOTH_TOL / CURVED_TOL
        nl = norm3(gl)
        sl = ti.cast(-1.0, F)
        if sided and nl > 0:
            sl = s1 / nl
        return gc, sc, gl, sl

    return dict(sample=sample, funcs=dict(unit=unit, sampled=sampled, lattice_gradient=lattice_gradient))
