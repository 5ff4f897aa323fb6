"""The fracture pipeline: an object, a pattern and an impact become fragments.

Nothing is computed before it is asked for, and each result is cached:

1. ``sf.fracture(...)`` places the pattern (epicenter at the impact point,
   its z axis along the impact direction, optionally spun at random) and
   culls the cells that cannot touch the object: for Voronoi patterns every
   seed whose distance to the object's bounding box exceeds the box's
   covering radius (the farthest any point of the box is from its nearest
   seed), or whose half-space against one of the seeds nearest the box misses
   the box, is dropped; this leaves the partition inside the box unchanged.
   Only a few numpy operations; no field evaluation.
2. ``.cells``: per-cell mass properties by sphere tracing
   (:func:`sf.fragment_mass_properties`); cells the rays find empty are
   culled too.  Enough for rendering (each cell's SDF is ``object ∩ cell``).
3. ``.islands``: each cell's connected pieces, decided from the SDF and
   the first ray level's chords (``sampling/islands.py``), whatever the
   meshing resolution; pieces under ``MIN_ISLAND`` of the object join their
   nearest piece (``island_report``).
4. ``.fragments``: the cells' meshes from one shared lattice
   (:func:`sf.mesh_fragments`), their mesh islands grouped by those pieces
   (a neck the lattice cut stays whole; a crumb it missed is meshed apart);
   one :class:`Fragment` per piece, with its mass properties, mesh and SDF.  The exact corners
   where several cells crowd into one meshing cell (``refine``) are left
   out by default: they move the volume by ~1e-5 and cost 4.5x to 14x the meshing.
5. ``.bonds``: neighbouring fragments and their contact areas (m^2), from
   the shared seams.

The real-time path, ``fracture(..., meshes=False)``, skips the meshes and
bonds: a fixed ray budget gives the islands, each piece's mass properties
(from its own chords) and, from the points where the rays enter and leave
it, its convex hull (mesh and collision shape), in 0.10-0.12 s for 64
impact cells on one thread;
:meth:`Fracture.meshed` gives the full fracture when export needs it.
A cell too thin for the shared lattice is meshed on a finer lattice of its
own (``remeshed``), so no cell with volume is lost.

Partial fracture: with ``partial_radius``, only fragments whose centre of
mass lies within that distance of the impact point detach; the others stay
glued (``Fragment.detached`` False) and ``glued_clusters()`` gives the
connected groups of glued fragments.  ``refracture`` breaks one fragment
again with a new pattern and impact (``depth`` counts the generations).
"""

from __future__ import annotations

import logging
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from typing import Any

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..meshing.appearance import SourceLook, in_mesh_frame, interior_material
from ..meshing.fragments import EXTERIOR, INTERIOR, FragmentMesh, mesh_fragments
from ..patterns.base import Pattern
from ..patterns.polytopes import box_halfspaces
from ..patterns.voronoi import cull_cells
from ..sampling.islands import Islands, find_islands
from ..sampling.mass import (
    FragmentMassProperties,
    MassProperties,
    cell_polytopes,
    equivalent_box,
    fragment_mass_properties,
    segment_mass_properties,
)
from ..sdf.mesh import MAX_RESOLUTION as MAX_MESH_RESOLUTION
from ..sdf.mesh import as_shape, mesh_nodes
from ..sdf.node import SDF, ArgumentTypeError, check_scalar, check_seed
from .collision import (
    CONCAVE_TOLERANCE,
    MARGIN,
    BodyShape,
    body_shape,
    clip_parts,
    collision_parts,
    extreme_points,
    hulls_and_insets,
)
from .impact import Impact

log = logging.getLogger("sdf_fracture.fracture")

DEFAULT_RESOLUTION = 96
"""Meshing cells along the object's longest side, unless asked otherwise."""
DEFAULT_DENSITY = 1000.0
"""Density (kg/m^3) unless asked otherwise (water's)."""
DEFAULT_RTOL = 1e-3
"""Relative accuracy of the volumes unless asked otherwise (ample for rigid bodies)."""
REALTIME_RUNS = 4
"""Independent ray grids of a ``meshes=False`` fracture."""
REALTIME_RAYS = 2048
"""Rays per grid of a ``meshes=False`` fracture (every one keeps its boundary points)."""
THIN_CELL_RESOLUTION = 32
"""Lattice cells along the box of a cell too thin for the shared lattice."""
ISLAND_RAYS = 4096
"""Rays per run of the first ray level that the islands reuse (a meshed fracture)."""
ISLAND_MAX_LIPSCHITZ = 2.0
"""Above this Lipschitz bound of the object (noise displacement, say) the
boxes certify too little for the islands, and each cell's pieces are its
mesh's connected components (``meshes=False``: one fragment a cell)."""
LOCAL_MESH_PAD = 0.25
"""A piece meshed on its own gets this fraction of its samples' extent around them."""
BOX_FLOOR = 1e-9
"""Least side of a fragment's equivalent box, as a fraction of the object's longest side."""
THIN_BOX_FLOOR = 1e-6
"""Least side of a too-thin cell's stand-in box, as a fraction of a lattice cell."""
MIN_ISLAND = 1e-5
"""Pieces of one cell smaller than this fraction of the object's volume (by
the rays) stay with the nearest larger piece of their cell."""


@dataclass
class Fragment:
    """One connected piece: island ``island`` of ``object ∩ cell``.

    ``mass_properties``: volume (m^3), mass (kg), centre of mass (m) and
    inertia about it (kg m^2), from sphere tracing (split between the
    pieces of a cell as the rays' chords split it).  ``mesh``: closed,
    outward triangle mesh in world coordinates with per-face materials.
    ``sdf``: the cell's SDF ``object ∩ cell`` (an island shares it with the
    other islands of its cell).  ``detached``: False for fragments glued to
    the unbroken rest in a partial fracture.  ``uv``: per-corner texture
    coordinates: on outer faces cut from a textured mesh the source's UVs,
    elsewhere planar (metres).
    """

    index: int
    cell: int
    island: int
    mass_properties: MassProperties
    mesh: trimesh.Trimesh
    material: np.ndarray
    neighbor: np.ndarray
    uv: np.ndarray
    detached: bool = True
    depth: int = 0
    source: tuple[SDF, Pattern, int] | None = field(default=None, repr=False)
    """(object, pattern, kept cell index) that :attr:`sdf` is built from."""
    colors: np.ndarray | None = field(default=None, repr=False)
    """Per-corner RGBA (F, 3, 4) uint8 carried over from a source mesh's
    vertex colours (outer faces; cut faces 0), or None."""
    on_source: np.ndarray | None = field(default=None, repr=False)
    """Per face, True where an outer face lies on a source mesh and carries
    its look (None: the object has no source mesh with one).  Outer faces
    off it (the surface of other shapes in the CSG) keep planar UVs and
    export with the plain exterior material."""

    @cached_property
    def sdf(self) -> SDF:
        """``object ∩ cell`` (built on first use: 1-3 ms of Python a cell, which
        the real-time path and its pickling should not pay for nothing)."""
        if self.source is None:
            raise ValueError("this fragment has no SDF source")
        shape, pattern, c = self.source
        return shape & pattern.cell(int(c))

    @property
    def volume(self) -> float:
        return self.mass_properties.volume

    @property
    def mass(self) -> float:
        return self.mass_properties.mass

    @property
    def center_of_mass(self) -> np.ndarray:
        return self.mass_properties.center_of_mass

    def __repr__(self) -> str:
        return (
            f"Fragment(index={self.index}, cell={self.cell}, island={self.island}, volume={self.volume:.4g} m^3, "
            f"mass={self.mass:.4g} kg, detached={self.detached})"
        )


@dataclass
class Bond:
    """Glue between fragments ``a`` and ``b`` (indices) over ``area`` m^2 of
    shared cut face.

    The face's geometry, for stress (``destruction/stress.py``): ``center``
    (3,) its area centroid (world m, rest pose), ``normal`` (3,) its mean
    unit normal pointing from ``a`` into ``b``, ``second_moment`` (3, 3) the
    area tensor ``integral((x - center)(x - center)^T dA)`` (m^4) and
    ``corners`` (k, 3) its vertices (world m) where stress peaks."""

    a: int
    b: int
    area: float
    center: np.ndarray | None = field(default=None, repr=False)
    normal: np.ndarray | None = field(default=None, repr=False)
    second_moment: np.ndarray | None = field(default=None, repr=False)
    corners: np.ndarray | None = field(default=None, repr=False)


MAX_BOND_CORNERS = 64
"""Vertices kept per bond face (its convex hull's, at most this many) for the peak stress."""


def _unique_rows(points: np.ndarray) -> np.ndarray:
    """``np.unique(points, axis=0)`` (the distinct rows, in lexicographic
    order) by one lexsort: some 5x sooner on a seam's thousands of corners."""
    if len(points) == 0:
        return points.reshape(0, 3)
    s = points[np.lexsort(points.T[::-1])]
    keep = np.ones(len(s), bool)
    keep[1:] = np.any(s[1:] != s[:-1], axis=1)
    return s[keep]


def _bond_geometry(
    a: int,
    b: int,
    tri: np.ndarray,
    normals: np.ndarray,
    areas: np.ndarray,
    corners: np.ndarray | None = None,
) -> Bond:
    """A :class:`Bond` from the seam triangles ``tri`` (k, 3, 3) of fragment
    ``a`` facing ``b`` (their outward normals and areas).  ``corners``: the
    triangles' corners once each where the caller knows them (rows may
    repeat; default: from ``tri``)."""
    total = float(areas.sum())
    cen = tri.mean(axis=1)
    center = (areas[:, None] * cen).sum(axis=0) / total
    n = (areas[:, None] * normals).sum(axis=0)
    n = n / max(float(np.linalg.norm(n)), 1e-30)
    v = tri - center
    s = v.sum(axis=1)
    # integral of x x^T over a triangle with corners v_j: A/12 (sum v_j v_j^T + s s^T)
    second = np.einsum("k,kij->ij", areas / 12.0, np.einsum("kci,kcj->kij", v, v) + np.einsum("ki,kj->kij", s, s))
    pts = _unique_rows(tri.reshape(-1, 3) if corners is None else np.asarray(corners, float))
    if len(pts) > MAX_BOND_CORNERS:  # the in-plane extremes carry the peak stress
        u = np.linalg.svd(second)[0][:, :2]
        ang = np.linspace(0, 2 * np.pi, MAX_BOND_CORNERS, endpoint=False)
        dirs = np.stack([np.cos(ang), np.sin(ang)], 1) @ u.T
        pts = _unique_rows(pts[np.argmax((pts - center) @ dirs.T, axis=0)])
    return Bond(a, b, total, center, n, second, pts)


def _closed(mesh: trimesh.Trimesh) -> bool:
    """Whether ``mesh`` is a closed, consistently wound, outward solid."""
    return bool(len(mesh.faces) and mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)


def _components(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """Face indices of each edge-connected component of ``mesh``."""
    lab = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    order = np.argsort(lab, kind="stable")
    cuts = np.flatnonzero(np.diff(lab[order])) + 1
    return np.split(order, cuts)


def _box_mesh(centre: np.ndarray, axes: np.ndarray, dims: np.ndarray, floor: float) -> trimesh.Trimesh:
    """A box of side lengths ``dims`` (at least ``floor``) along the columns
    of ``axes``, centred at ``centre``."""
    box = trimesh.creation.box(np.maximum(dims, floor))
    box.apply_transform(np.block([[axes, centre[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    return box


@dataclass(frozen=True)
class FractureOptions:
    """How a fracture is computed (:func:`fracture` checks them):
    ``resolution`` (meshing cells along the object's longest side),
    ``density`` (kg/m^3), ``rtol`` (relative accuracy of the volumes),
    ``seed``, ``refine`` (exact crowded corners), ``meshes`` (False: the
    real-time path), ``partial_radius`` (m: only fragments this close to the
    impact detach; None: all), ``depth`` (0 for a first fracture, one more
    for each re-fracture) and ``interior`` (the cut faces' material)."""

    resolution: int = DEFAULT_RESOLUTION
    density: float = DEFAULT_DENSITY
    rtol: float = DEFAULT_RTOL
    seed: int = 0
    refine: bool = False
    meshes: bool = True
    partial_radius: float | None = None
    depth: int = 0
    interior: Any = None
    """The cut faces' material (``meshing.appearance.interior_material``)."""


def _cut_field(shape: SDF, planes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A field whose zero set is ``shape`` ∩ the convex cell ``planes`` (rows
    ``(n, o)``: ``n . p <= o``): the larger of the object's SDF and the
    distance beyond the farthest plane (m; negative inside both)."""
    p = np.asarray(points, float)
    n = planes[:, :3] / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)
    o = planes[:, 3] / np.linalg.norm(planes[:, :3], axis=1)
    return np.maximum(np.asarray(shape(p), float), (p @ n.T - o).max(axis=1))


def _fragment_field(fragment: Fragment, points: np.ndarray) -> np.ndarray:
    """The fragment's own SDF at ``points`` (built on first use)."""
    return np.asarray(fragment.sdf(points), float)


class Fracture:
    """The result of :func:`fracture` (see the module notes); every stage is
    computed on first access and cached.  Its :class:`FractureOptions` are
    ``options`` and read as attributes too (``frac.resolution``, ...)."""

    def __init__(
        self,
        shape: SDF,
        pattern: Pattern,
        cell_ids: np.ndarray,
        impact: Impact | None,
        n_cells_total: int,
        options: FractureOptions,
    ):
        self.shape = shape
        self.pattern = pattern
        self.cell_ids = cell_ids
        self.impact = impact
        self.n_cells_total = n_cells_total
        self.options = options
        self.timings: dict[str, float] = {}
        self.remeshed: dict[str, Any] = dict(cells=[], boxes=0, volume_m3=0.0)
        self.island_report: dict[str, Any] = dict(merged=0, merged_volume_m3=0.0, meshed_apart=0, boxed=0)
        self._parts: dict[float, list[list[np.ndarray]]] = {}
        self._bodies: dict[float, list[BodyShape]] = {}
        self._group: np.ndarray | None = None
        """Kept-cell indices this object computes alone (``scale/split.py``), or None: all."""
        self._total_volume: float | None = None
        """The whole object's volume (m^3) crumbs are measured against, when ``cells`` holds only a group."""

    resolution = property(lambda self: self.options.resolution, doc="Meshing cells along the longest side.")
    density = property(lambda self: self.options.density, doc="Density (kg/m^3).")
    rtol = property(lambda self: self.options.rtol, doc="Relative accuracy of the volumes.")
    seed = property(lambda self: self.options.seed, doc="Randomness of the ray grids and the pattern's rotation.")
    refine = property(lambda self: self.options.refine, doc="Whether crowded corners are meshed exactly.")
    meshes = property(lambda self: self.options.meshes, doc="False on the real-time path.")
    partial_radius = property(lambda self: self.options.partial_radius, doc="Detach radius (m), or None.")
    depth = property(lambda self: self.options.depth, doc="0 for a first fracture, one more per re-fracture.")

    @property
    def culled_broad_phase(self) -> int:
        """Cells dropped by the broad phase, before any work."""
        return self.n_cells_total - len(self.cell_ids)

    # -- cells: mass properties, no meshing ---------------------------------
    @cached_property
    def cells(self) -> FragmentMassProperties:
        """Mass properties of every kept cell (index: position in
        ``cell_ids``); empty cells have zero volume."""
        t0 = time.perf_counter()
        if self.meshes:
            budget = dict(min_rays=ISLAND_RAYS, boundary_rays=ISLAND_RAYS)
        else:  # a fixed budget: ``converged`` says whether rtol was met
            budget = dict(
                runs=REALTIME_RUNS, min_rays=REALTIME_RAYS, max_rays=REALTIME_RAYS, boundary_rays=REALTIME_RAYS
            )
        with warnings.catch_warnings():
            if not self.meshes:
                warnings.simplefilter("ignore")
            out = fragment_mass_properties(
                self.shape,
                self.pattern,
                density=self.density,
                rtol=self.rtol,
                seed=self.seed,
                cells=self._group,
                **budget,
            )
        self.timings["mass_properties_s"] = time.perf_counter() - t0
        log.info(
            "fracture: mass properties of %d cells in %.2f s", len(self.cell_ids), self.timings["mass_properties_s"]
        )
        return out

    @property
    def culled(self) -> dict[str, int]:
        """How many cells were dropped before any work (``broad_phase``) and
        how many more the rays found empty (``empty``; computes ``cells``)."""
        return dict(total=self.n_cells_total, broad_phase=self.culled_broad_phase, empty=int(np.sum(self.cells.empty)))

    @cached_property
    def cell_polytopes(self) -> tuple[list, list] | None:
        """Every kept cell clipped to the object's bounds as a convex
        polytope: per cell its half-spaces (k, 4) and vertices (m), or None
        where it misses them; None when the pattern's cells are not convex
        polytopes (:func:`sampling.mass.cell_polytopes`).  A service's worker
        computes them, so that its caller draws the pieces without clipping."""
        return cell_polytopes(self.shape, self.pattern)

    def cell_sdf(self, i: int) -> SDF:
        """SDF of ``object ∩ cell`` for kept cell ``i``."""
        return self.shape & self.pattern.cell(int(i))

    # -- islands: the connected pieces of each cell, from the SDF -----------
    @cached_property
    def islands(self) -> Islands:
        """The connected pieces of every non-empty kept cell, decided from
        the fields and the first ray level's pieces (``sampling/islands.py``),
        before crumbs below ``MIN_ISLAND`` are merged (:attr:`fragments` does
        that; ``island_report`` says what it merged)."""
        cells = self.cells
        t0 = time.perf_counter()
        segs = cells.boundary_segments
        out = find_islands(
            self.shape,
            self.pattern,
            cells=np.flatnonzero(~cells.empty),
            segments=[s.ends for s in segs] if segs is not None else None,
        )
        self.timings["islands_s"] = time.perf_counter() - t0
        return out

    @property
    def _sdf_islands(self) -> bool:
        """Whether the islands come from the SDF (its Lipschitz bound is tight enough)."""
        return float(self.shape.lipschitz) * float(self.pattern.lipschitz) <= ISLAND_MAX_LIPSCHITZ

    def _cell_islands(self, c: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """(pieces of kept cell ``c`` after merging crumbs, the piece of each
        of its ray segments, the merged piece of each island of ``islands``,
        which segments lie in a merged crumb)."""
        segs = self.cells.boundary_segments
        seg = segs[c] if segs is not None else None
        m_seg = len(seg) if seg is not None else 0
        n = int(self.islands.counts[c]) if self._sdf_islands else 1
        if n <= 1:
            return 1, np.zeros(m_seg, np.int64), np.zeros(1, np.int64), np.zeros(m_seg, bool)
        isl = self.islands
        lab = isl.segment_island[c].copy() if seg is not None else np.zeros(0, np.int64)
        lost = lab < 0
        if lost.any():
            lab[lost] = isl.label(c, seg.ends[lost].mean(axis=1))
        vol = np.zeros(n)
        if seg is not None:
            np.add.at(vol, lab, np.linalg.norm(seg.ends[:, 1] - seg.ends[:, 0], axis=1) * seg.area / self.cells.runs)
        big = vol >= MIN_ISLAND * max(self.island_total_volume, 1e-300)
        if not big.any():
            big[int(np.argmax(vol if vol.any() else isl.volume_estimate(c)))] = True
        remap = np.full(n, -1, np.int64)
        remap[big] = np.arange(int(big.sum()))
        mine = isl.cell == c
        pts, which = isl.points[mine], isl.island[mine]
        keep_pts = big[which]
        tree = cKDTree(pts[keep_pts])
        for k in np.flatnonzero(~big):  # a crumb joins the nearest larger piece
            d, j = tree.query(pts[which == k])
            remap[k] = remap[which[keep_pts][j[int(np.argmin(d))]]]
            self.island_report["merged"] += 1
            self.island_report["merged_volume_m3"] += float(vol[k])
        return int(big.sum()), remap[lab], remap, ~big[lab]

    @property
    def island_total_volume(self) -> float:
        """The object's volume (m^3) that ``MIN_ISLAND`` is a fraction of: the
        estimate every cell's rays were judged by (``cells.reference_volume``,
        the same in every group of a split fracture), else the cells' total."""
        if self._total_volume is not None:
            return self._total_volume
        ref = self.cells.reference_volume
        return float(ref) if ref is not None else self.cells.total_volume

    # -- fragments: meshes and islands --------------------------------------
    @cached_property
    def _meshes(self) -> list[FragmentMesh]:
        t0 = time.perf_counter()
        out = mesh_fragments(self.shape, self.pattern, self.resolution, refine=self.refine, cells=self._group)
        self.timings["meshing_s"] = time.perf_counter() - t0
        return out

    @cached_property
    def fragments(self) -> list[Fragment]:
        """One :class:`Fragment` per island of every non-empty cell (with
        ``meshes=False``: its mesh the convex hull of its rays' boundary
        points)."""
        self.island_report = dict(merged=0, merged_volume_m3=0.0, meshed_apart=0, boxed=0)
        if not self.meshes:
            self._insets: list[tuple[np.ndarray, float] | None] = []
            return self._hull_fragments()
        cells = self.cells
        out: list[Fragment] = []
        broken: list[int] = []
        floor = BOX_FLOOR * float(np.max(np.ptp(self.shape.bounds, axis=0)))
        for fm in self._meshes:
            c = fm.cell
            if cells.empty[c]:
                continue
            pieces = self._cell_pieces(fm)
            if len(pieces) == 1 and not _closed(pieces[0][0]):
                broken.append(int(c))  # meshed again below, as a cell too thin for the lattice
                continue
            for k, (mesh, material, neighbor, uv, props) in enumerate(pieces):
                if not _closed(mesh):  # a piece the lattice could not close: its equivalent box
                    mesh = _box_mesh(*equivalent_box(props), floor)
                    n = len(mesh.faces)
                    material, neighbor, uv = (
                        np.full(n, INTERIOR, np.int8),
                        np.full(n, -1, np.int64),
                        np.zeros((n, 3, 2), np.float32),
                    )
                    self.island_report["boxed"] += 1
                out.append(
                    Fragment(
                        len(out),
                        int(self.cell_ids[c]),
                        k,
                        props,
                        mesh,
                        material,
                        neighbor,
                        uv,
                        depth=self.depth,
                        source=(self.shape, self.pattern, c),
                    )
                )
        # a cell too thin for the shared lattice still becomes a fragment:
        # meshed on a lattice of its own, or an equivalent box if even that
        # finds nothing (its mass properties come from the rays either way)
        # and so does a cell whose lattice mesh came out open, flat or inside out
        meshed = {fm.cell for fm in self._meshes} - set(broken)
        lost = [int(c) for c in np.flatnonzero(~cells.empty) if int(c) not in meshed]
        boxes = 0
        for c in lost:
            mesh, material, neighbor, uv, boxed = self._thin_cell_mesh(c, cells[c])
            boxes += boxed
            out.append(
                Fragment(
                    len(out),
                    int(self.cell_ids[c]),
                    0,
                    cells[c],
                    mesh,
                    material,
                    neighbor,
                    uv,
                    depth=self.depth,
                    source=(self.shape, self.pattern, c),
                )
            )
        self.remeshed = dict(
            cells=[int(self.cell_ids[c]) for c in lost],
            boxes=boxes,
            volume_m3=float(cells.volume[lost].sum()) if lost else 0.0,
        )
        if lost:
            log.info(
                "fracture: %d cells (%.3g m^3) thinner than the lattice meshed on their own (%d as boxes)",
                len(lost),
                self.remeshed["volume_m3"],
                boxes,
            )
        if self.impact is not None and self.partial_radius is not None:
            p = self.impact.point_array
            for fr in out:
                fr.detached = bool(np.linalg.norm(fr.center_of_mass - p) <= self.partial_radius)
        self._carry_look(out)
        if not out:
            warnings.warn("fracture: no fragment has any volume", stacklevel=2)
        return out

    @cached_property
    def look(self) -> tuple[Any, Any]:
        """(exterior material, interior material) of the fragments: the
        source mesh's material (None: the default colour, or vertex colours)
        and the cut faces' (``interior=`` of :func:`fracture`)."""
        found = self._source_look
        return (found[0].material if found else None), interior_material(self.options.interior)

    @cached_property
    def _source_look(self) -> tuple[SourceLook, int, int] | None:
        """The look of the first mesh node the object evaluates that has one,
        with its program variables (see ``sdf/mesh.py``)."""
        for node, point_var, value_var in mesh_nodes(self.shape):
            look = SourceLook.of(node.grid.source) if node.grid.source is not None else None
            if look is not None:
                return look, point_var, value_var
        return None

    def world_to_source(self, points: Any) -> np.ndarray:
        """World ``points`` (N, 3, m) mapped into the frame of the source mesh
        whose look the fragments carry (through the object's transforms)."""
        found = self._source_look
        if found is None:
            raise ValueError("this fracture's object has no source mesh with UVs or colours")
        return in_mesh_frame(self.shape, np.asarray(points, np.float64), found[1], found[2])[0]

    def _carry_look(self, fragments: list[Fragment]) -> None:
        """Give the outer faces lying on a source mesh its UVs and colours
        (``meshing/appearance.py``); a face is on it when the mesh node's
        value at its centroid is within a lattice cell of zero."""
        found = self._source_look
        if found is None:
            return
        t0 = time.perf_counter()
        look, point_var, value_var = found
        h = float(np.max(np.ptp(self.shape.bounds, axis=0))) / self.resolution
        for fr in fragments:
            outer = np.flatnonzero(fr.material == EXTERIOR)
            fr.on_source = np.zeros(len(fr.mesh.faces), bool)
            if len(outer) == 0:
                continue
            corners = fr.mesh.vertices[fr.mesh.faces[outer]]
            n = len(outer)
            local, value = in_mesh_frame(
                self.shape, np.concatenate([corners.reshape(-1, 3), corners.mean(axis=1)]), point_var, value_var
            )
            local = local[: 3 * n]
            on = np.abs(value[3 * n :]) <= h
            if not np.any(on):
                continue
            faces = outer[on]
            fr.on_source[faces] = True
            uv, colors = look.transfer(local.reshape(-1, 3, 3)[on])
            if uv is not None:
                fr.uv = fr.uv.astype(np.float64)
                fr.uv[faces] = uv
            if colors is not None:
                fr.colors = np.zeros((len(fr.mesh.faces), 3, 4), np.uint8)
                fr.colors[faces] = colors
        self.timings["look_s"] = time.perf_counter() - t0

    def export(self, path: Any) -> list[Any]:
        """Write the fragments' meshes to ``path`` (``.glb``, ``.obj`` with its
        ``.mtl`` and textures, or ``.ply``) with their look (:attr:`look`);
        one object per fragment and material, named ``fragment_NNNN_exterior``
        and ``_interior`` by fragment index (and ``_surface``: outer faces off
        the source mesh, in the plain exterior material).  Returns the files
        written."""
        from ..meshing.export import export

        meshes = [
            FragmentMesh(
                f.index,
                f.mesh,
                f.material,
                f.neighbor,
                np.zeros(len(f.mesh.faces), np.int64),
                f.uv,
                1,
                colors=f.colors,
                on_source=f.on_source,
            )
            for f in self.fragments
        ]
        exterior, interior = self.look
        return export(meshes, path, exterior=exterior, interior=interior)

    def _cell_pieces(
        self, fm: FragmentMesh
    ) -> list[tuple[trimesh.Trimesh, np.ndarray, np.ndarray, np.ndarray, MassProperties]]:
        """(mesh, face materials, neighbours, UVs, mass properties) of each piece of the
        cell ``fm`` meshes: its mesh islands grouped by the SDF's islands
        (a neck the lattice cut stays one piece); a piece the lattice
        missed is meshed on a finer lattice of its own."""
        c = fm.cell
        props = self.cells[c]
        if not self._sdf_islands:  # the mesh's connected components, shared by their volumes
            faces_of = _components(fm.mesh)
            meshes = [fm.mesh.submesh([f], append=True) for f in faces_of] if len(faces_of) > 1 else [fm.mesh]
            solid = [i for i, m in enumerate(meshes) if m.volume > 0]
            if 0 < len(solid) < len(meshes):  # flat or inside-out debris of the lattice: no piece of its own
                faces_of, meshes = [faces_of[i] for i in solid], [meshes[i] for i in solid]
            vols = np.array([max(m.volume, 0.0) for m in meshes])
            out = []
            for f, m, v in zip(faces_of, meshes, vols, strict=True):
                share = v / vols.sum() if vols.sum() > 0 else 1.0 / len(meshes)
                mp = m.mass_properties if m.volume > 0 else None
                com = np.asarray(mp["center_mass"]) if mp is not None else np.asarray(m.centroid)
                inertia = np.asarray(mp["inertia"]) * self.density if mp is not None else np.zeros((3, 3))
                p = props if len(meshes) == 1 else props.part(props.volume * share, com, inertia)
                out.append((m, fm.material[f], fm.neighbor[f], fm.uv[f], p))
            return out
        n, seg_lab, remap, _ = self._cell_islands(c)
        if n == 1:
            return [(fm.mesh, fm.material, fm.neighbor, fm.uv, props)]
        faces_of = _components(fm.mesh)  # debris the mesher left out of its islands too
        group = self._piece_of(fm, faces_of, remap, n)
        seg = self.cells.boundary_segments[c]
        parts = segment_mass_properties(seg, seg_lab, n, self.density, self.cells.runs)
        share = np.array([p.volume for p in parts])
        share = share / share.sum() if share.sum() > 0 else np.full(n, 1.0 / n)
        out = []
        for k in range(n):
            mine = np.flatnonzero(group == k)
            if len(mine):
                faces = np.concatenate([faces_of[i] for i in mine])
                mesh = fm.mesh.submesh([faces], append=True) if len(mine) < len(faces_of) else fm.mesh
                material, neighbor, uv = fm.material[faces], fm.neighbor[faces], fm.uv[faces]
            else:  # the lattice missed this piece
                mesh, material, neighbor, uv = self._piece_mesh(c, k, remap, parts[k])
                self.island_report["meshed_apart"] += 1
            v = props.volume * share[k]  # the cell's volume (to rtol), shared as the rays share it
            if mesh.is_watertight and mesh.volume > 0:  # centre and inertia from the mesh's shape
                mp = mesh.mass_properties
                com, inertia = np.asarray(mp["center_mass"]), np.asarray(mp["inertia"]) * self.density * v / mesh.volume
            else:  # from the piece's rays
                com, inertia = parts[k].center_of_mass, parts[k].inertia * v / max(parts[k].volume, 1e-300)
            out.append((mesh, material, neighbor, uv, props.part(v, com, inertia)))
        return out

    def _piece_of(self, fm: FragmentMesh, faces_of: list[np.ndarray], remap: np.ndarray, n: int) -> np.ndarray:
        """The (merged) piece of kept cell ``fm.cell`` that each mesh
        component ``faces_of`` belongs to: the one most of its vertices are nearest."""
        verts = [fm.mesh.vertices[np.unique(fm.mesh.faces[f])] for f in faces_of]
        return np.array([np.bincount(remap[self.islands.label(fm.cell, v)], minlength=n).argmax() for v in verts])

    def _local_mesh(self, c: int, blo: np.ndarray, bhi: np.ndarray) -> FragmentMesh | None:
        """Kept cell ``c`` meshed alone on a lattice of ``THIN_CELL_RESOLUTION``
        over the box ``blo..bhi`` (the same compiled kernels as the shared
        lattice), or None when that finds nothing of it."""
        if not np.all(bhi > blo):
            return None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a miss is the caller's to handle
            found = [
                fm
                for fm in mesh_fragments(
                    self.shape, self.pattern, THIN_CELL_RESOLUTION, bounds=(blo, bhi), refine=False
                )
                if fm.cell == c
            ]
        return found[0] if found else None

    def _piece_mesh(
        self, c: int, k: int, remap: np.ndarray, props: MassProperties
    ) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray, np.ndarray]:
        """Mesh, face materials, neighbours and UVs of piece ``k`` of kept
        cell ``c``, which the shared lattice missed: the fragment meshing on a
        finer lattice over the piece's samples, else a box of its volume."""
        isl = self.islands
        olds = np.flatnonzero(remap == k)
        boxes = [isl.bounds(c, int(o)) for o in olds]
        blo, bhi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
        pad = LOCAL_MESH_PAD * float(np.max(bhi - blo)) + BOX_FLOOR * float(np.max(np.ptp(self.shape.bounds, axis=0)))
        lo, hi = self.shape.bounds
        blo, bhi = np.maximum(blo - pad, lo), np.minimum(bhi + pad, hi)
        fm = self._local_mesh(c, blo, bhi)
        if fm is not None:
            faces_of = _components(fm.mesh)
            mine = np.flatnonzero(self._piece_of(fm, faces_of, remap, len(remap)) == k)
            if len(mine):
                faces = np.concatenate([faces_of[i] for i in mine])
                mesh = fm.mesh.submesh([faces], append=True)
                if mesh.is_watertight and mesh.volume > 0:
                    return mesh, fm.material[faces], fm.neighbor[faces], fm.uv[faces]
        floor = BOX_FLOOR * float(np.max(hi - lo))
        box = (
            _box_mesh(*equivalent_box(props), floor)
            if props.volume > 0
            else _box_mesh((blo + bhi) / 2, np.eye(3), bhi - blo, floor)
        )
        n = len(box.faces)
        return box, np.full(n, INTERIOR, np.int8), np.full(n, -1, np.int64), np.zeros((n, 3, 2), np.float32)

    def _hull_fragments(self) -> list[Fragment]:
        t0 = time.perf_counter()
        cells = self.cells
        out: list[Fragment] = []
        floor = BOX_FLOOR * float(np.max(np.ptp(self.shape.bounds, axis=0)))
        pieces, points = [], []
        for c in np.flatnonzero(~cells.empty):
            n, lab, _, crumb = self._cell_islands(int(c))
            seg = cells.boundary_segments[c]
            # each piece's mass properties from its own rays, its hull without merged crumbs
            parts = [cells[c]]
            if n > 1:  # shared as the rays share it, adding up to the cell's mass
                parts = segment_mass_properties(seg, lab, n, self.density, cells.runs)
                got = sum(p.volume for p in parts)
                scale = cells.volume[c] / got if got > 0 else 1.0
                parts = [p.part(p.volume * scale, p.center_of_mass, p.inertia * scale) for p in parts]
            for k, props in enumerate(parts):
                rays = (lab == k) & ~crumb
                if not rays.any():
                    rays = lab == k
                pieces.append((int(c), k, props))
                points.append(extreme_points(seg.ends[rays].reshape(-1, 3)))
        # the hulls and their insets for the physics, all at once
        for (c, k, props), (mesh, inset, margin) in zip(pieces, hulls_and_insets(points, MARGIN), strict=True):
            if mesh is None:  # too few points: its equivalent box
                mesh = _box_mesh(*equivalent_box(props), floor)
            self._insets.append(None if inset is None else (inset, margin))
            m = len(mesh.faces)
            out.append(
                Fragment(
                    len(out),
                    int(self.cell_ids[c]),
                    k,
                    props,
                    mesh,
                    np.full(m, EXTERIOR, np.int8),
                    np.full(m, -1, np.int64),
                    np.zeros((m, 3, 2), np.float32),
                    depth=self.depth,
                    source=(self.shape, self.pattern, c),
                )
            )
        self.timings["hulls_s"] = time.perf_counter() - t0
        if not out:
            warnings.warn("fracture: no fragment has any volume", stacklevel=3)
        return out

    def meshed(self, rtol: float | None = None, resolution: int | None = None) -> Fracture:
        """The same fracture (pattern, kept cells, impact) with meshes, islands
        and bonds, and volumes to ``rtol`` (default this one's): for export
        after a real-time ``meshes=False`` fracture."""
        options = replace(
            self.options,
            meshes=True,
            rtol=self.rtol if rtol is None else float(rtol),
            resolution=self.resolution if resolution is None else int(resolution),
        )
        return Fracture(self.shape, self.pattern, self.cell_ids, self.impact, self.n_cells_total, options)

    def _thin_cell_mesh(
        self, c: int, props: MassProperties
    ) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray, np.ndarray, bool]:
        """Mesh, face materials, neighbours and UVs of kept cell ``c``, which
        the shared lattice missed: the same fragment meshing (the same
        compiled kernels) on a finer lattice over a box about its centre of
        mass (twice its equivalent box, padded by two shared lattice cells),
        else that equivalent box; True for the box."""
        com, axes, dims = equivalent_box(props)
        lo, hi = self.shape.bounds
        h = float(np.max(hi - lo)) / self.resolution
        half = np.abs(axes) @ dims + 2 * h  # world half extents of twice the box
        blo, bhi = np.maximum(com - half, lo), np.minimum(com + half, hi)
        fm = self._local_mesh(c, blo, bhi)
        if fm is not None and fm.mesh.is_watertight and fm.mesh.volume > 0:
            return fm.mesh, fm.material, fm.neighbor, fm.uv, False
        box = _box_mesh(com, axes, dims, THIN_BOX_FLOOR * h)
        n = len(box.faces)
        return box, np.full(n, INTERIOR, np.int8), np.full(n, -1, np.int64), np.zeros((n, 3, 2), np.float32), True

    @cached_property
    def bonds(self) -> list[Bond]:
        """Neighbouring fragments and the area (m^2) of the cut face they
        share (none with ``meshes=False``: they come from the shared seams)."""
        frs = self.fragments
        if not self.meshes:
            return []
        kept_of = {int(cid): i for i, cid in enumerate(self.cell_ids)}
        # every seam triangle by its corners in any order (both sides hold the
        # same floats): the corners' bits ordered, one 72-byte record each
        inner = [np.flatnonzero(fr.neighbor >= 0) for fr in frs]
        rows = []
        for fr, fis in zip(frs, inner, strict=True):
            bits = np.ascontiguousarray(fr.mesh.vertices[fr.mesh.faces[fis]], np.float64).view(np.uint64)
            order = np.lexsort((bits[:, :, 2], bits[:, :, 1], bits[:, :, 0]), axis=-1)
            rows.append(np.ascontiguousarray(np.take_along_axis(bits, order[:, :, None], axis=1)).reshape(len(bits), 9))
        if not sum(len(f) for f in inner):
            return [b for _, b in sorted(self._thin_bonds().items())]
        _, tri_id = np.unique(np.concatenate(rows).view("V72").ravel(), return_inverse=True)
        tri_id = tri_id.ravel().astype(np.int64)
        frag = np.concatenate([np.full(len(f), fr.index, np.int64) for fr, f in zip(frs, inner, strict=True)])
        face = np.concatenate(inner)
        cell = np.concatenate([np.full(len(f), kept_of[fr.cell], np.int64) for fr, f in zip(frs, inner, strict=True)])
        facing = np.concatenate([fr.neighbor[f].astype(np.int64) for fr, f in zip(frs, inner, strict=True)])
        k_cells = max(len(self.cell_ids), int(facing.max()) + 1, int(cell.max()) + 1)  # a stride past every cell
        # a triangle of cell c facing n belongs to the fragment of cell n that
        # holds the same triangle (the last such, were there two)
        owned = tri_id * k_cells + cell
        order = np.argsort(owned, kind="stable")
        j = np.searchsorted(owned[order], tri_id * k_cells + facing, side="right") - 1
        found = (j >= 0) & (owned[order][np.maximum(j, 0)] == tri_id * k_cells + facing)
        other = np.where(found, frag[order[np.maximum(j, 0)]], -1)
        pick = found & (other > frag)  # each pair once, from its lower fragment's side
        a, b, fi = frag[pick], other[pick], face[pick]
        o = np.lexsort((fi, b, a))
        a, b, fi = a[o], b[o], fi[o]
        cuts = np.flatnonzero((np.diff(a) != 0) | (np.diff(b) != 0)) + 1
        out = {}
        for s0, s1 in zip(np.r_[0, cuts], np.r_[cuts, len(a)], strict=True) if len(a) else ():
            m = frs[int(a[s0])].mesh
            fis = fi[s0:s1]
            tri = m.vertices[m.faces[fis]]
            # trimesh's face normals and areas of these faces alone (the same
            # arithmetic, the same bits, without the whole mesh's)
            cross = trimesh.triangles.cross(tri)
            unit, valid = trimesh.triangles.normals(tri, crosses=cross)
            normals = np.zeros((len(tri), 3))
            normals[valid] = unit  # a degenerate triangle's is zero, as trimesh pads it
            areas = np.sqrt((cross**2).sum(axis=1)) / 2.0
            corners = m.vertices[np.unique(m.faces[fis])]
            out[(int(a[s0]), int(b[s0]))] = _bond_geometry(int(a[s0]), int(b[s0]), tri, normals, areas, corners)
        out.update(self._thin_bonds())
        return [out[k] for k in sorted(out)]

    def _thin_bonds(self) -> dict[tuple[int, int], Bond]:
        """Bonds of the fragments meshed on a lattice of their own (cells too
        thin for the shared one: no seam is shared with them): their cut
        faces within half a lattice cell of a neighbour's surface."""
        frs = self.fragments
        thin = set(self.remeshed["cells"])
        if not thin:
            return {}
        lo, hi = self.shape.bounds
        tol = 0.5 * float(np.max(np.asarray(hi) - np.asarray(lo))) / self.resolution
        out: dict[tuple[int, int], Bond] = {}
        for t in (fr for fr in frs if fr.cell in thin):
            cut = np.flatnonzero(t.material == INTERIOR)
            if not len(cut):
                continue
            tlo, thi = t.mesh.bounds
            cen = t.mesh.triangles_center[cut]
            for o in frs:
                if o.index == t.index or (o.cell in thin and o.index < t.index):
                    continue  # two thin fragments are paired once
                olo, ohi = o.mesh.bounds
                if np.any(olo > thi + tol) or np.any(ohi < tlo - tol):
                    continue
                _, dist, _ = trimesh.proximity.closest_point(o.mesh, cen)
                near = cut[dist <= tol]
                if not len(near):
                    continue
                m = t.mesh
                tri, nrm, area = m.vertices[m.faces[near]], m.face_normals[near], m.area_faces[near]
                a, b = (t.index, o.index) if t.index < o.index else (o.index, t.index)
                if a != t.index:
                    nrm = -nrm  # from a into b
                out[(a, b)] = _bond_geometry(a, b, tri, nrm, area)
        return out

    def convex_parts(self, tolerance: float | None = None) -> list[list[np.ndarray]]:
        """Per fragment, the vertex sets (world, m) of its convex collision
        parts: its hull, or exact convex cuts (``collision.py``) where the hull is more than
        ``tolerance`` (default ``collision.CONCAVE_TOLERANCE``) larger than the
        fragment.  Hull vertices are projected onto the fragment's SDF where
        it describes the fragment alone (its cell holds one island).  Cached
        per tolerance."""
        tol = CONCAVE_TOLERANCE if tolerance is None else float(tolerance)
        if not self.meshes:
            return [[np.asarray(fr.mesh.vertices, float)] for fr in self.fragments]
        if tol not in self._parts:
            t0 = time.perf_counter()
            frs = self.fragments
            per_cell = Counter(fr.cell for fr in frs)
            polys = self.cell_polytopes
            kept = {int(cid): i for i, cid in enumerate(self.cell_ids)}
            cuts = [polys[0][kept[fr.cell]] if polys is not None else None for fr in frs]
            # what a lone piece's hull vertices are projected onto: the object
            # cut by its cell's planes (no SDF of the cell to build), else its
            # own SDF, built when a convex piece needs it
            sdfs = [
                None
                if per_cell[fr.cell] != 1
                else partial(_cut_field, self.shape, cut)
                if cut is not None
                else partial(_fragment_field, fr)
                for fr, cut in zip(frs, cuts, strict=True)
            ]
            parts = collision_parts([fr.mesh for fr in frs], tol, sdfs)
            # no hull pokes out of its cell into a neighbour's, nor out of the
            # object's bounds into the ground (non-convex cells: the bounds only)
            bounds = box_halfspaces(*self.shape.bounds)
            self._parts[tol] = [
                clip_parts(ps, bounds if cut is None else cut) for ps, cut in zip(parts, cuts, strict=True)
            ]
            self.timings["hulls_s"] = time.perf_counter() - t0
        return self._parts[tol]

    def body_shapes(self, tolerance: float | None = None) -> list[BodyShape]:
        """Per fragment, what its rigid body is built from
        (:class:`collision.BodyShape`): its principal frame
        (:meth:`MassProperties.principal_frame`) and its :meth:`convex_parts`
        in that frame, inset by ``collision.MARGIN``.  Cached per tolerance
        (a service computes them in its worker, so that building a physics
        world is pybullet calls only)."""
        tol = CONCAVE_TOLERANCE if tolerance is None else float(tolerance)
        if tol not in self._bodies:
            frs = self.fragments
            parts = self.convex_parts(tol)
            if self.meshes:  # every part's inset at once (an inset does not change with the frame)
                flat = [p for ps in parts for p in ps]
                done = [(i, m) if i is not None else None for _, i, m in hulls_and_insets(flat, MARGIN)]
                at = np.cumsum([0] + [len(ps) for ps in parts])
                insets = [done[at[k] : at[k + 1]] for k in range(len(parts))]
            else:  # each fragment's one part is its hull, inset when it was made
                insets = [[x] for x in self._insets]
            self._bodies[tol] = [
                body_shape(fr.mass_properties.principal_frame(), ps, insets=ins)
                for fr, ps, ins in zip(frs, parts, insets, strict=True)
            ]
        return self._bodies[tol]

    @property
    def collision_parts(self) -> list[list[np.ndarray]]:
        """:meth:`convex_parts` at the default tolerance."""
        return self.convex_parts()

    def glued_clusters(self) -> list[list[int]]:
        """Connected groups (fragment indices) of glued fragments; empty when
        everything detached."""
        glued = [fr.index for fr in self.fragments if not fr.detached]
        if not glued:
            return []
        pos = {g: i for i, g in enumerate(glued)}
        rows, cols = [], []
        for b in self.bonds:
            if b.a in pos and b.b in pos:
                rows.append(pos[b.a])
                cols.append(pos[b.b])
        graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(glued), len(glued)))
        n, lab = connected_components(graph, directed=False)
        return [[glued[i] for i in np.flatnonzero(lab == k)] for k in range(n)]

    def refracture(
        self, fragment: Fragment | int, pattern: Pattern, impact: Impact | None = None, **kwargs: Any
    ) -> Fracture:
        """Break ``fragment`` again (its cell's SDF) with ``pattern`` placed at
        ``impact``; keyword arguments as for :func:`fracture`."""
        fr = self.fragments[fragment] if isinstance(fragment, (int, np.integer)) else fragment
        kwargs.setdefault("resolution", self.resolution)
        kwargs.setdefault("density", self.density)
        kwargs.setdefault("rtol", self.rtol)
        kwargs.setdefault("refine", self.refine)
        kwargs.setdefault("seed", self.seed + 1)
        kwargs.setdefault("interior", self.options.interior)
        return fracture(fr.sdf, pattern, impact, _depth=self.depth + 1, **kwargs)

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary: counts, volumes, masses, islands, bonds, the
        regions meshing refined, timings."""
        frs = self.fragments
        return dict(
            cells=self.culled,
            fragments=len(frs),
            remeshed=dict(self.remeshed),
            islands=dict(self.island_report),
            depth=self.depth,
            total_volume_m3=float(sum(f.volume for f in frs)),
            total_mass_kg=float(sum(f.mass for f in frs)),
            detached=int(sum(f.detached for f in frs)),
            bonds=len(self.bonds),
            refine=self.refine,
            meshes=self.meshes,
            refined_regions=int(self._meshes[0].metadata["refined_regions"]) if self.meshes and self._meshes else 0,
            fragment_list=[
                dict(
                    index=f.index,
                    cell=f.cell,
                    island=f.island,
                    volume_m3=f.volume,
                    mass_kg=f.mass,
                    center_of_mass_m=f.center_of_mass.tolist(),
                    triangles=len(f.mesh.faces),
                    detached=f.detached,
                )
                for f in frs
            ],
            bond_list=[dict(a=b.a, b=b.b, area_m2=b.area) for b in self.bonds],
            timings_s=dict(self.timings),
        )

    def __repr__(self) -> str:
        return (
            f"Fracture({len(self.cell_ids)} of {self.n_cells_total} cells kept by the broad phase, depth={self.depth})"
        )


def fracture(
    shape: SDF | trimesh.Trimesh | str,
    pattern: Pattern,
    impact: Impact | None = None,
    partial_radius: float | None = None,
    resolution: int = DEFAULT_RESOLUTION,
    *,
    density: float = DEFAULT_DENSITY,
    rtol: float = DEFAULT_RTOL,
    seed: int = 0,
    refine: bool = False,
    meshes: bool = True,
    interior: Any = None,
    _depth: int = 0,
) -> Fracture:
    """Break ``shape`` with ``pattern`` (see the module notes).

    ``shape``: an SDF, or a triangle mesh (a ``trimesh.Trimesh``, a scene, or
    a mesh file's path), which becomes :func:`sdf_fracture.from_mesh` at
    ``resolution`` (at most its 1024; call it yourself to choose its grid);
    its UVs, colours and material carry over to the fragments' outer
    surfaces.

    ``impact``: where it is hit (the pattern's epicenter goes there); None
    uses the pattern where it stands.  ``partial_radius`` (metres): only
    fragments whose centre lies this close to the impact detach.
    ``resolution``: meshing cells along the object's longest side.
    ``density`` (kg/m^3, > 0), ``rtol``: relative accuracy of the volumes
    (sphere tracing; 1e-3 is ample for rigid bodies and takes seconds, 1e-4
    can take minutes on slivers), ``seed``: randomness (ray grids, pattern
    rotation), ``refine``: mesh the corners where several cells crowd into
    one meshing cell exactly (``sf.mesh_fragments(refine=True)``; for
    export, 4.5x to 14x the meshing time).  ``meshes=False`` is the
    real-time path: mass properties from a fixed budget of
    ``REALTIME_RUNS`` x ``REALTIME_RAYS`` rays (rtol is reported in
    ``cells.converged``, not pursued; measured worst 5e-2 and median 4e-3
    on the fragments of 64 impact cells above 1e-3 of the CSG scene against
    a meshed fracture at rtol 1e-4, pieces of split cells 2e-3 to 1.5e-2), each
    piece of a non-empty cell one fragment whose mesh and collision hull
    are the convex hull of its rays' boundary points; no bonds (so no
    ``partial_radius``); :meth:`Fracture.meshed` gives the full fracture.
    ``interior``: the cut faces' material, a colour (r, g, b[, a]), an image
    (path or array, mapped by the cut faces' planar UVs) or a material name
    (:func:`sdf_fracture.meshing.appearance.interior_material`).
    """
    if not isinstance(resolution, (int, np.integer)) or not 8 <= resolution <= 4096:
        raise ValueError(f"fracture: resolution must be an integer in [8, 4096], got {resolution!r}")
    shape = as_shape(shape, min(int(resolution), MAX_MESH_RESOLUTION), "fracture")
    if not isinstance(pattern, Pattern):
        raise ArgumentTypeError(f"fracture: expected a pattern (sf.voronoi(...), ...), got {type(pattern).__name__}")
    if impact is not None and not isinstance(impact, Impact):
        raise ArgumentTypeError(f"fracture: impact must be an sf.Impact, got {type(impact).__name__}")
    if not shape.bounded:
        raise ValueError("fracture: the shape is unbounded; intersect it with a bounded shape first")
    density = check_scalar("density", density, positive=True)
    rtol = check_scalar("rtol", rtol, positive=True)
    if rtol >= 1:
        raise ValueError(f"fracture: rtol must be below 1, got {rtol!r}")
    seed = check_seed(seed)
    if not isinstance(refine, (bool, np.bool_)):
        raise ValueError(f"fracture: refine must be True or False, got {refine!r}")
    if not isinstance(meshes, (bool, np.bool_)):
        raise ValueError(f"fracture: meshes must be True or False, got {meshes!r}")
    if partial_radius is not None and not meshes:
        raise ValueError("fracture: partial_radius needs meshes=True (bonds come from the shared seams)")
    if partial_radius is not None:
        partial_radius = check_scalar("partial_radius", partial_radius, positive=True)
        if impact is None:
            raise ValueError("fracture: partial_radius needs an impact to measure from")
    lo, hi = shape.bounds
    if impact is not None:
        size = float(np.linalg.norm(hi - lo))
        d = float(shape(impact.point_array[None])[0])
        if d > 0.05 * size:
            raise ValueError(f"fracture: the impact point is outside the object ({d:.3g} m from its surface)")
        pattern = pattern.placed(at=impact.point, normal=impact.direction, rotation=impact.rotation, seed=seed)
    n_total = pattern.n_cells
    reduced, keep = pattern.cull(lo, hi)
    log.info("fracture: broad phase kept %d of %d cells", len(keep), n_total)
    interior_material(interior)  # a bad interior= fails here, before any work
    options = FractureOptions(
        int(resolution), density, float(rtol), seed, bool(refine), bool(meshes), partial_radius, _depth, interior
    )
    return Fracture(shape, reduced, keep, impact, n_total, options)


__all__ = ["Bond", "Fracture", "FractureOptions", "Fragment", "Impact", "cull_cells", "fracture"]
