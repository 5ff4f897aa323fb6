"""Sphere tracing in Taichi: first hits and inside intervals along rays.

A ray marches by ``|f| / L`` (L: the shape's Lipschitz constant), which can
never step over the surface, but never by less than ``min_step``: near a
surface the march creeps in steps of ``min_step`` and a sign change between
two samples brackets a crossing, which regula falsi (``roots.py``) then
refines to ``tol``, far below the step size.  So rays that start inside, graze a surface or cross
features thicker than ``min_step`` behave; features thinner than ``min_step``
may be missed (make it smaller).  A ray that runs out of ``max_steps`` before
``t_max`` is reported as not converged instead of guessed.

Kernels are generated per shape structure (one per structure and dtype, like
the evaluation kernels) and take the shape's parameters as an ndarray, so
moving a shape does not recompile.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._taichi import ti
from ..backends.taichi_backend import DTYPES, KERNELS, compiled
from ..sdf.node import SDF, ArgumentTypeError, check_scalar
from .roots import march_step, next_eval


@dataclass
class Intervals:
    """Inside intervals along each ray, in ray parameter t (metres along unit
    directions): ``starts[i, :count[i]]`` to ``ends[i, :count[i]]``.

    ``overflow[i]``: the ray crossed more than ``max_intervals`` intervals
    (the extra ones are dropped); ``converged[i]``: False where the step cap
    stopped the ray before ``t_max``; ``steps[i]``: field evaluations used.
    """

    starts: np.ndarray
    ends: np.ndarray
    count: np.ndarray
    overflow: np.ndarray
    converged: np.ndarray
    steps: np.ndarray

    def lengths(self) -> np.ndarray:
        """Total inside length per ray (metres)."""
        k = np.arange(self.starts.shape[1])[None, :] < self.count[:, None]
        return np.where(k, self.ends - self.starts, 0.0).sum(axis=1)


@dataclass
class Hits:
    """First surface hit per ray: ``t`` (metres; ``inf`` where none before
    ``t_max``), ``hit``, ``converged`` and ``steps`` as for :class:`Intervals`.
    A ray that starts inside reports ``t = 0`` and ``inside = True``."""

    t: np.ndarray
    hit: np.ndarray
    inside: np.ndarray
    converged: np.ndarray
    steps: np.ndarray


def _kernel(shape: SDF, dtype: str, max_intervals: int):
    entry = compiled(shape, dtype)
    key = ("trace", entry.key, dtype, max_intervals)
    kernel = KERNELS.get(key)
    if kernel is not None:
        return entry, kernel
    f = entry.func
    F = DTYPES[dtype][0]
    K = max_intervals

    step = march_step(f)

    @ti.kernel
    def trace(
        origins: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=1),
        dirs: ti.types.ndarray(dtype=ti.types.vector(3, F), ndim=1),
        prm: ti.types.ndarray(dtype=F, ndim=1),
        cfg: ti.types.ndarray(dtype=F, ndim=1),
        starts: ti.types.ndarray(dtype=F, ndim=2),
        ends: ti.types.ndarray(dtype=F, ndim=2),
        info: ti.types.ndarray(dtype=ti.i32, ndim=2),
    ):
        inv_l = cfg[0]
        min_step = cfg[1]
        tol = cfg[2]
        t_max = cfg[3]
        max_steps = ti.cast(cfg[4], ti.i32)
        stop_at_first = cfg[5] > 0
        for i in range(origins.shape[0]):
            o = origins[i]
            d = dirs[i]
            t = 0.0 * cfg[0]
            t_eval = t
            v = t
            inside = False
            steps = 0
            count = 0
            overflow = 0
            first = True
            going = True
            while going:
                v_next, now, crossed, tc, n = step(o, d, prm, t, t_eval, v, inside, first, tol)
                steps += n
                if first:
                    inside = now
                    if inside:
                        starts[i, 0] = t_eval
                    first = False
                elif crossed:
                    if now:
                        if count < K:
                            starts[i, count] = tc
                        if stop_at_first:
                            t_eval = t_max
                    else:
                        if count < K:
                            ends[i, count] = tc
                        count += 1
                    inside = now
                t = t_eval
                v = v_next
                if t < t_max and steps < max_steps:
                    t_eval = next_eval(t, v, inv_l, min_step, t_max)
                else:
                    going = False
            if inside:  # still inside at t_max: close the interval there
                if count < K:
                    ends[i, count] = t
                count += 1
            if count > K:
                overflow = 1
                count = K
            info[i, 0] = count
            info[i, 1] = overflow
            info[i, 2] = 1 if t >= t_max else 0
            info[i, 3] = steps

    return entry, KERNELS.put(key, trace)


def _rays(origins: Any, directions: Any) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    for name, a in (("origins", o), ("directions", d)):
        if a.shape[-1:] != (3,) or a.ndim > 2:
            raise ValueError(f"{name} must be a 3-vector or an (N, 3) array, got shape {a.shape}")
    if o.ndim == 1:
        o = np.broadcast_to(o, d.shape if d.ndim == 2 else (1, 3))
    if d.ndim == 1:
        d = np.broadcast_to(d, o.shape)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise ValueError(f"origins and directions must be (N, 3) arrays of one length, got {o.shape} and {d.shape}")
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        raise ValueError("origins and directions must be finite")
    n = np.linalg.norm(d, axis=1)
    if np.any(n == 0):
        raise ValueError("directions must be non-zero")
    return o, d / n[:, None]


def inside_intervals(
    shape: SDF,
    origins: Any,
    directions: Any,
    t_max: float,
    *,
    min_step: float | None = None,
    tol: float | None = None,
    max_intervals: int = 8,
    max_steps: int = 4096,
    dtype: str = "f32",
    stop_at_first: bool = False,
) -> Intervals:
    """Inside intervals of ``shape`` along rays ``origins + t * directions``
    for ``0 <= t <= t_max`` (directions are normalised).

    ``min_step`` defaults to 1e-4 of ``t_max``, ``tol`` (final bracket width) to
    1e-3 of ``min_step`` (and never below float32 resolution of ``t_max`` for
    float32 kernels).  Works in the frame of the rays: pass origins near the
    shape for float32 accuracy.  ``stop_at_first`` ends each ray at its first
    entry (used by :func:`first_hit`).
    """
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"expected an SDF shape, got {type(shape).__name__}")
    o, d = _rays(origins, directions)
    tm = check_scalar("t_max", t_max, positive=True)
    ms = check_scalar("min_step", min_step if min_step is not None else 1e-4 * tm, positive=True)
    floor = (4e-7 if dtype == "f32" else 1e-15) * tm
    tl = max(check_scalar("tol", tol if tol is not None else 1e-3 * ms, positive=True), floor)
    if not isinstance(max_intervals, int) or max_intervals < 1:
        raise ValueError(f"max_intervals must be a positive integer, got {max_intervals!r}")
    if not isinstance(max_steps, int) or max_steps < 2:
        raise ValueError(f"max_steps must be an integer >= 2, got {max_steps!r}")
    entry, kernel = _kernel(shape, dtype, max_intervals)
    np_dtype = DTYPES[dtype][1]
    n = len(o)
    starts = np.zeros((n, max_intervals), np_dtype)
    ends = np.zeros((n, max_intervals), np_dtype)
    info = np.zeros((n, 4), np.int32)
    if n:
        cfg = np.array([1.0 / shape.lipschitz, ms, tl, tm, max_steps, 1.0 if stop_at_first else 0.0], np_dtype)
        kernel(
            np.ascontiguousarray(o, np_dtype),
            np.ascontiguousarray(d, np_dtype),
            entry.params(shape.program()),
            cfg,
            starts,
            ends,
            info,
        )
    return Intervals(
        starts.astype(np.float64),
        ends.astype(np.float64),
        info[:, 0].astype(np.int64),
        info[:, 1].astype(bool),
        info[:, 2].astype(bool),
        info[:, 3].astype(np.int64),
    )


def first_hit(shape: SDF, origins: Any, directions: Any, t_max: float, **kwargs: Any) -> Hits:
    """First surface crossing along each ray (see :func:`inside_intervals`
    for the options).  Rays that start inside report ``t = 0``, ``inside``."""
    iv = inside_intervals(shape, origins, directions, t_max, max_intervals=1, stop_at_first=True, **kwargs)
    o, d = _rays(origins, directions)
    inside0 = shape(o) < 0
    hit = (iv.count > 0) & ~inside0
    t = np.where(inside0, 0.0, np.where(iv.count > 0, iv.starts[:, 0], np.inf))
    return Hits(t, hit | inside0, inside0, iv.converged, iv.steps)
