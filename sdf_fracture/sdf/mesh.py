"""Signed distance to a user's triangle mesh, as a node like any other.

:func:`from_mesh` samples the signed distance to the triangles (libigl's
``signed_distance``: exact unsigned distance, sign from the fast generalized
winding number, so holes and non-manifold input still get a sign) on a
sparse narrow-band grid and stores it in the node's table:

* space near the mesh is cut into bricks of ``BRICK`` cells; a brick whose
  centre lies within ``band + half its diagonal`` of the triangles is kept
  with its ``(BRICK + 1)^3`` corner samples (shared faces repeated), the
  samples clamped to ``[-band, band]``;
* every other brick is entirely farther than ``band`` from the triangles and
  stores only its sign: its value is ``-band`` (inside) or ``+band``;
* outside the grid's box the value is ``band`` plus the distance to the box.

The value is trilinear inside kept bricks.  The three pieces meet
continuously (a kept brick's samples on a face it shares with a far brick are
all farther than ``band``, so they are clamped to the far brick's value; the
grid's border lies farther than ``band`` from the mesh), and
:attr:`MeshGrid.lipschitz` is computed from the stored samples: per cell, a
trilinear function's partial derivative along an axis is a convex
combination of its four edge differences along that axis, so ``sqrt(sum of
the squared largest edge slopes)`` bounds its gradient there.  The value is
within a fraction of a cell of the true distance within ``band`` of the
surface and a bound (never larger in magnitude) farther away.

Conventions: SDF < 0 inside, metres (the mesh's own units), the mesh's frame.
"""

import hashlib
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._taichi import ti
from .._ti_math import norm3
from .node import SDF, ArgumentTypeError, check_scalar
from .program import F32_INT, VEC, instruction

BRICK = 8
"""Cells per brick edge; a kept brick stores ``(BRICK + 1)^3`` samples."""

BAND_CELLS = 4.0
"""Default half-width of the narrow band, in cells: samples are exact (up
to float32) within it and clamped beyond."""

MAX_RESOLUTION = 1024
"""Largest ``resolution`` (cells along the mesh's longest side) accepted."""

_HEADER = 10  # lo(3), h, cells(3), brick, band, bricks (the map's length)
_I32_MAX = (1 << 31) - 1  # kernels index the table with int32


class MeshGrid:
    """The sampled signed distance of one mesh: a sparse brick grid.

    Attributes
    ----------
    lo:
        Lowest corner of the grid box (m).
    h:
        Cell size (m).
    cells:
        Cells per axis (multiples of :data:`BRICK`).
    band:
        Clamp of the stored values (m): exact within it.
    brick_map:
        Per brick (C order over the brick grid): the index of its samples in
        ``samples``, or -1 (all outside, value ``+band``) or -2 (all inside).
    samples:
        ``(kept, BRICK+1, BRICK+1, BRICK+1)`` float32 values (m).
    lipschitz, bounds, growth:
        The node's metadata (see :class:`sdf_fracture.sdf.node.Node`).
    source:
        The ``trimesh.Trimesh`` it was built from (its UVs, colours and
        materials travel with the fragments), or None.
    """

    def __init__(
        self,
        lo: np.ndarray,
        h: float,
        cells: np.ndarray,
        band: float,
        brick_map: np.ndarray,
        samples: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray],
        source: Any = None,
    ) -> None:
        self.lo = np.asarray(lo, np.float64)
        self.h = float(h)
        self.cells = np.asarray(cells, np.int64)
        self.band = float(band)
        self.brick_map = np.asarray(brick_map, np.int64)
        self.samples = np.asarray(samples, np.float32)
        self.bounds = (np.asarray(bounds[0], np.float64), np.asarray(bounds[1], np.float64))
        self.source = source
        self.lipschitz = max(1.0, _trilinear_lipschitz(self.samples, self.h))
        hi = self.lo + self.cells * self.h
        reach = float(np.linalg.norm(np.maximum(self.bounds[0] - self.lo, hi - self.bounds[1])))
        self.growth = min(1.0, self.band / reach) if reach > 0 else 1.0
        digest = hashlib.sha1()
        for arr in (self.lo, np.array([self.h, self.band]), self.cells, self.brick_map, self.samples):
            digest.update(np.ascontiguousarray(arr).tobytes())
        self.digest = digest.hexdigest()

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MeshGrid) and other.digest == self.digest

    def __repr__(self) -> str:
        return (
            f"<MeshGrid cells={self.cells.tolist()} h={self.h:.4g} kept bricks={len(self.samples)}"
            f"/{self.brick_map.size} L={self.lipschitz:.3g}>"
        )

    @property
    def nbytes(self) -> int:
        """Bytes of the table the kernels read (float64 in the program)."""
        return 8 * (_HEADER + self.brick_map.size + self.samples.size)

    def header(self) -> np.ndarray:
        """The table's first numbers: lo (3), h, cells (3), brick, band, bricks."""
        return np.asarray([*self.lo, self.h, *self.cells, BRICK, self.band, self.brick_map.size], np.float64)

    def table(self) -> np.ndarray:
        """The instruction's table: header, brick map, samples."""
        return np.concatenate([self.header(), self.brick_map.astype(np.float64), self.samples.reshape(-1)])


def _edge_slopes(s: np.ndarray) -> list[np.ndarray]:
    """Per cell of ``(K, n, n, n)`` samples and per axis, the four edge
    differences along that axis: arrays ``(K, n-1, n-1, n-1, 2, 2)`` indexed
    last by the edge's offsets along the other two axes (in axis order)."""
    c = s.shape[1] - 1
    dx = s[:, 1:] - s[:, :-1]  # (K, c, n, n)
    dy = s[:, :, 1:] - s[:, :, :-1]  # (K, n, c, n)
    dz = s[:, :, :, 1:] - s[:, :, :, :-1]  # (K, n, n, c)

    def four(d: np.ndarray, axes: tuple[int, int]) -> np.ndarray:
        rows = []
        for a in (0, 1):
            cols = []
            for b in (0, 1):
                sl = [slice(None), slice(0, c), slice(0, c), slice(0, c)]
                sl[axes[0]] = slice(a, a + c)
                sl[axes[1]] = slice(b, b + c)
                cols.append(d[tuple(sl)])
            rows.append(np.stack(cols, axis=-1))
        return np.stack(rows, axis=-2)

    return [four(dx, (2, 3)), four(dy, (1, 3)), four(dz, (1, 2))]


LIPSCHITZ_SPLIT = 4
"""Cells whose first gradient bound exceeds 1 are split into this many
parts per axis for a tighter one (still a bound: see
:func:`_trilinear_lipschitz`)."""


def _trilinear_lipschitz(samples: np.ndarray, h: float) -> float:
    """A bound on the gradient norm of the trilinear interpolant over every
    cell (m/m).

    Along axis x, the partial derivative is the bilinear interpolation (in
    y, z) of the cell's four x-edge slopes, so over any sub-box its largest
    magnitude is at the sub-box's corners; ``sqrt`` of the sum over the axes
    of those maxima squared bounds the gradient norm there.  Each cell is
    bounded whole first; cells above 1 are split into
    :data:`LIPSCHITZ_SPLIT` ^3 sub-boxes, which tightens the bound towards
    the true maximum."""
    if samples.size == 0:
        return 0.0
    worst = 0.0
    k = LIPSCHITZ_SPLIT
    grid = np.linspace(0.0, 1.0, k + 1)
    for start in range(0, len(samples), 128):  # bounded temporaries
        slopes = _edge_slopes(samples[start : start + 128].astype(np.float64))
        flat = [e.reshape(-1, 2, 2) for e in slopes]  # per cell: the four edges of each axis
        coarse = np.sqrt(sum(np.abs(e).max(axis=(1, 2)) ** 2 for e in flat))
        hot = coarse > 1.0 * h
        worst = max(worst, float(coarse[~hot].max(initial=0.0)))
        if not np.any(hot):
            continue
        maxima = []
        for e in flat:
            e = e[hot]
            # the bilinear slope at the (k+1)^2 sub-grid points of the other two axes
            u = grid[None, :, None]
            w = grid[None, None, :]
            g = (
                e[:, 0, 0, None, None] * (1 - u) * (1 - w)
                + e[:, 1, 0, None, None] * u * (1 - w)
                + e[:, 0, 1, None, None] * (1 - u) * w
                + e[:, 1, 1, None, None] * u * w
            )
            g = np.abs(g)
            m = np.maximum(np.maximum(g[:, :-1, :-1], g[:, 1:, :-1]), np.maximum(g[:, :-1, 1:], g[:, 1:, 1:]))
            maxima.append(m)  # (hot, k, k): the largest slope on each sub-rectangle
        mx, my, mz = maxima  # x: over (y, z); y: over (x, z); z: over (x, y)
        total = mx[:, None, :, :] ** 2 + my[:, :, None, :] ** 2 + mz[:, :, :, None] ** 2
        worst = max(worst, float(np.sqrt(total.max())))
    return worst / h


# ---------------------------------------------------------------------------
# the instruction: numpy reference and Taichi, side by side
# ---------------------------------------------------------------------------
def _np_mesh_grid(p, prm, off):
    base = int(off)
    lo = prm[base : base + 3]
    h = prm[base + 3]
    cells = prm[base + 4 : base + 7]
    brick = int(prm[base + 7])
    band = prm[base + 8]
    n_map = int(prm[base + 9])
    map0 = base + _HEADER
    data0 = map0 + n_map
    x = (p - lo) / h
    ext = np.linalg.norm(np.maximum(np.maximum(-x, x - cells), 0.0), axis=1) * h
    out = band + ext
    inside = ext <= 0
    xi = x[inside]
    nb = (cells // brick).astype(np.int64)
    bi = np.clip(np.floor(xi / brick).astype(np.int64), 0, nb - 1)
    m = prm[map0 + (bi[:, 0] * nb[1] + bi[:, 1]) * nb[2] + bi[:, 2]]
    val = np.where(m < -1.5, -band, band)
    kept = m >= 0
    if np.any(kept):
        u = xi[kept] - bi[kept] * brick
        c = np.clip(np.floor(u).astype(np.int64), 0, brick - 1)
        t = u - c
        s = brick + 1
        start = data0 + m[kept].astype(np.int64) * s**3
        acc = np.zeros(len(u))
        for dx in (0, 1):
            wx = t[:, 0] if dx else 1.0 - t[:, 0]
            for dy in (0, 1):
                wy = t[:, 1] if dy else 1.0 - t[:, 1]
                for dz in (0, 1):
                    wz = t[:, 2] if dz else 1.0 - t[:, 2]
                    idx = start + ((c[:, 0] + dx) * s + c[:, 1] + dy) * s + c[:, 2] + dz
                    acc += wx * wy * wz * prm[idx]
        val[kept] = acc
    out[inside] = val
    return out


@ti.func
def ti_mesh_grid(p, prm: ti.template(), off):
    base = ti.cast(off, ti.i32)
    lo = ti.Vector([prm[base], prm[base + 1], prm[base + 2]])
    h = prm[base + 3]
    cells = ti.Vector([prm[base + 4], prm[base + 5], prm[base + 6]])
    brick = ti.cast(prm[base + 7], ti.i32)
    band = prm[base + 8]
    map0 = base + 10
    data0 = map0 + ti.cast(prm[base + 9], ti.i32)
    x = (p - lo) / h
    ext = norm3(ti.max(ti.max(-x, x - cells), 0.0)) * h
    out = band + ext
    if ext <= 0:
        nb = ti.cast(cells, ti.i32) // brick
        bi = ti.min(ti.max(ti.cast(ti.floor(x / brick), ti.i32), 0), nb - 1)
        m = prm[map0 + (bi[0] * nb[1] + bi[1]) * nb[2] + bi[2]]
        out = band
        if m < -1.5:
            out = -band
        elif m >= 0:
            u = x - bi * brick
            c = ti.min(ti.max(ti.cast(ti.floor(u), ti.i32), 0), brick - 1)
            t = u - c
            s = brick + 1
            start = data0 + ti.cast(m, ti.i32) * s * s * s
            i0 = start + (c[0] * s + c[1]) * s + c[2]
            c00 = prm[i0] * (1 - t[2]) + prm[i0 + 1] * t[2]
            c01 = prm[i0 + s] * (1 - t[2]) + prm[i0 + s + 1] * t[2]
            c10 = prm[i0 + s * s] * (1 - t[2]) + prm[i0 + s * s + 1] * t[2]
            c11 = prm[i0 + s * s + s] * (1 - t[2]) + prm[i0 + s * s + s + 1] * t[2]
            c0 = c00 * (1 - t[1]) + c01 * t[1]
            c1 = c10 * (1 - t[1]) + c11 * t[1]
            out = c0 * (1 - t[0]) + c1 * t[0]
    return out


instruction(
    "mesh_grid", args=[VEC], params=[1], table=True, numpy=_np_mesh_grid, taichi=ti_mesh_grid, glsl=""
)  # no GLSL form: the table is far larger than GLSL arrays (backends/glsl.py NO_GLSL)


class MeshSDF(SDF):
    """The sampled signed distance of a triangle mesh (static: its
    :class:`MeshGrid`).  Not exact: a trilinear grid near the surface, a
    bound farther away."""

    __slots__ = ()

    @property
    def grid(self) -> MeshGrid:
        return self.static[0]

    def exit(self, b, p, values):
        return b.emit("mesh_grid", [p], (), table=self.grid.table())

    def _metadata(self):
        g = self.grid
        return False, g.lipschitz, g.bounds, g.growth


# ---------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------
def load_mesh(mesh_or_path: Any):
    """A ``trimesh.Trimesh`` from a path (any format trimesh reads: OBJ,
    GLB/glTF, STL, PLY, OFF, ...; COLLADA needs ``pycollada``; a scene is
    merged into one mesh with its visuals, several textures into one atlas)
    or a mesh.  ValueError naming what is wrong with the file or the mesh;
    :class:`ArgumentTypeError` (a ValueError too) for something that is
    neither a mesh nor a path."""
    import trimesh

    mesh = mesh_or_path
    if isinstance(mesh_or_path, (str, os.PathLike)):
        path = Path(mesh_or_path)
        if not path.is_file():
            raise ValueError(f"mesh file {str(path)!r} does not exist")
        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for bad files
            raise ValueError(f"cannot read mesh file {str(path)!r}: {type(exc).__name__}: {exc}") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError(f"mesh file {str(path)!r} holds no triangles (is it a mesh file?)")
    elif isinstance(mesh_or_path, trimesh.Scene):
        mesh = mesh_or_path.to_mesh() if hasattr(mesh_or_path, "to_mesh") else mesh_or_path.dump(concatenate=True)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ArgumentTypeError(f"from_mesh: expected a trimesh.Trimesh or a path, got {type(mesh_or_path).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError("the mesh is empty: it has no triangles")
    vertices = np.asarray(mesh.vertices, np.float64)
    if not np.all(np.isfinite(vertices)):
        raise ValueError("the mesh has NaN or infinite vertex coordinates")
    faces = np.asarray(mesh.faces)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError("the mesh's faces index vertices it does not have")
    extent = vertices.max(axis=0) - vertices.min(axis=0)
    if np.any(extent <= 0):
        raise ValueError(f"the mesh is flat (extent {extent.tolist()} m): it encloses no volume")
    return mesh


def _igl():
    try:
        import igl
    except ImportError:  # pragma: no cover - libigl is a core dependency
        raise ImportError("from_mesh needs libigl: pip install libigl") from None
    return igl


def _signed_distance(points: np.ndarray, v: np.ndarray, f: np.ndarray, band: float | None = None) -> np.ndarray:
    """libigl signed distance (negative inside, sign from the fast winding
    number) at ``points``; with ``band``, values beyond it are only signed
    (``±band``), which is much faster."""
    igl = _igl()
    sign = igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER
    pts = np.ascontiguousarray(points, np.float64)
    if band is None:
        return igl.signed_distance(pts, v, f, sign_type=sign)[0]
    d = igl.signed_distance(pts, v, f, sign_type=sign, lower_bound=-band, upper_bound=band)[0]
    far = ~np.isfinite(d)  # libigl leaves points beyond the bounds unset
    if np.any(far):
        w = igl.fast_winding_number(v, f, pts[far])
        d[far] = np.where(w > 0.5, -band, band)
    return np.clip(d, -band, band)


def build_grid(mesh: Any, resolution: int = 64, band_cells: float = BAND_CELLS) -> MeshGrid:
    """Sample ``mesh``'s signed distance on a sparse brick grid of
    ``resolution`` cells along its longest side (see the module text)."""
    from .._memory import check_budget

    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be an integer, got {resolution!r}")
    if not 8 <= int(resolution) <= MAX_RESOLUTION:
        raise ValueError(f"resolution must be between 8 and {MAX_RESOLUTION} cells, got {resolution}")
    band_cells = check_scalar("band", band_cells, positive=True)
    if band_cells < 1.5:
        raise ValueError(f"band must be at least 1.5 cells, got {band_cells}")
    v = np.ascontiguousarray(mesh.vertices, np.float64)
    f = np.ascontiguousarray(mesh.faces, np.int64)
    vlo, vhi = v.min(axis=0), v.max(axis=0)
    h = float((vhi - vlo).max()) / int(resolution)
    band = band_cells * h
    pad = band + 2.0 * h
    want = (vhi - vlo + 2.0 * pad) / h
    cells = (np.ceil(want / BRICK).astype(np.int64)) * BRICK
    lo = (vlo + vhi) / 2.0 - cells * h / 2.0
    nb = cells // BRICK
    # bricks: centre distance decides which are kept
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in nb], indexing="ij"), axis=-1).reshape(-1, 3)
    centres = lo + (idx + 0.5) * BRICK * h
    d_centre = _signed_distance(centres, v, f)
    half_diag = math.sqrt(3.0) / 2.0 * BRICK * h
    keep = np.abs(d_centre) < band + half_diag
    n_keep = int(keep.sum())
    side = BRICK + 1
    check_budget(
        # the samples in float32 and float64 (the program's table), the points
        n_keep * side**3 * (4 + 8 + 8 + 24 + 8),
        f"a mesh SDF at resolution {resolution}",
        "lower resolution= (the need grows with its square)",
    )
    if n_keep * side**3 + nb.prod() + _HEADER >= _I32_MAX or nb.prod() >= F32_INT:
        raise ValueError(
            f"a mesh SDF at resolution {resolution} needs {n_keep * side**3:,} samples in "
            f"{int(nb.prod()):,} bricks, more than float32 kernels index; lower resolution="
        )
    brick_map = np.where(d_centre < 0, -2, -1).astype(np.int64)
    brick_map[keep] = np.arange(n_keep)
    # the kept bricks' lattice points, each computed once
    local = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    lattice = (idx[keep][:, None, :] * BRICK + local[None, :, :]).reshape(-1, 3)
    dims = cells + 1
    flat = (lattice[:, 0] * dims[1] + lattice[:, 1]) * dims[2] + lattice[:, 2]
    unique, inverse = np.unique(flat, return_inverse=True)
    ijk = np.stack(np.unravel_index(unique, tuple(dims)), axis=1)
    values = _signed_distance(lo + ijk * h, v, f, band=band)
    samples = values[inverse].astype(np.float32).reshape(n_keep, side, side, side)
    if not (np.any(samples < 0) or np.any(brick_map == -2)):
        raise ValueError(
            "the mesh encloses no volume at this resolution (no point of the grid is inside it); "
            "is it a surface without thickness, or does it need a higher resolution="
        )
    e = 2.0 * math.sqrt(3.0) * h  # see from_mesh: the region f < 0 and the growth argument
    return MeshGrid(lo, h, cells, band, brick_map, samples, (vlo - e, vhi + e), source=mesh)


UP_AXES = ("z", "y", "x")
"""Values of ``from_mesh(up=...)``: the mesh's axis that points up."""


def from_mesh(mesh_or_path: Any, resolution: int = 64, *, band: float = BAND_CELLS, up: str = "z") -> SDF:
    """The signed distance of a triangle mesh (a ``trimesh.Trimesh``, a
    scene, or a path to any file trimesh reads), as an SDF node: CSG,
    patterns, sampling, meshing and rendering take it like any shape.

    Parameters
    ----------
    resolution:
        Cells along the mesh's longest side (8 to :data:`MAX_RESOLUTION`);
        the grid's cell is ``h = longest side / resolution`` metres (the
        mesh's units).  Features thinner than a cell may be lost.
    band:
        Half-width of the exactly sampled band, in cells (>= 1.5; default
        :data:`BAND_CELLS`).  Beyond it the value is a bound: sphere tracing
        steps by at least ``band`` cells there.
    up:
        The mesh's axis that points up: ``"z"`` (the default, as here),
        ``"y"`` (glTF and most OBJ exports: the node is rotated by +90
        degrees about x, so the mesh's +y becomes +z) or ``"x"``.  Other
        than ``"z"`` the result is that rotation of the :class:`MeshSDF`.

    The sign comes from the generalized winding number (inside where it
    exceeds 1/2), so meshes with holes or non-manifold edges still get an
    inside: an open mesh is closed by the winding number's smooth cap over
    each hole.  Across such a cap (away from any triangle) the value jumps
    from ``+d`` to ``-d`` (d the distance to the nearest triangle), which
    :attr:`~sdf_fracture.SDF.lipschitz`, computed from the stored samples,
    reports honestly (it grows for open meshes).  The region ``f < 0`` lies
    in the mesh's bounding box expanded by ``2 sqrt(3) h``, which is the
    node's :attr:`~sdf_fracture.SDF.bounds`.

    Raises ValueError for a missing or unreadable file, an empty or flat
    mesh, NaN vertices, a mesh enclosing no volume, and a resolution whose
    grid would not fit in memory (:class:`sdf_fracture.MemoryBudgetError`).
    """
    if up not in UP_AXES:
        raise ValueError(f"up must be one of {UP_AXES}, got {up!r}")
    mesh = load_mesh(mesh_or_path)
    grid = build_grid(mesh, resolution, band)
    node = MeshSDF((), (), (grid,))
    if up == "y":
        return node.rotate(math.pi / 2, "x")
    if up == "x":
        return node.rotate(-math.pi / 2, "y")
    return node


MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".stl", ".ply", ".off", ".dae", ".3mf")
"""File suffixes :func:`as_shape` reads as meshes (any format trimesh reads
works through :func:`from_mesh`)."""


def as_shape(obj: Any, resolution: int = 64, what: str = "expected", up: str = "z") -> SDF:
    """``obj`` if it is an SDF; a mesh (``trimesh.Trimesh`` or scene) or a
    mesh file's path through :func:`from_mesh` at ``resolution`` (with
    ``up``); otherwise :class:`ArgumentTypeError` (``what`` names the
    caller)."""
    if isinstance(obj, SDF):
        return obj
    if isinstance(obj, (str, os.PathLike)) and Path(obj).suffix.lower() in MESH_SUFFIXES:
        return from_mesh(obj, resolution, up=up)
    if type(obj).__module__.startswith("trimesh"):
        return from_mesh(obj, resolution, up=up)
    raise ArgumentTypeError(
        f"{what}: expected an SDF shape, a trimesh mesh or a mesh file ({', '.join(MESH_SUFFIXES)}), "
        f"got {type(obj).__name__}"
    )


def mesh_nodes(shape: SDF) -> list[tuple[MeshSDF, int, int]]:
    """The mesh nodes ``shape`` evaluates: (node, point variable, value
    variable) of each ``mesh_grid`` instruction of its program (matched by
    the table's header), so that
    :func:`sdf_fracture.meshing.appearance.in_mesh_frame` can map world
    points into the mesh's frame."""
    nodes: dict[tuple, MeshSDF] = {}
    stack, seen = [shape], set()
    while stack:
        n = stack.pop()
        if id(n) in seen:
            continue
        seen.add(id(n))
        if isinstance(n, MeshSDF):
            nodes[tuple(n.grid.header().tolist())] = n
        stack.extend(n.children)
    if not nodes:
        return []
    program = shape.program()
    prm = program.param_array(np.float64)
    out = []
    for op in program.ops:
        if op.name == "mesh_grid":
            off = int(prm[op.p0])
            node = nodes.get(tuple(prm[off : off + _HEADER].tolist()))
            if node is not None:
                out.append((node, op.args[0], op.out))
    return out
