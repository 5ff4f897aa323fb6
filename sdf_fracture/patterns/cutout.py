"""Cutout patterns: a 2-D label image (e.g. a PNG) extruded along z.

Each distinct label (grey level, or RGB(A) colour) is one cell; cell ids
follow the sorted label values.  Pixels are merged into maximal horizontal
runs and runs into rectangles, so the cost per point follows the number of
rectangles, not pixels.  Border pixels extend to infinity, so the pattern
partitions all of space; the wall distance is exact for the pixelated
boundary.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._files import read_image
from ..sdf.csg import complement, union
from ..sdf.node import check_scalar
from .base import Pattern
from .cells import BIG
from .kinds import IntervalBox


class Cutout(Pattern):
    """params: rows of lo(3), hi(3), label (label = cell id)."""

    __slots__ = ()
    kind = "cutout"

    @property
    def rows(self) -> np.ndarray:
        return np.array(self.params).reshape(-1, 7)

    @property
    def n_cells(self) -> int:
        return int(self.rows[:, 6].max()) + 1

    def exit(self, b, p, values):
        return b.emit("label_boxes", [p], (), table=np.concatenate([[len(self.rows)], self.params]))

    def cell(self, i):
        i = self._check_cell(i)
        rows = self.rows
        own = [IntervalBox((), tuple(r[:6])) for r in rows if r[6] == i]
        others = [IntervalBox((), tuple(r[:6])) for r in rows if r[6] != i]
        if not others:
            from ..sdf.primitives import everything

            return everything()
        # min(own union, -(others union)): exact inside (the others tile the
        # complement), a valid bound outside
        return union(union(*own), complement(union(*others)))


def _labels(image) -> np.ndarray:
    if isinstance(image, (str, Path)):
        image = read_image(image, "cutout image")
    arr = np.asarray(image)
    if arr.ndim == 3:  # colours: one label per distinct RGB(A) value
        flat = arr.reshape(-1, arr.shape[2])
        _, inverse = np.unique(flat, axis=0, return_inverse=True)
        arr = inverse.reshape(arr.shape[:2])
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"cutout image must be a non-empty 2-D label array or an image, got shape {arr.shape}")
    _, inverse = np.unique(arr, return_inverse=True)
    return inverse.reshape(arr.shape)


def _rectangles(labels: np.ndarray) -> list[tuple[int, int, int, int, int]]:
    """(row0, row1, col0, col1, label) rectangles covering the image."""
    h, w = labels.shape
    runs_prev: dict[tuple[int, int, int], list[int]] = {}
    out: list[list[int]] = []
    for r in range(h):
        row = labels[r]
        cuts = np.flatnonzero(np.diff(row)) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts, [w]])
        runs_now: dict[tuple[int, int, int], list[int]] = {}
        for c0, c1 in zip(starts, ends, strict=True):
            key = (int(c0), int(c1), int(row[c0]))
            rect = runs_prev.get(key)
            if rect is not None:
                rect[1] = r + 1  # extend downwards
            else:
                rect = [r, r + 1, int(c0), int(c1), int(row[c0])]
                out.append(rect)
            runs_now[key] = rect
        runs_prev = runs_now
    return [tuple(x) for x in out]


def cutout(image, size: float | tuple[float, float] = 1.0) -> Cutout:
    """Cutout pattern from ``image`` (a path to a PNG or other image, or a
    2-D array of labels) spanning ``size`` metres (width, or (width, height))
    centred on the epicenter in the xy plane, extruded along z.  Image row 0
    is the top (+y)."""
    labels = _labels(image)
    if labels.max() >= 1 << 24:
        raise ValueError("cutout supports at most 2^24 labels")
    h, w = labels.shape
    if np.ndim(size) == 0:
        width = check_scalar("size", size, positive=True)
        height = width * h / w
    else:
        width, height = (check_scalar("size", v, positive=True) for v in size)
    px, py = width / w, height / h
    rows = []
    for r0, r1, c0, c1, lab in _rectangles(labels):
        x0 = -width / 2 + c0 * px if c0 > 0 else -BIG
        x1 = -width / 2 + c1 * px if c1 < w else BIG
        y1 = height / 2 - r0 * py if r0 > 0 else BIG
        y0 = height / 2 - r1 * py if r1 < h else -BIG
        rows.append([x0, y0, -BIG, x1, y1, BIG, lab])
    return Cutout((), tuple(np.array(rows, dtype=np.float64).reshape(-1)))
