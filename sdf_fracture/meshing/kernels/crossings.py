"""Crossings and their vertices: every crossing edge written after the
prefix sum of their counts, then its point and normal (a bracketed root of
the object's distance or of the pattern's wall, or the lattice gradient
where the field is smooth: both in ``edge_points``), vertices
moved onto the surface (``project``) and shared vertices completed with
the walls and surfaces their quadric missed (``complete``), compiled per
shape and pattern structure.
"""

# (No ``from __future__ import annotations`` here: Taichi reads the
# ``ti.template()`` annotations at compile time.)

from typing import Any

from ..._taichi import ti
from ..._ti_math import dot3, norm3, outer3
from ...backends.taichi_backend import DTYPES
from ...sampling.roots import root_guess, root_update
from .storage import (
    COMPLETE_MARGIN,
    COMPLETE_STEPS,
    COMPLETE_TOL,
    I3,
    NORMAL_EPS,
    ROOT_TOL,
    SMOOTH_STEP,
    SMOOTH_TOL,
    SUB,
    WALL_NORMAL_TRIES,
    local,
    nslot,
)
from .topology import topology_kernels
from .vertices import vertex_kernels


def crossing_kernels(f: Any, g: Any, has_pattern: bool, dtype: str, field: dict[str, Any]) -> dict[str, Any]:
    """The crossing kernels for the object's ``f`` and the pattern's ``g``
    (as :func:`field.field_kernels`), inlining the field stage's helpers
    ``field`` and the vertex stage's solver."""
    F = DTYPES[dtype][0]
    V3 = ti.types.vector(3, F)
    unit, lattice_gradient = field["unit"], field["lattice_gradient"]
    vertex_funcs = vertex_kernels(dtype)["funcs"]
    solve, crowded = vertex_funcs["solve"], vertex_funcs["crowded"]
    cell_labels = topology_kernels(dtype)["funcs"]["cell_labels"]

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
        blocks: ti.types.ndarray(dtype=I3, ndim=1),
        nbr: ti.types.ndarray(dtype=ti.i32, ndim=1),
        cases: ti.types.ndarray(dtype=ti.i16, ndim=1),
        base: ti.types.ndarray(dtype=ti.i32, ndim=1),
        epoint: ti.types.ndarray(dtype=ti.i32, ndim=1),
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
        # first every crossing edge (ends of different labels) at its place
        # after the prefix sum ``base`` (the loops run one after the other;
        # one kernel: one compile, one cache load)
        for t in range(m_kept):
            e0 = base[t]
            for k in range(64):
                i = t * 64 + k
                eb = ti.cast(cases[i], ti.i32) >> 8
                epoint[i] = e0
                for a in ti.static(range(3)):
                    if (eb >> a) & 1:
                        j = nslot(t, local(k), 1 << a, nbr)
                        eq[e0] = blocks[t] * SUB + local(k)
                        eax[e0] = a
                        elab[e0] = ti.Vector([labs[i], labs[j]])
                        eval_[e0] = ti.Vector([vals[i], vals[j]])
                        e0 += 1
        for e in range(eq.shape[0]):
            d = unit(eax[e])
            p0 = lo + ti.cast(eq[e], F) * h
            lab = elab[e]
            n_eval = 0
            x = p0
            nv = ti.Vector([0.0, 0.0, 0.0], F)
            eps = NORMAL_EPS * h
            surface = lab[0] < 0 or lab[1] < 0
            if surface:
                fa = eval_[e][0]
                fb = eval_[e][1]
                if ti.static(want_normals):
                    # where the field is smooth about the edge (all neighbours
                    # of both ends evaluated, small second differences), or
                    # linear on the same side of a crease at both ends, the
                    # lattice's differences give the gradient, a cubic Hermite
                    # fit along the edge the crossing, and one evaluation there
                    # a Newton correction: one evaluation instead of about
                    # seven, the same crossings to well under 1e-3 h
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
                        lmin = ti.min(norm3(la), norm3(lb))
                        if (
                            norm3(la - lb) <= SMOOTH_TOL * lmin
                            and ti.abs(fb - fa - 0.5 * dot3(la + lb, d)) <= SMOOTH_TOL * lmin
                        ):
                            ga = la
                            gb = lb
                            use = True
                    # every evaluation of the object in one loop (stage 0: the
                    # Newton correction of the smooth case, 1: the bracketed
                    # root's steps, as ``roots.bracketed_root``, 2: the normal's
                    # tetrahedral stencil about the crossing), so its SDF is
                    # inlined once here
                    t = 0.0 * fa
                    gt = ti.Vector([0.0, 0.0, 0.0], F)
                    slope = 0.0 * fa
                    stage = 1
                    if use:
                        da = dot3(ga, d)
                        db = dot3(gb, d)
                        t = fa / (fa - fb)
                        for _ in range(4):
                            pv, pd = hermite(t, fa, da, fb, db)
                            if pd != 0:
                                t = ti.min(ti.max(t - pv / pd, 0.0), 1.0)
                        gt = (1.0 - t) * ga + t * gb
                        slope = dot3(gt, d)
                        if ti.abs(slope) > 0.1 * norm3(gt):
                            stage = 0
                    # sharp features need the crossing itself: near an edge of
                    # the surface f is piecewise linear along the edge, so one
                    # secant step can miss by a good part of a cell
                    tol = ROOT_TOL * h
                    r_lo = 0.0 * h
                    r_hi = h
                    f_lo = fa
                    f_hi = fb
                    key = fa < 0
                    n_root = 0
                    last_side = 0
                    c4 = 0
                    m = 0.5 * (r_lo + r_hi)
                    off = ti.Vector([0.0, 0.0, 0.0], F)
                    if stage == 1 and not (r_hi - r_lo > tol):
                        x = p0 + 0.5 * (r_lo + r_hi) * d
                        stage = 2
                    while stage < 3:
                        q = p0 + t * h * d
                        if stage == 1:
                            m = root_guess(r_lo, r_hi, f_lo, f_hi, n_root, tol)
                            q = p0 + m * d
                        elif stage == 2:
                            off = tetra(c4)
                            q = x + eps * off
                        val = f(q, prm)
                        if stage == 0:
                            n_eval += 1
                            step = val / slope
                            t1 = t - step
                            stage = 1
                            if ti.abs(step) <= SMOOTH_STEP and t1 >= 0 and t1 <= 1:
                                # off the lattice points by as much as a refined crossing
                                t1 = ti.min(ti.max(t1, 0.5 * ROOT_TOL), 1.0 - 0.5 * ROOT_TOL)
                                x = p0 + t1 * h * d
                                nv = gt
                                stage = 3
                        elif stage == 1:
                            n_root += 1
                            r_lo, r_hi, f_lo, f_hi, last_side = root_update(
                                (val < 0) == key, m, val, r_lo, r_hi, f_lo, f_hi, last_side
                            )
                        else:
                            nv += off * val
                            c4 += 1
                            if c4 == 4:
                                n_eval += 4
                                stage = 3
                        if stage == 1 and not (r_hi - r_lo > tol and n_root < 200):
                            n_eval += n_root
                            x = p0 + 0.5 * (r_lo + r_hi) * d
                            stage = 2
                else:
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
            else:
                if ti.static(has_pattern):
                    # a wall between two cells: regula falsi on the signed wall
                    # distance (as ``roots.bracketed_root``), then with normals
                    # one-sided differences: across the wall the signed
                    # distance measures the far cell's nearest wall, which for
                    # a wedge thinner than a cell is another wall.  Try the
                    # first cell's side, then the second's, stepping back along
                    # the edge until the stencil lies inside the cell and its
                    # values fit a plane through the crossing (else the cell's
                    # nearest wall there is another one); the last attempt, if
                    # none fits: the first cell's differences at the crossing
                    # itself.  Every evaluation in one loop (stage 0-1: the
                    # edge's ends, 2: the root's steps, 3: the stencils), so
                    # the pattern's SDF is inlined once here.
                    ca = lab[0]
                    tol = ROOT_TOL * h
                    r_lo = 0.0 * h
                    r_hi = h
                    f_lo = 0.0 * h
                    f_hi = 0.0 * h
                    n_root = 0
                    last_side = 0
                    attempt = 0
                    c4 = 0
                    cid = ca
                    xin = p0
                    g4 = ti.Vector([0.0, 0.0, 0.0], F)
                    mean = 0.0 * h
                    inside = True
                    stage = 0
                    while stage < 4:
                        q = p0
                        key = ca
                        off = ti.Vector([0.0, 0.0, 0.0], F)
                        m = 0.5 * (r_lo + r_hi)
                        if stage == 1:
                            q = p0 + h * d
                        elif stage == 2:
                            m = root_guess(r_lo, r_hi, f_lo, f_hi, n_root, tol)
                            q = p0 + m * d
                        elif stage == 3:
                            if c4 == 0:
                                final = attempt == 2 * WALL_NORMAL_TRIES
                                side = ti.min(attempt // WALL_NORMAL_TRIES, 1)
                                cid = lab[side]
                                sgn = ti.select(side == 0, -1.0, 1.0)
                                back = 2.0 * ti.sqrt(3.0) * eps
                                for _far in range(attempt % WALL_NORMAL_TRIES):
                                    back *= 4.0
                                xin = x + sgn * back * d
                                if final:
                                    cid = ca
                                    xin = x
                                g4 = ti.Vector([0.0, 0.0, 0.0], F)
                                mean = 0.0 * h
                                inside = True
                            off = tetra(c4)
                            q = xin + eps * off
                            key = cid
                        cc = g(q, pprm)
                        same = cc[0] == key
                        val = ti.select(same, cc[1], -cc[1])
                        if stage == 0:
                            f_lo = val
                            stage = 1
                        elif stage == 1:
                            f_hi = val
                            n_eval += 2
                            stage = 2
                        elif stage == 2:
                            n_root += 1
                            r_lo, r_hi, f_lo, f_hi, last_side = root_update(
                                same, m, val, r_lo, r_hi, f_lo, f_hi, last_side
                            )
                        else:
                            if val <= 0:
                                inside = False
                            g4 += off * val
                            mean += 0.25 * val
                            c4 += 1
                            if c4 == 4:
                                n_eval += 4
                                grad = g4 / (4.0 * eps)
                                pred = dot3(grad, xin - x)
                                if attempt == 2 * WALL_NORMAL_TRIES or (
                                    inside and ti.abs(mean - pred) <= 0.1 * ti.abs(pred)
                                ):
                                    nv = g4
                                    stage = 4
                                else:
                                    attempt += 1
                                    c4 = 0
                        if stage == 2 and not (r_hi - r_lo > tol and n_root < 200):
                            # the root is bracketed: the crossing, then its normal
                            n_eval += n_root
                            x = p0 + 0.5 * (r_lo + r_hi) * d
                            stage = ti.select(want_normals, 3, 4)
            nn = norm3(nv)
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
                g2 = dot3(gv, gv)
                if g2 > 0:
                    step = fv * gv / g2
                    if norm3(step) < h:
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
            for c8 in range(8):
                if ls[c8] == -1:
                    outside = True
                if ls[c8] >= 0 and ls[c8] != ls[0] and ls[0] >= 0:
                    walls = True
                for c2 in range(c8):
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
                # Evaluations in one runtime loop (slot 0: f at x, 1: the
                # pattern at x, 2-5: the chosen quantity's tetrahedral
                # stencil), so each SDF is inlined at one site.
                fv = 0.0 * h
                miss = 0.0 * h
                kind = 0
                lab = -1
                eps = NORMAL_EPS * h
                gv = ti.Vector([0.0, 0.0, 0.0], F)
                go = True
                for k6 in range(6):
                    if go and (k6 != 1 or ti.static(has_pattern)):
                        off = ti.Vector([0.0, 0.0, 0.0], F)
                        if k6 >= 2:
                            off = tetra(k6 - 2)
                        p = x + eps * off
                        val = 0.0 * h
                        cc = ti.Vector([0.0, 0.0], F)
                        if k6 == 0 or (k6 >= 2 and kind == 0):
                            val = f(p, prm)
                        else:
                            if ti.static(has_pattern):
                                cc = g(p, pprm)
                                val = ti.select(cc[0] == lab, cc[1], -cc[1])
                        n_eval += 1
                        if k6 == 0:
                            fv = val
                            miss = ti.max(fv, 0.0)
                            if outside:
                                miss = ti.abs(fv)
                        elif k6 == 1:
                            cid = ti.cast(cc[0], ti.i32)
                            known = False
                            for c8 in range(8):
                                if ls[c8] == cid:
                                    known = True
                            # inside a pattern cell: fine if the vertex's cell has one
                            # label and it is that one, else off the wall by c[1]
                            if (walls or not known) and cc[1] > miss:
                                miss = cc[1]
                                kind = 1
                                lab = cid
                        else:
                            gv += off * val
                        if k6 == 1 or (k6 == 0 and ti.static(not has_pattern)):
                            # that plane, by tetrahedral differences, if the miss is worth it
                            go = miss > COMPLETE_TOL * h
                if go:
                    gn = norm3(gv)
                    if gn > 0:
                        nv = gv / gn
                        dist = fv if kind == 0 else miss  # the quantity's value at x
                        xw = (x - dist * nv - cell_lo) / h
                        ata += outer3(nv, nv)
                        atb += nv * dot3(nv, xw - mass)
                        xs = solve(mass, ata, atb, ti.select(crowded(ls), COMPLETE_MARGIN, 1e9))
                        xs = ti.min(ti.max(xs, -COMPLETE_MARGIN), 1.0 + COMPLETE_MARGIN)
                        x = cell_lo + xs * h
                        moved = True
            if moved:
                for j in range(count[i]):
                    vpos[v0 + j] = x
            evals[i] = n_eval

    return dict(edge_points=edge_points, project=project, complete=complete)
