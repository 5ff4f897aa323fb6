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
two workers against one process: the same volumes, meshes and bonds.

A worker that dies mid-group loses nothing (its group runs again on a fresh
worker); a group that fails is tried again up to ``retries`` times, then the
split raises with its error.
"""

from __future__ import annotations

import os
import pickle
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..fracture.pipeline import Fracture, Fragment, fracture
from ..sampling.islands import Islands
from ..sampling.mass import FragmentMassProperties, cell_polytopes

DEFAULT_RETRIES = 1
"""Extra tries of a failed group before the split gives up."""


@dataclass(frozen=True)
class GroupTask:
    """One group of cells to compute (what a pool runs): ``id`` and the
    pickled request."""

    id: str
    payload: bytes

    def to_dict(self) -> dict:
        return dict(task="group", id=self.id, payload=self.payload)


def spatial_groups(centres: np.ndarray, k: int) -> list[np.ndarray]:
    """Indices of ``centres`` (N, 3) in ``k`` spatially coherent groups of
    (nearly) equal size: recursive bisection along the longest side of each
    group's box, split in proportion to the groups each half gets."""
    pts = np.asarray(centres, float)
    if k < 1:
        raise ValueError(f"groups must be >= 1, got {k!r}")
    out: list[np.ndarray] = []

    def split(idx: np.ndarray, parts: int) -> None:
        if parts == 1 or len(idx) <= 1:
            out.append(np.sort(idx))
            return
        p = pts[idx]
        axis = int(np.argmax(np.ptp(p, axis=0))) if len(p) else 0
        order = idx[np.lexsort((idx, p[:, axis]))]  # ties by index: the same groups every run
        left = parts // 2
        cut = int(round(len(idx) * left / parts))
        split(order[:cut], left)
        split(order[cut:], parts - left)

    split(np.arange(len(pts)), int(k))
    return [g for g in out if len(g)]


def _cell_centres(frac: Fracture) -> np.ndarray:
    """A point for each kept cell: its polytope's vertex mean, or (cells that
    are not convex polytopes) the mean of the points of a coarse grid over
    the object's bounds that fall in it."""
    polys = cell_polytopes(frac.shape, frac.pattern)
    lo, hi = frac.shape.bounds
    out = np.tile((lo + hi) / 2, (frac.pattern.n_cells, 1))
    if polys is not None:
        for c, v in enumerate(polys[1]):
            if v is not None:
                out[c] = v.mean(axis=0)
        return out
    axes = [np.linspace(a, b, 48) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    cid = frac.pattern.cell_of(grid)
    count = np.bincount(cid, minlength=frac.pattern.n_cells)
    for d in range(3):
        s = np.bincount(cid, grid[:, d], minlength=frac.pattern.n_cells)
        out[:, d] = np.where(count > 0, s / np.maximum(count, 1), out[:, d])
    return out


def _subset(cells: FragmentMassProperties, group: np.ndarray) -> FragmentMassProperties:
    """``cells`` with every cell outside ``group`` empty (the rows a worker needs)."""
    mask = np.zeros(len(cells), bool)
    mask[group] = True

    def keep(a: np.ndarray) -> np.ndarray:
        shape = (len(mask),) + (1,) * (a.ndim - 1)
        return np.where(mask.reshape(shape), a, 0)

    segs = cells.boundary_segments
    if segs is not None:
        empty = type(segs[0])(np.zeros((0, 2, 3)), np.zeros(0, np.int64), np.zeros(0)) if segs else None
        segs = [s if mask[c] else empty for c, s in enumerate(segs)]
    return FragmentMassProperties(
        volume=keep(cells.volume),
        volume_stderr=keep(cells.volume_stderr),
        mass=keep(cells.mass),
        center_of_mass=keep(cells.center_of_mass),
        center_of_mass_stderr=keep(cells.center_of_mass_stderr),
        inertia=keep(cells.inertia),
        inertia_stderr=keep(cells.inertia_stderr),
        empty=np.where(mask, cells.empty, True),
        density=cells.density,
        rays=cells.rays,
        runs=cells.runs,
        converged=cells.converged,
        evaluations=cells.evaluations,
        boundary_segments=segs,
        reference_volume=cells.reference_volume,
    )


def run_group(payload: bytes) -> bytes:
    """Compute one group (a worker's side): the request's cells' mass
    properties (unless given), islands, meshes and fragments, pickled."""
    req = pickle.loads(payload)
    t0 = time.perf_counter()
    frac = Fracture(req["shape"], req["pattern"], req["cell_ids"], req["impact"], req["n_total"], req["options"])
    frac._group = req["group"]
    if req.get("cells") is not None:
        frac.__dict__["cells"] = req["cells"]
        frac._total_volume = req["total_volume"]
    frags = frac.fragments
    for fr in frags:
        fr.source = None  # the caller has the object and pattern: not sent back
    out = dict(
        group=req["group"],
        cells=frac.cells,
        islands=frac.islands if "islands" in frac.__dict__ else None,
        meshes=frac._meshes,
        fragments=frags,
        remeshed=frac.remeshed,
        island_report=frac.island_report,
        timings=dict(frac.timings, group_s=time.perf_counter() - t0),
        pid=os.getpid(),
    )
    return pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)


def _merge_cells(n: int, parts: list[dict]) -> FragmentMassProperties:
    first = parts[0]["cells"]
    arrays = {
        k: np.array(getattr(first, k))
        for k in (
            "volume",
            "volume_stderr",
            "mass",
            "center_of_mass",
            "center_of_mass_stderr",
            "inertia",
            "inertia_stderr",
        )
    }
    empty = np.ones(n, bool)
    segs = list(first.boundary_segments) if first.boundary_segments is not None else None
    for p in parts:
        g, c = p["group"], p["cells"]
        for k, a in arrays.items():
            a[g] = getattr(c, k)[g]
        empty[g] = c.empty[g]
        if segs is not None:
            for i in g:
                segs[i] = c.boundary_segments[i]
    cells = [p["cells"] for p in parts]
    return FragmentMassProperties(
        **arrays,
        empty=empty,
        density=first.density,
        rays=int(sum(c.rays for c in cells)),
        runs=first.runs,
        converged=all(c.converged for c in cells),
        evaluations=int(sum(c.evaluations for c in cells)),
        boundary_segments=segs,
        reference_volume=first.reference_volume,
    )


def _merge_islands(n: int, parts: list[dict]) -> Islands | None:
    got = [p["islands"] for p in parts]
    if any(i is None for i in got):
        return None
    counts = np.zeros(n, got[0].counts.dtype)
    seg = [np.zeros(0, np.int64)] * n if got[0].segment_island is not None else None
    for p, isl in zip(parts, got, strict=True):
        g = p["group"]
        counts[g] = isl.counts[g]
        if seg is not None:
            for i in g:
                seg[i] = isl.segment_island[i]
    return Islands(
        counts=counts,
        points=np.concatenate([i.points for i in got]),
        half=np.concatenate([i.half for i in got]),
        cell=np.concatenate([i.cell for i in got]),
        island=np.concatenate([i.island for i in got]),
        evaluations=int(sum(i.evaluations for i in got)),
        segment_island=seg,
    )


def merge_groups(frac: Fracture, parts: list[dict]) -> Fracture:
    """Fill ``frac`` (placed and culled, nothing computed) with the groups'
    results, as one process would have computed them (module notes)."""
    n = len(frac.cell_ids)
    frac.__dict__["cells"] = cells = _merge_cells(n, parts)
    islands = _merge_islands(n, parts)
    if islands is not None:
        frac.__dict__["islands"] = islands
    frac.__dict__["_meshes"] = sorted((m for p in parts for m in p["meshes"]), key=lambda fm: fm.cell)
    kept_of = {int(cid): i for i, cid in enumerate(frac.cell_ids)}
    lost = sorted(c for p in parts for c in p["remeshed"]["cells"])
    lost_set = set(lost)
    frs: list[Fragment] = [fr for p in parts for fr in p["fragments"]]
    lattice = sorted((fr for fr in frs if fr.cell not in lost_set), key=lambda fr: (kept_of[fr.cell], fr.island))
    alone = sorted((fr for fr in frs if fr.cell in lost_set), key=lambda fr: kept_of[fr.cell])
    out = lattice + alone
    for i, fr in enumerate(out):
        fr.index = i
        fr.source = (frac.shape, frac.pattern, kept_of[fr.cell])
    frac.__dict__["fragments"] = out
    frac.remeshed = dict(
        cells=lost,
        boxes=int(sum(p["remeshed"]["boxes"] for p in parts)),
        volume_m3=float(cells.volume[[kept_of[c] for c in lost]].sum()) if lost else 0.0,
    )
    report: dict[str, Any] = dict(merged=0, merged_volume_m3=0.0, meshed_apart=0, boxed=0)
    for p in parts:
        for k in report:
            report[k] += p["island_report"].get(k, 0)
    frac.island_report = report
    frac.timings.update(
        groups=len(parts),
        group_s=[float(p["timings"]["group_s"]) for p in parts],
        mass_properties_s=max(float(p["timings"].get("mass_properties_s", 0.0)) for p in parts),
        meshing_s=max(float(p["timings"].get("meshing_s", 0.0)) for p in parts),
    )
    return frac


def _request(frac: Fracture, group: np.ndarray, cells: FragmentMassProperties | None) -> bytes:
    req = dict(
        shape=frac.shape,
        pattern=frac.pattern,
        cell_ids=frac.cell_ids,
        impact=frac.impact,
        n_total=frac.n_cells_total,
        options=frac.options,
        group=group,
        cells=None if cells is None else _subset(cells, group),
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
    (module notes): the same fragments, volumes, meshes and bonds.
    Other arguments as for :func:`sf.fracture` (``meshes=False``, the
    real-time path, is refused: it is one worker's work).  Returns a
    :class:`Fracture` whose ``timings`` hold each group's seconds.

    Local workers are spawned processes: a script that calls this needs the
    ``if __name__ == "__main__":`` guard."""
    from ..fracture.pipeline import DEFAULT_RESOLUTION

    if kwargs.get("meshes", True) is False:
        raise ValueError("fracture_split: meshes=False (the real-time path) runs in one process; use sf.fracture")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 0:
        raise ValueError(f"fracture_split: workers must be an integer >= 0 (0: this process), got {workers!r}")
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise ValueError(f"fracture_split: retries must be an integer >= 0, got {retries!r}")
    k = max(workers, 1) if groups is None else groups
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ValueError(f"fracture_split: groups must be an integer >= 1, got {groups!r}")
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
    members = spatial_groups(_cell_centres(frac), k)
    from ..sampling.chords import castable

    # the sphere tracer estimates every cell at once: here, once, shipped to the groups by rows
    cells = None if castable(frac.shape.program()) and cell_polytopes(frac.shape, frac.pattern) else frac.cells
    tasks = [GroupTask(f"group-{i}", _request(frac, g, cells)) for i, g in enumerate(members)]
    parts = _drive(pool_factory(), tasks, retries, progress)
    merge_groups(frac, [parts[t.id] for t in tasks])
    frac.timings["split_s"] = time.perf_counter() - t0
    return frac


def _drive(pool, tasks: list[GroupTask], retries: int, progress: bool) -> dict[str, dict]:
    """Run ``tasks`` on ``pool``: a lost one (its worker died) runs again, a
    failed one up to ``retries`` more times, then RuntimeError."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="group", desc="fracture_split")
    queue, tries, done = list(tasks), {t.id: 0 for t in tasks}, {}
    try:
        while queue or pool.busy():
            while queue and pool.idle():
                pool.submit(queue.pop(0))
            for task, _, (kind, value) in pool.wait():
                if kind == "lost":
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


__all__ = ["GroupTask", "fracture_split", "merge_groups", "run_group", "spatial_groups"]
