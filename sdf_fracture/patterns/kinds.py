"""Table patterns: slices, bricks (box cells) and radial glass (annular sectors).

Each cell is a row of a table with an exact SDF; a point belongs to the cell
whose SDF is smallest (the only negative one), and its wall distance is minus
that value.  Cost is linear in the number of cells, which suits the tens to
hundreds of cells of these patterns; Voronoi patterns use a grid instead.
The outermost cells extend to infinity so that every pattern partitions all
of space.
"""

from __future__ import annotations

import math

import numpy as np

from ..sdf.node import SDF, check_axis, check_scalar, check_seed
from .base import Pattern
from .cells import BIG, TWO_PI


class IntervalBox(SDF):
    """Axis-aligned box with possibly unbounded sides (+-BIG).  Exact."""

    __slots__ = ()
    emits = "interval_box"

    def _metadata(self):
        lo = np.array(self.params[:3])
        hi = np.array(self.params[3:])
        return True, 1.0, (np.where(lo <= -BIG / 2, -np.inf, lo), np.where(hi >= BIG / 2, np.inf, hi)), 1.0


class Sector(SDF):
    """Annular sector r_in <= rho < r_out, a0 <= angle < a0 + span, extruded along z.  Exact."""

    __slots__ = ()
    emits = "sector"

    def _metadata(self):
        r_out = self.params[1]
        r = np.inf if r_out >= BIG / 2 else r_out
        return True, 1.0, (np.array([-r, -r, -np.inf]), np.array([r, r, np.inf])), 1.0


class BoxCells(Pattern):
    """Cells are interval boxes (params: rows of lo(3), hi(3))."""

    __slots__ = ()
    kind = "box_cells"

    @property
    def n_cells(self) -> int:
        return len(self.params) // 6

    @property
    def rows(self) -> np.ndarray:
        return np.array(self.params).reshape(-1, 6)

    def exit(self, b, p, values):
        return b.emit("box_cells", [p], (), table=np.concatenate([[self.n_cells], self.params]))

    def cell(self, i):
        r = self.rows[self._check_cell(i)]
        return IntervalBox((), tuple(r))


class Sectors(Pattern):
    """Cells are annular sectors (params: rows of r_in, r_out, a0, span)."""

    __slots__ = ()
    kind = "sectors"

    @property
    def n_cells(self) -> int:
        return len(self.params) // 4

    @property
    def rows(self) -> np.ndarray:
        return np.array(self.params).reshape(-1, 4)

    def exit(self, b, p, values):
        return b.emit("sector_cells", [p], (), table=np.concatenate([[self.n_cells], self.params]))

    def cell(self, i):
        return Sector((), tuple(self.rows[self._check_cell(i)]))


def check_box_tiling(rows: np.ndarray, what: str = "box cells") -> None:
    """Raise ValueError unless the boxes (k, 6+) tile all of space: no two
    overlap, they fill the region around every finite coordinate, and boxes
    reaching that region's border extend to infinity."""
    lo, hi = rows[:, :3], rows[:, 3:6]
    if np.any(lo >= hi):
        raise ValueError(f"{what}: every box needs lo < hi")
    for i in range(len(rows)):  # pairwise overlap, one row against the rest
        inter = np.minimum(hi[i], hi[i + 1 :]) - np.maximum(lo[i], lo[i + 1 :])
        if np.any(np.all(inter > 0, axis=1)):
            raise ValueError(f"{what}: box {i} overlaps another box")
    finite = np.concatenate([lo.reshape(-1), hi.reshape(-1)])
    finite = finite[np.abs(finite) < BIG / 2]
    span = (finite.min() - 1.0, finite.max() + 1.0) if len(finite) else (-1.0, 1.0)
    clo, chi = np.clip(lo, *span), np.clip(hi, *span)
    volume = np.prod(np.maximum(chi - clo, 0), axis=1).sum()
    if abs(volume - (span[1] - span[0]) ** 3) > 1e-9 * (span[1] - span[0]) ** 3:
        raise ValueError(f"{what}: the boxes leave gaps (they must tile all of space)")


def check_sector_tiling(rows: np.ndarray) -> None:
    """Raise ValueError unless the annular sectors tile the plane: rings
    chained from 0 to infinity, each ring's wedges covering 2 pi once."""
    r_in, r_out, a0, span = rows.T
    if np.any(r_in < 0) or np.any(r_out <= r_in) or np.any(span <= 0) or np.any(span > TWO_PI + 1e-9):
        raise ValueError("sectors: rows need 0 <= r_in < r_out and 0 < span <= 2 pi")
    rings = sorted({(float(a), float(b)) for a, b in zip(r_in, r_out, strict=True)})
    if rings[0][0] != 0 or rings[-1][1] < BIG / 2 or any(p[1] != q[0] for p, q in zip(rings, rings[1:], strict=False)):
        raise ValueError("sectors: rings must chain from radius 0 to infinity")
    for a, b in rings:
        mine = (r_in == a) & (r_out == b)
        starts = np.sort(np.mod(a0[mine], TWO_PI))
        order = np.argsort(np.mod(a0[mine], TWO_PI))
        spans = span[mine][order]
        if abs(spans.sum() - TWO_PI) > 1e-9 or np.any(starts[:-1] + spans[:-1] > starts[1:] + 1e-9):
            raise ValueError(f"sectors: the wedges of ring [{a:.6g}, {b:.6g}) do not cover the circle exactly once")


def _count(name: str, v, lo: int = 1, hi: int = 100_000) -> int:
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not lo <= int(v) <= hi:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
    return int(v)


def box_cells(rows) -> BoxCells:
    """A pattern from explicit interval boxes (k, 6) = lo(3), hi(3); use
    +-inf for unbounded sides.  The boxes must tile all of space (checked)."""
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    if np.any(np.isnan(arr)):
        raise ValueError("box rows contain NaN")
    arr = np.clip(arr, -BIG, BIG)
    check_box_tiling(arr)
    return BoxCells((), tuple(arr.reshape(-1)))


def slices(
    count: int,
    thickness: float,
    axis: str = "z",
    jitter: float = 0.0,
    tilt: float = 0.0,
    seed: int = 0,
) -> Pattern:
    """``count`` slabs stacked along ``axis`` around the epicenter (wood
    slices, planks): cut planes ``thickness`` metres apart, each moved by up
    to ``jitter * thickness / 2`` (0 <= jitter < 1), all planes tilted by
    ``tilt`` radians about a random axis (seeded).  The end slabs extend to
    infinity."""
    n = _count("count", count)
    t = check_scalar("thickness", thickness, positive=True)
    j = check_scalar("jitter", jitter, nonneg=True)
    if j >= 1:
        raise ValueError(f"jitter must be < 1 so slices never cross, got {j}")
    tl = check_scalar("tilt", tilt)
    a = check_axis(axis)
    rng = np.random.default_rng(check_seed(seed))
    cuts = (np.arange(1, n) - n / 2) * t + rng.uniform(-0.5, 0.5, n - 1) * j * t
    edges = np.concatenate([[-BIG], cuts, [BIG]])
    rows = np.tile([-BIG, -BIG, 0.0, BIG, BIG, 0.0], (n, 1))
    rows[:, 2] = edges[:-1]
    rows[:, 5] = edges[1:]
    pattern: Pattern = BoxCells((), tuple(rows.reshape(-1)))
    spin = float(rng.uniform(0, TWO_PI))
    normal = np.array([math.sin(tl) * math.cos(spin), math.sin(tl) * math.sin(spin), math.cos(tl)])
    world = np.roll(normal, a - 2)  # z-normal onto the requested axis (cyclic)
    if a != 2 or tl != 0.0:
        pattern = pattern.placed(normal=world)
    return pattern


def bricks(
    rows: int,
    columns: int,
    size: tuple[float, float] = (0.4, 0.2),
    stagger: float = 0.5,
    jitter: float = 0.0,
    seed: int = 0,
) -> Pattern:
    """A brick wall in the xz plane (depth along y, unbounded), centred on
    the epicenter: ``rows`` x ``columns`` bricks of ``size`` = (width,
    height) metres, every other row shifted by ``stagger`` widths, each
    vertical joint moved by up to ``jitter * width / 2``.  Border bricks extend
    to infinity."""
    nr = _count("rows", rows)
    nc = _count("columns", columns)
    w, h = (check_scalar("size", v, positive=True) for v in np.broadcast_to(size, (2,)))
    st = check_scalar("stagger", stagger)
    j = check_scalar("jitter", jitter, nonneg=True)
    if j >= 1:
        raise ValueError(f"jitter must be < 1 so joints never cross, got {j}")
    rng = np.random.default_rng(check_seed(seed))
    out = []
    z_edges = np.concatenate([[-BIG], (np.arange(1, nr) - nr / 2) * h, [BIG]])
    for r in range(nr):
        shift = (st * w) * (r % 2)
        xs = (np.arange(1, nc) - nc / 2) * w + shift + rng.uniform(-0.5, 0.5, nc - 1) * j * w
        x_edges = np.concatenate([[-BIG], xs, [BIG]])
        for c in range(nc):
            out.append([x_edges[c], -BIG, z_edges[r], x_edges[c + 1], BIG, z_edges[r + 1]])
    return BoxCells((), tuple(np.array(out).reshape(-1)))


def radial(
    rings: int = 4,
    sectors: int | list[int] = 8,
    radius: float = 1.0,
    center_radius: float = 0.1,
    jitter: float = 0.3,
    growth: float = 1.6,
    seed: int = 0,
) -> Pattern:
    """Radial glass shatter about the z axis through the epicenter: a centre
    disc of ``center_radius``, then ``rings`` rings out to ``radius`` whose
    widths grow by ``growth`` outward (small shards at the impact), each split
    into ``sectors`` wedges (an int, or one per ring).  ``jitter`` (0..1)
    moves ring radii and wedge angles; the last ring extends to infinity."""
    nr = _count("rings", rings, 1, 1000)
    per = [sectors] * nr if isinstance(sectors, (int, np.integer)) else list(sectors)
    if len(per) != nr:
        raise ValueError(f"sectors must be an int or one count per ring ({nr}), got {len(per)}")
    per = [_count("sectors", s, 1, 10_000) for s in per]
    rad = check_scalar("radius", radius, positive=True)
    c0 = check_scalar("center_radius", center_radius, positive=True)
    if c0 >= rad:
        raise ValueError(f"center_radius {c0} must be below radius {rad}")
    j = check_scalar("jitter", jitter, nonneg=True)
    if j >= 1:
        raise ValueError(f"jitter must be < 1, got {j}")
    g = check_scalar("growth", growth, positive=True)
    rng = np.random.default_rng(check_seed(seed))
    # ring widths grow by g; computed relative to the widest ring so nothing overflows
    k = np.arange(nr)
    widths = np.exp((k - (nr - 1 if g >= 1 else 0)) * np.log(g))
    widths = widths / widths.sum() * (rad - c0)
    if not np.all(np.isfinite(widths)) or np.any(widths <= 1e-12 * rad):
        raise ValueError(f"growth {g} over {nr} rings makes rings thinner than 1e-12 of the radius")
    edges = c0 + np.concatenate([[0.0], np.cumsum(widths)])
    edges[1:-1] += rng.uniform(-0.5, 0.5, nr - 1) * j * np.minimum(widths[:-1], widths[1:])
    edges[-1] = BIG
    rows = [[0.0, c0, 0.0, TWO_PI]]
    for r in range(nr):
        k = per[r]
        base = rng.uniform(0, TWO_PI)
        cuts = base + (np.arange(k) + rng.uniform(-0.5, 0.5, k) * j) * TWO_PI / k
        cuts = np.sort(np.mod(cuts, TWO_PI))
        spans = np.diff(np.concatenate([cuts, [cuts[0] + TWO_PI]]))
        for a0, span in zip(cuts, spans, strict=True):
            rows.append([edges[r], edges[r + 1], a0, TWO_PI if k == 1 else span])
    return Sectors((), tuple(np.array(rows).reshape(-1)))
