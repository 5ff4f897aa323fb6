"""Patterns: partitions of space into cells, and their composition.

A pattern maps every point to exactly one cell id and to the distance from
the point to the wall of its own cell.  Fragment i of an object is
``object & pattern.cell(i)``.  Patterns are graph nodes like shapes: they
lower into the same programs, so one definition runs in numpy float64, in
Taichi kernels and in GLSL, and every number (seed positions, counts,
placements) is a parameter, never structure.

The pattern frame: the epicenter is the origin, z is the impact normal.
:meth:`Pattern.placed` maps the epicenter to an impact point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..sdf.csg import intersection
from ..sdf.node import (
    SDF,
    ArgumentTypeError,
    Field,
    Node,
    Vec3,
    check_points,
    check_scalar,
    check_seed,
    check_vec3,
    unit_vector,
)
from ..sdf.noise import Noise
from ..sdf.transforms import rotation_matrix
from .cells import NO_WALL
from .seeds import seeds_meeting_box


class Pattern(Node):
    """Base class of patterns (a graph node whose value is a cell)."""

    __slots__ = ()
    kind: str = "pattern"

    # --- properties every pattern defines --------------------------------
    @property
    def n_cells(self) -> int:
        """Number of cells; ids run from 0 to ``n_cells - 1``."""
        raise TypeError(f"{type(self).__name__} must define n_cells")

    @property
    def exact(self) -> bool:
        """True when :meth:`boundary_distance` is the exact distance to the wall."""
        return True

    @property
    def lipschitz(self) -> float:
        """Lipschitz constant of the cell SDFs (1 for exact patterns)."""
        return 1.0

    def cell(self, i: int) -> SDF:
        """SDF node of cell ``i``: exact inside, a valid bound outside."""
        raise TypeError(f"{type(self).__name__} must define cell()")

    # --- evaluation ---------------------------------------------------------
    def _check_cell(self, i: Any) -> int:
        if not isinstance(i, (int, np.integer)) or isinstance(i, bool) or not 0 <= int(i) < self.n_cells:
            raise ValueError(f"cell index must be an integer in [0, {self.n_cells}), got {i!r}")
        return int(i)

    def evaluate(self, points: Any, backend: str = "numpy", dtype: str = "f32") -> tuple[np.ndarray, np.ndarray]:
        """(cell ids (N,) int64, wall distances (N,) float64) at ``points`` (N, 3)."""
        pts = check_points(points)
        if backend == "numpy":
            from ..backends.numpy_backend import evaluate_numpy

            out = evaluate_numpy(self, pts)
        elif backend == "taichi":
            from ..backends.taichi_backend import evaluate_taichi

            out = evaluate_taichi(self, pts, dtype=dtype)
        else:
            raise ValueError(f"unknown backend {backend!r}: expected 'numpy' or 'taichi'")
        if len(pts) == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        # ids are exact integers in every backend's floats; "no wall" is
        # NO_WALL whatever the backend's rounding of it
        wall = out[:, 1].astype(np.float64)
        wall[wall >= NO_WALL / 2] = NO_WALL
        return out[:, 0].astype(np.int64), wall

    def cell_of(self, points: Any, backend: str = "numpy", dtype: str = "f32") -> np.ndarray:
        """Cell id of each point (N,) int64."""
        return self.evaluate(points, backend, dtype)[0]

    def boundary_distance(self, points: Any, backend: str = "numpy", dtype: str = "f32") -> np.ndarray:
        """Distance (metres, >= 0) from each point to the wall of its own cell;
        exact for every kind, a bound (divided by the warp's Lipschitz
        constant) for warped patterns; ``NO_WALL`` where a cell has none."""
        return self.evaluate(points, backend, dtype)[1]

    # --- seeds and culling ---------------------------------------------------------
    def world_seeds(self) -> np.ndarray | None:
        """The seeds (n, 3, world m) whose nearest-seed regions are this
        pattern's cells (seed i owns cell i), or None for kinds whose cells
        are not that (the default)."""
        return None

    def with_seeds(self, seeds: np.ndarray) -> Pattern:
        """The same kind and placement around other world ``seeds``; only
        for kinds with :meth:`world_seeds`."""
        raise TypeError(f"{type(self).__name__} has no seeds to replace")

    def cull(self, lo: Vec3, hi: Vec3) -> tuple[Pattern, np.ndarray]:
        """The pattern reduced to the cells that can meet the box ``[lo,
        hi]`` (world m), and the original id of each kept cell.  Seed kinds
        (:meth:`world_seeds`) drop the seeds whose cells miss the box
        (:func:`seeds.seeds_meeting_box`; the partition inside the box is
        unchanged); other kinds are returned whole."""
        seeds = self.world_seeds()
        if seeds is None or self.n_cells < 2:
            return self, np.arange(self.n_cells)
        keep = seeds_meeting_box(seeds, np.asarray(lo, np.float64), np.asarray(hi, np.float64))
        if len(keep) == len(seeds):
            return self, keep
        if len(keep) == 0:
            raise ValueError("fracture: no cell of the pattern touches the object")
        return self.with_seeds(seeds[keep]), keep

    # --- composition ------------------------------------------------------------
    def placed(
        self,
        at: Vec3 = (0.0, 0.0, 0.0),
        normal: Vec3 | None = None,
        rotation: float | str | None = None,
        scale: float = 1.0,
        seed: int = 0,
    ) -> Pattern:
        """Map the epicenter (origin) to ``at``, the pattern's z axis to
        ``normal`` and scale by ``scale``.  ``rotation`` spins the pattern
        about the normal: an angle in radians, or ``"random"`` (drawn from
        ``seed``, so the same seed places it the same way)."""
        return place(self, at, normal, rotation, scale, seed)

    def warp(self, noise: Field, amplitude: float) -> Pattern:
        """Warp the cell walls by ``amplitude`` (metres) of vector noise.  The
        boundary distance becomes a bound: it is divided by the warp's
        Lipschitz constant ``1 + amplitude * sqrt(3) * noise.lipschitz``."""
        if not isinstance(noise, Noise):
            raise ArgumentTypeError(f"warp: expected a noise field (sf.noise(...)), got {type(noise).__name__}")
        a = check_scalar("amplitude", amplitude)
        return Warped((self, noise), (a, 1.0 + abs(a) * math.sqrt(3.0) * noise.lipschitz))

    def within(self, region: SDF) -> Pattern:
        """Cells of this pattern inside ``region``; everything outside is one
        more cell, id ``n_cells`` (the basis of partial fracture)."""
        if not isinstance(region, SDF):
            raise ArgumentTypeError(f"within: expected an SDF region, got {type(region).__name__}")
        return Within((self, region), (1.0 / region.lipschitz, float(self.n_cells)))

    def refine(self, cells: int | Sequence[int], subpattern: Pattern) -> Pattern:
        """Split each of ``cells`` by ``subpattern`` (evaluated in the same
        frame).  Ids stay stable: sub-cell 0 of cell c keeps id c, the others
        get new ids from ``n_cells`` up.  Refinements nest to any depth."""
        if not isinstance(subpattern, Pattern):
            raise ArgumentTypeError(f"refine: expected a pattern, got {type(subpattern).__name__}")
        cells = [cells] if isinstance(cells, (int, np.integer)) else list(cells)
        chosen = sorted({self._check_cell(c) for c in cells})
        if not chosen:
            raise ValueError("refine needs at least one cell")
        return Refined((self, subpattern), tuple(float(c) for c in chosen))

    def __repr__(self) -> str:
        return f"<{type(self).__name__} cells={self.n_cells} exact={self.exact}>"


# ---------------------------------------------------------------------------
# placement
# ---------------------------------------------------------------------------
def frame_to(normal: np.ndarray) -> np.ndarray:
    """A rotation taking +z to the unit vector ``normal``."""
    z = normal / np.linalg.norm(normal)
    c = float(z[2])
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return rotation_matrix(math.pi, "x")
    axis = np.cross([0.0, 0.0, 1.0], z)
    return rotation_matrix(math.acos(max(-1.0, min(1.0, c))), axis)


def place(
    pattern: Pattern, at: Vec3, normal: Vec3 | None, rotation: float | str | None, scale: float, seed: int
) -> Pattern:
    t = check_vec3("at", at)
    s = check_scalar("scale", scale, positive=True)
    if not np.isfinite(1.0 / s):
        raise ValueError(f"scale {s} is too small")
    seed = check_seed(seed)
    frame = np.eye(3)
    if normal is not None:
        frame = frame_to(unit_vector("normal", normal))
    if rotation is None:
        spin = 0.0
    elif isinstance(rotation, str):
        if rotation != "random":
            raise ValueError(f"rotation must be an angle, None or 'random', got {rotation!r}")
        spin = float(np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi))
    else:
        spin = check_scalar("rotation", rotation)
    r = frame @ rotation_matrix(spin, "z")
    return Placed((pattern,), (*t, *r.T.reshape(-1), s))


class Placed(Pattern):
    """Child pattern at ``R^T (p - t) / s``; params: t, rows of R^T, s."""

    __slots__ = ()
    kind = "placed"

    @property
    def n_cells(self) -> int:
        return self.children[0].n_cells

    @property
    def exact(self) -> bool:
        return self.children[0].exact

    @property
    def lipschitz(self) -> float:
        return self.children[0].lipschitz

    @property
    def matrix(self) -> np.ndarray:
        return np.array(self.params[3:12]).reshape(3, 3).T

    def enter(self, b, p):
        q = b.emit("translate", [p], self.params[:3])
        q = b.emit("linear", [q], self.params[3:12])
        s = self.params[12]
        if s != 1.0:
            q = b.emit("mul_point", [q], (1.0 / s,) * 3)
        return [(self.children[0], q)]

    def exit(self, b, p, values):
        s = self.params[12]
        return values[0] if s == 1.0 else b.emit("cell_scale", values, (s,))

    def cell(self, i):
        c = self.children[0].cell(self._check_cell(i))
        return c.scale(self.params[12]).rotate(matrix=self.matrix).translate(self.params[:3])

    def to_world(self, q: np.ndarray) -> np.ndarray:
        """Child-frame points (N, 3) in world metres: ``t + s R q``."""
        prm = np.asarray(self.params, float)
        return prm[:3] + prm[12] * np.asarray(q, float) @ prm[3:12].reshape(3, 3)

    def to_local(self, p: np.ndarray) -> np.ndarray:
        """World points (N, 3) in the child's frame: ``R^T (p - t) / s``."""
        prm = np.asarray(self.params, float)
        return ((np.asarray(p, float) - prm[:3]) @ prm[3:12].reshape(3, 3).T) / prm[12]

    def world_seeds(self) -> np.ndarray | None:
        local = self.children[0].world_seeds()
        return None if local is None else self.to_world(local)

    def with_seeds(self, seeds: np.ndarray) -> Pattern:
        return Placed((self.children[0].with_seeds(self.to_local(seeds)),), self.params)


class Warped(Pattern):
    """Children: pattern, noise; params: amplitude, warp Lipschitz constant."""

    __slots__ = ()
    kind = "warped"

    @property
    def n_cells(self) -> int:
        return self.children[0].n_cells

    @property
    def exact(self) -> bool:
        return False

    @property
    def lipschitz(self) -> float:
        return self.children[0].lipschitz * self.params[1]

    def enter(self, b, p):
        inner, noise = self.children
        v = b.emit("fbm3", [p], noise.params, noise.static)
        return [(inner, b.emit("add_point", [p, v], self.params[:1]))]

    def exit(self, b, p, values):
        return b.emit("cell_scale", values, (1.0 / self.params[1],))

    def cell(self, i):
        inner, noise = self.children
        return inner.cell(self._check_cell(i)).warp(noise, self.params[0])


class Within(Pattern):
    """Children: pattern, region; params: 1 / L(region), n_inner."""

    __slots__ = ()
    kind = "within"

    @property
    def n_cells(self) -> int:
        return self.children[0].n_cells + 1

    @property
    def exact(self) -> bool:
        return self.children[0].exact and self.children[1].exact

    @property
    def lipschitz(self) -> float:
        return max(self.children[0].lipschitz, self.children[1].lipschitz)

    def exit(self, b, p, values):
        return b.emit("cell_within", values, self.params)

    def cell(self, i):
        inner, region = self.children
        i = self._check_cell(i)
        if i == inner.n_cells:
            from ..sdf.csg import complement

            return complement(region)
        return intersection(inner.cell(i), region)


class Refined(Pattern):
    """Children: parent, sub-pattern; params: the refined parent cell ids."""

    __slots__ = ()
    kind = "refined"

    @property
    def n_cells(self) -> int:
        parent, sub = self.children
        return parent.n_cells + len(self.params) * (sub.n_cells - 1)

    @property
    def exact(self) -> bool:
        return self.children[0].exact and self.children[1].exact

    @property
    def lipschitz(self) -> float:
        return max(c.lipschitz for c in self.children)

    def exit(self, b, p, values):
        parent, sub = self.children
        k = np.full(parent.n_cells, -1.0)
        k[np.array(self.params, dtype=np.int64)] = np.arange(len(self.params))
        return b.emit("cell_refine", values, (float(parent.n_cells), float(sub.n_cells)), table=k)

    def cell(self, i):
        parent, sub = self.children
        i = self._check_cell(i)
        chosen = [int(c) for c in self.params]
        if i < parent.n_cells:
            return intersection(parent.cell(i), sub.cell(0)) if i in chosen else parent.cell(i)
        k, j = divmod(i - parent.n_cells, sub.n_cells - 1)
        return intersection(parent.cell(chosen[k]), sub.cell(j + 1))
