"""Instructions of pattern programs: cell lookups and cell-value operators.

A pattern value (kind ``"cell"``) is a vec2 ``(cell id, distance to the wall
of that cell)``; ids travel as floats (exact below 2^24).  Cell kinds read
their data from a table appended to the parameter array (see
:class:`sdf_fracture.sdf.program.Instruction`), so seeds, rows and counts are
numbers, not structure: moving or re-seeding a pattern never recompiles.

Each kind's numpy, Taichi and GLSL (``shaders/patterns.glsl``) forms are side
by side here.  A point whose cell has no wall (a single Voronoi seed) reports
``NO_WALL``.
"""

import math

import numpy as np
from scipy.spatial import cKDTree

from .._taichi import ti
from .._ti_math import dot3, norm3, norm_sqr3
from ..sdf.program import CELL, SCALAR, VEC, instruction

NO_WALL = 1e30
"""Boundary distance reported where a cell has no wall (metres)."""

BIG = 1e30
"""Stands for an unbounded side of a box cell (finite so float32 and GLSL agree)."""

TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------
# interval boxes: cells of slices and bricks (exact SDF; +-BIG = unbounded)
# ---------------------------------------------------------------------------
def _np_interval_box(p, lo, hi):
    q = np.maximum(lo - p, p - hi)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@ti.func
def ti_interval_box(p, lo, hi):
    q = ti.max(lo - p, p - hi)
    return norm3(ti.max(q, 0.0)) + ti.min(ti.max(q[0], q[1], q[2]), 0.0)


instruction(
    "interval_box", args=[VEC], params=[3, 3], numpy=_np_interval_box, taichi=ti_interval_box, glsl="fIntervalBox"
)


def _np_argmin_cells(p, prm, off, width, cell_sdf):
    """Reference lookup of table kinds: the cell whose exact SDF is smallest
    (the only negative one), and minus that value as the wall distance."""
    base = int(off)
    n = int(prm[base])
    rows = prm[base + 1 : base + 1 + width * n].reshape(n, width)
    best = np.full(len(p), np.inf)
    best_id = np.zeros(len(p))
    for i in range(n):
        d = cell_sdf(p, rows[i])
        better = d < best
        best = np.where(better, d, best)
        best_id = np.where(better, i, best_id)
    return np.stack([best_id, -best], axis=1)


def _np_box_cells(p, prm, off):
    return _np_argmin_cells(p, prm, off, 6, lambda q, r: _np_interval_box(q, r[:3], r[3:]))


@ti.func
def ti_box_cells(p, prm: ti.template(), off):
    # the containing box by a cheap inside test (cells tile space with shared
    # faces, so exactly one half-open box holds p), then its exact SDF; the
    # argmin over all boxes (the numpy reference) is the fallback
    base = ti.cast(off, ti.i32)
    n = ti.cast(prm[base], ti.i32)
    best = 0.0 * p[0] + BIG
    best_id = 0.0 * p[0]
    found = -1
    for i in range(n):
        r = base + 1 + 6 * i
        if prm[r] <= p[0] < prm[r + 3] and prm[r + 1] <= p[1] < prm[r + 4] and prm[r + 2] <= p[2] < prm[r + 5]:
            found = i
            break
    if found >= 0:
        r = base + 1 + 6 * found
        best = ti_interval_box(
            p, ti.Vector([prm[r], prm[r + 1], prm[r + 2]]), ti.Vector([prm[r + 3], prm[r + 4], prm[r + 5]])
        )
        best_id = 0.0 * p[0] + found
        n = 0  # skip the fallback
    for i in range(n):
        r = base + 1 + 6 * i
        lo = ti.Vector([prm[r], prm[r + 1], prm[r + 2]])
        hi = ti.Vector([prm[r + 3], prm[r + 4], prm[r + 5]])
        d = ti_interval_box(p, lo, hi)
        if d < best:
            best = d
            best_id = 0.0 * p[0] + i
    return ti.Vector([best_id, -best])


instruction(
    "box_cells",
    args=[VEC],
    params=[1],
    result=CELL,
    table=True,
    numpy=_np_box_cells,
    taichi=ti_box_cells,
    glsl="cBoxCells",
)


# ---------------------------------------------------------------------------
# annular sectors: cells of radial (glass) patterns, extruded along z.
# Exact: the distance to the union of the four boundary pieces (two arcs, two
# radial segments), signed by the inside test.  r_out >= BIG / 2: no outer arc.
# ---------------------------------------------------------------------------
def _np_seg(px, py, ax, ay, ux, uy, length):
    t = np.clip((px - ax) * ux + (py - ay) * uy, 0.0, length)
    return np.hypot(px - ax - t * ux, py - ay - t * uy)


def _np_sector(p, r_in, r_out, a0, span):
    x, y = p[:, 0], p[:, 1]
    rho = np.hypot(x, y)
    t = np.mod(np.arctan2(y, x) - a0, TWO_PI)
    full = span >= TWO_PI - 1e-6  # the same threshold in Taichi and GLSL
    in_ang = np.ones(len(p), bool) if full else t < span
    a1 = a0 + span
    u0 = (math.cos(a0), math.sin(a0))
    u1 = (math.cos(a1), math.sin(a1))

    def arc(r):
        end = np.minimum(np.hypot(x - r * u0[0], y - r * u0[1]), np.hypot(x - r * u1[0], y - r * u1[1]))
        return np.where(in_ang, np.abs(rho - r), end)

    d = arc(r_in) if r_in > 0 else np.full(len(p), np.inf)  # a zero inner radius is no wall
    if r_out < BIG / 2:
        d = np.minimum(d, arc(r_out))
    if not full:
        length = r_out - r_in
        d = np.minimum(d, _np_seg(x, y, r_in * u0[0], r_in * u0[1], u0[0], u0[1], length))
        d = np.minimum(d, _np_seg(x, y, r_in * u1[0], r_in * u1[1], u1[0], u1[1], length))
    inside = in_ang & (rho >= r_in) & (rho < r_out)
    return np.where(inside, -d, d)


@ti.func
def _ti_seg(px, py, ax, ay, ux, uy, length):
    t = ti.math.clamp((px - ax) * ux + (py - ay) * uy, 0.0, length)
    dx = px - ax - t * ux
    dy = py - ay - t * uy
    return ti.sqrt(dx * dx + dy * dy)


@ti.func
def ti_sector(p, r_in, r_out, a0, span):
    x = p[0]
    y = p[1]
    rho = ti.sqrt(x * x + y * y)
    t = ti.atan2(y, x) - a0
    t = t - TWO_PI * ti.floor(t / TWO_PI)
    full = span >= TWO_PI - 1e-6
    in_ang = full or t < span
    a1 = a0 + span
    c0, s0 = ti.cos(a0), ti.sin(a0)
    c1, s1 = ti.cos(a1), ti.sin(a1)
    d = 0.0 * x + BIG
    # inner arc (a zero inner radius is no wall)
    if r_in <= 0:
        d = 0.0 * x + BIG
    elif in_ang:
        d = ti.abs(rho - r_in)
    else:
        d = ti.min(
            ti.sqrt((x - r_in * c0) ** 2 + (y - r_in * s0) ** 2), ti.sqrt((x - r_in * c1) ** 2 + (y - r_in * s1) ** 2)
        )
    if r_out < BIG / 2:
        if in_ang:
            d = ti.min(d, ti.abs(rho - r_out))
        else:
            d = ti.min(
                d,
                ti.sqrt((x - r_out * c0) ** 2 + (y - r_out * s0) ** 2),
                ti.sqrt((x - r_out * c1) ** 2 + (y - r_out * s1) ** 2),
            )
    if not full:
        length = r_out - r_in
        d = ti.min(d, _ti_seg(x, y, r_in * c0, r_in * s0, c0, s0, length))
        d = ti.min(d, _ti_seg(x, y, r_in * c1, r_in * s1, c1, s1, length))
    out = d
    if in_ang and rho >= r_in and rho < r_out:
        out = -d
    return out


instruction("sector", args=[VEC], params=[1, 1, 1, 1], numpy=_np_sector, taichi=ti_sector, glsl="fSector")


def _np_sector_cells(p, prm, off):
    return _np_argmin_cells(p, prm, off, 4, lambda q, r: _np_sector(q, *r))


@ti.func
def ti_sector_cells(p, prm: ti.template(), off):
    # the containing sector by a cheap radius-and-angle test, then its exact
    # SDF; the argmin over all sectors (the numpy reference) is the fallback
    # for points that rounding leaves between two wedges
    base = ti.cast(off, ti.i32)
    n = ti.cast(prm[base], ti.i32)
    best = 0.0 * p[0] + BIG
    best_id = 0.0 * p[0]
    rho = ti.sqrt(p[0] * p[0] + p[1] * p[1])
    theta = ti.atan2(p[1], p[0])
    found = -1
    for i in range(n):
        r = base + 1 + 4 * i
        if prm[r] <= rho < prm[r + 1]:
            t = theta - prm[r + 2]
            t = t - TWO_PI * ti.floor(t / TWO_PI)
            if prm[r + 3] >= TWO_PI - 1e-6 or t < prm[r + 3]:
                found = i
                break
    if found >= 0:
        r = base + 1 + 4 * found
        best = ti_sector(p, prm[r], prm[r + 1], prm[r + 2], prm[r + 3])
        best_id = 0.0 * p[0] + found
        n = 0
    for i in range(n):
        r = base + 1 + 4 * i
        d = ti_sector(p, prm[r], prm[r + 1], prm[r + 2], prm[r + 3])
        if d < best:
            best = d
            best_id = 0.0 * p[0] + i
    return ti.Vector([best_id, -best])


instruction(
    "sector_cells",
    args=[VEC],
    params=[1],
    result=CELL,
    table=True,
    numpy=_np_sector_cells,
    taichi=ti_sector_cells,
    glsl="cSectorCells",
)


# ---------------------------------------------------------------------------
# Voronoi.  Table: [n, gx, gy, gz, lo(3), h, origin(3), rep(G), seeds(3n)
# relative to origin, nb_start(n + 1), nb(...)]: a coarse grid whose cells
# name a seed near them, and each seed's Delaunay neighbours.
#
# Nearest seed: a greedy walk over the Delaunay graph from the grid cell's
# seed.  If s is not the nearest seed to x, a facet of s's Voronoi cell
# separates them and the neighbour across it is nearer, so the walk ends at
# the nearest seed.  Wall: the nearest bisector plane among the neighbours of
# that seed, |e| / 2 - (x - s1) . e / |e| with e = s_j - s1; a superset of the
# Voronoi neighbours is fine, since a redundant plane bounds a half-space
# containing the cell and is never nearer than the cell's own walls.
# ---------------------------------------------------------------------------
VORONOI_HEADER = 11


def voronoi_table(seeds: np.ndarray, indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Walk table for ``seeds`` (n, 3) float64; ``indptr``, ``indices`` hold
    each seed's Delaunay neighbours (CSR), a superset of its Voronoi
    neighbours."""
    n = len(seeds)
    origin = seeds.mean(axis=0)
    local = seeds - origin
    lo = local.min(axis=0)
    extent = local.max(axis=0) - lo
    live = extent > 1e-12 * max(float(extent.max()), 1e-300)
    h = 1.0
    if np.any(live):  # about one grid cell per seed, at most 64 per axis
        h = max((float(np.prod(extent[live])) / n) ** (1.0 / int(live.sum())), float(extent.max()) / 64.0)
    dims = np.maximum(np.ceil(extent / h).astype(np.int64), 1)
    axes = [lo[a] + (np.arange(dims[a]) + 0.5) * h for a in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    _, rep = cKDTree(local).query(centres)
    return np.concatenate([[n, *dims, *lo, h, *origin], rep, local.reshape(-1), indptr, indices]).astype(np.float64)


_TREES: dict[tuple, cKDTree] = {}


def _np_voronoi(p, prm, off):
    base = int(off)
    n = int(prm[base])
    dims = prm[base + 1 : base + 4].astype(np.int64)
    origin = prm[base + 8 : base + 11]
    s0 = base + VORONOI_HEADER + int(np.prod(dims))
    local = prm[s0 : s0 + 3 * n].reshape(n, 3)
    key = (n, hash(local.tobytes()))
    if key not in _TREES:
        if len(_TREES) > 16:
            _TREES.clear()
        _TREES[key] = cKDTree(local)
    return np.stack(voronoi_query(_TREES[key], local, p - origin), axis=1)


def voronoi_query(tree: cKDTree, seeds: np.ndarray, x: np.ndarray):
    """(cell id, exact wall distance) of points ``x`` for ``seeds``, float64,
    independent of the walk: KD-tree neighbours in growing batches until the
    next one is provably too far ((d_k - d_1) / 2 >= wall)."""
    n = len(seeds)
    d1, i1 = tree.query(x, k=1)
    wall = np.full(len(x), NO_WALL)
    if n == 1:
        return np.asarray(i1, np.float64), wall
    todo = np.arange(len(x))
    k = min(16, n)
    while len(todo):
        d, idx = tree.query(x[todo], k=k)
        s1 = seeds[i1[todo]]
        e = seeds[idx] - s1[:, None, :]
        le = np.linalg.norm(e, axis=2)
        # on ties the k-query may order the nearest seed anywhere: skip it by index
        own = idx == i1[todo, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            w = le / 2 - ((x[todo] - s1)[:, None, :] * e).sum(axis=2) / le
        w[own] = np.inf
        wall[todo] = np.minimum(wall[todo], w.min(axis=1))
        if k >= n:
            break
        done = (d[:, -1] - d1[todo]) / 2 >= wall[todo]
        todo = todo[~done]
        k = min(4 * k, n)
    return np.asarray(i1, np.float64), wall


@ti.func
def ti_voronoi(p, prm: ti.template(), off):
    base = ti.cast(off, ti.i32)
    n = ti.cast(prm[base], ti.i32)
    dims = ti.Vector([ti.cast(prm[base + 1], ti.i32), ti.cast(prm[base + 2], ti.i32), ti.cast(prm[base + 3], ti.i32)])
    lo = ti.Vector([prm[base + 4], prm[base + 5], prm[base + 6]])
    h = prm[base + 7]
    x = p - ti.Vector([prm[base + 8], prm[base + 9], prm[base + 10]])
    rep0 = base + VORONOI_HEADER
    s0 = rep0 + dims[0] * dims[1] * dims[2]
    nb0 = s0 + 3 * n
    cf = ti.floor((x - lo) / h)
    c = ti.Vector([0, 0, 0])
    for a in ti.static(range(3)):
        c[a] = ti.cast(ti.math.clamp(cf[a], 0.0, 0.0 + dims[a] - 1), ti.i32)
    bi = ti.cast(prm[rep0 + (c[0] * dims[1] + c[1]) * dims[2] + c[2]], ti.i32)
    s1 = ti.Vector([prm[s0 + 3 * bi], prm[s0 + 3 * bi + 1], prm[s0 + 3 * bi + 2]])
    best = norm_sqr3(x - s1)
    # walk; each pass also takes the walls of the current seed, so the last
    # pass (the one that finds no nearer neighbour) leaves the answer
    wall = 0.0 * x[0] + BIG
    moving = 1
    while moving:
        moving = 0
        nxt = bi
        s1 = ti.Vector([prm[s0 + 3 * bi], prm[s0 + 3 * bi + 1], prm[s0 + 3 * bi + 2]])
        u = x - s1
        wall = 0.0 * x[0] + BIG
        for t in range(ti.cast(prm[nb0 + bi], ti.i32), ti.cast(prm[nb0 + bi + 1], ti.i32)):
            j = ti.cast(prm[nb0 + n + 1 + t], ti.i32)
            sj = ti.Vector([prm[s0 + 3 * j], prm[s0 + 3 * j + 1], prm[s0 + 3 * j + 2]])
            d2 = norm_sqr3(x - sj)
            if d2 < best:
                best = d2
                nxt = j
                moving = 1
            e = sj - s1
            le = norm3(e)
            if le > 0:  # seeds are merged far above float32 resolution; guard anyway
                wall = ti.min(wall, 0.5 * le - dot3(u, e) / le)
        bi = nxt
    return ti.Vector([0.0 * x[0] + bi, wall])


instruction(
    "voronoi", args=[VEC], params=[1], result=CELL, table=True, numpy=_np_voronoi, taichi=ti_voronoi, glsl="cVoronoi"
)


# ---------------------------------------------------------------------------
# cell-value operators
# ---------------------------------------------------------------------------
def _np_cell_scale(c, s):
    return np.stack([c[:, 0], np.where(c[:, 1] >= NO_WALL * 0.5, NO_WALL, c[:, 1] * s)], axis=1)


@ti.func
def ti_cell_scale(c, s):
    w = c[1] * s
    if c[1] >= NO_WALL * 0.5:
        w = c[1]
    return ti.Vector([c[0], w])


instruction(
    "cell_scale", args=[CELL], params=[1], result=CELL, numpy=_np_cell_scale, taichi=ti_cell_scale, glsl="cScale"
)


def _np_cell_within(c, d, inv_lip, n_inner):
    inside = d < 0
    wall = np.abs(d) * inv_lip
    return np.stack([np.where(inside, c[:, 0], n_inner), np.where(inside, np.minimum(c[:, 1], wall), wall)], axis=1)


@ti.func
def ti_cell_within(c, d, inv_lip, n_inner):
    wall = ti.abs(d) * inv_lip
    out = ti.Vector([n_inner + 0.0 * c[0], wall])
    if d < 0:
        out = ti.Vector([c[0], ti.min(c[1], wall)])
    return out


instruction(
    "cell_within",
    args=[CELL, SCALAR],
    params=[1, 1],
    result=CELL,
    numpy=_np_cell_within,
    taichi=ti_cell_within,
    glsl="cWithin",
)


def _np_cell_refine(c, sub, prm, off, n_parent, n_sub):
    base = int(off)
    parent = c[:, 0].astype(np.int64)
    k = prm[base + parent]
    j = sub[:, 0]
    refined = k >= 0
    new_id = np.where(j == 0, c[:, 0], n_parent + k * (n_sub - 1) + j - 1)
    return np.stack(
        [np.where(refined, new_id, c[:, 0]), np.where(refined, np.minimum(c[:, 1], sub[:, 1]), c[:, 1])], axis=1
    )


@ti.func
def ti_cell_refine(c, sub, prm: ti.template(), off, n_parent, n_sub):
    k = prm[ti.cast(off, ti.i32) + ti.cast(c[0], ti.i32)]
    out = c
    if k >= 0:
        j = sub[0]
        new_id = c[0]
        if j != 0:
            new_id = n_parent + k * (n_sub - 1) + j - 1
        out = ti.Vector([new_id, ti.min(c[1], sub[1])])
    return out


instruction(
    "cell_refine",
    args=[CELL, CELL],
    params=[1, 1, 1],
    result=CELL,
    table=True,
    numpy=_np_cell_refine,
    taichi=ti_cell_refine,
    glsl="cRefine",
)


# ---------------------------------------------------------------------------
# labelled boxes: cutout patterns.  A cell is the union of the boxes carrying
# its label; the boxes tile space, so the wall of a point's cell is at the
# nearest box of another label: min over those of their (positive) SDFs.
# Table rows: lo(3), hi(3), label.
# ---------------------------------------------------------------------------
def _np_label_boxes(p, prm, off):
    base = int(off)
    n = int(prm[base])
    rows = prm[base + 1 : base + 1 + 7 * n].reshape(n, 7)
    d = np.stack([_np_interval_box(p, r[:3], r[3:6]) for r in rows], axis=1)
    labels = rows[:, 6]
    own = labels[np.argmin(d, axis=1)]
    other = np.where(labels[None, :] != own[:, None], d, np.inf).min(axis=1)
    return np.stack([own, np.minimum(other, NO_WALL)], axis=1)


@ti.func
def ti_label_boxes(p, prm: ti.template(), off):
    base = ti.cast(off, ti.i32)
    n = ti.cast(prm[base], ti.i32)
    best = 0.0 * p[0] + BIG
    own = 0.0 * p[0]
    for i in range(n):
        r = base + 1 + 7 * i
        d = ti_interval_box(
            p, ti.Vector([prm[r], prm[r + 1], prm[r + 2]]), ti.Vector([prm[r + 3], prm[r + 4], prm[r + 5]])
        )
        if d < best:
            best = d
            own = prm[r + 6]
    wall = 0.0 * p[0] + NO_WALL
    for i in range(n):
        r = base + 1 + 7 * i
        if prm[r + 6] != own:
            lo = ti.Vector([prm[r], prm[r + 1], prm[r + 2]])
            hi = ti.Vector([prm[r + 3], prm[r + 4], prm[r + 5]])
            wall = ti.min(wall, ti_interval_box(p, lo, hi))
    return ti.Vector([own, wall])


instruction(
    "label_boxes",
    args=[VEC],
    params=[1],
    result=CELL,
    table=True,
    numpy=_np_label_boxes,
    taichi=ti_label_boxes,
    glsl="cLabelBoxes",
)
