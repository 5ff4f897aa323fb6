"""One huge object split across workers: its cells in spatially coherent
groups, each group computed by a worker, the results merged into the
:class:`~sdf_fracture.fracture.pipeline.Fracture` one process gives.

:func:`fracture_split` places the pattern and culls its cells as
:func:`sf.fracture` does (no field work), then partitions the kept cells by
recursive bisection of their centres along the longest axis (equal counts),
and sends each group to a worker (local processes or Ray actors, the pools of
:func:`fracture_batch`).  A worker computes, for its group alone:

- the cells' mass properties on the exact-chord path, each cell from its own
  random stream and judged against the object's reference volume, so every
  number is the one a single process computes
  (``fragment_mass_properties(cells=...)``); on the sphere-traced path
  (shapes the chords cannot cast) the caller computes the mass properties of
  all cells once and ships each group its rows;
- the cells' islands (``find_islands(cells=...)``, per cell already);
- the cells' meshes on the part of the shared lattice within
  ``meshing.fragments.HALO`` cells of the group (``mesh_fragments(cells=...)``),
  vertex for vertex the single-process meshes, so the seams between groups
  are shared exactly and the bonds across them come out as in one process;
- the fragments (pieces, cells too thin for the lattice meshed on their own).

The merge orders the fragments as one process does (the lattice's fragments
by cell and piece, then the cells meshed on their own, by cell) and numbers
them; bonds, hulls and everything after are computed from the merged
fragments as usual.  ``tests/scale/test_split.py`` checks 2,000 cells over
two workers against one process (the same volumes, meshes and neighbours,
bit for bit, and cut faces across the groups), and a traced object's bonds;
``benchmarks/bench_split.py`` compares digests of the fragments and bonds
of the 2,000 cells on one process, local workers and Ray actors.  Bit for
bit holds where the workers run the caller's Taichi arch on the same kind of
CPU (others may round differently).

A worker that dies mid-group loses nothing (its group runs again on a fresh
worker, up to ``MAX_LOST`` times); a group that fails is tried again up to
``retries`` times, then the split raises with its error.  Every group still
culls and measures the polytopes of all kept cells (their shares of
``max_rays`` come from them): cheap next to its own work at thousands of
cells, not at millions.
"""

from __future__ import annotations

import pickle
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .groups import GroupTask, cell_centres, group_rows, merge_groups, spatial_groups

if TYPE_CHECKING:  # the fracture pipeline (and Taichi) load when a split runs, not with the batch API
    from ..fracture.pipeline import Fracture
    from ..sampling.mass import FragmentMassProperties

DEFAULT_RETRIES = 1
"""Extra tries of a failed group before the split gives up."""


def _request(frac: Fracture, group: np.ndarray, cells: FragmentMassProperties | None) -> bytes:
    req = dict(
        shape=frac.shape,
        pattern=frac.pattern,
        cell_ids=frac.cell_ids,
        impact=frac.impact,
        n_total=frac.n_cells_total,
        options=frac.options,
        group=group,
        cells=None if cells is None else group_rows(cells, group),
        total_volume=None if cells is None else frac.island_total_volume,
    )
    return pickle.dumps(req, protocol=pickle.HIGHEST_PROTOCOL)


class _InProcess:
    """The pool interface over this process (``workers=0``): each group runs at submit."""

    def __init__(self) -> None:
        self._done: list = []

    def idle(self) -> bool:
        return True

    def busy(self) -> bool:
        return bool(self._done)

    def submit(self, task: GroupTask) -> None:
        from .jobs import execute

        self._done.append((task, None, execute(task.to_dict())))

    def wait(self) -> list:
        out, self._done = self._done, []
        return out

    def close(self) -> None:
        pass


def fracture_split(
    shape: Any,
    pattern: Any,
    impact: Any = None,
    partial_radius: float | None = None,
    resolution: int | None = None,
    *,
    groups: int | None = None,
    cluster: str | None = None,
    workers: int = 2,
    retries: int = DEFAULT_RETRIES,
    arch: str = "cpu",
    progress: bool = True,
    **kwargs: Any,
) -> Fracture:
    """:func:`sf.fracture` of ``shape`` by ``pattern`` with its cells split
    into ``groups`` spatially coherent groups (default: one per worker),
    computed on ``workers`` local worker processes (``cluster=None``;
    ``workers=0`` runs the groups one after another in this process) or
    Ray actors (``cluster="auto"`` or an address, as for
    :func:`fracture_batch`), and merged into the fracture one process gives
    (module notes): the same fragments, volumes, meshes and bonds, bit for
    bit, where the workers run the caller's Taichi arch on the same kind of
    CPU (other CPUs or a GPU may round differently).
    Other arguments as for :func:`sf.fracture` (``meshes=False``, the
    real-time path, is refused: it is one worker's work).  Returns a
    :class:`Fracture` whose ``timings`` hold each group's seconds.

    Local workers are spawned processes: a script that calls this needs the
    ``if __name__ == "__main__":`` guard."""
    from ..fracture.pipeline import DEFAULT_RESOLUTION, fracture
    from ..sampling.mass import cell_polytopes

    if "meshes" in kwargs and not kwargs["meshes"]:
        raise ValueError("fracture_split: meshes=False (the real-time path) runs in one process; use sf.fracture")

    def whole(name: str, v: Any, least: int) -> int:
        if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)) or v < least:
            raise ValueError(f"fracture_split: {name} must be an integer >= {least}, got {v!r}")
        return int(v)

    workers = whole("workers (0: this process)", workers, 0)
    retries = whole("retries", retries, 0)
    k = max(workers, 1) if groups is None else whole("groups", groups, 1)
    if cluster is not None and workers == 0:
        raise ValueError("fracture_split: workers=0 runs in this process; give workers >= 1 with a cluster")
    res = DEFAULT_RESOLUTION if resolution is None else resolution
    frac = fracture(shape, pattern, impact, partial_radius, res, **kwargs)
    if cluster is not None:
        from .cluster import RayPool, connect

        connect(cluster)  # an unreachable address fails here, before any work
        pool_factory = lambda: RayPool(workers, arch)  # noqa: E731
    elif workers == 0:
        pool_factory = _InProcess
    else:
        from .local import LocalPool

        pool_factory = lambda: LocalPool(workers, arch)  # noqa: E731
    t0 = time.perf_counter()
    members = spatial_groups(cell_centres(frac), k)
    if not members:  # the broad phase kept no cell: nothing to send anywhere
        _ = frac.fragments
        return frac
    from ..sampling.chords import castable

    # the sphere tracer estimates every cell at once: here, once, shipped to the groups by rows
    cells = None if castable(frac.shape.program()) and cell_polytopes(frac.shape, frac.pattern) else frac.cells
    tasks = [GroupTask(f"group-{i}", _request(frac, g, cells)) for i, g in enumerate(members)]
    parts = _drive(pool_factory(), tasks, retries, progress)
    merge_groups(frac, [parts[t.id] for t in tasks], cells)
    frac.timings["split_s"] = time.perf_counter() - t0
    return frac


MAX_LOST = 3
"""Times a group may lose its worker (killed, out of memory) before the split gives up."""


def _drive(pool, tasks: list[GroupTask], retries: int, progress: bool) -> dict[str, dict]:
    """Run ``tasks`` on ``pool``: a lost one (its worker died) runs again, up
    to ``MAX_LOST`` times; a failed one up to ``retries`` more times; then
    RuntimeError."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="group", desc="fracture_split")
    queue, tries, done = list(tasks), {t.id: 0 for t in tasks}, {}
    lost = dict.fromkeys(tries, 0)
    try:
        while queue or pool.busy():
            while queue and pool.idle():
                pool.submit(queue.pop(0))
            for task, _, (kind, value) in pool.wait():
                if kind == "lost":
                    lost[task.id] += 1
                    if lost[task.id] > MAX_LOST:
                        raise RuntimeError(
                            f"fracture_split: {task.id} lost its worker {lost[task.id]} times (killed, or out "
                            "of memory?); use more groups, or a lower resolution"
                        )
                    queue.insert(0, task)
                    continue
                tries[task.id] += 1
                if kind == "ok":
                    done[task.id] = pickle.loads(value[0])
                    if bar is not None:
                        bar.update(1)
                elif tries[task.id] <= retries:
                    queue.append(task)
                else:
                    raise RuntimeError(f"fracture_split: {task.id} failed {tries[task.id]} times: {value}")
    finally:
        pool.close()
        if bar is not None:
            bar.close()
    return done


__all__ = ["fracture_split"]
