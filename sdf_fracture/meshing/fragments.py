"""Meshing every fragment ``object ∩ cell i`` of a pattern at once.

All fragments come from one sparse lattice (``sparse.py``): each lattice
point is labelled -1 outside the object or with the pattern cell it lies in,
and each edge between two labels gives one quad, used by both fragments it
separates (with opposite windings).  The quad's corners are dual vertices
placed once per lattice cell, by the quadric error of every crossing in the
cell (object surface and cell walls alike, so the lines and corners where
cut faces meet the surface stay sharp), so two neighbouring fragments share
their interface exactly: the same vertices, bit for bit.  A completion pass
then checks each vertex against the pattern and the object: one shared by
two fragments must lie on a wall, one of a single fragment inside its cell,
and one by the outside on the surface.  Where the quadric's minimisers (a
feature line) carried it past the corner where the feature ends, into a
region no corner of its cell samples, the plane of that region's nearest
boundary joins the quadric and the vertex is solved again.  A cell that
holds two junctions (two Voronoi vertices, or one beside a corner of the
object) has no single point on all its walls: its vertex is split in two
(``junctions.py``).  Where three or more fragments crowd into a cell and
its vertex lies off one of their walls (or one fragment's copy lies off its
own cell), with ``refine`` (the default) the cells about it are dual
contoured again on an octree down to h/16 (``refine.py``): this puts the
Voronoi fragments of a box within 0.05 cells of the exact polytopes.  Cells
where the object's surface is curved are left to the lattice, and so are the
rest that refinement cannot settle; there the junction splits apply, and
cells holding three or more junctions keep one vertex.  Topology is kept
per fragment: a fragment gets one vertex per marching-cubes loop of its own
corners in a cell, so every fragment mesh is closed and manifold.

Faces carry a material (exterior: the object's surface; interior: a cut
face), the cell across an interior face, an island (connected component)
and per-corner UVs: planar along each flat cut face (the same mapping on
both sides of a crack), box projection on the exterior and on curved walls.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..patterns.base import Pattern
from ..sampling.mass import check_cells
from ..sdf.node import SDF, ArgumentTypeError
from .junctions import split_junction_cells
from .kernels import SUB
from .lattice_mesh import LatticeMesh
from .refine import refine_crowded
from .surface import check_resolution, lattice

EXTERIOR, INTERIOR = 0, 1
MATERIALS = ("exterior", "interior")


@dataclass
class FragmentMesh:
    """The mesh of one fragment (``object ∩ cell``), world coordinates in metres.

    ``mesh``: closed, manifold, outward-wound.  Per face: ``material``
    (0 exterior, 1 interior), ``neighbor`` (the cell across an interior
    face, -1 on the exterior), ``island`` (0 .. ``n_islands`` - 1, or -1 for
    debris below the resolution) and
    ``uv`` (F, 3, 2) float32, texture coordinates of the face's corners in
    metres divided by ``uv_scale``.
    """

    cell: int
    mesh: trimesh.Trimesh
    material: np.ndarray
    neighbor: np.ndarray
    island: np.ndarray
    uv: np.ndarray
    n_islands: int
    metadata: dict = field(default_factory=dict)
    colors: np.ndarray | None = None
    """Per-corner RGBA (F, 3, 4) uint8 (from a source mesh's vertex colours), or None."""
    on_source: np.ndarray | None = None
    """Per face, True where an outer face carries a source mesh's look, or None."""

    def islands(self) -> list[trimesh.Trimesh]:
        """One closed mesh per island (debris left out)."""
        return [self.mesh.submesh([np.flatnonzero(self.island == i)], append=True) for i in range(self.n_islands)]

    def part(self, material: str | int) -> trimesh.Trimesh:
        """The faces of one material (``"exterior"`` or ``"interior"``) as an
        open mesh with its own vertices and UVs (for export and rendering)."""
        return material_part(self.mesh, self.material, self.uv, material, self.colors)


def material_part(
    mesh: trimesh.Trimesh,
    face_material: np.ndarray,
    uv: np.ndarray,
    material: str | int,
    colors: np.ndarray | None = None,
    where: np.ndarray | None = None,
) -> trimesh.Trimesh:
    """The faces of ``mesh`` whose ``face_material`` is ``material`` (and,
    given ``where``, a per-face mask, only those it marks), with one vertex
    per distinct (position, uv[, colour]) corner and the UVs as visuals
    (``visual.uv``); with per-corner ``colors`` (F, 3, 4) the vertices'
    colours are in ``metadata["vertex_colors"]``."""
    if material not in (*MATERIALS, 0, 1):
        raise ValueError(f"material must be one of {MATERIALS}, got {material!r}")
    m = MATERIALS.index(material) if isinstance(material, str) else int(material)
    chosen = face_material == m
    if where is not None:
        chosen &= np.asarray(where, bool)
    idx = np.flatnonzero(chosen)
    columns = [mesh.vertices[mesh.faces[idx]], uv[idx]]
    if colors is not None:
        columns.append(colors[idx].astype(np.float64))
    corners = np.concatenate(columns, axis=2).reshape(-1, sum(c.shape[2] for c in columns))
    uniq, inverse = np.unique(corners, axis=0, return_inverse=True)
    out = trimesh.Trimesh(uniq[:, :3], inverse.reshape(-1, 3), process=False)
    out.visual = trimesh.visual.TextureVisuals(uv=uniq[:, 3:5])
    if colors is not None:
        out.metadata["vertex_colors"] = uniq[:, 5:9].astype(np.uint8)
    return out


def mesh_fragments(
    shape: SDF,
    pattern: Pattern,
    resolution: int = 128,
    method: str = "dc",
    bounds: Any = None,
    *,
    uv_scale: float = 1.0,
    min_island_volume: float | None = None,
    dtype: str = "f32",
    refine: bool = True,
    cells: Any = None,
) -> list[FragmentMesh]:
    """Meshes of the fragments ``shape ∩ cell i`` of ``pattern`` (see the
    module notes), one per cell whose piece the lattice sees (a piece thinner
    than a lattice cell can be missed), sorted by cell.

    ``resolution``: cells along the longest side of ``bounds`` (default the
    shape's bounds).  ``method``: ``"dc"`` (sharp cut edges) or ``"nets"``.
    ``uv_scale``: metres per unit of UV.  ``min_island_volume`` (m^3,
    default two cells, 2 h^3): smaller connected pieces are below the
    resolution (slivers thinner than a cell) and count as debris (island -1,
    kept in the mesh so seams stay shared; ``metadata["debris_volume"]``
    says how much).  ``refine`` (``"dc"`` only): refine the cells where
    fragments crowd (module notes) so their corners come out exact, at some
    seconds per few hundred such cells; False keeps the one-vertex-per-cell
    lattice mesh (corners up to ~0.8 cells off where four or more fragments
    meet within a cell).  ``metadata`` also holds the shared ``evaluations``,
    ``pattern_evaluations``, ``cell_size`` and ``refined_regions``.

    ``cells`` (cell indices): mesh only those cells, on the part of the same
    lattice within ``HALO`` cells of them, each mesh identical to the one a
    call over all cells gives (so groups of cells meshed apart share their
    seams exactly); the others are left out.  Convex polytope cells
    (Voronoi, slices, bricks) narrow the lattice to the cells' neighbourhood;
    other patterns keep every lattice block near a wall (the same meshes, no
    less work).
    """
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"mesh_fragments: expected an SDF shape, got {type(shape).__name__}")
    if not isinstance(pattern, Pattern):
        raise ArgumentTypeError(
            f"mesh_fragments: expected a pattern (sf.voronoi(...), ...), got {type(pattern).__name__}"
        )
    if method not in ("dc", "nets"):
        raise ValueError(
            f"mesh_fragments: method must be 'dc' or 'nets' (marching cubes cannot share seams), got {method!r}"
        )
    if not (isinstance(uv_scale, (int, float)) and np.isfinite(uv_scale) and uv_scale > 0):
        raise ValueError(f"mesh_fragments: uv_scale must be a positive number of metres, got {uv_scale!r}")
    if min_island_volume is not None and not (
        isinstance(min_island_volume, (int, float)) and np.isfinite(min_island_volume) and min_island_volume >= 0
    ):
        raise ValueError(f"mesh_fragments: min_island_volume must be >= 0 (m^3), got {min_island_volume!r}")
    if not isinstance(refine, (bool, np.bool_)):
        raise ValueError(f"mesh_fragments: refine must be True or False, got {refine!r}")
    resolution = check_resolution(resolution)
    group = None if cells is None else check_cells(cells, pattern.n_cells)
    lat, centre = lattice(shape, pattern, resolution, bounds, dtype)
    within = None if group is None else _region(shape, pattern, lat, centre, group)
    lat.sample(lat.cull(within))
    lat.edges(normals=method == "dc")
    vpos, vlab, faces, elab, missing = lat.dual(use_qef=method == "dc", per_loop=False)
    if missing and group is None:  # a group's lattice ends in a halo of broken cells, left out below
        warnings.warn(
            f"mesh_fragments: {missing} lattice lookups found no samples; meshes may have holes", stacklevel=2
        )
    # faces[4 e + 2 side + j]: side 0 belongs to the edge's lower label
    side = (np.arange(len(faces)) // 2) % 2
    e = np.arange(len(faces)) // 4
    flab = elab[e, side]
    other = elab[e, 1 - side]
    ok = faces[:, 0] >= 0
    faces, flab, other, fedge = faces[ok], flab[ok], other[ok], e[ok]
    n_refined = 0
    if method == "dc" and len(faces):
        vbase = lat.arrays["vbase"]
        vcell = np.searchsorted(vbase, np.arange(len(vpos)), side="right") - 1
        v64 = vpos.astype(np.float64)
        if refine:
            blocks = lat.arrays["blocks"].astype(np.int64)
            cc = blocks[vcell // 64] * SUB + np.stack([vcell % 64 // 16, vcell % 16 // 4, vcell % 4], 1)
            got, n_refined, (ev, pev) = refine_crowded(lat, LatticeMesh(v64, vlab, faces, flab, other, fedge, cc))
            v64, vlab, faces, flab, other, fedge, cc = got.arrays()
            lat.evaluations += ev
            lat.pattern_evaluations += pev
            # one cell id per lattice cell, and one of its own per new vertex
            vcell = np.where(
                cc[:, 0] >= 0,
                (cc[:, 0] * (lat.n[1] + 1) + cc[:, 1]) * (lat.n[2] + 1) + cc[:, 2],
                -1 - np.arange(len(cc)),
            )
        verts = v64 + centre
        xp = lat.arrays["xp"].astype(np.float64) + centre
        nrm = lat.arrays["nrm"].astype(np.float64)
        got, n_split = split_junction_cells(
            LatticeMesh(verts, vlab, faces, flab, other, fedge, vcell), xp, nrm, elab, shape, pattern.evaluate, lat.h
        )
        verts, vlab, faces, flab, other, fedge, _ = got.arrays()
    else:
        verts = vpos.astype(np.float64) + centre
        n_split = 0
    if not len(faces):
        warnings.warn(
            "mesh_fragments: no surface found inside the bounds at this resolution; returning no fragments",
            stacklevel=2,
        )
        return []
    island = _islands(faces, len(verts))
    # islands below the resolution (slivers thinner than a cell, pinched
    # copies of a vertex) are debris: kept in the mesh, so every seam stays
    # shared, but not counted or split off as islands
    tri = verts[faces]  # (F, 3, 3)
    normal = _cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vol = np.einsum("ij,ij->i", tri[:, 0], normal) / 6.0  # = a . (b x c) / 6
    vol_of = np.bincount(island, vol, minlength=int(island.max()) + 1)
    limit = 2.0 * lat.h**3 if min_island_volume is None else float(min_island_volume)
    debris = vol_of[island] < limit
    island = np.where(debris, -1, island)
    debris_volume = np.bincount(flab[debris], vol[debris], minlength=int(flab.max()) + 1)
    uv = _uvs(tri, normal, flab, other, lat.h, float(uv_scale))
    meta = dict(
        evaluations=lat.evaluations,
        pattern_evaluations=lat.pattern_evaluations,
        cell_size=lat.h,
        method=method,
        min_island_volume=limit,
        junction_splits=n_split,
        refined_regions=n_refined,
    )
    out = _split(verts, vlab, faces, flab, other, island, uv, meta, debris_volume)
    if group is not None:
        mine = np.zeros(pattern.n_cells, bool)
        mine[group] = True
        out = [fm for fm in out if mine[fm.cell]]
    return out


HALO = 6
"""Lattice cells around a group of cells (``mesh_fragments(cells=...)``)
that are meshed too, so that every vertex and face of the group's cells
sees the same samples as on the whole lattice (its dual vertices, the faces
around its crossing edges and the junction splits reach two to three
cells; ``tests/meshing/test_fragments.py`` checks the meshes are identical)."""


def _region(shape: SDF, pattern: Pattern, lat, centre: np.ndarray, group: np.ndarray):
    """``within`` for :meth:`Lattice.cull`: the blocks within ``HALO``
    lattice cells of the cells ``group`` (local frame)."""
    from ..patterns.polytopes import polytope_balls
    from ..sampling.mass import cell_polytopes

    halo = HALO * lat.h
    polys = cell_polytopes(shape, pattern)
    if polys is None:  # not convex polytopes: a block away from the group's cells is one wholly inside another cell
        mine = np.zeros(pattern.n_cells, bool)
        mine[group] = True

        def within(centres: np.ndarray, half: float) -> np.ndarray:
            cid, wall = pattern.evaluate(centres + centre)
            return mine[cid] | (wall <= half + halo)

        return within
    planes, verts = polys
    cells = [int(c) for c in group if verts[c] is not None]
    if not cells:
        return lambda centres, half: np.zeros(len(centres), bool)
    unit = []
    for c in cells:
        pl = np.asarray(planes[c], float)
        norm = np.linalg.norm(pl[:, :3], axis=1, keepdims=True)
        # n . x <= o in the local frame, unit normals
        unit.append(np.column_stack([pl[:, :3] / norm, (pl[:, 3:] - pl[:, :3] @ centre[:, None]) / norm]))
    mids, rads = polytope_balls(verts, cells)
    mids = mids - centre

    def within(centres: np.ndarray, half: float) -> np.ndarray:
        out = np.zeros(len(centres), bool)
        tree = cKDTree(centres)
        reach = half + halo
        for pl, m, r in zip(unit, mids, rads, strict=True):
            near = np.asarray(tree.query_ball_point(m, r + reach), np.int64)
            near = near[~out[near]]
            if len(near):
                # within reach of every face plane of the cell (a superset of the points within reach of it)
                out[near[(centres[near] @ pl[:, :3].T - pl[:, 3]).max(axis=1) <= reach]] = True
        return out

    return within


def _islands(faces: np.ndarray, n_verts: int) -> np.ndarray:
    """Connected component of each face (vertices are never shared between
    fragments, so components never cross one)."""
    rows = np.concatenate([faces[:, 0], faces[:, 1]])
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = sp.coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_verts, n_verts))
    _, comp = connected_components(graph, directed=False)
    return comp[faces[:, 0]]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross is several times
    slower on many short rows)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


def _box_uv(p: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Box projection: drop the dominant axis of each face normal (u, v are
    the next two axes in cyclic order)."""
    ax = np.argmax(np.abs(normal), axis=1)
    rows = np.arange(len(p))[:, None]
    cols = np.arange(3)[None, :]
    uv = np.empty(p.shape[:2] + (2,), p.dtype)
    uv[:, :, 0] = p[rows, cols, ((ax + 1) % 3)[:, None]]
    uv[:, :, 1] = p[rows, cols, ((ax + 2) % 3)[:, None]]
    return uv


def _uvs(tri, normal, flab, other, h, scale) -> np.ndarray:
    """Per-corner UVs (F, 3, 2) of the triangles ``tri`` (F, 3, 3) with
    normals ``normal``: box projection, then one planar frame per flat crack."""
    uv = _box_uv(tri, normal)
    interior = np.flatnonzero(other >= 0)
    if len(interior):
        # one planar frame per unordered pair of cells, if that wall is flat
        a = np.minimum(flab[interior], other[interior]).astype(np.int64)
        b = np.maximum(flab[interior], other[interior]).astype(np.int64)
        key = a * (int(b.max()) + 1) + b
        order = np.argsort(key, kind="stable")
        bounds = np.flatnonzero(np.diff(key[order])) + 1
        for group in np.split(interior[order], bounds):
            pts = tri[group].reshape(-1, 3)
            c = pts.mean(axis=0)
            _, sv, vt = np.linalg.svd(pts - c, full_matrices=False)
            # flat if nine in ten corners lie within 0.05 h of the fitted plane
            # (a few vertices where several cells meet sit off it)
            if len(sv) < 3 or np.percentile(np.abs((pts - c) @ vt[2]), 90) > 0.05 * h:
                continue  # not flat: keep the box projection
            axes = vt[:2]
            # a frame that does not depend on the side: fix the signs
            for k in range(2):
                if axes[k][np.argmax(np.abs(axes[k]))] < 0:
                    axes[k] = -axes[k]
            uv[group] = np.einsum("fcj,kj->fck", tri[group] - c, axes) + c @ axes.T
    return (uv / scale).astype(np.float32)


def _split(verts, vlab, faces, flab, other, island, uv, meta, debris_volume) -> list[FragmentMesh]:
    vid = np.arange(len(vlab))
    order_v = vid[np.argsort(vlab, kind="stable")]
    labels_v, start_v = np.unique(vlab[order_v], return_index=True)
    rank = np.full(len(vlab), -1, np.int64)
    rank[order_v] = np.arange(len(order_v)) - np.repeat(start_v, np.diff(np.append(start_v, len(order_v))))
    order_f = np.argsort(flab, kind="stable")
    labels_f, start_f = np.unique(flab[order_f], return_index=True)
    end_f = np.append(start_f[1:], len(order_f))
    vstart = dict(zip(labels_v.tolist(), start_v.tolist(), strict=True))
    vend = dict(zip(labels_v.tolist(), np.append(start_v[1:], len(order_v)).tolist(), strict=True))
    out = []
    for lab, s0, s1 in zip(labels_f.tolist(), start_f, end_f, strict=True):
        fi = order_f[s0:s1]
        vi = order_v[vstart[lab] : vend[lab]]
        f_local = rank[faces[fi]]
        comp = island[fi]
        real = comp >= 0
        _, first = np.unique(comp[real], return_index=True)
        remap = {c: i for i, c in enumerate(comp[real][np.sort(first)].tolist())}
        remap[-1] = -1
        isl = np.array([remap[c] for c in comp.tolist()], np.int64)
        n_islands = len(remap) - 1
        m = trimesh.Trimesh(verts[vi], f_local, process=False)
        material = np.where(other[fi] >= 0, INTERIOR, EXTERIOR).astype(np.int8)
        info = dict(meta, cell=lab, debris_volume=float(debris_volume[lab]) if lab < len(debris_volume) else 0.0)
        m.metadata.update(info)
        out.append(FragmentMesh(int(lab), m, material, other[fi].astype(np.int64), isl, uv[fi], n_islands, info))
    return out
