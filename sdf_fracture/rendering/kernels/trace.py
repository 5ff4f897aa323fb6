"""The render kernel's state machine -- primary march, normal taps, ambient
occlusion taps, soft-shadow march -- around one call of the scene distance
(``render``), and the scene distance at given points (``distance``: tests,
picking).
"""

# (No ``from __future__ import annotations`` here: Taichi reads the annotations.)

from typing import Any

from ..._taichi import ti
from .. import look
from .layout import (
    BIG,
    C_AO,
    C_ASPECT,
    C_EYE,
    C_FWD,
    C_GROUND,
    C_GZ,
    C_H,
    C_HI,
    C_INV_LF,
    C_INV_LP,
    C_LO,
    C_NODES,
    C_RIGHT,
    C_SHADOWS,
    C_SIZE,
    C_SPP,
    C_SUN,
    C_TAN,
    C_UP,
    C_W,
)


def trace_kernels(F: Any, funcs: dict[str, Any]) -> tuple[Any, Any]:
    """(render, distance) for float type ``F`` over the scene helpers ``funcs``
    (:func:`scene.scene_funcs`)."""
    V3 = ti.types.vector(3, F)
    sun_col = V3(look.SUN_COLOR)
    zenith, horizon, sky_amb = V3(look.SKY_ZENITH), V3(look.SKY_HORIZON), V3(look.SKY_AMBIENT)
    interior_col, ground_a, ground_b = V3(look.INTERIOR), V3(look.GROUND_A), V3(look.GROUND_B)
    box_dist, vec, scene, vec1, ray_box, collect = (
        funcs["box_dist"],
        funcs["vec"],
        funcs["scene"],
        funcs["vec1"],
        funcs["ray_box"],
        funcs["collect"],
    )

    @ti.func
    def sky(rd):
        return horizon + (zenith - horizon) * ti.min(ti.max(rd[2] * 1.5, 0.0), 1.0)

    @ti.kernel
    def render(
        img: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=2),
        aux: ti.types.ndarray(dtype=ti.types.vector(4, F), ndim=2),
        cand: ti.types.ndarray(dtype=ti.i32, ndim=2),
        cout: ti.types.ndarray(dtype=F, ndim=2),
        pc: ti.types.ndarray(dtype=F, ndim=2),
        pl: ti.types.ndarray(dtype=F, ndim=2),
        nd: ti.types.ndarray(dtype=F, ndim=2),
        prm_o: ti.types.ndarray(dtype=F, ndim=1),
        prm_p: ti.types.ndarray(dtype=F, ndim=1),
        cfg: ti.types.ndarray(dtype=F, ndim=1),
    ):
        w = ti.cast(cfg[C_W], ti.i32)
        h = ti.cast(cfg[C_H], ti.i32)
        for idx in range(w * h):
            py = idx // w
            px = idx % w
            eye = vec1(cfg, C_EYE)
            fwd, right, up = vec1(cfg, C_FWD), vec1(cfg, C_RIGHT), vec1(cfg, C_UP)
            tan_half, size, gz = cfg[C_TAN], cfg[C_SIZE], cfg[C_GZ]
            ground_on, shadows_on, ao_on = cfg[C_GROUND] > 0, cfg[C_SHADOWS] > 0, cfg[C_AO] > 0
            slo, shi, sun = vec1(cfg, C_LO), vec1(cfg, C_HI), vec1(cfg, C_SUN)
            inv_lf, inv_lp = cfg[C_INV_LF], cfg[C_INV_LP]
            n_nodes = ti.cast(cfg[C_NODES], ti.i32)
            spp = ti.cast(cfg[C_SPP], ti.i32)
            pix = 2.0 * tan_half / h
            acc = ti.Vector([0.0, 0.0, 0.0]) * cfg[0]
            for s in range(spp):
                ox = 0.5 + s * 0.7548776662
                oy = 0.5 + s * 0.5698402910
                ox -= ti.floor(ox)
                oy -= ti.floor(oy)
                u = (2.0 * (px + ox) / w - 1.0) * tan_half * cfg[C_ASPECT]
                v = (1.0 - 2.0 * (py + oy) / h) * tan_half
                rd = (fwd + u * right + v * up).normalized()
                t0, t1 = ray_box(eye, rd, slo, shi)
                tg = BIG + 0.0 * t0
                if ground_on and rd[2] < -1e-6:
                    tg = (gz - eye[2]) / rd[2]
                    if tg < 0.0:
                        tg = BIG
                t = ti.max(t0, 0.0)
                tlim = ti.min(t1, tg)
                phase = 0
                if not (t0 < t1 and t1 > 0.0 and n_nodes > 0):
                    phase = 5  # straight to ground or sky
                # the pieces whose boxes the ray crosses before tlim, in BVH order: the primary
                # march evaluates only these (more than MAX_CANDIDATES: the whole BVH per step)
                ncand = 0
                if phase == 0:
                    ncand, t_first = collect(eye, rd, t, tlim, 0.0, nd, n_nodes, cand, cout, idx)
                    if ncand == 0:
                        phase = 5
                    else:
                        t = ti.max(t, t_first)  # no piece before its box: start there
                steps = 0
                n_evals = 0
                refine = 0
                d0 = 0.0 * t0
                k = 0
                hp = eye
                hid = -1
                hin = 0
                nrm = ti.Vector([0.0, 0.0, 1.0]) * cfg[0] + ti.Vector([0.0, 0.0, 1.0])
                nacc = ti.Vector([0.0, 0.0, 0.0]) * cfg[0]
                en = 0.0 * t0
                occ = 0.0 * t0
                sca = 1.0 + 0.0 * t0
                ao = 1.0 + 0.0 * t0
                res = 1.0 + 0.0 * t0
                st = 0.01 * size
                margin = 1e-4 * size
                ub = BIG + 0.0 * t0
                s_end = -1.0 + 0.0 * t0
                while phase != 4:
                    p = hp
                    only = -1
                    if phase == 1:
                        ub = BIG
                    elif phase == 2:
                        ub = d0 + size * look.AO_STEP * (k + 0.35) + margin
                    # tetrahedral normal taps (1,-1,-1), (-1,-1,1), (-1,1,-1), (1,1,1)
                    tet = ti.Vector([1.0, -1.0, -1.0])
                    if k == 1:
                        tet = ti.Vector([-1.0, -1.0, 1.0])
                    elif k == 2:
                        tet = ti.Vector([-1.0, 1.0, -1.0])
                    elif k == 3:
                        tet = ti.Vector([1.0, 1.0, 1.0])
                    if phase == 0:
                        p = eye + t * rd
                    elif phase == 1:
                        p = hp + en * tet
                        only = hid
                    elif phase == 2:
                        p = hp + nrm * (size * look.AO_STEP * (k + 0.35))
                    elif phase == 3:
                        p = hp + nrm * (2.0 * en) + sun * st
                    if phase < 4:
                        nc = -1
                        tc = t
                        if phase == 0:
                            nc = ncand
                        elif phase == 2:
                            nc = ncand
                            tc = -BIG
                        elif phase == 3:
                            nc = ncand
                            tc = st
                        d, did, din, ne = scene(
                            p, only, ub, pc, pl, nd, prm_o, prm_p, inv_lf, inv_lp, n_nodes, cand, cout, idx, nc, tc
                        )
                        n_evals += ne
                        if phase == 0:
                            steps += 1
                            eps = ti.max(0.5 * pix * t, 1e-5 * size)
                            if d < eps and (d < 0.05 * eps or refine >= 8):
                                hp = p
                                d0 = ti.max(d, 0.0)
                                hid = did
                                hin = din
                                en = ti.max(0.05 * pix * t, 2e-5 * size)
                                phase = 1
                                k = 0
                            else:
                                if d < eps:  # close: a few more steps put the hit on the surface
                                    refine += 1
                                t += d
                                ub = 2.0 * d + margin
                                if t > tlim or steps >= look.MAX_STEPS:
                                    phase = 5
                        elif phase == 1:
                            nacc += tet * d
                            k += 1
                            if k == 4:
                                nrm = nacc.normalized()
                                phase = 2
                                k = 0
                        elif phase == 2:
                            dd = d
                            if ground_on:
                                dd = ti.min(dd, p[2] - gz)
                            occ += (size * look.AO_STEP * (k + 0.35) + d0 - dd) * sca
                            sca *= 0.8
                            k += 1
                            if k == look.AO_TAPS:
                                ao = ti.min(
                                    ti.max(
                                        1.0 - look.AO_STRENGTH * occ / (size * look.AO_STEP * look.AO_TAPS),
                                        look.AO_FLOOR,
                                    ),
                                    1.0,
                                )
                                phase = 3
                                k = 0
                        elif phase == 3:
                            res = ti.min(res, look.SHADOW_K * d / st)
                            step = ti.min(ti.max(d, look.SHADOW_MIN_STEP * size), 0.08 * size)
                            st += step
                            ub = d + step + margin
                            k += 1
                            if res < 0.002 or st > s_end or k >= look.SHADOW_STEPS:
                                phase = 4
                    if phase == 5:  # the march ended without a hit
                        phase = 4
                        if tg < BIG:
                            hp = eye + tg * rd
                            hid = -2
                            nrm = ti.Vector([0.0, 0.0, 1.0])
                            en = ti.max(0.05 * pix * tg, 2e-5 * size)
                            phase = 2
                            k = 0
                    if phase == 2 and k == 0:
                        # taps farther from every piece than they rise see only the ground: ao = 1 exactly
                        if not ao_on or box_dist(hp, slo, shi) > 2.0 * size * look.AO_STEP * (look.AO_TAPS - 0.65) + d0:
                            phase = 3
                        else:
                            # the pieces that can come nearer to a tap than its height
                            top = size * look.AO_STEP * (look.AO_TAPS - 0.65)
                            ncand, _ = collect(hp, nrm, 0.0, top, d0 + top + margin, nd, n_nodes, cand, cout, idx)
                    if phase == 3 and s_end < 0.0:
                        # march the shadow ray only where it is inside the scene's box, and only
                        # for surfaces facing the sun (the others get no sunlight anyway)
                        so = hp + nrm * (2.0 * en)
                        s0, s_end = ray_box(so, sun, slo, shi)
                        s_end = ti.min(s_end, 1.5 * size)
                        st = ti.max(st, s0)
                        ub = BIG
                        if not shadows_on or st > s_end or nrm.dot(sun) <= 0.0:
                            phase = 4
                        else:
                            # pieces near enough to the shadow ray to darken it (the penumbra
                            # reaches st / SHADOW_K from it; its faint outer part is cut at
                            # PENUMBRA x the scene size)
                            grow = ti.min(s_end / look.SHADOW_K, look.PENUMBRA * size)
                            ncand, _ = collect(so, sun, st, s_end, grow, nd, n_nodes, cand, cout, idx)
                            if ncand == 0:
                                phase = 4
                col = sky(rd)
                if hid != -1:
                    sha = ti.max(ti.min(res, 1.0), 0.0)
                    base = interior_col
                    spec = 0.0 * sha
                    if hid == -2:
                        tile = look.GROUND_TILE * size
                        cx = ti.floor(hp[0] / tile) + ti.floor(hp[1] / tile)
                        base = ground_a
                        if cx - 2.0 * ti.floor(cx * 0.5) > 0.5:
                            base = ground_b
                    elif hin == 0:
                        base = vec(pc, hid, 18)
                        if nrm.dot(sun) > 0.0:
                            refl = sun - 2.0 * sun.dot(nrm) * nrm
                            spec = look.SPECULAR * ti.pow(ti.max(refl.dot(rd), 0.0), look.SHININESS)
                    dif = ti.max(nrm.dot(sun), 0.0) * sha
                    amb = (0.55 + 0.45 * nrm[2]) * ao
                    col = base * (sun_col * dif + sky_amb * amb) + spec * sha
                    if hid == -2:
                        fog = 1.0 - ti.exp(-((tg / (look.FOG * size)) ** 2))
                        col = col + (sky(rd) - col) * fog
                acc += col
                if s == 0:
                    th = BIG + 0.0 * t0
                    if hid >= 0:
                        th = t
                    elif hid == -2:
                        th = tg
                    aux[py, px] = ti.Vector([th, hid, hin, n_evals])
            c = acc / spp
            img[py, px] = ti.pow(ti.min(ti.max(c, 0.0), 1.0), look.GAMMA)

    @ti.kernel
    def distance(
        pts: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=1),
        out: ti.types.ndarray(dtype=ti.types.vector(4, F), ndim=1),
        cand: ti.types.ndarray(dtype=ti.i32, ndim=2),
        cout: ti.types.ndarray(dtype=F, ndim=2),
        pc: ti.types.ndarray(dtype=F, ndim=2),
        pl: ti.types.ndarray(dtype=F, ndim=2),
        nd: ti.types.ndarray(dtype=F, ndim=2),
        prm_o: ti.types.ndarray(dtype=F, ndim=1),
        prm_p: ti.types.ndarray(dtype=F, ndim=1),
        cfg: ti.types.ndarray(dtype=F, ndim=1),
    ):
        for i in range(pts.shape[0]):
            d, k, inter, ev = scene(
                pts[i],
                -1,
                BIG,
                pc,
                pl,
                nd,
                prm_o,
                prm_p,
                cfg[C_INV_LF],
                cfg[C_INV_LP],
                ti.cast(cfg[C_NODES], ti.i32),
                cand,
                cout,
                0,
                -1,
                0.0,
            )
            out[i] = ti.Vector([d, k, inter, ev])

    return render, distance
