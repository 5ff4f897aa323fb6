"""Vertex splits where one lattice cell holds two junctions of fragments.

Fragment meshing places one vertex per lattice cell, shared by every
fragment in the cell, so seams stay shared and meshes manifold.  Where a cell
holds two junctions (two Voronoi vertices, or one beside a corner of the
object), no single point lies on all the walls crossing the cell: the
vertex's distance to some of its crossing planes stays a good part of a
cell.  Such a cell's vertex is split in two:

1. its crossing planes are parted into two groups by two-means on the
   plane residuals, each group solved as its own quadric (points P1, P2);
2. every triangle at the cell's vertex follows its crossing edge's group,
   so in each fragment's fan of triangles around the vertex the two groups
   must form two arcs (else the cell is left alone);
3. where the fan changes group, across the spoke edge to a neighbour
   vertex w, a fill triangle (P1, w, P2) closes the gap.  Fills of the
   fragments around one spoke coincide pairwise, wound opposite ways, so
   the seam between two fragments stays shared; a fill with no partner
   faces the outside.

This is the vertex split of mesh simplification run backwards: it keeps
every fragment mesh closed and manifold.  It only applies where it lowers
the cell's worst plane residual to a fifth of what it was or less.
"""

from __future__ import annotations

import numpy as np

from .lattice_mesh import LatticeMesh

SPLIT_TOL = 0.05  # plane residual (cells) above which a cell with >= 3 fragments is split
MEANS_STEPS = 8
SPLIT_GAIN = 0.2  # a split must bring the cell's worst plane residual down to this fraction


# the point itself, the six axis directions and the eight diagonals (unit)
_PROBES = np.concatenate(
    [
        np.zeros((1, 3)),
        np.eye(3),
        -np.eye(3),
        np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) / 3**0.5,
    ]
)


def _solve(x: np.ndarray, n: np.ndarray, centre: np.ndarray, h: float) -> np.ndarray:
    """Least-squares point of the planes (x_i, n_i), eigenvalues under 1e-3
    of the largest dropped (minimum-norm offset from their mass point), kept
    within two cells of ``centre``."""
    mass = x.mean(axis=0)
    a = n.T @ n
    b = n.T @ np.einsum("ij,ij->i", n, x - mass)
    w, v = np.linalg.eigh(a)
    keep = w > 1e-3 * w.max()
    p = mass + v[:, keep] @ ((v[:, keep].T @ b) / w[keep])
    return np.clip(p, centre - 2.5 * h, centre + 2.5 * h)


def _two_means(x: np.ndarray, n: np.ndarray, p0: np.ndarray, centre: np.ndarray, h: float):
    """Two points and a 0/1 group per plane, from the planes' residuals at
    ``p0`` (the larger half starts the second group)."""
    r = np.abs(np.einsum("ij,ij->i", n, p0 - x))
    group = (r > np.median(r)).astype(np.int64)
    if group.min() == group.max():
        return None
    pts = None
    for _ in range(MEANS_STEPS):
        pts = [_solve(x[group == g], n[group == g], centre, h) for g in (0, 1)]
        res = np.stack([np.abs(np.einsum("ij,ij->i", n, pt - x)) for pt in pts], 1)
        near = np.stack([np.linalg.norm(x - pt, axis=1) for pt in pts], 1)
        # the smaller residual wins; ties (planes through both points, such
        # as a wall holding the edge between two junctions) go to the nearer
        new = np.where(np.abs(res[:, 0] - res[:, 1]) <= 1e-3 * h, np.argmin(near, 1), np.argmin(res, 1))
        if new.min() == new.max():
            return None
        if np.array_equal(new, group):
            break
        group = new
    return pts, group


def _fan(tris: np.ndarray, v: int) -> list[int] | None:
    """Indices (into ``tris``) of the triangles around vertex ``v`` in cyclic
    order, or None if they do not form one closed fan."""
    nxt = {}
    for i, t in enumerate(tris):
        k = int(np.flatnonzero(t == v)[0])
        a, b = int(t[(k + 1) % 3]), int(t[(k + 2) % 3])
        if a in nxt:
            return None
        nxt[a] = (b, i)
    start = next(iter(nxt))
    order, a = [], start
    for _ in range(len(nxt)):
        if a not in nxt:
            return None
        a, i = nxt[a]
        order.append(i)
        if a == start:
            break
    return order if len(order) == len(tris) and a == start else None


def _plan(tri_ids, copies, faces, fedge, verts, vlab, xp, nrm, elab, sdf, cells, h):
    """The split of one cell's vertex (copies ``copies``, triangles
    ``tri_ids``), checked, or None: the two points and, per copy, its fan of
    triangles, their groups and the spokes (fan index, neighbour vertex)
    where the group changes."""
    edges = np.unique(fedge[tri_ids])
    x, n = xp[edges], nrm[edges]
    p0 = verts[copies[0]]
    fit = _two_means(x, n, p0, p0, h)
    if fit is None:
        return None
    (p1, p2), group = fit
    pts = np.stack([p1, p2])
    before = np.abs(np.einsum("ij,ij->i", n, p0 - x)).max()
    after = np.abs(np.einsum("ij,ij->i", n, pts[group] - x)).max()
    if after > SPLIT_GAIN * before:
        return None
    # on the surface if the group has a surface crossing, else not outside;
    # not inside a pattern cell none of the group's crossings borders
    fv = sdf(pts)
    ids, wall = cells(pts)
    for g in (0, 1):
        labs = elab[edges[group == g]]
        miss = abs(fv[g]) if (labs < 0).any() else max(fv[g], 0.0)
        if int(ids[g]) not in set(labs[labs >= 0].tolist()):
            miss = max(miss, float(wall[g]))
        if miss > SPLIT_TOL * h:
            return None
    g_of_edge = dict(zip(edges.tolist(), group.tolist(), strict=True))
    plan = []
    for v in copies.tolist():
        tv = tri_ids[np.any(faces[tri_ids] == v, axis=1)]
        fan = _fan(faces[tv], v)
        if fan is None:
            return None
        tv = tv[fan]
        g = np.array([g_of_edge[int(fedge[t])] for t in tv.tolist()])
        changes = np.flatnonzero(g != np.roll(g, -1))  # between tv[i] and tv[i + 1]
        if len(changes) not in (0, 2):
            return None  # each group must be one arc of the fan
        spokes = []
        for i in changes.tolist():
            shared = set(faces[tv[i]].tolist()) & set(faces[tv[(i + 1) % len(tv)]].tolist())
            shared.discard(v)
            if len(shared) != 1:
                return None
            w = shared.pop()
            if np.linalg.norm(np.cross(verts[w] - p1, p2 - p1)) <= 1e-9 * h * h:
                return None  # a degenerate fill
            spokes.append((i, w))
        plan.append((v, tv, g, spokes))
    # each point within SPLIT_TOL of every fragment whose triangles it takes:
    # one of the probes about it lands in that fragment's pattern cell
    need = {(int(vlab[v]), gi) for v, _, g, _ in plan for gi in np.unique(g).tolist()}
    pid = cells((pts[:, None, :] + SPLIT_TOL * h * _PROBES[None]).reshape(-1, 3))[0].reshape(2, -1)
    if any(lab not in set(pid[gi].tolist()) for lab, gi in need):
        return None
    return p1, p2, plan


def split_junction_cells(mesh: LatticeMesh, xp, nrm, elab, sdf, cells, h) -> tuple[LatticeMesh, int]:
    """Split the vertices of cells holding two junctions (module notes).

    ``mesh``: world positions, ``vcell`` (V,) the lattice cell id of each
    vertex; ``xp`` / ``nrm`` (E, 3) crossing
    points (world) and unit normals, ``elab`` (E, 2) the labels at their ends
    (-1 outside), ``sdf`` the object's distance on (N, 3) world points,
    ``cells`` the pattern's (cell ids, wall distances) on them, ``h`` the cell
    size.  A split point must lie on the surface if its group has a surface
    crossing, else not outside the object, and not inside a pattern cell
    that none of its group's crossings borders.  Returns the new mesh (new
    faces have ``fedge`` -1; ``vcell`` as it was, new vertices -1) and the
    number of cells split.
    """
    verts, vlab, faces, flab, other, fedge, vcell = mesh.arrays()
    corner_v = faces.reshape(-1)
    corner_e = np.repeat(fedge, 3)
    resid = np.abs(np.einsum("ij,ij->i", nrm[corner_e], verts[corner_v] - xp[corner_e]))
    resid[corner_e < 0] = 0.0  # faces of refined regions (``refine.py``) have no lattice edge
    bad = resid > SPLIT_TOL * h
    if not bad.any():
        return mesh, 0
    # cells with a far plane, then those holding three or more fragments
    cell_of = vcell[corner_v]
    cand = np.unique(cell_of[bad])
    at = np.isin(cell_of, cand)
    corners_at = np.flatnonzero(at)
    pairs = np.unique(np.stack([cell_of[corners_at], vlab[corner_v[corners_at]]], 1), axis=0)
    ucell, nlab = np.unique(pairs[:, 0], return_counts=True)
    worst = np.zeros(len(ucell))
    np.maximum.at(worst, np.searchsorted(ucell, cell_of[corners_at]), resid[corners_at])
    flagged = np.flatnonzero(nlab >= 3)
    flagged = flagged[np.argsort(-worst[flagged], kind="stable")]  # worst first: neighbours of a split wait
    if not len(flagged):
        return mesh, 0
    inv = np.searchsorted(ucell, cell_of[corners_at])
    order = corners_at[np.argsort(inv, kind="stable")]
    starts = np.searchsorted(np.sort(inv, kind="stable"), np.arange(len(ucell) + 1))
    verts = verts.copy()
    faces = faces.copy()
    nv = len(verts)
    new_v, new_vlab = [], []
    fills, fill_lab = [], []
    done = 0
    # vertices of the triangles around a split cell: a cell touching them is
    # left alone, so no fan ever meets a fill
    locked = np.zeros(nv, bool)
    for c in flagged.tolist():
        corners = order[starts[c] : starts[c + 1]]  # corners at this cell's vertices
        tri_ids = np.unique(corners // 3)
        copies = np.unique(corner_v[corners])
        if locked[copies].any() or (fedge[tri_ids] < 0).any():
            continue
        split = _plan(tri_ids, copies, faces, fedge, verts, vlab, xp, nrm, elab, sdf, cells, h)
        if split is None:
            continue
        p1, p2, plan = split
        for v, tv, g, spokes in plan:
            if not spokes:
                verts[v] = p1 if g[0] == 0 else p2
                continue
            v2 = nv + len(new_v)
            new_v.append(p2)
            new_vlab.append(vlab[v])
            verts[v] = p1
            for t in tv[g == 1].tolist():
                faces[t][faces[t] == v] = v2
            for i, w in spokes:
                # wound so its edges pair with both triangles and the other fill
                fills.append((v, w, v2) if g[i] == 0 else (v2, w, v))
                fill_lab.append(vlab[v])
        ring = np.unique(faces[tri_ids])
        locked[ring[ring < nv]] = True
        done += 1
    if new_v:
        verts = np.concatenate([verts, np.array(new_v)])
        vlab = np.concatenate([vlab, np.array(new_vlab, vlab.dtype)])
    if fills:
        fills = np.array(fills, faces.dtype)
        fill_lab = np.array(fill_lab, flab.dtype)
        # pair coincident fills: the fragment across each is its partner's;
        # one without a partner faces the outside
        partner: dict[tuple, list[int]] = {}
        for i, p in enumerate(verts[fills]):
            partner.setdefault(tuple(sorted(map(bytes, p))), []).append(i)
        fill_other = np.full(len(fills), -1, other.dtype)
        for idx in partner.values():
            if len(idx) == 2:
                fill_other[idx[0]], fill_other[idx[1]] = fill_lab[idx[1]], fill_lab[idx[0]]
        faces = np.concatenate([faces, fills])
        flab = np.concatenate([flab, fill_lab])
        other = np.concatenate([other, fill_other])
        fedge = np.concatenate([fedge, np.full(len(fills), -1, fedge.dtype)])
    vcell = np.concatenate([vcell, np.full(len(verts) - len(vcell), -1, vcell.dtype)])
    return LatticeMesh(verts, vlab, faces, flab, other, fedge, vcell), done
