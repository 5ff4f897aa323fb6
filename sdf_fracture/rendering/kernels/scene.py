"""The scene's distance inside the render kernel: each piece is the object
(or a box) clipped by its walls or by the pattern's cell (``piece``), the
scene the nearest piece over a BVH of their boxes (``scene``), and the
pieces a ray's box test lists (``ray_box``, ``collect``).
"""

# (No ``from __future__ import annotations`` here: Taichi reads the annotations.)

from typing import Any

from ..._taichi import ti
from .layout import BIG, MAX_CANDIDATES


def scene_funcs(f_obj: Any, f_pat: Any, has_pat: bool) -> dict[str, Any]:
    """The ``ti.func`` helpers of the scene distance for the object's
    ``f_obj`` and the pattern's ``f_pat`` (``f_obj`` again without one)."""

    @ti.func
    def box_dist(p, lo, hi):
        q = ti.max(lo - p, p - hi)
        return ti.max(q, 0.0).norm()

    @ti.func
    def box_sdf(p, lo, hi):
        """Signed distance to the box (negative inside)."""
        q = ti.max(lo - p, p - hi)
        return ti.max(q, 0.0).norm() + ti.min(ti.max(q[0], ti.max(q[1], q[2])), 0.0)

    @ti.func
    def vec(a: ti.template(), k, i):
        return ti.Vector([a[k, i], a[k, i + 1], a[k, i + 2]])

    @ti.func
    def piece(
        k, p, best, pc: ti.template(), pl: ti.template(), prm_o: ti.template(), prm_p: ti.template(), inv_lf, inv_lp
    ):
        rel = p - vec(pc, k, 9)
        q = ti.Vector([vec(pc, k, 0).dot(rel), vec(pc, k, 3).dot(rel), vec(pc, k, 6).dot(rel)])
        d = box_sdf(q, vec(pc, k, 12), vec(pc, k, 15))
        interior = 0
        evaluated = 0
        if d < best:
            # the cheap terms first: the object (and the pattern) only when they could matter
            wall = -BIG + 0.0 * d
            first = ti.cast(pc[k, 21], ti.i32)
            for j in range(first, first + ti.cast(pc[k, 22], ti.i32)):
                wall = ti.max(wall, pl[j, 0] * q[0] + pl[j, 1] * q[1] + pl[j, 2] * q[2] - pl[j, 3])
            if ti.max(d, wall) < best:
                evaluated = 1
                fo = f_obj(q, prm_o) * inv_lf
                if ti.static(has_pat):
                    cell = pc[k, 23]
                    if cell >= 0:
                        cv = f_pat(q, prm_p)
                        ct = cv[1] * inv_lp
                        if ti.abs(cv[0] - cell) < 0.5:
                            ct = -ct
                        wall = ti.max(wall, ct)
                d = ti.max(d, ti.max(fo, wall))
                if wall > fo:
                    interior = 1
            else:
                d = ti.max(d, wall)
        return d, interior, evaluated

    @ti.func
    def scene(
        p,
        only,
        ub,
        pc: ti.template(),
        pl: ti.template(),
        nd: ti.template(),
        prm_o: ti.template(),
        prm_p: ti.template(),
        inv_lf,
        inv_lp,
        n_nodes,
        cand: ti.template(),
        cout: ti.template(),
        row,
        ncand,
        t,
    ):
        # ub: an upper bound of the answer (1-Lipschitz: the last value plus the distance moved), so
        # subtrees farther than it are skipped from the start; a result of ub means "nothing nearer".
        # ncand >= 0: only the pieces listed in cand[row, :ncand] whose boxes the ray has not yet
        # left at t (cout[row, j]): the primary ray's candidates, instead of the BVH
        best = ub + 0.0 * p[0]
        best_id = -1
        best_in = 0
        evals = 0
        n = 0
        done = False
        while not done:
            k = -1
            if only >= 0:
                k = only
                done = True
            elif ncand >= 0:
                if n >= ncand:
                    done = True
                else:
                    if cout[row, n] >= t:
                        k = cand[row, n]
                    n += 1
            elif n >= n_nodes:
                done = True
            elif box_dist(p, vec(nd, n, 0), vec(nd, n, 3)) < best:
                k = ti.cast(nd[n, 7], ti.i32)
                n += 1
            else:
                n = ti.cast(nd[n, 6], ti.i32)
            if k >= 0:
                d, inter, ev = piece(k, p, best, pc, pl, prm_o, prm_p, inv_lf, inv_lp)
                evals += ev
                if d < best:
                    best = d
                    best_id = k
                    best_in = inter
        return best, best_id, best_in, evals

    @ti.func
    def vec1(a: ti.template(), i):
        return ti.Vector([a[i], a[i + 1], a[i + 2]])

    @ti.func
    def ray_box(o, rd, lo, hi):
        """Entry and exit t of the ray o + t rd through the box (t0 > t1: missed)."""
        inv = 1.0 / ti.select(ti.abs(rd) < 1e-12, ti.Vector([1e-12, 1e-12, 1e-12]), rd)
        ta = (lo - o) * inv
        tb = (hi - o) * inv
        t0 = ti.max(ti.max(ti.min(ta[0], tb[0]), ti.min(ta[1], tb[1])), ti.min(ta[2], tb[2]))
        t1 = ti.min(ti.min(ti.max(ta[0], tb[0]), ti.max(ta[1], tb[1])), ti.max(ta[2], tb[2]))
        return t0, t1

    @ti.func
    def collect(o, rd, t_lo, t_hi, grow, nd: ti.template(), n_nodes, cand: ti.template(), cout: ti.template(), row):
        """List in cand[row] the pieces whose world boxes, grown by ``grow``, the ray o + t rd
        crosses for t_lo <= t <= t_hi (BVH order), with the t where it leaves each; returns
        their count, or -1 when more than MAX_CANDIDATES (then the BVH is walked per step),
        and the first t at which the ray is inside one of those boxes."""
        count = 0
        first = BIG + 0.0 * t_lo
        n = 0
        while n < n_nodes:
            a, b = ray_box(o, rd, vec(nd, n, 0) - grow, vec(nd, n, 3) + grow)
            if ti.max(a, t_lo) <= ti.min(b, t_hi):
                leaf = ti.cast(nd[n, 7], ti.i32)
                if leaf >= 0:
                    if count < MAX_CANDIDATES:
                        cand[row, count] = leaf
                        cout[row, count] = ti.min(b, t_hi)
                    count += 1
                    first = ti.min(first, ti.max(a, t_lo))
                n += 1
            else:
                n = ti.cast(nd[n, 6], ti.i32)
        if count > MAX_CANDIDATES:
            count = -1
        return count, first

    return dict(
        box_dist=box_dist,
        box_sdf=box_sdf,
        vec=vec,
        piece=piece,
        scene=scene,
        vec1=vec1,
        ray_box=ray_box,
        collect=collect,
    )
