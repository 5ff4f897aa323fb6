"""Mass properties by parallel rays, with error bars.

Two paths share the estimator (runs of randomly rotated, shifted lattices,
means and standard errors, refinement until ``rtol``).  Where the SDF graph
is hard CSG of analytic primitives and the pattern's cells are convex
polytopes (Voronoi cells, slices, bricks, box cells), rays are cast exactly
(:mod:`.chords`): every cell gets its own lattices, refined per cell, and a
control variate from its polytope's exact moments.  A cell's lattices come
from its own random stream (:func:`cell_stream`), and its refinement
depends only on its own estimate, the object's reference volume
(``REFERENCE_RAYS``) and its share of ``max_rays``: so a cell computed
alone (``cells=``) gets the bits it gets among all, which is what lets a
fracture split across workers (``scale/split.py``).  Everything else (smooth
blends, noise, twists, tori, radial or warped cells) is sphere traced, as
described below; ``method="trace"`` asks for the tracer everywhere.

Sphere tracing: one *run* sends parallel rays in a random direction (a uniformly random
rotation) on a regular grid with a random shift, across the shape's bounds.
Along each ray the inside intervals are found by sphere tracing and refined
by regula falsi far below the step size, and the moments of 1, x and x x^T over
an interval integrate in closed form, so volume, centre of mass and inertia
come from the same rays.  A shifted grid is an unbiased estimate of each
moment; ``runs`` independent runs (rotation and shift) give a mean and a
standard error.  Random directions keep faces from lying along the rays,
where a grid converges only like its spacing h; elsewhere the chord length is
continuous across the grid and the error falls like h^2 to h^2.6 (measured
on the CSG scene's 32 Voronoi fragments: rms relative volume error 8.4e-4,
9.8e-5, 2.2e-5 at 2^14, 2^16, 2^18 rays per run; per-ray jitter instead of a
shifted lattice was 10x worse).  Each level
predicts the rays the next one needs from the measured error, so only what
the requested accuracy needs is spent.

Fragments of a pattern come from the same rays: inside an interval a ray
walks the pattern's cells, stepping by the wall distance (exact for
Voronoi cells, whose walls are bisector planes) and, where the id changes,
solving for the wall by regula falsi on the signed wall distance; every
piece adds its moments to its own cell.

Accumulation is in 64-bit fixed point (integer atomics are associative), so
results are bit-identical whatever the thread count or backend schedule.
Work happens in a frame centred on the shape's bounds, with moments in units
of the bounds' half-diagonal, so objects far from the origin or at any scale
keep their relative precision; kernels are float64 by default.
"""

import hashlib
import logging
import math
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from .._memory import check_budget
from .._taichi import ti
from ..backends.taichi_backend import DTYPES, KERNELS, compiled
from ..patterns.base import Pattern
from ..patterns.polytopes import box_halfspaces
from ..sdf.node import SDF, ArgumentTypeError, check_scalar, check_seed
from .roots import bracketed_root, cell_sampler, march_step, next_eval

_QUANTUM = 2.0**-50
"""Fixed-point quantum of the moment accumulators (normalised units)."""

MAX_PIECES = 8
"""Pieces (cells crossed inside the object) kept per recorded ray for boundary points."""

CELL_BYTES = 64 * 1024
"""Memory one cell of a pattern may take while its mass properties are
estimated (bytes: its polytope, lattices, moments and recorded chords; a
fracture adds its islands and hull); a request for more cells than fit in
the memory available is refused before it allocates.  ``python
benchmarks/bench_memory.py --sections cells`` measures it (BENCHMARKS.md)."""

_LOG = logging.getLogger("sdf_fracture.sampling")


@dataclass
class MassProperties:
    """Mass properties of a solid of uniform density.

    Units: metres, kilograms (density in kg/m^3).  ``inertia`` is the 3x3
    inertia tensor about the centre of mass (kg m^2), in world axes, with the
    usual sign convention (positive diagonal, products of inertia
    ``-rho * integral(x y)``).  ``*_stderr`` are standard errors over ``runs``
    independent ray grids of ``rays`` rays each (delta method for the centre
    and inertia); ``converged`` is False when ``max_rays`` stopped the
    refinement before ``rtol`` was met; ``evaluations`` counts field
    evaluations spent on the final level.
    """

    volume: float
    volume_stderr: float
    mass: float
    center_of_mass: np.ndarray
    center_of_mass_stderr: np.ndarray
    inertia: np.ndarray
    inertia_stderr: np.ndarray
    density: float
    rays: int
    runs: int
    converged: bool
    evaluations: int = 0

    def part(self, volume: float, center_of_mass: np.ndarray, inertia: np.ndarray) -> "MassProperties":
        """A part of this solid (one island of a fragment): its ``volume``
        (m^3), ``center_of_mass`` (m) and ``inertia`` (kg m^2, about that
        centre), with this solid's density, rays and runs, its volume and
        inertia errors scaled to the part's share and its centre's error kept."""
        whole = max(self.volume, 1e-300)
        return MassProperties(
            volume=volume,
            volume_stderr=self.volume_stderr * volume / whole,
            mass=self.density * volume,
            center_of_mass=center_of_mass,
            center_of_mass_stderr=self.center_of_mass_stderr,
            inertia=inertia,
            inertia_stderr=self.inertia_stderr * volume / whole,
            density=self.density,
            rays=self.rays,
            runs=self.runs,
            converged=self.converged,
            evaluations=0,
        )

    def principal_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centre of mass (m), principal axes as the columns of a rotation
        (right-handed), principal moments (kg m^2, ascending, floored at 1e-9
        of the largest so that no body gets a zero moment))."""
        return (self.center_of_mass, *principal_axes(self.inertia))


def principal_axes(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes of an inertia tensor (kg m^2) as the columns of a
    rotation (right-handed) and its principal moments (ascending, floored
    at 1e-9 of the largest so that no body gets a zero moment)."""
    w, v = np.linalg.eigh(inertia)
    if np.linalg.det(v) < 0:
        v[:, 0] = -v[:, 0]
    return v, np.maximum(w, 1e-9 * max(float(w.max()), 1e-30))


@dataclass
class RaySegments:
    """The pieces of one cell that the recorded rays crossed.

    ``ends`` (M, 2, 3): where each piece's chord enters and leaves
    ``object ∩ cell`` (world m; the chord between them lies inside);
    ``run`` (M,): the run (independent grid) of its ray; ``area`` (M,): the
    cross-section (m^2) each ray of that run stands for.  The moments of a
    set of pieces, summed over a run, estimate that set's moments
    (:func:`segment_mass_properties`).
    """

    ends: np.ndarray
    run: np.ndarray
    area: np.ndarray

    def __len__(self) -> int:
        return len(self.ends)


@dataclass
class FragmentMassProperties:
    """Mass properties of every cell of a pattern over one object (arrays
    indexed by cell id; see :class:`MassProperties` for units).  Cells that
    miss the object have zero volume, mass and inertia and their centre of
    mass is the zero vector (``empty[i]`` is True)."""

    volume: np.ndarray
    volume_stderr: np.ndarray
    mass: np.ndarray
    center_of_mass: np.ndarray
    center_of_mass_stderr: np.ndarray
    inertia: np.ndarray
    inertia_stderr: np.ndarray
    empty: np.ndarray
    density: float
    rays: int
    runs: int
    converged: bool
    evaluations: int = 0
    boundary_segments: list[RaySegments] | None = None
    reference_volume: float | None = None
    """The object's volume (m^3) that ``min_fraction`` was measured against
    (the exact-chord path, several cells, refining), else None."""

    def __len__(self) -> int:
        return len(self.volume)

    def __getitem__(self, i: int) -> MassProperties:
        return MassProperties(
            float(self.volume[i]),
            float(self.volume_stderr[i]),
            float(self.mass[i]),
            self.center_of_mass[i],
            self.center_of_mass_stderr[i],
            self.inertia[i],
            self.inertia_stderr[i],
            self.density,
            self.rays,
            self.runs,
            self.converged,
            self.evaluations,
        )

    @property
    def boundary_points(self) -> list[np.ndarray] | None:
        """Per cell, where the recorded rays enter and leave its pieces
        (M, 3) (world m; views of ``boundary_segments``), or None."""
        if self.boundary_segments is None:
            return None
        return [s.ends.reshape(-1, 3) for s in self.boundary_segments]

    @property
    def total_volume(self) -> float:
        """Sum of the fragment volumes (m^3)."""
        return float(self.volume.sum())


def equivalent_box(props: MassProperties) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The solid box with the same mass, centre and inertia: its centre (m),
    axes (3x3, columns: principal axes, a right-handed frame) and full side
    lengths (m) along them.  For a box of sides a, b, c the principal
    moments are m (b^2 + c^2) / 12 and so on, so a^2 = 6 (I2 + I3 - I1) / m."""
    w, v = np.linalg.eigh(np.asarray(props.inertia, float))
    if np.linalg.det(v) < 0:
        v[:, 0] = -v[:, 0]
    m = max(float(props.mass), 1e-300)
    sq = 6.0 * (w.sum() - 2.0 * w) / m
    return np.asarray(props.center_of_mass, float), v, np.sqrt(np.maximum(sq, 0.0))


# ---------------------------------------------------------------------------
# kernel
# ---------------------------------------------------------------------------
def _kernel(shape: SDF, pattern: Pattern | None, dtype: str):
    entry = compiled(shape, dtype)
    pentry = compiled(pattern, dtype) if pattern is not None else None
    key = ("mass", entry.key, dtype, pentry.key if pentry else None)
    kernel = KERNELS.get(key)
    if kernel is not None:
        return entry, pentry, kernel
    f = entry.func
    F = DTYPES[dtype][0]
    has_pattern = pentry is not None
    g = pentry.func if has_pattern else f

    step = march_step(f)
    root_cell = bracketed_root(cell_sampler(g))

    @ti.func
    def add(acc: ti.template(), r, c, o, d, a, b, w):
        # moments of 1, x, x x^T over x = o + t d, t in [a, b] (normalised
        # units), times the ray's area weight w, in fixed point
        ln = b - a
        s1 = ln * (a + b) * 0.5
        s2 = ln * (a * a + a * b + b * b) / 3.0
        q = w / _QUANTUM
        acc[r, c, 0] += ti.cast(ti.round(q * ln), ti.i64)
        for k in ti.static(range(3)):
            acc[r, c, 1 + k] += ti.cast(ti.round(q * (ln * o[k] + s1 * d[k])), ti.i64)
        for k in ti.static(range(3)):
            acc[r, c, 4 + k] += ti.cast(
                ti.round(q * (ln * o[k] * o[k] + 2.0 * s1 * o[k] * d[k] + s2 * d[k] * d[k])), ti.i64
            )
        for k in ti.static(range(3)):
            i = ti.static((0, 0, 1)[k])
            j = ti.static((1, 2, 2)[k])
            val = ln * o[i] * o[j] + s1 * (o[i] * d[j] + d[i] * o[j]) + s2 * d[i] * d[j]
            acc[r, c, 7 + k] += ti.cast(ti.round(q * val), ti.i64)

    @ti.func
    def keep(pieces: ti.template(), r, i, k, c, a, b):
        # piece k of ray i of run r (cell, ends in metres along the ray) for
        # the boundary points, if this ray is one of those recorded
        if r < pieces.shape[0] and i < pieces.shape[1] and k < pieces.shape[2]:
            pieces[r, i, k] = ti.Vector([ti.cast(c, F), a, b])

    @ti.func
    def segment(
        acc: ti.template(),
        pieces: ti.template(),
        pprm: ti.template(),
        r,
        i,
        npc,
        o,
        d,
        a,
        b,
        w,
        inv_s,
        min_step,
        tol,
        ncells,
    ):
        # add [a, b] (metres along the ray) to the cells it crosses.  One
        # pattern evaluation per pass (each call site inlines the whole
        # pattern, so fewer sites compile faster): after a wall the next pass
        # evaluates just beyond it to learn the new cell.  Returns the
        # evaluations and the ray's count of pieces.
        on = o * inv_s
        steps = 0
        if ti.static(has_pattern):
            cid = ti.cast(-1.0, F)
            wall = ti.cast(0.0, F)
            start = a
            t = a
            t_prev = a
            fresh = True
            going = True
            while going:
                cn = g(o + t * d, pprm)
                steps += 1
                if fresh:
                    cid = cn[0]
                    wall = cn[1]
                    fresh = False
                elif cn[0] != cid:
                    lo, hi, nb = root_cell(o, d, pprm, t_prev, t, wall, -cn[1], cid, tol)
                    steps += nb
                    tb = 0.5 * (lo + hi)
                    c = ti.min(ti.max(ti.cast(cid, ti.i32), 0), ncells - 1)
                    add(acc, r, c, on, d, start * inv_s, tb * inv_s, w)
                    keep(pieces, r, i, npc, c, start, tb)
                    npc += 1
                    start = tb
                    t = hi
                    fresh = True
                else:
                    wall = cn[1]
                if not fresh:
                    if t >= b:
                        going = False
                    else:
                        t_prev = t
                        t = ti.min(t + ti.max(wall, min_step), b)
            c = ti.min(ti.max(ti.cast(cid, ti.i32), 0), ncells - 1)
            add(acc, r, c, on, d, start * inv_s, b * inv_s, w)
            keep(pieces, r, i, npc, c, start, b)
        else:
            add(acc, r, 0, on, d, a * inv_s, b * inv_s, w)
            keep(pieces, r, i, npc, 0, a, b)
        return steps, npc + 1

    @ti.kernel
    def moments(
        prm: ti.types.ndarray(dtype=F, ndim=1),
        pprm: ti.types.ndarray(dtype=F, ndim=1),
        frames: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=2),
        grids: ti.types.ndarray(dtype=ti.i32, ndim=2),
        cfg: ti.types.ndarray(dtype=F, ndim=1),
        acc: ti.types.ndarray(dtype=ti.i64, ndim=3),
        stats: ti.types.ndarray(dtype=ti.i64, ndim=2),
        pieces: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=3),
    ):
        inv_l = cfg[0]
        min_step = cfg[1]
        tol = cfg[2]
        t_max = cfg[3]
        max_steps = ti.cast(cfg[4], ti.i64)
        inv_s = cfg[5]
        ncells = acc.shape[1]
        n_max = ti.cast(cfg[6], ti.i32)
        for r, i in ti.ndrange(grids.shape[0], n_max):
            mu = grids[r, 0]
            if i < mu * grids[r, 1]:
                iu = i % mu
                iv = i // mu
                o = frames[r, 0] + ti.cast(iu, F) * frames[r, 1] + ti.cast(iv, F) * frames[r, 2]
                d = frames[r, 3]
                wr = frames[r, 4][0]  # the ray's area weight
                # one field evaluation per pass and one segment call (each
                # site inlines the whole SDF or pattern)
                t = 0.0 * inv_l
                t_eval = t
                v = t
                inside = False
                start = t
                seg_b = t
                steps = ti.cast(0, ti.i64)
                npc = 0  # pieces of this ray so far
                first = True
                going = True
                while going:
                    v_next, now, crossed, tc, n = step(o, d, prm, t, t_eval, v, inside, first, tol)
                    steps += n
                    emit = False
                    if first:
                        inside = now
                        start = t_eval
                        first = False
                    elif crossed:
                        if now:
                            start = tc
                        else:
                            emit = True
                            seg_b = tc
                        inside = now
                    t = t_eval
                    v = v_next
                    if t < t_max and steps < max_steps:
                        t_eval = next_eval(t, v, inv_l, min_step, t_max)
                    else:
                        going = False
                        if inside:
                            emit = True
                            seg_b = t
                    if emit:
                        ns, npc = segment(
                            acc, pieces, pprm, r, i, npc, o, d, start, seg_b, wr, inv_s, min_step, tol, ncells
                        )
                        steps += ns
                stats[r, 0] += steps
                if t < t_max:
                    stats[r, 1] += 1

    return entry, pentry, KERNELS.put(key, moments)


# ---------------------------------------------------------------------------
# estimator
# ---------------------------------------------------------------------------
def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


class _Estimator:
    """Shape (and pattern) in the local frame, with its compiled kernel."""

    def __init__(self, shape: SDF, pattern: Pattern | None, dtype: str, min_step: float | None):
        if dtype not in DTYPES:
            raise ValueError(f"dtype must be 'f32' or 'f64', got {dtype!r}")
        lo, hi = shape.bounds
        self.centre = (lo + hi) / 2
        ext = float(np.max(hi - lo))
        self.half = np.maximum((hi - lo) / 2, 1e-9 * ext)
        self.scale = float(np.linalg.norm(self.half))  # moments in units of this
        self.local = shape.translate(-self.centre)
        self.pattern = pattern.placed(at=-self.centre) if pattern is not None else None
        self.n_cells = pattern.n_cells if pattern is not None else 1
        self.dtype = dtype
        size = 2 * self.scale
        self.min_step = check_scalar("min_step", min_step if min_step is not None else 1e-4 * size, positive=True)
        floor = (4e-7 if dtype == "f32" else 1e-15) * size
        self.tol = max(1e-6 * self.min_step, floor)
        self.entry, self.pentry, self.kernel = _kernel(self.local, self.pattern, dtype)
        np_dtype = DTYPES[dtype][1]
        self.prm = self.entry.params(self.local.program())
        self.pprm = self.pentry.params(self.pattern.program()) if self.pattern is not None else np.zeros(1, np_dtype)
        self.inv_l = 1.0 / shape.lipschitz

    def level(self, rays: int, runs: int, rng: np.random.Generator, keep_rays: int = 0) -> tuple[np.ndarray, int]:
        """Normalised moments (runs, n_cells, 10) from ``runs`` grids of about
        ``rays`` rays each, and the field evaluations spent.  With
        ``keep_rays``, the ends of the pieces of the first ``keep_rays``
        rays of each run (all of them when ``keep_rays >= rays``) are kept in
        ``self.segments`` (per cell)."""
        np_dtype = DTYPES[self.dtype][1]
        frames = np.zeros((runs, 5, 3))
        grids = np.zeros((runs, 2), np.int32)
        ext = np.zeros(runs)  # half extent of the bounds along each run's rays
        for r in range(runs):
            rot = _random_rotation(rng)
            u, v, d = rot[:, 0], rot[:, 1], rot[:, 2]
            eu, ev, ed = (float(np.abs(a) @ self.half) for a in (u, v, d))
            h = math.sqrt(4 * eu * ev / rays)
            mu, mv = math.ceil(2 * eu / h), math.ceil(2 * ev / h)
            su, sv = rng.uniform(0.0, 1.0, 2)
            ext[r] = ed * (1 + 1e-6) + 1e-9 * self.scale
            frames[r, 0] = -eu * u - ev * v - ext[r] * d + su * h * u + sv * h * v
            frames[r, 1] = h * u
            frames[r, 2] = h * v
            frames[r, 3] = d
            frames[r, 4, 0] = h * h / self.scale**2
            grids[r] = (mu, mv)
        # one t_max for all runs: every ray starts outside the bounds on its side
        t_max = 2 * ext.max()
        frames[:, 0] -= (ext.max() - ext)[:, None] * frames[:, 3]
        n_max = int(grids.prod(axis=1).max())
        max_steps = int(2 * t_max / self.min_step) + 1024
        cfg = np.array([self.inv_l, self.min_step, self.tol, t_max, max_steps, 1.0 / self.scale, n_max], np_dtype)
        acc = np.zeros((runs, self.n_cells, 10), np.int64)
        stats = np.zeros((runs, 2), np.int64)
        if keep_rays >= rays:
            keep_rays = n_max  # the whole grid of every run
        pieces = np.full((runs, keep_rays, MAX_PIECES, 3) if keep_rays else (1, 1, 1, 3), -1.0, np_dtype)
        self.kernel(self.prm, self.pprm, frames.astype(np_dtype), grids, cfg, acc, stats, pieces)
        if keep_rays:
            self.segments = self._boundary_segments(pieces.astype(np.float64), frames, grids)
        if stats[:, 1].any():
            raise ValueError(
                f"sphere tracing hit its step cap on {int(stats[:, 1].sum())} rays; "
                "the shape's Lipschitz bound may be far too loose"
            )
        return acc.astype(np.float64) * _QUANTUM, int(stats[:, 0].sum())

    def _boundary_segments(self, pieces: np.ndarray, frames: np.ndarray, grids: np.ndarray) -> list[RaySegments]:
        r, i, k = np.nonzero(pieces[..., 0] >= 0)
        mu = grids[r, 0]
        o = frames[r, 0] + (i % mu)[:, None] * frames[r, 1] + (i // mu)[:, None] * frames[r, 2] + self.centre
        d = frames[r, 3]
        got = pieces[r, i, k]
        ends = np.stack([o + got[:, 1:2] * d, o + got[:, 2:3] * d], axis=1)
        area = frames[r, 4, 0] * self.scale**2
        lab = got[:, 0].round().astype(np.int64)
        order = np.argsort(lab, kind="stable")
        bounds = np.searchsorted(lab[order], np.arange(self.n_cells + 1))
        out = []
        for c in range(self.n_cells):
            sel = order[bounds[c] : bounds[c + 1]]
            out.append(RaySegments(ends[sel], r[sel].astype(np.int64), area[sel]))
        return out


@dataclass
class _Summary:
    """Per-cell estimates and their standard errors: volumes (m^3), centres
    of mass (m), inertia tensors about the centres (kg m^2), which cells the
    rays found empty, and the recorded ray segments (when asked for)."""

    volume: np.ndarray
    volume_stderr: np.ndarray
    com: np.ndarray
    com_stderr: np.ndarray
    inertia: np.ndarray
    inertia_stderr: np.ndarray
    empty: np.ndarray
    segments: list[RaySegments] | None = None


@dataclass
class _Estimate:
    """What an estimator returns: the summary, the rays per run it used, whether
    it met the tolerances, the field evaluations it spent, its worst standard
    error over what the tolerances allow, and the density (kg/m^3)."""

    summary: _Summary
    rays: int
    converged: bool
    evaluations: int
    worst: float
    density: float
    reference: float | None = None


def _summarise(mom: np.ndarray, scale: float, centre: np.ndarray, rho: float) -> _Summary:
    """Means, values and delta-method standard errors from per-run normalised
    moments (runs, cells, 10)."""
    runs = mom.shape[0]
    mean = mom.mean(axis=0)
    vol = mean[:, 0]
    empty = vol <= 0
    safe = np.where(empty, 1.0, vol)
    c = np.where(empty[:, None], 0.0, mean[:, 1:4] / safe[:, None])

    def sym(m):
        return np.stack(
            [
                np.stack([m[..., 4], m[..., 7], m[..., 8]], -1),
                np.stack([m[..., 7], m[..., 5], m[..., 9]], -1),
                np.stack([m[..., 8], m[..., 9], m[..., 6]], -1),
            ],
            -2,
        )

    def inertia_of(s_c):
        tr = np.trace(s_c, axis1=-2, axis2=-1)
        return rho * (tr[..., None, None] * np.eye(3) - s_c)

    s = sym(mean)
    s_c = s - vol[:, None, None] * c[:, :, None] * c[:, None, :]
    inertia = inertia_of(s_c)
    d = mom - mean[None]
    dv = d[..., 0]
    dm1 = d[..., 1:4]
    dcom = (dm1 - c[None] * dv[..., None]) / safe[None, :, None]
    ds_c = sym(d) - (dm1[..., :, None] * c[None, :, None, :] + c[None, :, :, None] * dm1[..., None, :])
    ds_c = ds_c + c[None, :, :, None] * c[None, :, None, :] * dv[..., None, None]
    di = inertia_of(ds_c)

    def err(x):
        return np.sqrt((x**2).sum(axis=0) / (runs - 1) / runs)

    s3, s5 = scale**3, scale**5
    return _Summary(
        volume=vol * s3,
        volume_stderr=err(dv) * s3,
        com=np.where(empty[:, None], 0.0, c * scale + centre),
        com_stderr=np.where(empty[:, None], 0.0, err(dcom) * scale),
        inertia=np.where(empty[:, None, None], 0.0, inertia * s5),
        inertia_stderr=np.where(empty[:, None, None], 0.0, err(di) * s5),
        empty=empty,
    )


def _worst(summary: _Summary, rtol: float, min_fraction: float, moment_rtol: float) -> float:
    """Largest ratio of a standard error to what the tolerances allow: the
    total volume relative to itself (``rtol``), and for every fragment of at
    least ``min_fraction`` of the total its volume relative to itself
    (``rtol``), its centre relative to its size (cube root of its volume) and
    its inertia relative to its largest entry (``moment_rtol``).  Smaller
    fragments count only through the total."""
    vol = summary.volume
    total = vol.sum()
    if total <= 0:
        return math.inf
    ratios = [math.sqrt(float((summary.volume_stderr**2).sum())) / total / rtol]
    big = vol >= min_fraction * total
    if not big.any():  # thousands of cells, none of min_fraction: the total answers for them all
        return ratios[0]
    ratios.append(float(np.max(summary.volume_stderr[big] / vol[big])) / rtol)
    size = np.cbrt(vol[big])
    ratios.append(float(np.max(summary.com_stderr[big].max(axis=1) / size)) / moment_rtol)
    scale_i = np.abs(summary.inertia[big]).max(axis=(1, 2))
    ratios.append(float(np.max(summary.inertia_stderr[big].max(axis=(1, 2)) / scale_i)) / moment_rtol)
    return max(ratios)


def _estimate(
    shape: SDF,
    pattern: Pattern | None,
    density: float,
    rtol: float,
    runs: int,
    min_rays: int,
    max_rays: int,
    seed: int,
    dtype: str,
    min_step: float | None,
    min_fraction: float,
    moment_rtol: float,
    boundary_rays: int = 0,
    method: str = "auto",
    cells: np.ndarray | None = None,
) -> _Estimate:
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"mass_properties: expected an SDF shape, got {type(shape).__name__}")
    if pattern is not None and not isinstance(pattern, Pattern):
        raise ArgumentTypeError(f"expected a pattern (sf.voronoi(...), ...), got {type(pattern).__name__}")
    rho = check_scalar("density", density, positive=True)
    tol = check_scalar("rtol", rtol, positive=True)
    frac = check_scalar("min_fraction", min_fraction, positive=True)
    mtol = check_scalar("moment_rtol", moment_rtol, positive=True)
    seed = check_seed(seed)
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 2:
        raise ValueError(f"runs must be an integer >= 2 (error bars need two), got {runs!r}")
    for name, value in (("min_rays", min_rays), ("max_rays", max_rays)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 16:
            raise ValueError(f"{name} must be an integer >= 16, got {value!r}")
    if not shape.bounded:
        raise ValueError("mass_properties needs a shape with finite bounds (intersect it with a box)")
    if method not in ("auto", "trace", "chords"):
        raise ValueError(f"method must be 'auto', 'trace' or 'chords', got {method!r}")
    n_cells = 1 if pattern is None else pattern.n_cells
    check_budget(
        n_cells * CELL_BYTES,
        f"mass properties of {n_cells} cells",
        "use fewer cells (about {fit} fit; a fracture keeps the cells that meet the object's bounds)",
        per_item=CELL_BYTES,
    )
    rng = np.random.default_rng(seed)
    if method != "trace":
        from .chords import castable

        polys = cell_polytopes(shape, pattern) if castable(shape.program()) else None
        if polys is None and method == "chords":
            raise ValueError(
                "method='chords' needs hard CSG of spheres, sharp boxes, cylinders, capsules, half-spaces and "
                "ellipsoids under affine transforms, cut by convex cells; use 'auto' or 'trace'"
            )
        if polys is not None:
            if dtype not in DTYPES:
                raise ValueError(f"dtype must be 'f32' or 'f64', got {dtype!r}")
            return _finish(
                _estimate_chords(
                    shape,
                    pattern,
                    polys,
                    rho,
                    tol,
                    runs,
                    min_rays,
                    max_rays,
                    seed,
                    dtype,
                    frac,
                    mtol,
                    bool(boundary_rays),
                    cells,
                ),
                tol,
                cells is not None,
            )
    if cells is not None:
        raise ValueError(
            "cells= needs the exact-chord path (hard CSG of analytic primitives cut by convex cells); "
            "sphere tracing estimates every cell at once"
        )
    est = _Estimator(shape, pattern, dtype, min_step)
    rays = min(min_rays, max_rays)
    rate = 1.0  # assumed until two levels measure it: error ~ rays^-rate (module notes: rays^-1 to rays^-1.3)
    previous = None
    keep = False  # the first level's rays are the ones recorded
    while True:
        mom, evaluations = est.level(rays, runs, rng, 0 if keep else boundary_rays)
        keep = keep or bool(boundary_rays)
        summary = _summarise(mom, est.scale, est.centre, rho)
        worst = _worst(summary, tol, frac, mtol)
        _LOG.info(
            "mass properties: %d rays x %d runs, %d evaluations, worst error %.3g of tolerance",
            rays,
            runs,
            evaluations,
            worst,
        )
        if worst <= 1 or rays >= max_rays or not math.isfinite(worst):
            break
        if previous is not None and previous[1] > worst:
            rate = min(max(math.log(previous[1] / worst) / math.log(rays / previous[0]), 0.5), 1.25)
        previous = (rays, worst)
        grow = min(max(1.5 * worst ** (1.0 / rate), 2.0), 64.0)
        rays = min(int(rays * grow), max_rays)
    if boundary_rays:
        summary.segments = est.segments
    return _finish(_Estimate(summary, rays, worst <= 1, evaluations, worst, rho), tol)


def _finish(est: _Estimate, tol: float, subset: bool = False) -> _Estimate:
    if est.summary.volume.sum() <= 0 and not subset:  # a subset of cells may all miss the object
        raise ValueError("the shape has no volume inside its bounds (empty shape?)")
    if not est.converged:
        warnings.warn(
            f"mass_properties: rtol {tol} not met with {est.rays} rays per run ({est.worst * tol:.2g} reached); "
            "raise max_rays",
            stacklevel=4,
        )
    return est


MIN_CELL_RAYS = 64
"""Least rays per run a cell's first lattice gets on the exact-chord path."""


def cell_polytopes(shape: SDF, pattern: Pattern | None) -> tuple[list, list] | None:
    """Every cell of ``pattern`` (one cell: the shape's bounds without one)
    as a convex polytope clipped to the shape's bounds: per cell its
    half-spaces (k, 4) (``n . p <= o``, world metres, the bounds' faces
    included) and its vertices (world metres), or None where the cell
    misses the bounds; None when some cell is not a convex polytope.
    Cached per pattern and bounds (read-only arrays)."""
    lo, hi = shape.bounds
    return _cell_polytopes(pattern, tuple(lo.tolist()), tuple(hi.tolist()))


@lru_cache(maxsize=16)
def _cell_polytopes(pattern: Pattern | None, lo_t: tuple, hi_t: tuple) -> tuple[list, list] | None:
    from ..patterns.polytopes import pattern_polytopes

    return pattern_polytopes(pattern, np.array(lo_t), np.array(hi_t))


def _cell_ratios(summary: _Summary, rtol: float, min_fraction: float, moment_rtol: float, total: float) -> np.ndarray:
    """Per cell, its standard errors over what the tolerances allow (see
    :func:`_worst`); a cell below ``min_fraction`` of ``total`` (m^3) answers for
    its volume's error relative to that fraction of it."""
    vol = summary.volume
    floor = min_fraction * max(float(total), 1e-300)
    ratio = summary.volume_stderr / (rtol * np.maximum(vol, floor))
    big = vol >= floor
    size = np.cbrt(np.where(big, vol, 1.0))
    com = summary.com_stderr.max(axis=1) / size / moment_rtol
    scale_i = np.maximum(np.abs(summary.inertia).max(axis=(1, 2)), 1e-300)
    inertia = summary.inertia_stderr.max(axis=(1, 2)) / scale_i / moment_rtol
    return np.where(big, np.maximum(ratio, np.maximum(com, inertia)), ratio)


REFERENCE_RAYS = 1024
"""Rays per run of the object's own volume estimate (the bounds as one cell)
that the exact-chord path measures ``min_fraction`` against when there are
several cells: one number every cell can be judged by without the others'
estimates, so a cell's rays do not depend on which cells share the call
(:func:`fragment_mass_properties`' ``cells``).  About 2 ms."""
REFERENCE_RUNS = 4
"""Runs of the reference volume estimate."""
REFERENCE_RTOL = 0.02
"""Relative standard error the reference volume estimate refines to."""
REFERENCE_MAX_RAYS = 1 << 18
"""Most rays per run the reference volume estimate spends (a sparse object)."""
REFERENCE_CACHE_SIZE = 32
"""Objects whose reference volume is remembered (:func:`clear_reference_cache`)."""
_REFERENCE_CACHE: OrderedDict[tuple, float] = OrderedDict()


def clear_reference_cache() -> None:
    """Forget the remembered reference volumes (each object's costs 2-4 ms
    again on its next estimate; for timing a first fracture)."""
    _REFERENCE_CACHE.clear()


SEE_SURFACES_CELL_RAYS = 1 << 13
"""Rays (all runs) a cell's next level must need before the normals its first
rays met are gathered to steer its later lattices (a cell's own decision, so
that it does not depend on the other cells; on the CSG scene's 32 cells at
rtol 1e-4 steering every cell that refines this far gave a worst error of
7.8e-5 where 1 << 15 gave 1.9e-4, in the same time within noise)."""


def check_cells(cells: Any, n_cells: int) -> np.ndarray:
    """``cells`` as sorted unique cell indices in ``[0, n_cells)``, or a
    ValueError that says what is wrong."""
    arr = np.asarray(cells)
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise ValueError(f"cells must be a 1-D sequence of integer cell indices, got {cells!r}")
    if arr.size and (int(arr.min()) < 0 or int(arr.max()) >= n_cells):
        raise ValueError(f"cells must be cell indices in [0, {n_cells}), got values from {arr.min()} to {arr.max()}")
    return np.unique(arr.astype(np.int64))


def cell_stream(seed: int, cell: int) -> np.random.Generator:
    """The random stream of cell ``cell``'s ray lattices on the exact-chord
    path for ``seed``: each cell its own, so that its estimate is the same
    whichever cells are computed with it."""
    return np.random.default_rng([int(seed), 1, int(cell)])


def _estimate_chords(
    shape: SDF,
    pattern: Pattern | None,
    polytopes: tuple[list, list],
    rho: float,
    tol: float,
    runs: int,
    min_rays: int,
    max_rays: int,
    seed: int,
    dtype: str,
    frac: float,
    mtol: float,
    record: bool,
    cells: np.ndarray | None = None,
) -> _Estimate:
    """The exact-chord estimator (:mod:`.chords`): every convex cell its own
    lattices, refined per cell.  Each cell's result depends on its own
    polytope, the object, the seed and the totals every cell shares (the
    object's reference volume, the first-level rays of all kept cells, which
    split ``max_rays``), never on the other cells' rays: ``cells`` (indices)
    computes only those (the others come back empty) with the same numbers
    as a call over all."""
    from ..patterns.polytopes import polytope_balls, polytope_moments
    from .chords import LEAVES, ChordCaster, lattice_rays, leaf_modes, recorded_segments

    lo, hi = shape.bounds
    centre = (lo + hi) / 2
    ext = float(np.max(hi - lo))
    half = np.maximum((hi - lo) / 2, 1e-9 * ext)
    scale = float(np.linalg.norm(half))
    planes, verts = polytopes
    n = len(verts)
    keep = np.array([v is not None for v in verts])
    # cull cells the object cannot reach: f(centre) > L * radius
    idx = np.nonzero(keep)[0]
    mid, rad = polytope_balls(verts, idx)
    if len(idx):
        near = shape(mid) <= shape.lipschitz * rad * (1 + 1e-9) + 1e-12 * scale
        keep[idx[~near]] = False
        idx, mid, rad = idx[near], mid[near], rad[near]
    local_planes, local_verts, unit = [], [], []
    for c in range(n):
        if keep[c]:
            pl = planes[c]
            lp = np.column_stack([pl[:, :3], pl[:, 3] - pl[:, :3] @ centre])
            local_planes.append(lp)
            local_verts.append(verts[c] - centre)
            unit.append(((verts[c] - centre) / scale, np.column_stack([lp[:, :3], lp[:, 3] / scale])))
        else:
            local_planes.append(np.zeros((0, 4)))
            local_verts.append(None)
    exact = np.zeros((n, 10))
    area = np.zeros(n)
    if len(idx):
        m, a = polytope_moments(unit, tol=1e-7)
        exact[idx] = m
        area[idx] = a * scale**2
    box_area = 2 * float((hi - lo)[0] * (hi - lo)[1] + (hi - lo)[1] * (hi - lo)[2] + (hi - lo)[0] * (hi - lo)[2])
    rays = np.zeros(n, np.int64)
    rays[idx] = lattice_rays(area[idx], box_area, min_rays, MIN_CELL_RAYS)
    # max_rays caps a run's rays over all kept cells: each its share, by its
    # first level (geometry alone, the same whichever cells are computed)
    n_kept = len(idx)
    cap = np.maximum(np.floor(max_rays * (rays / max(int(rays.sum()), 1))).astype(np.int64), rays)
    if cells is not None:
        chosen = np.zeros(n, bool)
        chosen[np.asarray(cells, np.int64)] = True
        keep &= chosen
        sel = chosen[idx]
        idx, mid, rad = idx[sel], mid[sel], rad[sel]
    pstart = np.concatenate([[0], np.cumsum([len(p) for p in local_planes])])
    local = shape.translate(-centre)
    modes = np.zeros((n, sum(op.name in LEAVES for op in local.program().ops)), np.int32)
    if len(idx):
        modes[idx] = leaf_modes(local.program(), [local_verts[c] for c in idx], mid - centre, rad)
    caster = ChordCaster(local, np.concatenate(local_planes), pstart, local_verts, scale, dtype, modes)
    streams = {int(c): cell_stream(seed, int(c)) for c in idx}
    # min_fraction is of the object's volume: one estimate every cell shares
    # (not on a fixed budget, min_rays == max_rays: nothing refines there)
    total = _reference_volume(shape, local, caster, seed, dtype) if n_kept > 1 and min_rays < max_rays else None
    mom = np.zeros((runs, n, 10))
    pending = idx
    evaluations = 0
    segments = None
    worst = 0.0
    summary = _summarise(mom, scale, centre, rho)
    first = True
    while len(pending):
        got, spent, rec = caster.level(pending, rays[pending], runs, [streams[int(c)] for c in pending], first)
        evaluations += spent
        if first and record:
            segments = recorded_segments(rec, n, centre, scale)
        frag, poly = got[..., :10], got[..., 10:]
        # control variate: a fragment filling most of its cell is its exact
        # polytope less what the rays find missing
        beta = frag[..., 0].mean(axis=0) > 0.5 * poly[..., 0].mean(axis=0)
        mom[:, pending] = np.where(beta[None, :, None], frag + (exact[pending][None] - poly), frag)
        summary = _summarise(mom, scale, centre, rho)
        ref = float(summary.volume.sum()) if total is None else total
        ratio = np.where(keep, _cell_ratios(summary, tol, frac, mtol, ref), 0.0)
        worst = float(ratio.max())
        _LOG.info(
            "mass properties (exact chords): %d cells re-sampled, %d rays a run, worst error %.3g of tolerance",
            len(pending),
            int(rays[pending].sum()),
            worst,
        )
        if not math.isfinite(worst):
            break
        pending = np.nonzero((ratio > 1) & (rays < cap))[0]
        # error ~ rays^-1 on the lattices (silhouettes and edges): aim 20% below
        grow = np.clip(1.2 * ratio[pending], 1.5, 64.0)
        more = np.minimum(np.maximum((rays[pending] * (grow - 1)).astype(np.int64), 1), cap[pending] - rays[pending])
        if first and len(pending):
            # later lattices of a cell with many rays to come cross the surfaces its first met
            big = pending[(rays[pending] + more) * runs >= SEE_SURFACES_CELL_RAYS]
            if len(big):
                caster.see_surfaces(local, rec, np.zeros(3), big)
        first = False
        rays[pending] += more
    if record:
        summary.segments = (
            [RaySegments(*s) for s in segments]
            if segments is not None
            else [RaySegments(np.zeros((0, 2, 3)), np.zeros(0, np.int64), np.zeros(0)) for _ in range(n)]
        )
    return _Estimate(summary, int(rays[idx].sum()), worst <= 1, evaluations, worst, rho, total)


def _reference_volume(shape: SDF, local: SDF, caster, seed: int, dtype: str) -> float:
    """The object's volume (m^3) inside its bounds from ``REFERENCE_RUNS``
    runs of ``REFERENCE_RAYS`` rays over the bounds as one cell (the
    caster's compiled kernel, ``local`` being ``shape`` in the caster's
    frame; its own random stream), four times the rays
    while its standard error exceeds ``REFERENCE_RTOL`` of it (a sparse
    object: two small spheres far apart), up to ``REFERENCE_MAX_RAYS``."""
    from .chords import ChordCaster

    lo, hi = shape.bounds
    # a function of the object (structure, parameters, bounds: the caster's
    # scale and leaves follow from them), the seed and the precision alone:
    # remembered, as a real-time loop breaks one object many times (the same
    # number, bit for bit)
    program = local.program()
    key = (
        program.key,
        hashlib.sha1(program.param_array(np.float64).tobytes()).hexdigest(),
        np.asarray(lo, np.float64).tobytes(),
        np.asarray(hi, np.float64).tobytes(),
        int(seed),
        dtype,
    )
    hit = _REFERENCE_CACHE.get(key)
    if hit is not None:
        _REFERENCE_CACHE.move_to_end(key)
        return hit
    centre = (lo + hi) / 2
    planes = np.asarray(box_halfspaces(lo, hi), float)
    local_planes = np.column_stack([planes[:, :3], planes[:, 3] - planes[:, :3] @ centre])
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij")).reshape(3, -1).T - centre
    one = ChordCaster(
        local,
        local_planes,
        np.array([0, len(local_planes)]),
        [corners],
        caster.scale,
        dtype,
        np.zeros((1, caster.modes.shape[1]), np.int32),
    )
    stream = np.random.default_rng([int(seed), 0])
    rays = REFERENCE_RAYS
    while True:
        got, _, _ = one.level(np.array([0]), np.array([rays]), REFERENCE_RUNS, [stream])
        v = got[:, 0, 0]
        mean, err = float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v)))
        if (mean > 0 and err <= REFERENCE_RTOL * mean) or rays >= REFERENCE_MAX_RAYS:
            out = max(mean, 0.0) * caster.scale**3
            _REFERENCE_CACHE[key] = out
            while len(_REFERENCE_CACHE) > REFERENCE_CACHE_SIZE:
                _REFERENCE_CACHE.popitem(last=False)
            return out
        rays *= 4


def mass_properties(
    shape: SDF,
    density: float = 1.0,
    rtol: float = 1e-4,
    *,
    runs: int = 8,
    min_rays: int = 4096,
    max_rays: int = 1 << 24,
    seed: int = 0,
    dtype: str = "f64",
    min_step: float | None = None,
    method: str = "auto",
) -> MassProperties:
    """Volume (m^3), mass (kg), centre of mass (m) and inertia about it
    (kg m^2) of ``shape`` at ``density`` (kg/m^3), with standard errors.

    Refines until the volume's, the centre's (relative to the cube root of the
    volume) and the inertia's (relative to its largest entry) standard errors
    meet ``rtol``, or ``max_rays`` rays per run (then warns and returns
    ``converged=False``).  ``min_step`` (metres, default 1e-4 of the bounds'
    diagonal) is the smallest tracing step: features thinner than it may be
    missed.  ``method``: ``"auto"`` (exact chords where the graph allows, see
    the module notes; else sphere tracing), ``"chords"`` (ValueError where it
    does not) or ``"trace"``.  On the exact path ``max_rays`` caps a run's
    rays over all cells, each cell getting its share in proportion to its
    first level.  Same arguments and seed give bit-identical results.
    """
    est = _estimate(shape, None, density, rtol, runs, min_rays, max_rays, seed, dtype, min_step, 1e-3, rtol, 0, method)
    s, rho = est.summary, est.density
    return MassProperties(
        volume=float(s.volume[0]),
        volume_stderr=float(s.volume_stderr[0]),
        mass=rho * float(s.volume[0]),
        center_of_mass=s.com[0],
        center_of_mass_stderr=s.com_stderr[0],
        inertia=s.inertia[0],
        inertia_stderr=s.inertia_stderr[0],
        density=rho,
        rays=est.rays,
        runs=runs,
        converged=est.converged,
        evaluations=est.evaluations,
    )


def fragment_mass_properties(
    shape: SDF,
    pattern: Pattern,
    density: float = 1.0,
    rtol: float = 1e-4,
    *,
    min_fraction: float = 1e-3,
    moment_rtol: float | None = None,
    runs: int = 8,
    min_rays: int = 4096,
    max_rays: int = 1 << 24,
    seed: int = 0,
    dtype: str = "f64",
    min_step: float | None = None,
    boundary_rays: int = 0,
    method: str = "auto",
    cells: Any = None,
) -> FragmentMassProperties:
    """Mass properties of every fragment ``shape ∩ cell i`` of ``pattern`` in
    one pass: each ray walks the cells inside the object (see the module
    notes), so the cost is that of one object plus the walls it crosses.

    ``rtol`` applies to the total volume and to every fragment of at least
    ``min_fraction`` of it (smaller ones come from the same rays, with error
    bars, but do not drive refinement).  Centres and inertias of fragments meet
    ``moment_rtol`` (default 1e-2, ample for rigid-body physics; a small
    fragment's inertia converges slower than its volume, so tighter costs).
    ``boundary_rays``: keep, from the first that many rays of each run of
    the first level (all its rays when ``boundary_rays >= min_rays``), the
    pieces of each cell they cross (``boundary_segments``) and the points
    where they enter and leave them (``boundary_points``: on the piece's
    surface or its walls, so their hull approaches the piece's convex hull
    from inside; a collision hull with no mesh); on the exact-chord path
    every ray of the first level is kept, cell by cell, and a cell that
    fills most of its polytope takes the polytope's exact moments less what
    the rays find missing, so its pieces agree with it to within the error
    bars rather than to rounding.  ``cells``: cell indices to compute (the
    others come back empty), each with the same numbers as in a call over
    all cells (exact-chord path only: every cell its own random stream,
    :func:`cell_stream`); ``rays`` and ``evaluations`` are then theirs.
    Other options as :func:`mass_properties`.
    """
    if not isinstance(pattern, Pattern):
        raise ArgumentTypeError(f"expected a pattern (sf.voronoi(...), ...), got {type(pattern).__name__}")
    if not isinstance(boundary_rays, int) or isinstance(boundary_rays, bool) or boundary_rays < 0:
        raise ValueError(f"boundary_rays must be a non-negative integer, got {boundary_rays!r}")
    if cells is not None:
        cells = check_cells(cells, pattern.n_cells)
    est = _estimate(
        shape,
        pattern,
        density,
        rtol,
        runs,
        min_rays,
        max_rays,
        seed,
        dtype,
        min_step,
        min_fraction,
        1e-2 if moment_rtol is None else moment_rtol,
        boundary_rays,
        method,
        cells,
    )
    s, rho = est.summary, est.density
    return FragmentMassProperties(
        volume=s.volume,
        volume_stderr=s.volume_stderr,
        mass=rho * s.volume,
        center_of_mass=s.com,
        center_of_mass_stderr=s.com_stderr,
        inertia=s.inertia,
        inertia_stderr=s.inertia_stderr,
        empty=s.empty,
        density=rho,
        rays=est.rays,
        runs=runs,
        converged=est.converged,
        evaluations=est.evaluations,
        boundary_segments=s.segments,
        reference_volume=est.reference,
    )


def segment_mass_properties(
    segments: RaySegments, labels: np.ndarray, n: int, density: float, runs: int
) -> list[MassProperties]:
    """Mass properties of the ``n`` parts of a cell whose recorded pieces
    carry part ``labels`` (M,) (pieces labelled -1 are left out), from the
    pieces alone: the same closed-form chord moments as the rays' kernel, so
    with every ray recorded the parts add up to the cell (``runs`` runs,
    error bars from their spread)."""
    rho = check_scalar("density", density, positive=True)
    lab = np.asarray(labels, np.int64)
    if len(lab) != len(segments):
        raise ValueError(f"labels: expected {len(segments)}, got {len(lab)}")
    ends = segments.ends
    centre = ends.reshape(-1, 3).mean(axis=0) if len(ends) else np.zeros(3)
    a, b = ends[:, 0] - centre, ends[:, 1] - centre
    ln = np.linalg.norm(b - a, axis=1) * segments.area
    m = np.zeros((len(ends), 10))
    m[:, 0] = ln
    m[:, 1:4] = ln[:, None] * (a + b) / 2
    outer = (np.einsum("ni,nj->nij", a, a) + np.einsum("ni,nj->nij", b, b)) / 3
    outer += (np.einsum("ni,nj->nij", a, b) + np.einsum("ni,nj->nij", b, a)) / 6
    outer *= ln[:, None, None]
    m[:, 4:7] = outer[:, [0, 1, 2], [0, 1, 2]]
    m[:, 7:10] = outer[:, [0, 0, 1], [1, 2, 2]]
    mom = np.zeros((runs, n, 10))
    ok = (lab >= 0) & (lab < n)
    np.add.at(mom, (segments.run[ok], lab[ok]), m[ok])
    # each run's sum is one estimate, as the kernel's per-run moments
    s = _summarise(mom, 1.0, centre, rho)
    return [
        MassProperties(
            float(s.volume[k]),
            float(s.volume_stderr[k]),
            rho * float(s.volume[k]),
            s.com[k],
            s.com_stderr[k],
            s.inertia[k],
            s.inertia_stderr[k],
            rho,
            0,
            runs,
            True,
            0,
        )
        for k in range(n)
    ]
