"""Collision shapes for rigid bodies: convex parts of fragment meshes.

pybullet collides convex hulls cheaply, but a fragment of a concave object
(a piece of the CSG scene around a bored hole) is far from its hull.  Where
the hull exceeds the fragment's volume by more than ``CONCAVE_TOLERANCE``,
the fragment is cut into convex parts.

The cutting is exact (manifold3d's plane splits close each cut with a cap):
the part whose hull exceeds it most is split by the best of six planes
(three principal axes of its vertices, each at a third and two thirds of
its extent; best = smallest sum of the two hulls), until the hulls together
exceed the fragment by at most the tolerance, or ``MAX_PARTS`` parts exist.
The hulls (the first test and the candidates' scores, twelve a cut) are
manifold3d's quickhull, which gives qhull's volumes in about half the time.
On the 19 fragments of README's "Break something" (12 of them concave) this
took 0.67 s and left the concave ones' hulls 12 % (median) and at most 15 %
above their volume; pybullet's V-HACD took 2.5-4.5 s there and returned one
part each (hulls up to 3.2x the fragment).  V-HACD remains the fallback for
meshes that are not closed manifolds (a user's open asset).

Only meshes come in and vertex sets go out; the fracture pipeline and the
physics world both use this module.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

MARGIN = 0.001
"""pybullet's default collision margin for convex hulls (m); hulls are inset by it."""
THIN_INSET = 0.45
"""A hull too thin for the margin is inset by this share of its depth, and padded back by as much."""
MIN_MARGIN = 1e-4
"""Smallest collision margin a body is given (m)."""
CONCAVE_TOLERANCE = 0.15
"""A hull more than this fraction larger than its fragment is cut into convex parts."""
MAX_PARTS = 16
"""Most convex parts one fragment gets."""
SPLIT_FRACTIONS = (1 / 3, 2 / 3)
"""Where along a part's principal axes the candidate cutting planes lie."""
SIMPLIFY = 1e-3
"""Detail (fraction of the mesh's diagonal) below which a mesh is simplified before it is cut."""
EXTREME_DIRECTIONS = 128
"""Directions along which :func:`extreme_points` keeps the farthest point."""
CLIP_TOLERANCE = 1e-5
"""A part at most this far (m) outside its cell is kept as it is (:func:`clip_parts`): the lattice's
wall vertices stray by float32 rounding, and so small an overlap pushes nothing apart."""
CLIP_ROUNDS = 16
"""Rounds of moving vertices onto the planes they are outside (:func:`clip_parts`)."""
INSET_TOLERANCE = 1e-3
"""An inset hull's faces may lie this fraction of the inset short of where they should
(float rounding and quickhull's merging of nearly coplanar faces); further short, the hull
is shrunk towards its centre instead."""
PLANE_TOLERANCE = 1e-6
"""A hull face with one of the hull's vertices further beyond it than this fraction of the
hull's diagonal is a sliver whose plane is noise, and bounds nothing (:func:`hulls_and_insets`)."""
MIN_PART = 1e-4
"""Parts below this fraction of the fragment's volume are not cut further."""

_LOG = logging.getLogger("sdf_fracture.collision")


def sphere_directions(k: int) -> np.ndarray:
    """``k`` unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


_EXTREME_DIRECTIONS = sphere_directions(EXTREME_DIRECTIONS)


def extreme_points(points: np.ndarray) -> np.ndarray:
    """The points of ``points`` farthest along each of ``EXTREME_DIRECTIONS``
    directions: hull vertices, so their hull lies inside the hull of all
    (for thousands of sampled points, qhull then costs a tenth)."""
    if len(points) <= EXTREME_DIRECTIONS:
        return points
    # directions by points, reduced along the contiguous axis (the transposed
    # product reduced down its columns is some 40x slower)
    return points[np.unique(np.argmax(_EXTREME_DIRECTIONS @ points.T, axis=1))]


def hull_mesh(points: np.ndarray) -> trimesh.Trimesh | None:
    """The convex hull of ``points`` (m) as a closed, outward mesh
    (manifold3d's quickhull: qhull's vertices, wound outward), or None for
    fewer than four points or a flat set."""
    return hulls_and_insets([points], None)[0][0]


def hull_and_inset(
    points: np.ndarray, margin: float | None
) -> tuple[trimesh.Trimesh | None, np.ndarray | None, float | None]:
    """:func:`hull_mesh` of ``points`` and, with a ``margin`` (m), its
    inset (:func:`inset_hull`) and the margin it was inset by;
    (None, None, None) for fewer than four points or a flat set."""
    return hulls_and_insets([points], margin)[0]


def hulls_and_insets(
    point_sets: Sequence[np.ndarray], margin: float | None
) -> list[tuple[trimesh.Trimesh | None, np.ndarray | None, float | None]]:
    """:func:`hull_and_inset` of every point set (m), with the per-face
    arithmetic of all of them done at once: a real-time fracture makes some
    forty small hulls, where per-call costs were much of the time (the 79
    hulls of 45 points of two real-time fractures: 45 ms by qhull's
    ``ConvexHull`` and ``HalfspaceIntersection`` one at a time, 29-31 ms here).

    Each hull is manifold3d's quickhull of the points; its inset is the
    intersection of its faces' halfspaces moved in by the margin, found as
    qhull's halfspace intersection finds it: the hull of the dual points
    ``n / (h - inset)`` (``h`` the face's distance from the hull's vertex
    centroid), whose faces ``m . q = k`` are the inset's vertices
    ``centre + m / k``."""
    hulls = [_hull(pts) for pts in point_sets]
    out: list[tuple[trimesh.Trimesh | None, np.ndarray | None, float | None]] = [
        (None, None, None) if hv is None else (trimesh.Trimesh(hv[0], hv[1], process=False), None, None) for hv in hulls
    ]
    live = [i for i, hv in enumerate(hulls) if hv is not None]
    if margin is None or not live:
        return out
    # every live hull's faces at once: planes, the centre's distance, the inset, the dual points
    verts = [hulls[i][0] for i in live]
    V, F, piece, voff, foff = _stack([hulls[i] for i in live])
    nv = np.diff(np.append(voff, len(V)))
    centre = np.add.reduceat(V, voff, axis=0) / nv[:, None]
    nrm, off = _planes(V, F)
    h = off - np.einsum("ij,ij->i", nrm, centre[piece])
    # a face bounds the hull when none of its vertices lies beyond it: quickhull
    # leaves slivers between nearly coplanar faces whose computed normal is off
    # (one of 4e-9 m^2 in a test had a vertex 0.9 mm beyond it) and faces of no area
    ok = np.isfinite(h)
    faces = [slice(foff[k], foff[k + 1] if k + 1 < len(live) else len(F)) for k in range(len(live))]
    for k, mine in enumerate(faces):
        v = verts[k]
        tol = PLANE_TOLERANCE * float(np.sqrt(((v.max(axis=0) - v.min(axis=0)) ** 2).sum()))
        with np.errstate(invalid="ignore"):
            ok[mine] &= (v @ nrm[mine].T - off[mine]).max(axis=0) <= tol
    depth = np.minimum.reduceat(np.where(ok, h, np.inf), foff)
    depth[~np.isfinite(depth)] = 0.0  # no face left to bound it: taken as flat
    inset = np.where(depth > 2 * margin, margin, THIN_INSET * depth)
    with np.errstate(invalid="ignore", divide="ignore"):
        dual = nrm / (h - inset[piece])[:, None]
    # the dual hulls one by one, then their faces at once: the inset's vertices
    duals: list[tuple[np.ndarray, np.ndarray] | None] = []
    for k, mine in enumerate(faces):
        q = dual[mine][ok[mine]]
        duals.append(_dual_hull(q) if depth[k] > 0 else None)
    done = [k for k, d in enumerate(duals) if d is not None]
    got: dict[int, np.ndarray] = {}
    if done:
        DV, DF, dpiece, _, _ = _stack([duals[k] for k in done])
        dn, do = _planes(DV, DF)
        keep = np.isfinite(do) & (do > 0)
        owner = np.asarray(done)[dpiece[keep]]
        pts = centre[owner] + dn[keep] / do[keep, None]
        # coplanar dual triangles give one vertex each: merged
        key = np.column_stack([owner, np.round(pts, 12)])
        order = np.lexsort(key.T[::-1])
        key, pts, owner = key[order], pts[order], owner[order]
        first = np.ones(len(key), bool)
        first[1:] = np.any(key[1:] != key[:-1], axis=1)
        pts, owner = pts[first], owner[first]
        cuts = np.searchsorted(owner, np.arange(len(live) + 1))
        got = {k: pts[cuts[k] : cuts[k + 1]] for k in done}
    for k, i in enumerate(live):
        v = verts[k]
        if not depth[k] > 0:
            out[i] = (out[i][0], v, MIN_MARGIN)
            continue
        g = got.get(k)
        if g is not None and len(g) >= 4:
            # every face the inset in, to INSET_TOLERANCE of it: a dual point
            # quickhull merged into a near neighbour (two nearly coplanar
            # faces) leaves its face's halfspace out, by 6e-8 m in a test
            mine = faces[k]
            sel = ok[mine]
            if (g @ nrm[mine][sel].T - off[mine][sel]).max() > -inset[k] * (1.0 - INSET_TOLERANCE):
                g = None
        else:
            g = None
        if g is None:  # qhull's halfspace intersection, more careful with nearly coplanar faces
            mine = faces[k]
            g = _halfspace_inset(nrm[mine][ok[mine]], off[mine][ok[mine]] - inset[k], centre[k])
        if g is None:  # shrink towards the centre instead, which moves every face in by >= inset
            g = centre[k] + (v - centre[k]) * (1.0 - inset[k] / depth[k])
        out[i] = (out[i][0], g, max(float(inset[k]), MIN_MARGIN))
    return out


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and outward triangles of the hull of ``points`` (manifold3d's
    quickhull), or None for fewer than four, non-finite or flat points."""
    import manifold3d

    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1:] != (3,) or len(pts) < 4 or not np.isfinite(pts).all():
        return None
    h = manifold3d.Manifold.hull_points(np.ascontiguousarray(pts))
    if h.is_empty():  # flat (or thinner than manifold's tolerance)
        return None
    m = h.to_mesh64()
    return np.array(m.vert_properties[:, :3], float), np.array(m.tri_verts, np.int64)


def _dual_hull(dual: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`_hull` of an inset's dual points (its own name, for tests to make it fail)."""
    return _hull(dual)


def _halfspace_inset(nrm: np.ndarray, off: np.ndarray, centre: np.ndarray) -> np.ndarray | None:
    """The vertices of ``nrm . x <= off`` around ``centre`` by qhull's
    halfspace intersection (the fallback of :func:`hulls_and_insets`), None where qhull gives up."""
    try:
        return HalfspaceIntersection(np.column_stack([nrm, -off]), centre).intersections
    except (QhullError, ValueError):
        return None


def _stack(meshes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """The meshes as one: vertices, faces (renumbered), each face's mesh, and
    where each mesh's vertices and faces start."""
    nv = np.array([len(v) for v, _ in meshes])
    nf = np.array([len(f) for _, f in meshes])
    voff = np.concatenate([[0], np.cumsum(nv)[:-1]])
    foff = np.concatenate([[0], np.cumsum(nf)[:-1]])
    V = np.concatenate([v for v, _ in meshes])
    F = np.concatenate([f for _, f in meshes]) + np.repeat(voff, nf)[:, None]
    return V, F, np.repeat(np.arange(len(meshes)), nf), voff, foff


def _planes(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward normals ``n`` and offsets ``o`` (``n . p = o`` on the
    face) of counter-clockwise triangles; NaN rows for faces of no area."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    u, w = b - a, c - a
    # the cross product written out (np.cross costs more than the rest on small arrays)
    cr = np.stack(
        [
            u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1],
            u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2],
            u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0],
        ],
        axis=1,
    )
    length = np.sqrt(np.einsum("ij,ij->i", cr, cr))
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = cr / np.where(length > 0, length, np.nan)[:, None]
    return nrm, np.einsum("ij,ij->i", nrm, a)


def inset_hull(points: np.ndarray, margin: float) -> np.ndarray:
    """Vertices of the convex hull of ``points`` with every face moved
    ``margin`` inward, or less where the hull is too thin for that
    (:func:`inset_and_margin` says how much); the points as they are if
    they are flat."""
    return inset_and_margin(points, margin)[0]


def inset_and_margin(points: np.ndarray, margin: float) -> tuple[np.ndarray, float]:
    """:func:`inset_hull` of ``points`` and the margin (m) it was inset by:
    ``margin``, or ``THIN_INSET`` of the depth of a hull whose centre lies
    within ``2 margin`` of a face (at least ``MIN_MARGIN``), so that the
    physics engine padding the inset by that margin puts its surface back
    where the hull's is (padded by the full margin, a 2 mm sliver lying on
    the ground would start 1 mm into it and jump); the points and
    ``MIN_MARGIN`` for a flat set (as little padding as there can be)."""
    _, inset, used = hulls_and_insets([points], margin)[0]
    if inset is None:
        return np.asarray(points, float), MIN_MARGIN
    return inset, used


@dataclass(frozen=True)
class BodyShape:
    """What a rigid body is built from, in its principal frame (body
    coordinates ``(p - center_of_mass) @ axes`` for a world point ``p``).

    ``center_of_mass`` (3,) world m; ``axes`` (3, 3) the principal axes as
    columns (a rotation); ``moments`` (3,) the principal moments (kg m^2);
    ``orientation`` (4,) the quaternion (x, y, z, w) of ``axes``; ``hulls``
    the convex parts' vertices in body coordinates (m), each hull inset by
    its entry of ``margins`` (m), the collision margin the physics engine
    must pad it by.  ``hulls[0]`` is the base; the others (the links of a
    compound) all take the full margin.
    """

    center_of_mass: np.ndarray
    axes: np.ndarray
    moments: np.ndarray
    orientation: np.ndarray
    hulls: list[np.ndarray]
    margins: list[float]


def quaternion(axes: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of the rotation matrix ``axes``:
    scipy's ``Rotation.from_matrix(axes).as_quat()`` (the same choice of the
    largest of the trace and the diagonal, bitwise the same on 2000 random
    rotations) without its per-call cost (some 0.1 ms)."""
    m = np.asarray(axes, float)
    d = np.array([m[0, 0], m[1, 1], m[2, 2], m[0, 0] + m[1, 1] + m[2, 2]])
    k = int(np.argmax(d))
    q = np.empty(4)
    if k == 3:
        q[:] = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 1 + d[3]
    else:
        i, j, l = k, (k + 1) % 3, (k + 2) % 3
        q[i], q[j], q[l], q[3] = 1 - d[3] + 2 * m[i, i], m[j, i] + m[i, j], m[l, i] + m[i, l], m[l, j] - m[j, l]
    return q / np.linalg.norm(q)


def body_shape(
    frame: tuple[np.ndarray, np.ndarray, np.ndarray],
    parts: list[np.ndarray],
    margin: float = MARGIN,
    insets: list[tuple[np.ndarray, float] | None] | None = None,
) -> BodyShape:
    """The :class:`BodyShape` of a body with principal ``frame`` (centre of
    mass, axes, moments: ``MassProperties.principal_frame``) and convex
    ``parts`` (world vertex sets, m), each hull inset by ``margin`` (m) so
    that the physics engine's collision margin puts its surface back where
    the part's is (less for a hull too thin for it: :func:`inset_and_margin`).
    ``insets``: per part its inset hull (world m) and the margin it was inset
    by, where already known (:func:`hull_and_inset`)."""
    com, axes, moments = frame
    hulls, margins = [], []
    for k, verts in enumerate(parts):
        known = None if insets is None else insets[k]
        if known is not None:
            hulls.append((np.asarray(known[0], float) - com) @ axes)
            margins.append(float(known[1]))
            continue
        local = (np.asarray(verts, float) - com) @ axes
        inset, used = inset_and_margin(local, margin) if len(local) >= 4 else (local, MIN_MARGIN)
        hulls.append(inset)
        margins.append(float(used))
    if len(hulls) > 1:
        # pybullet gives a body's own margin to its base alone (a link keeps the
        # default): the thickest part is the base, and a part too thin for the
        # full margin is left out of the links, where it would stand out of the
        # fragment by up to the margin (it is thinner than twice the margin)
        order = sorted(range(len(hulls)), key=lambda k: (-margins[k], -float(np.prod(np.ptp(hulls[k], axis=0)))))
        keep = [order[0]] + [k for k in order[1:] if margins[k] >= margin]
        hulls, margins = [hulls[k] for k in keep], [margins[k] for k in keep]
    return BodyShape(com, axes, moments, quaternion(axes), hulls, margins)


def project(sdf: Callable[[np.ndarray], np.ndarray], points: np.ndarray, steps: int = 3) -> np.ndarray:
    """``points`` moved onto the zero set of ``sdf`` by Newton steps along
    its numpy gradient (a mesh vertex a fraction of a cell off the surface
    would make a hull poke through the ground or a neighbour)."""
    p = np.array(points, float)
    eps = 1e-6 * max(float(np.ptp(p, axis=0).max()), 1e-9)
    # the point and its six central-difference neighbours in one evaluation
    k = np.concatenate([np.zeros((1, 3)), np.eye(3) * eps, -np.eye(3) * eps])
    n = len(p)
    for _ in range(steps):
        v = np.asarray(sdf((p[None] + k[:, None]).reshape(-1, 3)), float).reshape(7, n)
        f = v[0]
        g = ((v[1:4] - v[4:7]) / (2 * eps)).T
        g2 = np.einsum("ij,ij->i", g, g)
        ok = g2 > 1e-12
        p[ok] -= (f[ok] / g2[ok])[:, None] * g[ok]
    return p


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level prints (V-HACD reports its progress on stdout)."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _vhacd(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    import pybullet as pb

    client = pb.connect(pb.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            src, dst, logf = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
            mesh.export(src)
            with _quiet_stdout():
                pb.vhacd(src, dst, logf, resolution=50000, physicsClientId=client)
            parts = trimesh.load(dst, force="scene", process=False)
            geoms = [g for g in parts.geometry.values() if len(g.vertices) >= 4]
    finally:
        pb.disconnect(client)
    return [np.asarray(g.vertices, float) for g in geoms] or [np.asarray(mesh.vertices, float)]


class _Part:
    """A closed piece of the fragment with its hull."""

    def __init__(self, solid) -> None:
        self.solid = solid
        self.volume = float(solid.volume())
        hull = solid.hull()
        self.hull_volume = float(hull.volume())
        self.hull_vertices = np.asarray(hull.to_mesh().vert_properties[:, :3], float)

    @property
    def excess(self) -> float:
        return self.hull_volume - self.volume


def _manifold(mesh: trimesh.Trimesh):
    import manifold3d

    try:
        solid = manifold3d.Manifold(
            manifold3d.Mesh(
                vert_properties=np.ascontiguousarray(mesh.vertices, np.float32),
                tri_verts=np.ascontiguousarray(mesh.faces, np.uint32),
            )
        )
    except manifold3d.ManifoldError:  # open or non-manifold
        return None
    if solid.status() != manifold3d.Error.NoError or solid.is_empty():
        return None
    # collision needs no detail finer than 1e-3 of the size: merge the many
    # coplanar triangles of a lattice mesh first (each cut costs O(triangles);
    # a 24,800-triangle fragment keeps 1,836, its volume within 5e-5)
    return solid.simplify(SIMPLIFY * float(np.linalg.norm(mesh.extents)))


def _hull_volume(points: np.ndarray) -> float:
    """The volume (m^3) of the points' hull; 0 when they span no volume.
    Manifold's quickhull: the same volumes as qhull's (to ~1e-15) in half
    the time, which matters for the cut candidates' scores."""
    import manifold3d

    if len(points) < 4:
        return 0.0
    return float(manifold3d.Manifold.hull_points(np.ascontiguousarray(points, float)).volume())


_SCORE_DIRECTIONS = sphere_directions(64)


def _extremes(points: np.ndarray) -> np.ndarray:
    """The points farthest along each of 64 directions (their hull: the
    points' hull to a few per cent, at a third of its cost)."""
    if len(points) <= len(_SCORE_DIRECTIONS):
        return points
    return points[np.unique(np.argmax(_SCORE_DIRECTIONS @ points.T, axis=1))]


def _split(part: _Part, total: float) -> tuple[_Part, _Part] | None:
    """The best cut of ``part`` (smallest sum of the two hulls), or None
    when no candidate plane makes the hulls smaller.  Candidates are scored
    by the exact hulls of the two sides (quickhull over the part's vertices
    on that side and its edges' crossings of the plane); only the winner is cut
    as a solid."""
    mesh = part.solid.to_mesh()
    verts = np.asarray(mesh.vert_properties[:, :3], float)
    tris = np.asarray(mesh.tri_verts, np.int64)
    # unique edges as one integer key each (row-wise np.unique sorts far slower)
    pairs = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    nv = max(len(verts), 1)
    keys = np.unique(pairs[:, 0] * nv + pairs[:, 1])
    edges = np.stack([keys // nv, keys % nv], axis=1)
    centred = verts - verts.mean(axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    best, best_score = None, part.hull_volume * (1.0 - 1e-3)
    for axis in axes.T[::-1]:  # the longest axis first
        t = verts @ axis
        lo, hi = float(t.min()), float(t.max())
        for frac in SPLIT_FRACTIONS:
            cut = lo + frac * (hi - lo)
            # the cut solid's vertices: the part's on that side and where its edges cross the plane
            ta, tb = t[edges[:, 0]] - cut, t[edges[:, 1]] - cut
            cross = edges[(ta < 0) != (tb < 0)]
            w = (t[cross[:, 0]] - cut) / (t[cross[:, 0]] - t[cross[:, 1]])
            ring = verts[cross[:, 0]] + w[:, None] * (verts[cross[:, 1]] - verts[cross[:, 0]])
            score = _hull_volume(_extremes(np.vstack([verts[t >= cut], ring]))) + _hull_volume(
                _extremes(np.vstack([verts[t < cut], ring]))
            )
            if score < best_score:
                best, best_score = (axis, cut), score
    if best is None:
        return None
    a, b = part.solid.split_by_plane(best[0], best[1])
    if a.is_empty() or b.is_empty():
        return None
    children = _Part(a), _Part(b)
    if min(c.volume for c in children) < MIN_PART * total:
        return None
    return children


def convex_decomposition(
    mesh: trimesh.Trimesh, tolerance: float = CONCAVE_TOLERANCE, max_parts: int = MAX_PARTS
) -> list[np.ndarray]:
    """Vertex sets (m) of convex parts whose hulls together exceed the
    closed ``mesh``'s volume by at most ``tolerance`` of it (or
    ``max_parts`` parts; see the module notes).  Meshes that are not closed
    manifolds go to V-HACD instead."""
    solid = _manifold(mesh)
    if solid is None:
        _LOG.info("collision: mesh is not a closed manifold; V-HACD instead of exact cuts")
        return _vhacd(mesh)
    parts = [_Part(solid)]
    total = parts[0].volume
    while len(parts) < max_parts:
        if sum(p.hull_volume for p in parts) <= (1.0 + tolerance) * total:
            break
        order = sorted(range(len(parts)), key=lambda i: -parts[i].excess)
        for i in order:
            if parts[i].volume < MIN_PART * total:
                continue
            children = _split(parts[i], total)
            if children is not None:
                parts[i : i + 1] = children
                break
        else:
            break  # no part can be cut to any gain
    return [p.hull_vertices for p in parts]


def convex_parts(
    mesh: trimesh.Trimesh,
    tolerance: float = CONCAVE_TOLERANCE,
    sdf: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[np.ndarray]:
    """Vertex sets (world, m) of the convex collision parts of a closed,
    outward mesh: its hull (vertices projected onto ``sdf`` when given: the
    SDF of this piece alone), or :func:`convex_decomposition` when the hull
    is more than ``tolerance`` larger than the mesh."""
    import manifold3d

    verts = np.asarray(mesh.vertices, float)
    hull = manifold3d.Manifold.hull_points(np.ascontiguousarray(verts)) if len(verts) >= 4 else None
    if hull is None or hull.is_empty():  # flat, or fewer than four points
        return [verts]
    if hull.volume() <= (1.0 + tolerance) * max(mesh.volume, 1e-30):
        v = np.array(hull.to_mesh64().vert_properties[:, :3], float)  # a subset of ``verts``
        return [project(sdf, v) if sdf is not None else v]
    return convex_decomposition(mesh, tolerance)


def clip_parts(parts: Sequence[np.ndarray], planes: np.ndarray) -> list[np.ndarray]:
    """Each convex part (vertex set, m) brought inside the convex cell
    ``planes`` (rows ``(n, o)``: ``n . p <= o``, world m).  A fragment's mesh
    can stray from its cell by up to half a lattice cell where walls meet
    (at resolution 16 on the fuzz suite's scenes: 5 cm of a 1.5 m object),
    and the simplified solid its convex parts are cut from by a millimetre
    or two; neighbours' hulls would then start interpenetrated and be pushed
    apart at rest.  Every vertex outside is moved onto the plane it is
    furthest outside, a few rounds (the hull of a part that pokes out by
    ``d`` shrinks back by about ``d``, far cheaper than qhull's halfspace
    intersection), and a part still outside after
    ``CLIP_ROUNDS`` (far out across a corner) is intersected exactly.  Parts within ``CLIP_TOLERANCE``
    are kept as they are; a part wholly outside one plane is dropped (all of
    them: the parts unchanged)."""
    planes = np.asarray(planes, float)
    norm = np.linalg.norm(planes[:, :3], axis=1)
    unit, off = planes[:, :3] / norm[:, None], planes[:, 3] / norm
    out = []
    for verts in parts:
        v = np.array(verts, float)
        over = v @ unit.T - off
        if not len(v) or over.max() <= CLIP_TOLERANCE:
            out.append(v)
            continue
        if (over > CLIP_TOLERANCE).all(axis=0).any():
            continue  # wholly outside the cell
        for _ in range(CLIP_ROUNDS):
            j = np.argmax(over, axis=1)
            d = over[np.arange(len(v)), j]
            bad = d > 0
            if not bad.any():
                break
            v[bad] -= d[bad, None] * unit[j[bad]]
            over = v @ unit.T - off
        if over.max() > CLIP_TOLERANCE:  # far out across a corner: the exact intersection
            v = _clip_exact(np.asarray(verts, float), planes)
        if v is not None:
            out.append(v)
    return out or [np.asarray(v, float) for v in parts]


def _clip_exact(verts: np.ndarray, planes: np.ndarray) -> np.ndarray | None:
    """The vertices of hull(``verts``) ∩ ``planes`` by qhull's halfspace
    intersection; None when that is empty, ``verts`` when qhull gives up."""
    from ..patterns.polytopes import clip_polytope

    try:
        hull = ConvexHull(verts)
    except QhullError:  # flat: nothing to collide with
        return verts
    own = np.column_stack([hull.equations[:, :3], -hull.equations[:, 3]])
    inner = ((verts @ planes[:, :3].T - planes[:, 3]) <= 0).all(axis=1)
    got = clip_polytope(
        np.vstack([own, planes]),
        verts.min(axis=0),
        verts.max(axis=0),
        inside=verts[inner].mean(axis=0) if inner.any() else verts.mean(axis=0),
    )
    return None if got is None else np.unique(np.round(got[0], 12), axis=0)


def collision_parts(
    meshes: Sequence[trimesh.Trimesh],
    tolerance: float = CONCAVE_TOLERANCE,
    sdfs: Sequence[Callable[[np.ndarray], np.ndarray] | None] | None = None,
) -> list[list[np.ndarray]]:
    """:func:`convex_parts` of every mesh; ``sdfs[i]`` (or None) is the SDF
    that describes mesh ``i`` alone."""
    sdfs = [None] * len(meshes) if sdfs is None else list(sdfs)
    if len(sdfs) != len(meshes):
        raise ValueError(f"collision_parts: {len(meshes)} meshes but {len(sdfs)} SDFs")
    return [convex_parts(m, tolerance, s) for m, s in zip(meshes, sdfs, strict=True)]


__all__ = [
    "CONCAVE_TOLERANCE",
    "MARGIN",
    "MAX_PARTS",
    "BodyShape",
    "body_shape",
    "clip_parts",
    "collision_parts",
    "convex_decomposition",
    "convex_parts",
    "extreme_points",
    "hull_and_inset",
    "hull_mesh",
    "hulls_and_insets",
    "inset_and_margin",
    "inset_hull",
    "project",
    "quaternion",
]
