"""What the renderer draws: pieces (an object, or object ∩ cell) at rigid poses.

A piece is the object clipped to a convex set of half-spaces (the cell's
walls) or, for cells that are not convex polytopes (warped, radial, ...), to
its cell of the pattern function, at a rigid transform.  Its distance bound in
its local (rest) frame ``q = R^T (p - t)`` is

    max(box(q), f(q) / L_f, walls(q), cell(q) / L_p)

where ``box`` is the exact signed distance to the piece's local bounding box
(negative inside, so the bound is negative inside the piece), ``walls(q) = max_k n_k . q - o_k`` over its half-spaces and
``cell(q)`` is minus the wall distance inside its own cell, plus the wall
distance outside it (leaving the own cell means crossing one of its walls, so
this is a bound).  Each term is 1-Lipschitz and below the distance to its set,
so the max is a valid step for sphere tracing, exact inside.

The scene's distance is the minimum over pieces.  Pieces sit in a bounding
volume hierarchy over their world boxes, stored depth first with skip
pointers so that kernels and shaders walk it without a stack; a subtree is
skipped when its box is farther than the best distance so far.  Since each
piece's value is at least its box distance, the result does not depend on the
order of the walk (outside the pieces, where the march needs it): it is
exactly the minimum, but only pieces near the query
point are evaluated (cost grows with the pieces a ray can meet).

Halfspace extraction recognises planes, boxes, hard intersections and rigid
or uniformly scaled transforms of them (Voronoi, slices, bricks, box cells);
redundant walls (the all-pairs neighbours of small Voronoi patterns) are
dropped by intersecting the cell with the piece's box.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..patterns.base import Pattern
from ..patterns.polytopes import box_halfspaces, cell_halfspaces, clip_polytope
from ..sdf.node import SDF, ArgumentTypeError

PIECE_WIDTH = 24
"""Floats per piece row: R^T rows (9), t (3), local box lo (3) and hi (3),
tint (3), first half-space, half-space count, cell id (-1: none)."""

EXTERIOR = (0.72, 0.68, 0.63)
"""Tint of a plain shape (linear RGB)."""


def _dop_directions() -> np.ndarray:
    axes = [
        (1, 0, 0),
        (0, 1, 0),
        (0, 0, 1),
        (1, 1, 0),
        (1, -1, 0),
        (1, 0, 1),
        (1, 0, -1),
        (0, 1, 1),
        (0, 1, -1),
        (1, 1, 1),
        (1, 1, -1),
        (1, -1, 1),
        (1, -1, -1),
    ]
    a = np.array(axes, dtype=np.float64)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return np.concatenate([a, -a])


DOP_DIRECTIONS = _dop_directions()
"""Normals of the 26-sided discrete oriented polytope that clips each island
of a cell holding several (padded by a meshing cell, so it never cuts the
island itself; bits of a sibling island inside it would show)."""


def _tint(i: int) -> np.ndarray:
    """A light, saturated colour per index (golden-ratio hues, linear RGB)."""
    hue = (i * 0.618033988749895 + 0.12) % 1.0
    rgb = 0.5 + 0.5 * np.cos(2 * np.pi * (hue + np.array([0.0, 1 / 3, 2 / 3])))
    return (0.25 + 0.6 * rgb) ** 1.6


def _world_boxes(rot: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    c = np.einsum("nij,nj->ni", rot, centre) + t
    e = np.einsum("nij,nj->ni", np.abs(rot), half)
    return c - e, c + e


def build_bvh(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Depth-first BVH over boxes ``lo[i]..hi[i]`` (median splits along the
    longest axis of the centres): rows ``lo(3), hi(3), skip, leaf`` where
    ``skip`` is the next node after the subtree and ``leaf`` the box index
    (-1 for inner nodes)."""
    n = len(lo)
    rows: list[list[float]] = []

    def build(idx: np.ndarray) -> int:
        row = len(rows)
        rows.append([*lo[idx].min(axis=0), *hi[idx].max(axis=0), 0.0, -1.0])
        if len(idx) == 1:
            rows[row][7] = float(idx[0])
        else:
            c = (lo[idx] + hi[idx]) / 2
            axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
            srt = idx[np.argsort(c[:, axis], kind="stable")]
            half = len(srt) // 2
            build(srt[:half])
            build(srt[half:])
        rows[row][6] = float(len(rows))
        return row

    if n:  # median splits: the recursion is about log2(n) deep
        build(np.arange(n))
    return np.array(rows, dtype=np.float64).reshape(-1, 8)


@dataclass
class Scene:
    """Pieces at poses, ready for a kernel or a shader.

    ``shape``: the object (local frame of every piece); ``pattern``: the
    pattern whose cells clip pieces that are not convex polytopes (None when
    all are); ``pieces``: (n, 24) rows (see ``PIECE_WIDTH``); ``planes``:
    (m, 4) half-spaces in piece frames; ``bvh``: rows from
    :func:`build_bvh`; ``lo``/``hi``: world box of all pieces; ``ground``:
    height of the ground plane (m) or None.
    """

    shape: SDF
    pattern: Pattern | None
    pieces: np.ndarray
    planes: np.ndarray
    bvh: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    ground: float | None
    labels: list[str] = field(default_factory=list)
    sources: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    """(n, 2): per piece, the fracture's kept-cell index and fragment index (-1: none)."""

    @property
    def n_pieces(self) -> int:
        return len(self.pieces)

    @property
    def size(self) -> float:
        """The scale of shading distances (AO taps, shadow steps, checker
        tiles; m): the diagonal of the object's bounds, so it stays the same
        for every pose of its pieces (frames of an animation match)."""
        lo, hi = self.shape.bounds
        if self.n_pieces == 0 or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            return float(np.linalg.norm(self.hi - self.lo)) if self.n_pieces else 1.0
        return float(np.linalg.norm(hi - lo))

    def distance(self, points: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The scene's distance bound at world ``points`` (n, 3), in numpy
        float64 over every piece (no BVH: the reference the kernels are
        tested against): ``(distance, piece, interior)``, piece -1 where
        there is none."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        best = np.full(len(p), np.inf)
        best_id = np.full(len(p), -1, np.int64)
        best_in = np.zeros(len(p), bool)
        inv_lf = 1.0 / self.shape.lipschitz
        for k, row in enumerate(self.pieces):
            q = (p - row[9:12]) @ row[0:9].reshape(3, 3).T
            gap = np.maximum(row[12:15] - q, q - row[15:18])
            box = np.linalg.norm(np.maximum(gap, 0.0), axis=1) + np.minimum(gap.max(axis=1), 0.0)
            fo = self.shape(q) * inv_lf
            first, count, cell = int(row[21]), int(row[22]), row[23]
            wall = np.full(len(p), -np.inf)
            if count:
                pl = self.planes[first : first + count]
                wall = (q @ pl[:, :3].T - pl[:, 3]).max(axis=1)
            if cell >= 0 and self.pattern is not None:
                ids, walls = self.pattern.evaluate(q)
                ct = walls / self.pattern.lipschitz
                wall = np.maximum(wall, np.where(ids == cell, -ct, ct))
            d = np.maximum(box, np.maximum(fo, wall))
            better = d < best
            best = np.where(better, d, best)
            best_id = np.where(better, k, best_id)
            best_in = np.where(better, wall > fo, best_in)
        return best, best_id, best_in

    def posed(self, transforms: np.ndarray) -> Scene:
        """The same pieces at new rigid transforms (n, 4, 4) (world from rest)."""
        tr = np.asarray(transforms, dtype=np.float64)
        if tr.shape != (self.n_pieces, 4, 4) or not np.all(np.isfinite(tr)):
            raise ValueError(f"transforms must be finite and of shape ({self.n_pieces}, 4, 4), got {tr.shape}")
        pieces = self.pieces.copy()
        pieces[:, 0:9] = np.transpose(tr[:, :3, :3], (0, 2, 1)).reshape(-1, 9)
        pieces[:, 9:12] = tr[:, :3, 3]
        return _finish(self.shape, self.pattern, pieces, self.planes, self.ground, self.labels, self.sources)


def _finish(shape, pattern, pieces, planes, ground, labels, sources) -> Scene:
    rot = np.transpose(pieces[:, 0:9].reshape(-1, 3, 3), (0, 2, 1))
    wlo, whi = _world_boxes(rot, pieces[:, 9:12], pieces[:, 12:15], pieces[:, 15:18])
    bvh = build_bvh(wlo, whi)
    lo = wlo.min(axis=0) if len(wlo) else np.zeros(3)
    hi = whi.max(axis=0) if len(whi) else np.zeros(3)
    if ground is not None and len(wlo):
        lo = np.minimum(lo, [lo[0], lo[1], ground])
    uses_pattern = pattern is not None and bool(np.any(pieces[:, 23] >= 0))
    return Scene(
        shape,
        pattern if uses_pattern else None,
        pieces,
        np.asarray(planes, np.float64).reshape(-1, 4),
        bvh,
        lo,
        hi,
        ground,
        list(labels),
        np.asarray(sources, np.int64).reshape(-1, 2),
    )


def _row(
    rot_t: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, tint, first: int, count: int, cell: int
) -> np.ndarray:
    return np.concatenate([rot_t.reshape(-1), t, lo, hi, tint, [first, count, cell]]).astype(np.float64)


def shape_scene(shape: SDF, *, bounds=None, ground: float | None | str = "auto") -> Scene:
    """One piece: ``shape`` at rest (its bounds, or ``bounds``, must be finite)."""
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"expected an SDF shape, got {type(shape).__name__}")
    lo, hi = shape.bounds if bounds is None else (np.asarray(bounds[0], float), np.asarray(bounds[1], float))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("shape is unbounded: pass bounds=(lo, hi) to render it")
    pad = 1e-3 * float(np.linalg.norm(hi - lo))
    row = _row(np.eye(3), np.zeros(3), lo - pad, hi + pad, EXTERIOR, 0, 0, -1)
    g = float(lo[2]) if ground == "auto" else ground
    return _finish(shape, None, row[None], np.zeros((0, 4)), g, ["shape"], [[-1, -1]])


SAMPLES = 96
"""Grid points along the object's longest side used to box the cells of a
fracture at rest: a cell's box is the box of its samples inside the object,
padded by 1.5 grid steps (for polytope cells, intersected with the
polytope's box: hollow objects leave much of a polytope empty, and tighter
boxes mean fewer pieces per ray).  Parts of a cell thinner than about a grid
step (1/96 of the object) may be clipped, and a non-polytope cell with no
sample is not drawn."""


def sampled_cell_boxes(
    shape: SDF, pattern: Pattern, lo: np.ndarray, hi: np.ndarray, samples: int = SAMPLES
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Boxes ``{cell: (lo, hi)}`` of the cells' parts inside ``shape``
    within ``lo..hi``, from the pattern and the object sampled on a grid
    (Taichi; see :data:`SAMPLES`)."""
    step = float(np.max(hi - lo)) / samples
    n = np.maximum(np.ceil((hi - lo) / step).astype(int) + 1, 2)
    axes = [np.linspace(lo[a], hi[a], n[a]) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = shape.evaluate(pts, backend="taichi") <= 0.87 * step * shape.lipschitz
    pts = pts[inside]
    if not len(pts):
        return {}
    ids, _ = pattern.evaluate(pts, backend="taichi")
    order = np.argsort(ids, kind="stable")
    ids, pts = ids[order], pts[order]
    cuts = np.flatnonzero(np.diff(ids)) + 1
    out = {}
    for chunk_ids, chunk in zip(np.split(ids, cuts), np.split(pts, cuts), strict=True):
        out[int(chunk_ids[0])] = (
            np.maximum(chunk.min(axis=0) - 1.5 * step, lo),
            np.minimum(chunk.max(axis=0) + 1.5 * step, hi),
        )
    return out


def _clip_rows(
    fr_pattern: Pattern,
    c: int,
    lo: np.ndarray,
    hi: np.ndarray,
    sampled: Callable[[], dict],
    tighten: bool = False,
    polytopes: tuple[list, list] | None = None,
):
    """Half-spaces and a tight box of cell ``c`` within ``lo..hi``; None
    planes: the cell is generic (evaluate the pattern), "empty": nothing to
    draw.  ``polytopes``: every cell already clipped to ``lo..hi``
    (``Fracture.cell_polytopes``), which spares the clipping."""
    if polytopes is not None:
        pl, v = polytopes[0][c], polytopes[1][c]
        if v is None:
            return "empty", lo, hi
        box = box_halfspaces(lo, hi)
        walls = pl[~(np.abs(pl[:, None, :] - box[None]) <= 1e-12 * (1 + np.abs(box[None]))).all(axis=2).any(axis=1)]
        planes, active = walls, np.ones(len(walls), bool)
    else:
        planes, seed = cell_halfspaces(fr_pattern, c)
        if planes is None:
            box = sampled().get(c)
            if box is None:
                return "empty", lo, hi
            return None, box[0], box[1]
        if len(planes) == 0:
            return planes, lo, hi
        got = clip_polytope(planes, lo, hi, seed)
        if got is None:
            return "empty", lo, hi
        v, active = got
    lo, hi = np.maximum(v.min(axis=0), lo), np.minimum(v.max(axis=0), hi)
    if tighten:  # the object's own extent in the cell (hollow objects leave much of a polytope empty)
        box = sampled().get(c)
        if box is not None:
            lo, hi = np.maximum(lo, box[0]), np.minimum(hi, box[1])
    return planes[active], lo, hi


def fracture_scene(
    frac: Any,
    *,
    transforms=None,
    explode: float = 0.0,
    fragments: bool | None = None,
    ground: float | None | str = "auto",
) -> Scene:
    """The pieces of a :class:`~sdf_fracture.Fracture`.

    ``fragments``: draw its fragments (islands; meshes them if they are not
    yet) rather than its kept cells; default: fragments when they are already
    computed or ``transforms`` are given, else cells, so a render-only use
    never meshes.  ``transforms`` (n, 4, 4): poses of the fragments (e.g.
    ``Simulation.transforms(frame)``).  ``explode``: push pieces away from
    the object's centre by this fraction of their offset from it (rest
    pose only).
    """
    shape, pattern = frac.shape, frac.pattern
    olo, ohi = (np.asarray(v, float) for v in shape.bounds)
    if not (np.all(np.isfinite(olo)) and np.all(np.isfinite(ohi))):
        raise ValueError("the fractured shape is unbounded: cannot render it")
    if fragments is None:
        fragments = transforms is not None or "fragments" in frac.__dict__
    if explode < 0 or not math.isfinite(explode):
        raise ValueError(f"explode must be a finite number >= 0, got {explode}")
    extent = float(np.max(ohi - olo))
    rows, planes, labels, sources = [], [], [], []
    kept_of = {int(cid): k for k, cid in enumerate(frac.cell_ids)}
    cache: dict[int, Any] = {}
    boxes: list[dict] = []

    def sampled() -> dict:
        if not boxes:
            boxes.append(sampled_cell_boxes(shape, pattern, olo, ohi))
        return boxes[0]

    def clip(c: int):
        if c not in cache:
            cache[c] = _clip_rows(
                pattern, c, olo, ohi, sampled, tighten=not fragments, polytopes=getattr(frac, "cell_polytopes", None)
            )
        return cache[c]

    def add(c: int, lo, hi, extra: np.ndarray | None, tint_index: int, label: str, fragment: int) -> None:
        cp, clo, chi = clip(c)
        if isinstance(cp, str) or np.any(np.minimum(hi, chi) <= np.maximum(lo, clo)):
            if fragment < 0:
                return  # a cell with nothing of the object in it
            # a fragment its cell's sampled box misses (a small piece of a non-polytope
            # cell no sample hit): its own box, the pattern evaluated there
            cp = None
        else:
            lo, hi = np.maximum(lo, clo), np.minimum(hi, chi)
        own = np.zeros((0, 4)) if cp is None else cp
        ps = own if extra is None else np.concatenate([own, extra])
        first = sum(len(p) for p in planes)
        planes.append(ps)
        rows.append(_row(np.eye(3), np.zeros(3), lo, hi, _tint(tint_index), first, len(ps), c if cp is None else -1))
        labels.append(label)
        sources.append((c, fragment))

    if fragments:
        frs = frac.fragments
        h = extent / frac.resolution
        per_cell: dict[int, int] = {}
        for fr in frs:
            per_cell[fr.cell] = per_cell.get(fr.cell, 0) + 1
        for fr in frs:
            c = kept_of[fr.cell]
            v = np.asarray(fr.mesh.vertices)
            lo, hi = v.min(axis=0) - 1.5 * h, v.max(axis=0) + 1.5 * h
            extra = None
            if per_cell[fr.cell] > 1 and len(v):  # separate islands of one cell by their 26-DOPs
                extra = np.column_stack([DOP_DIRECTIONS, (v @ DOP_DIRECTIONS.T).max(axis=0) + h])
            # tinted by cell, like the cells of a render-only fracture: the same colours either way
            add(c, lo, hi, extra, c, f"fragment {fr.index} (cell {fr.cell}, island {fr.island})", fr.index)
        if len(rows) != len(frs):
            raise ValueError("a fragment lies outside its cell's polytope: cannot pose the fragments")
    else:
        for c, cid in enumerate(frac.cell_ids):
            add(c, olo, ohi, None, c, f"cell {int(cid)}", -1)
    if not rows:
        warnings.warn("render: no piece of the fracture touches the object", stacklevel=3)
        pieces = np.zeros((0, PIECE_WIDTH))
    else:
        pieces = np.array(rows)
    allp = np.concatenate(planes) if planes else np.zeros((0, 4))
    g = float(olo[2]) if ground == "auto" else ground
    if transforms is None and explode > 0 and len(pieces):
        # away from the bottom centre, so that nothing sinks below the ground
        centre = np.array([(olo[0] + ohi[0]) / 2, (olo[1] + ohi[1]) / 2, olo[2]])
        mid = (pieces[:, 12:15] + pieces[:, 15:18]) / 2
        pieces[:, 9:12] = explode * (mid - centre)
    scene = _finish(shape, pattern, pieces, allp, g, labels, sources)
    if transforms is not None:
        scene = scene.posed(transforms)
    return scene


def scene_of(scene: Any, **kwargs: Any) -> Scene:
    """A :class:`Scene` from a Scene, an SDF shape or a Fracture (keyword
    arguments as for :func:`shape_scene` / :func:`fracture_scene`)."""
    from ..fracture.pipeline import Fracture

    if isinstance(scene, Scene):
        if kwargs.get("transforms") is not None:
            return scene.posed(kwargs["transforms"])
        return scene
    if isinstance(scene, Fracture):
        return fracture_scene(scene, **kwargs)
    if isinstance(scene, SDF):
        extra = set(kwargs) - {"bounds", "ground"}
        if extra:
            raise ValueError(f"options {sorted(extra)} apply to fractures, not to a plain shape")
        return shape_scene(scene, **kwargs)
    raise ArgumentTypeError(f"cannot render a {type(scene).__name__}: expected an SDF, a Fracture or a Scene")
