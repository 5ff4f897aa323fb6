"""Exact ray chords: CSG of analytic primitives cut by convex cells.

Where an SDF graph is hard CSG (union, intersection, difference, negation)
of primitives whose ray intersection has a closed form (sphere, box,
cylinder, capped cylinder, capsule, half-space, ellipsoid, all of space) under affine
point transforms (translate, rotate, scale, orient), a ray's inside intervals
need no sphere tracing: each primitive gives one interval along the ray (they
are convex; an affine map keeps a ray a ray with the same parameter t), and
the inside set is the tree's boolean function of those intervals.  Between
two consecutive interval ends every primitive's membership is constant, so
the tree is evaluated once there, on membership values -1 (inside) and +1
(outside), with the same min / max / difference instructions as the distance
kernel.  A ray costs a few flops per primitive and per wall, and its chord
is exact to rounding: no step size, no root tolerance, no missed thin parts.

Cells that are convex polytopes (Voronoi cells, slices, bricks, box cells)
clip each ray exactly by their half-spaces, so every cell gets its own rays:
a randomly rotated and shifted lattice over the cell's own projection, with
its own budget, refined only while that cell misses its tolerance.  The same
rays measure the moments of the cell's polytope, whose exact moments are
known (:func:`..patterns.polytopes.polytope_moments`): for a fragment that
fills most of its cell the estimate is ``exact polytope - rays(polytope -
fragment)`` (a control variate), so only the parts the object leaves out
carry sampling error, and a cell wholly inside the object comes out exact.

The lattice of each (cell, run) has a uniformly random rotation and shift,
so every run is an unbiased estimate of every moment; runs give means and
standard errors exactly as in :mod:`.mass`.  Rays are summed per chunk in
the kernel's float type and added to 64-bit fixed-point accumulators, so
results are bit-identical whatever the thread count.

(No ``from __future__ import annotations`` here: Taichi reads the
``ti.template()`` annotations at compile time.)
"""

import hashlib
import linecache
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._taichi import ti
from .._ti_math import dot3
from ..backends.taichi_backend import DTYPES, KERNELS, _param_exprs
from ..sdf.program import INSTRUCTIONS, SCALAR, Program

BIG = 1e30
"""Stands for an unbounded interval end (metres along a ray)."""

MAX_LEAVES = 32
"""Primitives of the largest graph cast exactly (more: sphere tracing)."""

CHUNK = 256
"""Rays per kernel task (one fixed-point add per task and moment)."""

MAX_PIECES = 8
"""Pieces recorded per ray for :class:`..mass.RaySegments`."""

CANDIDATES = 32
"""Random rotations drawn per lattice; the one whose rays are farthest from
lying in a face of the cell is used (the random shift alone makes a lattice
unbiased, whatever its rotation)."""

SURFACE_QUANTILE = 0.02
"""Of the normals the first rays met in a cell, the quantile of ``|n . d|``
a ray direction d is scored by (the rays should cross the surface, not
graze it)."""

SURFACE_SEED = 12345
"""Seeds (with the cell's index) the choice of the points whose normals a cell keeps (:meth:`ChordCaster.see_surfaces`)."""

_QUANTUM = 2.0**-50


# ---------------------------------------------------------------------------
# ray intervals of the primitives, in the primitive's frame (d need not be
# unit: affine maps keep t).  Each returns (lo, hi); empty is (BIG, -BIG).
# ---------------------------------------------------------------------------
@ti.func
def _quadric(a, b, c):
    # roots of a t^2 + 2 b t + c = 0 as the interval where it is negative
    lo = 0.0 * a + BIG  # typed like the kernel's floats
    hi = -lo
    disc = b * b - a * c
    if a > 0 and disc > 0:
        s = ti.sqrt(disc)
        q = -(b + ti.select(b >= 0, s, -s))
        r1 = q / a
        r2 = c / q
        lo = ti.min(r1, r2)
        hi = ti.max(r1, r2)
    elif a <= 0 and c < 0:  # the ray runs along the axis, inside
        lo = -BIG
        hi = BIG
    return ti.Vector([lo, hi])


@ti.func
def R_sphere(o, d, c, r):
    oc = o - c
    return _quadric(dot3(d, d), dot3(oc, d), dot3(oc, oc) - r * r)


@ti.func
def _slab(o, d, lo_b, hi_b, iv):
    lo = iv[0]
    hi = iv[1]
    if d != 0:
        ta = (lo_b - o) / d
        tb = (hi_b - o) / d
        lo = ti.max(lo, ti.min(ta, tb))
        hi = ti.min(hi, ti.max(ta, tb))
    elif o <= lo_b or o >= hi_b:
        lo = BIG
        hi = -BIG
    return ti.Vector([lo, hi])


@ti.func
def R_round_box(o, d, c, h, r):
    # r is 0 on this path (checked before the kernel runs)
    z = 0.0 * r
    iv = ti.Vector([z - BIG, z + BIG])
    for k in ti.static(range(3)):
        iv = _slab(o[k], d[k], c[k] - h[k], c[k] + h[k], iv)
    if iv[0] >= iv[1]:
        iv = ti.Vector([z + BIG, z - BIG])
    return iv


@ti.func
def R_cylinder(o, d, r):
    return _quadric(d[0] * d[0] + d[1] * d[1], o[0] * d[0] + o[1] * d[1], o[0] * o[0] + o[1] * o[1] - r * r)


@ti.func
def R_capped_cylinder(o, d, r, hh):
    iv = _slab(o[2], d[2], -hh, hh, R_cylinder(o, d, r))
    if iv[0] >= iv[1]:
        iv = ti.Vector([0.0 * hh + BIG, 0.0 * hh - BIG])
    return iv


@ti.func
def R_capsule(o, d, a, bb, r):
    # convex: one interval, the hull of the wall's (a cylinder about a-b, cut
    # to the segment) and the two end balls'
    ba = bb - a
    ln = ti.sqrt(dot3(ba, ba))
    u = ba / ti.max(ln, 1e-300)
    oa = o - a
    dp = d - dot3(d, u) * u
    op = oa - dot3(oa, u) * u
    wall = _slab(dot3(oa, u), dot3(d, u), 0.0 * r, ln, _quadric(dot3(dp, dp), dot3(op, dp), dot3(op, op) - r * r))
    end_a = R_sphere(o, d, a, r)
    end_b = R_sphere(o, d, bb, r)
    lo = ti.min(end_a[0], end_b[0])
    hi = ti.max(end_a[1], end_b[1])
    if wall[0] < wall[1]:
        lo = ti.min(lo, wall[0])
        hi = ti.max(hi, wall[1])
    return ti.Vector([lo, hi])


@ti.func
def R_plane(o, d, n, offset):
    nd = dot3(n, d)
    val = dot3(n, o) - offset
    z = 0.0 * val
    iv = ti.Vector([z + BIG, z - BIG])
    if nd > 0:
        iv = ti.Vector([z - BIG, -val / nd])
    elif nd < 0:
        iv = ti.Vector([-val / nd, z + BIG])
    elif val < 0:
        iv = ti.Vector([z - BIG, z + BIG])
    return iv


@ti.func
def R_ellipsoid(o, d, radii):
    oe = o / radii
    de = d / radii
    return _quadric(dot3(de, de), dot3(oe, de), dot3(oe, oe) - 1.0)


@ti.func
def R_constant(o, d, c):
    z = 0.0 * o[0]
    iv = ti.Vector([z + BIG, z - BIG])
    if c < 0:
        iv = ti.Vector([z - BIG, z + BIG])
    return iv


LEAVES = {"sphere", "round_box", "cylinder", "capped_cylinder", "capsule", "plane", "ellipsoid", "constant"}
POINT_OPS = {"translate", "linear", "mul_point", "permute"}
BOOLEAN_OPS = {"min", "max", "sub", "neg", "mul"}


def castable(program: Program) -> bool:
    """Whether rays through ``program`` can be cast exactly (see the module
    notes): hard CSG of the analytic primitives under affine transforms,
    sharp boxes only, at most :data:`MAX_LEAVES` primitives."""
    leaves = 0
    for op in program.ops:
        if op.name in LEAVES:
            leaves += 1
            if op.name == "round_box" and program.params[op.p0 + 6] != 0.0:
                return False
        elif op.name not in POINT_OPS and op.name not in BOOLEAN_OPS:
            return False
    return 0 < leaves <= MAX_LEAVES and program.kinds[program.output] == SCALAR


def flat_directions(program: Program) -> tuple[np.ndarray, np.ndarray]:
    """Where rays along ``d`` meet the primitives' surfaces edge-on: unit
    normals (k, 3) of their flat faces (boxes, half-spaces, cylinder caps; a
    ray lying in such a face makes the chord jump across the lattice) and
    unit axes (m, 3) of their cylinders (rays along an axis lie in the wall),
    in the program's input frame."""
    mats: dict[int, np.ndarray] = {0: np.eye(3)}
    normals, axes = [], []
    prm = np.asarray(program.params, np.float64)
    for op in program.ops:
        if op.name in POINT_OPS:
            a = mats[op.args[0]]
            if op.name == "translate":
                m = a
            elif op.name == "linear":
                m = prm[op.p0 : op.p0 + 9].reshape(3, 3) @ a
            elif op.name == "mul_point":
                m = np.diag(prm[op.p0 : op.p0 + 3]) @ a
            else:  # permute
                m = np.eye(3)[[(1, 2, 0), (2, 0, 1), (0, 1, 2)][op.static[0]], :] @ a
            mats[op.out] = m
        elif op.name in LEAVES:
            a = mats[op.args[0]]
            if op.name == "round_box":
                normals.extend(a)  # rows: A^T e_k
            elif op.name == "plane":
                normals.append(a.T @ prm[op.p0 : op.p0 + 3])
            elif op.name == "capsule":
                axes.append(np.linalg.solve(a, prm[op.p0 + 3 : op.p0 + 6] - prm[op.p0 : op.p0 + 3]))
            elif op.name in ("cylinder", "capped_cylinder"):
                axes.append(np.linalg.solve(a, [0.0, 0.0, 1.0]))
                if op.name == "capped_cylinder":
                    normals.append(a[2])

    def unit(v: list) -> np.ndarray:
        arr = np.asarray(v, np.float64).reshape(-1, 3)
        return arr / np.maximum(np.linalg.norm(arr, axis=1, keepdims=True), 1e-300)

    return unit(normals), unit(axes)


def leaf_modes(program: Program, verts: list, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Per cell and primitive (cells, leaves) int32: 1 where the cell lies
    wholly inside the primitive (every vertex inside; the primitives are
    convex), 2 where wholly outside (its value at the cell's centre exceeds
    ``|A| * radius``, A the affine map into the primitive's frame, where it is
    1-Lipschitz), else 0 (cast the ray).  ``verts``: each cell's vertices
    (k, 3), in the program's input frame."""
    from ..backends.numpy_backend import param_groups

    counts = [len(v) for v in verts]
    pts = np.concatenate([*verts, centers]) if len(verts) else np.zeros((0, 3))
    cell = np.repeat(np.arange(len(verts)), counts)
    nv = len(cell)
    params = np.asarray(program.params, np.float64)
    values: dict[int, np.ndarray] = {0: pts}
    mats: dict[int, np.ndarray] = {0: np.eye(3)}
    modes = []
    for op in program.ops:
        ins = INSTRUCTIONS[op.name]
        if op.name in POINT_OPS:
            values[op.out] = ins.numpy(values[op.args[0]], *param_groups(program, op, params), *op.static)
            a = mats[op.args[0]]
            if op.name == "linear":
                a = params[op.p0 : op.p0 + 9].reshape(3, 3) @ a
            elif op.name == "mul_point":
                a = np.diag(params[op.p0 : op.p0 + 3]) @ a
            mats[op.out] = a
        elif op.name in LEAVES:
            f = ins.numpy(values[op.args[0]], *param_groups(program, op, params), *op.static)
            inside = np.ones(len(verts), bool)
            np.logical_and.at(inside, cell, f[:nv] <= 0)  # on the boundary counts: the closed set
            norm = np.linalg.norm(mats[op.args[0]], 2)
            outside = f[nv:] > norm * radii * (1 + 1e-9)
            modes.append(np.where(inside, 1, np.where(outside, 2, 0)))
    return np.ascontiguousarray(np.stack(modes, axis=1), np.int32) if modes else np.zeros((len(verts), 0), np.int32)


EMPTY, WHOLE, CONVEX, UNKNOWN = 0, 1, 2, 3
"""What :func:`cell_shapes` says of ``shape ∩ cell``: nothing of the shape,
the whole cell, a convex part of it, or any set."""


def _meet(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection of two such sets, per cell."""
    both_convex = ((a == CONVEX) | (a == WHOLE)) & ((b == CONVEX) | (b == WHOLE))
    out = np.where(both_convex, CONVEX, UNKNOWN)
    out = np.where(a == WHOLE, b, np.where(b == WHOLE, a, out))
    return np.where((a == EMPTY) | (b == EMPTY), EMPTY, out)


def _complement(a: np.ndarray) -> np.ndarray:
    return np.where(a == WHOLE, EMPTY, np.where(a == EMPTY, WHOLE, UNKNOWN))


def cell_shapes(program: Program, modes: np.ndarray) -> np.ndarray:
    """Per cell (a row of :func:`leaf_modes`' ``modes``), what the cell
    holds of the castable ``program``'s shape, certain from the modes alone:
    :data:`EMPTY`, :data:`WHOLE` (the cell lies inside the shape),
    :data:`CONVEX` (a convex set: the cell meets only primitives it does not
    lie wholly inside or outside of under intersections, and every primitive
    is convex, as are the cells and their affine images) or :data:`UNKNOWN`.
    A convex fragment is one piece, so the islands need not look for more."""
    n = len(modes)
    vals: dict[int, np.ndarray] = {}
    k = 0
    for op in program.ops:
        if op.name in POINT_OPS:
            continue  # affine point maps keep every one of these answers
        if op.name in LEAVES:
            if op.name == "constant":  # all of space or nothing
                v = np.full(n, WHOLE if program.params[op.p0] <= 0 else EMPTY)
            else:
                m = modes[:, k]
                v = np.where(m == 1, WHOLE, np.where(m == 2, EMPTY, CONVEX))
            k += 1
        elif op.name == "mul":  # a positive scale of the distance: the same set
            v = vals[op.args[0]]
        elif op.name == "neg":
            v = _complement(vals[op.args[0]])
        elif op.name == "max":
            v = _meet(vals[op.args[0]], vals[op.args[1]])
        elif op.name == "sub":
            v = _meet(vals[op.args[0]], _complement(vals[op.args[1]]))
        elif op.name == "min":  # union: a convex set only where one side is whole or empty
            a, b = vals[op.args[0]], vals[op.args[1]]
            v = np.where((a == WHOLE) | (b == WHOLE), WHOLE, np.where(a == EMPTY, b, np.where(b == EMPTY, a, UNKNOWN)))
        else:
            raise ValueError(f"cell_shapes: {op.name!r} is not cast exactly (check castable first)")
        vals[op.out] = v
    return np.asarray(vals[program.output], np.int64)


def generate_source(program: Program) -> str:
    """The chord kernel for ``program``'s structure (see the module notes)."""
    leaf, events, classify = [], [], []
    nleaf = 0
    for op in program.ops:
        args = [f"v{a}" for a in op.args]
        prm = _param_exprs(op) + [str(s) for s in op.static]
        if op.name in POINT_OPS:
            a = op.args[0]
            if op.name == "translate":
                leaf.append(f"o{op.out} = o{a} - {prm[0]}")
                leaf.append(f"d{op.out} = d{a}")
            else:
                leaf.append(f"o{op.out} = T_{op.name}({', '.join([f'o{a}', *prm])})")
                leaf.append(f"d{op.out} = T_{op.name}({', '.join([f'd{a}', *prm])})")
        elif op.name in LEAVES:
            a = op.args[0]
            leaf.append(f"iv{op.out} = ti.Vector([z + BIG, z - BIG])")
            leaf.append(f"if lm[c, {nleaf}] == 0:")
            leaf.append(f"    iv{op.out} = R_{op.name}({', '.join([f'o{a}', f'd{a}', *prm])})")
            leaf.append(f"elif lm[c, {nleaf}] == 1:")
            leaf.append(f"    iv{op.out} = ti.Vector([z - BIG, z + BIG])")
            nleaf += 1
            events.append(f"tn = ti.min(tn, ti.select(iv{op.out}[0] > t, iv{op.out}[0], tn))")
            events.append(f"tn = ti.min(tn, ti.select(iv{op.out}[1] > t, iv{op.out}[1], tn))")
            classify.append(f"v{op.out} = ti.select((iv{op.out}[0] < tm) & (tm < iv{op.out}[1]), -1.0, 1.0)")
        else:
            classify.append(f"v{op.out} = T_{op.name}({', '.join(args + prm)})")

    def block(lines: list[str], depth: int) -> str:
        return "\n".join(" " * depth + s for s in lines)

    return f"""
@ti.func
def mom(o, d, a, b):
    ln = b - a
    s1 = ln * (a + b) * 0.5
    s2 = ln * (a * a + a * b + b * b) / 3.0
    return ti.Vector([ln, ln * o[0] + s1 * d[0], ln * o[1] + s1 * d[1], ln * o[2] + s1 * d[2],
                      ln * o[0] * o[0] + 2.0 * s1 * o[0] * d[0] + s2 * d[0] * d[0],
                      ln * o[1] * o[1] + 2.0 * s1 * o[1] * d[1] + s2 * d[1] * d[1],
                      ln * o[2] * o[2] + 2.0 * s1 * o[2] * d[2] + s2 * d[2] * d[2],
                      ln * o[0] * o[1] + s1 * (o[0] * d[1] + d[0] * o[1]) + s2 * d[0] * d[1],
                      ln * o[0] * o[2] + s1 * (o[0] * d[2] + d[0] * o[2]) + s2 * d[0] * d[2],
                      ln * o[1] * o[2] + s1 * (o[1] * d[2] + d[1] * o[2]) + s2 * d[1] * d[2]])


@ti.kernel
def chords(prm: ti.types.ndarray(dtype=F, ndim=1), fp: ti.types.ndarray(dtype=F, ndim=3),
           ff: ti.types.ndarray(dtype=F, ndim=2),
           fi: ti.types.ndarray(dtype=ti.i32, ndim=2), tasks: ti.types.ndarray(dtype=ti.i32, ndim=2),
           acc: ti.types.ndarray(dtype=ti.i64, ndim=3), rec: ti.types.ndarray(dtype=F, ndim=3),
           cnt: ti.types.ndarray(dtype=ti.i32, ndim=1),
           lm: ti.types.ndarray(dtype=ti.i32, ndim=2), cfg: ti.types.ndarray(dtype=F, ndim=1)):
    inv_s = cfg[0]
    q = cfg[1]
    for k in range(tasks.shape[0]):
        j = tasks[k, 0]
        c = fi[j, 0]
        r = fi[j, 1]
        mu = fi[j, 2]
        base = fi[j, 3]
        corner = ti.Vector([ff[j, 0], ff[j, 1], ff[j, 2]])
        hu = ti.Vector([ff[j, 3], ff[j, 4], ff[j, 5]])
        hv = ti.Vector([ff[j, 6], ff[j, 7], ff[j, 8]])
        v0 = ti.Vector([ff[j, 9], ff[j, 10], ff[j, 11]])
        d0 = v0
        w = ff[j, 12]
        t_max = ff[j, 13]
        mf = ti.Vector.zero(F, 10)
        mp = ti.Vector.zero(F, 10)
        walks = 0
        for i in range(tasks[k, 1] * mu, tasks[k, 2] * mu):  # whole rows of the lattice
            iv = i // mu
            fv = ti.cast(iv, F)
            fu = ti.cast(i - iv * mu, F)
            o0 = corner + fu * hu + fv * hv
            t0 = 0.0 * inv_s
            t1 = t_max
            for kw in range(fi[j, 4]):
                # the wall's crossing, linear in the lattice indices (precomputed per lattice)
                val = fp[j, kw, 1] - fu * fp[j, kw, 2] - fv * fp[j, kw, 3]
                if fp[j, kw, 0] > 0:
                    t1 = ti.min(t1, val)
                elif fp[j, kw, 0] < 0:
                    t0 = ti.max(t0, val)
                elif val < 0:
                    t1 = -1.0
            if t1 > t0:
                z = 0.0 * t0
                on = o0 * inv_s
                mp += w * mom(on, d0, t0 * inv_s, t1 * inv_s)
{block(leaf, 16)}
                t = t0
                inside = False
                start = t0
                npc = 0
                while t < t1:
                    tn = t1
{block(events, 20)}
                    tm = 0.5 * (t + tn)
{block(classify, 20)}
                    now = v{program.output} < 0
                    walks += 1
                    if now and not inside:
                        start = t
                    close = inside and not now
                    end = t
                    if now and tn >= t1:
                        close = True
                        end = t1
                    if close:
                        mf += w * mom(on, d0, start * inv_s, end * inv_s)
                        if base >= 0 and npc < rec.shape[1]:
                            rec[base + i, npc, 0] = start
                            rec[base + i, npc, 1] = end
                        npc += 1
                    inside = now
                    t = tn
                if base >= 0:
                    cnt[base + i] = ti.min(npc, rec.shape[1])
        for e in ti.static(range(10)):
            ti.atomic_add(acc[r, c, e], ti.cast(ti.round(mf[e] * q), ti.i64))
            ti.atomic_add(acc[r, c, 10 + e], ti.cast(ti.round(mp[e] * q), ti.i64))
        ti.atomic_add(acc[r, c, 20], ti.cast(walks, ti.i64))
"""


def _kernel(program: Program, dtype: str) -> Any:
    key = ("chords", program.key, dtype)
    hit = KERNELS.get(key)
    if hit is not None:
        return hit
    source = generate_source(program)
    digest = hashlib.sha1(source.encode()).hexdigest()[:16]
    filename = f"<sdf_fracture-chords-{digest}-{dtype}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    ns: dict[str, Any] = {"ti": ti, "F": DTYPES[dtype][0]}
    ns.update({f"T_{name}": ins.taichi for name, ins in INSTRUCTIONS.items()})
    ns.update({name: value for name, value in globals().items() if name.startswith("R_")})
    ns["BIG"] = BIG
    exec(compile(source, filename, "exec", dont_inherit=True), ns)  # noqa: S102 - our own generated code
    return KERNELS.put(key, ns["chords"])


def _unit_parts(q: np.ndarray) -> np.ndarray:
    """The components ``w, x, y, z`` of the quaternions ``q`` (..., 4), normalised."""
    return np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)


def _directions(q: np.ndarray) -> np.ndarray:
    """The third columns (..., 3) of :func:`_rotations` of ``q`` (the same
    numbers), without the other six entries."""
    w, x, y, z = _unit_parts(q)
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)


def _low_quantile(a: np.ndarray, q: float) -> np.ndarray:
    """``np.quantile(a, q, axis=-1)`` (its linear method) for a small ``q``
    from the two order statistics it needs (a partition, not a sort); inf
    where they are: ``np.quantile`` gives nan there."""
    n = a.shape[-1]
    pos = q * (n - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, n - 1)
    t = pos - lo
    part = np.partition(a, (lo, hi), axis=-1)
    a0, a1 = part[..., lo], part[..., hi]
    with np.errstate(invalid="ignore"):
        # numpy's lerp: from the upper end when t >= 0.5 (bitwise its answer)
        out = a1 - (a1 - a0) * (1 - t) if t >= 0.5 else a0 + (a1 - a0) * t
    return np.where(np.isinf(a1), np.inf, out)


def _rotations(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of the quaternions ``q`` (..., 4) (normalised here)."""
    w, x, y, z = _unit_parts(q)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


class ChordCaster:
    """One shape (in its local frame, metres) and its cells' polytopes,
    with the compiled chord kernel.

    ``planes`` (P, 4) and ``pstart`` (cells + 1,): each cell's half-spaces
    ``n . x <= o`` in the local frame; ``vertices``: per cell its polytope's
    vertices (k, 3), local metres (None: the cell is culled).
    """

    def __init__(
        self,
        local_shape,
        planes: np.ndarray,
        pstart: np.ndarray,
        vertices: list,
        scale: float,
        dtype: str,
        modes: np.ndarray | None = None,
    ) -> None:
        self.program = local_shape.program()
        self.dtype = dtype
        self.np_dtype = DTYPES[dtype][1]
        self.kernel = _kernel(self.program, dtype)
        self.prm = self.program.param_array(self.np_dtype)
        self.flat_normals, self.axes = flat_directions(self.program)
        leaves = sum(op.name in LEAVES for op in self.program.ops)
        self.modes = np.zeros((len(vertices), leaves), np.int32) if modes is None else modes
        self.planes = np.ascontiguousarray(planes, self.np_dtype).reshape(-1, 4)
        if len(self.planes) == 0:
            self.planes = np.zeros((1, 4), self.np_dtype)
        self.pstart = np.ascontiguousarray(pstart, np.int32)
        self.vertices = vertices
        self.scale = scale
        self.n_cells = len(vertices)
        # per cell, its vertices and face normals padded to one length (repeats)
        kv = max((len(v) for v in vertices if v is not None), default=1)
        self.padded = np.zeros((self.n_cells, kv, 3))
        kn = max(int(np.diff(self.pstart).max(initial=1)), 1)
        self.wall = np.zeros((self.n_cells, kn, 4))  # each cell's walls (n, o), padded with repeats
        self.wall[..., 2] = 1.0
        for c, v in enumerate(vertices):
            if v is not None:
                self.padded[c] = v[np.arange(kv) % len(v)]
                rows = self.planes[self.pstart[c] : self.pstart[c + 1]].astype(np.float64)
                if len(rows):
                    self.wall[c] = rows[np.arange(kn) % len(rows)]
        self.normals = self.wall[..., :3]
        self.surface: np.ndarray | None = None  # per cell, normals the rays met (see :meth:`see_surfaces`)

    def see_surfaces(self, shape, got: dict, center: np.ndarray, cells: np.ndarray, most: int = 48) -> None:
        """From recorded pieces (:meth:`level`), the object's unit normals
        where the rays entered or left it inside each of ``cells``, at most
        ``most`` per cell (gradients of ``shape``, world frame, by central
        differences), which later lattices of the cell keep from grazing.
        The points are ``4 most`` of the ends of the cell's recorded pieces,
        a fixed choice of its own (not the estimate's randomness, nor
        dependent on other cells); only the chosen ends are computed."""
        ff, fi, offsets, rec = got["ff"], got["fi"], got["offsets"], got["rec"]
        cells = np.asarray(cells, np.int64)
        out = np.zeros((self.n_cells, most, 3)) if self.surface is None else self.surface
        self.surface = out
        frame_cell = fi[:, 0]
        by_cell = np.argsort(frame_cell, kind="stable")
        cuts = np.searchsorted(frame_cell[by_cell], np.arange(self.n_cells + 1))
        # every recorded piece once, ray by ray (global ray index), and where each frame's rays start among them
        all_ray, all_piece = recorded_pieces(got["cnt"])
        starts = np.searchsorted(all_ray, offsets)
        chosen_ray, chosen_piece, chosen_end, owners = [], [], [], []
        for c in cells:
            frames = by_cell[cuts[c] : cuts[c + 1]]  # its lattices, in order
            if not len(frames):
                continue
            sel = np.concatenate([np.arange(starts[f], starts[f + 1]) for f in frames])
            ray, piece = all_ray[sel], all_piece[sel]  # its pieces, ray by ray
            k = np.arange(2 * len(ray))  # the pieces' ends: (start, end) of each in turn
            if len(k) > 4 * most:
                k = np.random.default_rng([SURFACE_SEED, int(c)]).choice(len(k), 4 * most, replace=False)
            chosen_ray.append(ray[k // 2])
            chosen_piece.append(piece[k // 2])
            chosen_end.append(k % 2)
            owners.append(np.full(len(k), c))
        if not owners:
            return
        hit, piece, end = np.concatenate(chosen_ray), np.concatenate(chosen_piece), np.concatenate(chosen_end)
        owner = np.concatenate(owners)
        frame = np.searchsorted(offsets, hit, side="right") - 1
        i = hit - offsets[frame]
        mu = fi[frame, 2]
        o = ff[frame, 0:3] + (i % mu)[:, None] * ff[frame, 3:6] + (i // mu)[:, None] * ff[frame, 6:9] + center
        p = o + rec[hit, piece, end][:, None] * ff[frame, 9:12]
        eps = 1e-6 * self.scale
        fval = shape(p)
        on = np.abs(fval) <= 1e-9 * self.scale  # on the object's surface, not on a wall inside it
        p, owner = p[on], owner[on]
        # each cell keeps its first ``most`` such points: only theirs get gradients
        order = np.argsort(owner, kind="stable")
        cut = np.searchsorted(owner[order], np.arange(self.n_cells + 1))
        rank = np.arange(len(order)) - cut[owner[order]]
        order = order[rank < most]
        p, owner = p[order], owner[order]
        # the six offset points in one evaluation: +x, -x, +y, -y, +z, -z
        step = np.concatenate([eps * np.eye(3), -eps * np.eye(3)])[[0, 3, 1, 4, 2, 5]]
        f6 = np.asarray(shape((p[None] + step[:, None]).reshape(-1, 3))).reshape(6, len(p))
        g = np.stack([f6[0] - f6[1], f6[2] - f6[3], f6[4] - f6[5]], axis=1)
        g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        cut = np.searchsorted(owner, np.arange(self.n_cells + 1))
        for c in cells:
            got_c = g[cut[c] : cut[c + 1]]
            out[c, : len(got_c)] = got_c

    def level(
        self,
        cells: np.ndarray,
        rays: np.ndarray,
        runs: int,
        rngs: Sequence[np.random.Generator],
        record: bool = False,
    ) -> tuple[np.ndarray, int, dict | None]:
        """Per-run normalised moments (runs, len(cells), 20): the fragment's
        10 and the polytope's 10, from a lattice of about ``rays[k]`` rays per
        run over cell ``cells[k]``, its orientations and offsets drawn from
        ``rngs[k]`` (each cell its own stream, so a cell's lattices do not
        depend on which other cells share the call); the walk steps spent;
        with ``record``, the pieces of every ray (dict of per-ray arrays)."""
        nc = len(cells)
        if len(rngs) != nc:
            raise ValueError(f"level: {nc} cells but {len(rngs)} random streams")
        q = np.empty((nc, runs * CANDIDATES, 4))
        shift = np.empty((nc, runs, 2))
        for k, g in enumerate(rngs):  # each cell's draws from its own stream, then one conversion for all
            q[k] = g.normal(size=(runs * CANDIDATES, 4))
            shift[k] = g.uniform(0.0, 1.0, (runs, 2))
        # the candidates' ray directions alone (the third columns of their
        # rotations), (nc, runs * CANDIDATES, 3); the picked ones' full rotations below
        d = _directions(q)
        # the ray direction farthest from lying in a face of the cell: one
        # batched product per cell against its walls and the primitives' flat faces
        score = np.abs(d @ self.normals[cells].transpose(0, 2, 1)).min(axis=2)
        if len(self.flat_normals):
            score = np.minimum(score, np.abs(d @ self.flat_normals.T).min(axis=2))
        if len(self.axes):
            along = np.abs(d @ self.axes.T).max(axis=2)
            score = np.minimum(score, np.sqrt(np.maximum(1.0 - along**2, 0.0)))
        if self.surface is not None:
            # and, where the rays met curved surfaces in the cell, from grazing them
            # (a silhouette is where the chord has its square-root edge)
            seen = self.surface[cells]  # (nc, m, 3), zero rows where nothing was seen
            has = np.einsum("cmi,cmi->cm", seen, seen) > 0
            steer = np.flatnonzero(has.any(axis=1))  # the cells that saw some surface
            if len(steer):
                graze = np.abs(d[steer] @ seen[steer].transpose(0, 2, 1))
                lowest = _low_quantile(np.where(has[steer][:, None, :], graze, np.inf), SURFACE_QUANTILE)
                score[steer] = np.minimum(score[steer], np.where(np.isfinite(lowest), lowest, 1.0))
        pick = score.reshape(nc, runs, CANDIDATES).argmax(axis=2)
        q = np.take_along_axis(q.reshape(nc, runs, CANDIDATES, 4), pick[:, :, None, None], axis=2)[:, :, 0]
        rot = _rotations(q)  # (nc, runs, 3, 3)
        proj = self.padded[cells][:, None] @ rot  # (nc, runs, kv, 3): coordinates along u, v, d
        lo, hi = proj.min(axis=2), proj.max(axis=2)  # (nc, runs, 3)
        ext = np.maximum(hi - lo, 1e-12 * self.scale)
        h = np.sqrt(ext[..., 0] * ext[..., 1] / np.asarray(rays, np.float64)[:, None])
        mu = np.floor(ext[..., 0] / h - shift[..., 0]).astype(np.int64) + 1
        mv = np.floor(ext[..., 1] / h - shift[..., 1]).astype(np.int64) + 1
        u, w, dd = rot[..., 0], rot[..., 1], rot[..., 2]
        pad = 1e-6 * ext[..., 2] + 1e-9 * self.scale
        ff = np.empty((nc, runs, 14))
        ff[..., 0:3] = (
            (lo[..., 0] + shift[..., 0] * h)[..., None] * u
            + (lo[..., 1] + shift[..., 1] * h)[..., None] * w
            + (lo[..., 2] - pad)[..., None] * dd
        )
        ff[..., 3:6] = h[..., None] * u
        ff[..., 6:9] = h[..., None] * w
        ff[..., 9:12] = dd
        ff[..., 12] = h * h / self.scale**2
        ff[..., 13] = ext[..., 2] + 2 * pad
        fi = np.empty((nc, runs, 5), np.int64)
        fi[..., 0] = np.asarray(cells)[:, None]
        fi[..., 1] = np.arange(runs)[None, :]
        fi[..., 2] = mu
        fi[..., 3] = mu * mv  # rays; turned into offsets below
        fi[..., 4] = np.diff(self.pstart)[cells][:, None]
        # each wall's crossing t = (o_w - n . o) / (n . d), o = corner + i_u hu + i_v hv: linear in (i_u, i_v)
        pl = self.wall[cells]  # (nc, k, 4)
        nd = np.einsum("ckx,crx->crk", pl[..., :3], dd)
        num0 = pl[:, None, :, 3] - np.einsum("ckx,crx->crk", pl[..., :3], ff[..., 0:3])
        au = np.einsum("ckx,crx->crk", pl[..., :3], ff[..., 3:6])
        av = np.einsum("ckx,crx->crk", pl[..., :3], ff[..., 6:9])
        div = np.where(nd != 0, nd, 1.0)
        fp = np.stack([np.sign(nd), num0 / div, au / div, av / div], axis=-1).reshape(nc * runs, -1, 4)
        ff = ff.reshape(-1, 14)
        fi = fi.reshape(-1, 5)
        n_rays = fi[:, 3].copy()
        offsets = np.concatenate([[0], np.cumsum(n_rays)])
        fi[:, 3] = offsets[:-1] if record else -1
        # tasks: runs of whole rows of one lattice, about CHUNK rays each
        rows = np.maximum(CHUNK // fi[:, 2], 1)
        n_rows = n_rays // fi[:, 2]
        per = -(-n_rows // rows)
        frame = np.repeat(np.arange(len(n_rays)), per)
        first = (np.arange(len(frame)) - np.repeat(np.cumsum(per) - per, per)) * rows[frame]
        last = np.minimum(first + rows[frame], n_rows[frame])
        tasks = np.ascontiguousarray(np.column_stack([frame, first, last]), np.int32)
        acc = np.zeros((runs, self.n_cells, 21), np.int64)
        # the pieces of each ray, its first ``cnt`` slots written (the rest left as they come)
        rec = np.empty((int(offsets[-1]), MAX_PIECES, 2) if record else (1, 1, 2), self.np_dtype)
        cnt = np.zeros(int(offsets[-1]) if record else 1, np.int32)
        cfg = np.array([1.0 / self.scale, 1.0 / _QUANTUM], self.np_dtype)
        if len(tasks):
            self.kernel(
                self.prm,
                np.ascontiguousarray(fp, self.np_dtype),
                ff.astype(self.np_dtype),
                fi.astype(np.int32),
                tasks,
                acc,
                rec,
                cnt,
                self.modes,
                cfg,
            )
        mom = acc[:, cells, :20].astype(np.float64) * _QUANTUM
        walks = int(acc[:, :, 20].sum())
        got = None
        if record:
            got = dict(ff=ff, fi=fi, n_rays=n_rays, offsets=offsets, rec=rec, cnt=cnt)
        return mom, walks + int(n_rays.sum()), got


def recorded_pieces(cnt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ray, piece) of every recorded piece, ray by ray, from each ray's piece count."""
    cnt = np.asarray(cnt, np.int64)
    ray = np.repeat(np.arange(len(cnt)), cnt)
    start = np.cumsum(cnt) - cnt
    return ray, np.arange(len(ray)) - start[ray]


def recorded_segments(got: dict, n_cells: int, center: np.ndarray, scale: float):
    """Per cell (world metres) the ends of the recorded pieces, their runs
    and the cross-section each ray stands for (see ``RaySegments``)."""
    ff, fi, offsets, rec = got["ff"], got["fi"], got["offsets"], got["rec"]
    ray, piece = recorded_pieces(got["cnt"])
    frame = np.searchsorted(offsets, ray, side="right") - 1
    i = ray - offsets[frame]
    mu = fi[frame, 2]
    o = ff[frame, 0:3] + (i % mu)[:, None] * ff[frame, 3:6] + (i // mu)[:, None] * ff[frame, 6:9] + center
    d = ff[frame, 9:12]
    a, b = rec[ray, piece, 0], rec[ray, piece, 1]
    ends = np.stack([o + a[:, None] * d, o + b[:, None] * d], axis=1)
    area = ff[frame, 12] * scale**2
    cell = fi[frame, 0]
    run = fi[frame, 1]
    order = np.argsort(cell, kind="stable")
    cuts = np.searchsorted(cell[order], np.arange(n_cells + 1))
    return [
        (
            ends[order[cuts[c] : cuts[c + 1]]],
            run[order[cuts[c] : cuts[c + 1]]].astype(np.int64),
            area[order[cuts[c] : cuts[c + 1]]],
        )
        for c in range(n_cells)
    ]


def lattice_rays(area_cell: np.ndarray, area_ref: float, min_rays: int, least: int) -> np.ndarray:
    """First-level rays per run of each cell: the density of ``min_rays``
    over a body of mean projected area ``area_ref`` (m^2), at least
    ``least``; mean projected areas are a quarter of surface areas
    (Cauchy's formula for convex bodies)."""
    return np.maximum(np.ceil(min_rays * np.asarray(area_cell) / area_ref), least).astype(np.int64)
