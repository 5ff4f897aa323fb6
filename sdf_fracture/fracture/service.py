"""A fracture service for real-time loops.

Requests return futures at once; one worker process owns all Taichi work
(docs/DESIGN.md: kernels must compile on the thread that initialised Taichi, and
a worker thread would also share the interpreter lock with the caller's
frame loop).  The worker computes the fragments, their bonds and their
convex collision parts, so the caller only has to create bodies.

Finished requests are handed to the caller's thread by :meth:`poll`, which
never blocks: call it once per frame; it fires the ``on_fracture``
callbacks (for particles and sound) with a :class:`FractureEvent`.

A worker that dies (killed, out of memory, a crash in native code) fails
the requests it held with :class:`WorkerDiedError`, which says so; the next
request starts a new worker (its kernels compile again: ``warm_up`` anew
if the first click must not pay for it) and ``restarts`` counts them.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..patterns.base import Pattern
from ..sdf.node import SDF
from .impact import Impact
from .pipeline import Fracture, Fragment, fracture


class WorkerDiedError(RuntimeError):
    """The service's worker process died while it held this request (killed,
    out of memory, a crash in native code); the service starts a new one for
    the next request."""


@dataclass
class FractureEvent:
    """A finished fracture: where (``point``, m), how hard (``energy``, J),
    the new ``fragments`` and how long the worker took (``seconds``)."""

    request: int
    point: np.ndarray | None
    energy: float
    fragments: list[Fragment]
    fracture: Fracture
    seconds: float


def _init_worker(arch: str, threads: int) -> None:
    from ..runtime import init

    init(arch, cpu_max_num_threads=threads)


def _job(shape: SDF, pattern: Pattern, impact: Impact | None, kwargs: dict[str, Any]) -> tuple[Fracture, float]:
    t0 = time.perf_counter()
    frac = fracture(shape, pattern, impact, **kwargs)
    _ = (
        frac.fragments,
        frac.bonds,
        frac.body_shapes(),
        frac.cell_polytopes,
    )  # what its caller's physics and renderer use
    # the rays' pieces the islands and hulls were built from (1-5 MB) stay in the worker
    frac.cells.boundary_segments = None
    for fr in frac.fragments:
        # trimesh's caches (adjacency, areas, ...) would triple what crosses
        # the pipe and is unpickled while the caller's loop waits
        fr.mesh._cache.clear()
    return frac, time.perf_counter() - t0


WARM_UP_RESOLUTION = 16
"""Meshing resolution of a warm-up fracture (kernels compile per structure, not per size)."""
WARM_UP_RTOL = 0.2
"""Volume tolerance of a warm-up fracture."""


def _inside_point(shape: SDF) -> np.ndarray:
    """The deepest point of ``shape`` on a 9^3 grid over its bounds."""
    lo, hi = shape.bounds
    axes = [np.linspace(a, b, 9) for a, b in zip(lo, hi, strict=True)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return pts[int(np.argmin(shape(pts)))]


def _warm_up(shape: SDF, pattern: Pattern, impact: Impact | None, kwargs: dict[str, Any]) -> float:
    t0 = time.perf_counter()
    if impact is None:
        impact = Impact(point=_inside_point(shape))
    kwargs = dict(kwargs, resolution=WARM_UP_RESOLUTION, rtol=WARM_UP_RTOL)
    frac = fracture(shape, pattern, impact, **kwargs)
    _ = frac.fragments, frac.bonds, frac.body_shapes()
    del frac
    # what the worker holds now (modules, kernels, caches) lives as long as it
    # does: out of the collector's sight, a full collection during a request
    # scans only what requests made (40-46 ms pauses otherwise, some 1 in 4
    # real-time requests of bench_speed's service section)
    gc.collect()
    gc.freeze()
    return time.perf_counter() - t0


class FractureService:
    """Fracture requests computed off the caller's thread (see the module
    notes).  ``arch``: Taichi backend of the worker (``"cpu"``, ``"cuda"``,
    ``"vulkan"``, ...).  ``threads``: CPU threads the worker may use
    (default: all cores but one, which is left to the caller's loop).  Use
    as a context manager, or call :meth:`close`."""

    def __init__(self, arch: str = "cpu", threads: int | None = None):
        if threads is None:
            threads = max(1, (os.cpu_count() or 2) - 1)
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        self._arch, self._threads = arch, threads
        self._pool = self._new_pool()
        self._broken = False
        self.restarts = 0
        """New workers started after one died."""
        self._pending: list[tuple[int, Future, Impact | None]] = []
        self._callbacks: list[Callable[[FractureEvent], None]] = []
        self._next = 0

    def _new_pool(self) -> ProcessPoolExecutor:
        ctx = multiprocessing.get_context("spawn")
        return ProcessPoolExecutor(
            max_workers=1, mp_context=ctx, initializer=_init_worker, initargs=(self._arch, self._threads)
        )

    def _submit(self, what: str, fn: Callable[..., Any], *args: Any) -> Future:
        """``fn(*args)`` in the worker, a new worker first if the last one
        died; the future's error says so if this one dies too."""
        if self._broken:
            self._restart()
        try:
            inner = self._pool.submit(fn, *args)
        except BrokenProcessPool:  # it died before we heard of it
            self._restart()
            inner = self._pool.submit(fn, *args)
        outer: Future = Future()

        def done(f: Future) -> None:
            if f.cancelled():
                outer.cancel()
                return
            exc = f.exception()
            if exc is None:
                outer.set_result(f.result())
            elif isinstance(exc, BrokenProcessPool):
                self._broken = True
                outer.set_exception(
                    WorkerDiedError(
                        f"fracture service: the worker process died while it held {what}; "
                        "the next request starts a new worker (its kernels compile again)"
                    )
                )
            else:
                outer.set_exception(exc)

        inner.add_done_callback(done)
        outer.add_done_callback(lambda f: inner.cancel() if f.cancelled() else None)
        return outer

    def _restart(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()
        self._broken = False
        self.restarts += 1

    def on_fracture(self, callback: Callable[[FractureEvent], None]) -> Callable[[FractureEvent], None]:
        """Register ``callback(event)``, called from :meth:`poll` (usable as a
        decorator)."""
        self._callbacks.append(callback)
        return callback

    def submit(self, shape: SDF, pattern: Pattern, impact: Impact | None = None, **kwargs: Any) -> Future:
        """Queue a fracture (arguments as for :func:`sf.fracture`); returns a
        future of ``(Fracture, seconds)`` at once."""
        if not isinstance(shape, SDF) or not isinstance(pattern, Pattern):
            raise ValueError("submit: expected an SDF shape and a pattern")
        fut = self._submit(f"request {self._next}", _job, shape, pattern, impact, kwargs)
        self._pending.append((self._next, fut, impact))
        self._next += 1
        return fut

    def warm_up(self, shape: SDF, pattern: Pattern, impact: Impact | None = None, **kwargs: Any) -> Future:
        """Compile the worker's kernels for fractures of ``shape`` by
        ``pattern`` before the first real request: a coarse fracture of the
        same structure (resolution 16, rtol 0.2; ``impact`` defaults to a
        point deep inside the shape), so that the first click pays no
        compile.  Keyword arguments as for :meth:`submit` (their resolution
        and rtol are replaced).  The worker then freezes what it holds
        (``gc.freeze``), so that no full collection of its heap pauses a
        request.  Returns a future of the seconds it took; it is not
        reported by :meth:`poll`."""
        if not isinstance(shape, SDF) or not isinstance(pattern, Pattern):
            raise ValueError("warm_up: expected an SDF shape and a pattern")
        return self._submit("a warm-up", _warm_up, shape, pattern, impact, kwargs)

    @property
    def busy(self) -> bool:
        return any(not f.done() for _, f, _ in self._pending)

    def poll(self) -> list[FractureEvent]:
        """Events of the requests finished since the last call (never
        blocks); fires the callbacks.  A failed request is dropped and its
        error raised here, once, after the successful ones are delivered."""
        events, still, errors = [], [], []
        for req, fut, impact in self._pending:
            if not fut.done():
                still.append((req, fut, impact))
                continue
            exc = fut.exception()
            if exc is not None:
                errors.append(exc)
                continue
            frac, seconds = fut.result()
            events.append(
                FractureEvent(
                    req,
                    None if impact is None else impact.point_array,
                    0.0 if impact is None else impact.energy,
                    frac.fragments,
                    frac,
                    seconds,
                )
            )
        self._pending = still
        for ev in events:
            for cb in self._callbacks:
                cb(ev)
        if errors:
            # the finished requests were delivered first; a failure is raised once
            raise errors[0]
        return events

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> FractureService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
