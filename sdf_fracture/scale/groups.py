"""The groups of a split fracture (``split.py`` has the module notes): how
the kept cells are grouped (:func:`spatial_groups`), what a worker computes
for one group (:func:`run_group`, run through ``jobs.execute``) and how the
groups' results merge into one :class:`Fracture` (:func:`merge_groups`)."""

from __future__ import annotations

import os
import pickle
import time
import warnings
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the fracture pipeline (and Taichi) load when a group runs, not with the batch API
    from ..fracture.pipeline import Fracture, Fragment
    from ..sampling.islands import Islands
    from ..sampling.mass import FragmentMassProperties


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


def cell_centres(frac: Fracture) -> np.ndarray:
    """A point for each kept cell: its polytope's vertex mean, or (cells that
    are not convex polytopes) the mean of the points of a coarse grid over
    the object's bounds that fall in it."""
    from ..patterns.polytopes import polytope_balls
    from ..sampling.mass import cell_polytopes

    polys = cell_polytopes(frac.shape, frac.pattern)
    lo, hi = frac.shape.bounds
    out = np.tile((lo + hi) / 2, (frac.pattern.n_cells, 1))
    if polys is not None:
        idx = [c for c, v in enumerate(polys[1]) if v is not None]
        out[idx] = polytope_balls(polys[1], idx)[0]
        return out
    axes = [np.linspace(a, b, 48) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    cid = frac.pattern.cell_of(grid)
    count = np.bincount(cid, minlength=frac.pattern.n_cells)
    for d in range(3):
        s = np.bincount(cid, grid[:, d], minlength=frac.pattern.n_cells)
        out[:, d] = np.where(count > 0, s / np.maximum(count, 1), out[:, d])
    return out


_ROWS = ("volume", "volume_stderr", "mass", "center_of_mass", "center_of_mass_stderr", "inertia", "inertia_stderr")
"""The per-cell arrays of a ``FragmentMassProperties`` (with ``empty`` and
``boundary_segments``) that a group owns rows of."""


def group_rows(cells: FragmentMassProperties, group: np.ndarray) -> FragmentMassProperties:
    """``cells`` with every cell outside ``group`` empty (the rows a worker needs)."""
    mask = np.zeros(len(cells), bool)
    mask[group] = True

    def keep(a: np.ndarray) -> np.ndarray:
        return np.where(mask.reshape((len(mask),) + (1,) * (a.ndim - 1)), a, 0)

    segs = cells.boundary_segments
    if segs:
        empty = type(segs[0])(np.zeros((0, 2, 3)), np.zeros(0, np.int64), np.zeros(0))
        segs = [s if mask[c] else empty for c, s in enumerate(segs)]
    return replace(
        cells,
        **{k: keep(getattr(cells, k)) for k in _ROWS},
        empty=np.where(mask, cells.empty, True),
        boundary_segments=segs,
    )


def run_group(payload: bytes) -> bytes:
    """Compute one group (a worker's side): the request's cells' mass
    properties (unless given), islands, meshes and fragments, pickled."""
    from ..fracture.pipeline import Fracture

    req = pickle.loads(payload)
    t0 = time.perf_counter()
    frac = Fracture(req["shape"], req["pattern"], req["cell_ids"], req["impact"], req["n_total"], req["options"])
    frac._group = req["group"]
    if req.get("cells") is not None:
        frac.__dict__["cells"] = req["cells"]
        frac._total_volume = req["total_volume"]
    with warnings.catch_warnings():
        # a group whose cells all miss the object is no news; the merge says so for the whole
        warnings.filterwarnings("ignore", message="fracture: no fragment has any volume")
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
    """The groups' mass properties as one: each cell's rows from its group."""
    first = parts[0]["cells"]
    arrays = {k: np.array(getattr(first, k)) for k in _ROWS}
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
    return replace(
        first,
        **arrays,
        empty=empty,
        rays=int(sum(c.rays for c in cells)),
        converged=all(c.converged for c in cells),
        evaluations=int(sum(c.evaluations for c in cells)),
        boundary_segments=segs,
    )


def _merge_islands(n: int, parts: list[dict]) -> Islands | None:
    from ..sampling.islands import Islands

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


def merge_groups(frac: Fracture, parts: list[dict], cells: FragmentMassProperties | None = None) -> Fracture:
    """Fill ``frac`` (placed and culled) with the groups' results, as one
    process would have computed them (module notes); ``cells``: the mass
    properties of every cell when the caller computed them (the sphere
    tracer), else they are merged from the groups'."""
    n = len(frac.cell_ids)
    mass_s = frac.timings.get("mass_properties_s")
    frac.__dict__["cells"] = cells = _merge_cells(n, parts) if cells is None else cells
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
    if not out:
        warnings.warn("fracture: no fragment has any volume", stacklevel=3)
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
        mass_properties_s=mass_s
        if mass_s is not None
        else max(float(p["timings"].get("mass_properties_s", 0.0)) for p in parts),
        meshing_s=max(float(p["timings"].get("meshing_s", 0.0)) for p in parts),
    )
    return frac


__all__ = ["GroupTask", "cell_centres", "group_rows", "merge_groups", "run_group", "spatial_groups"]
