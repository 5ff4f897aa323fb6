"""Sparse dual contouring of an SDF.

Evaluation is hierarchical and follows the surface: blocks of 32 cells, then
sub-blocks of 4, are kept only where ``|f(centre)| <= L * half-diagonal``
(L: the shape's Lipschitz bound), so no block that can hold surface is
dropped and nothing dense is ever allocated.  The field is sampled once per
lattice point of the kept sub-blocks.  Every lattice edge whose ends differ
in sign gets a crossing point (linear interpolation, then one secant step)
and a normal (tetrahedral finite differences); every cell touching such an
edge gets one vertex, and every crossing edge one quad of the four cells
around it, so the mesh is closed wherever the surface lies inside the bounds.

``method="dc"`` places each vertex at the minimiser of the quadric error of
its cell's crossing planes (truncated eigen-solve about the mass point, then
clamped to the cell): flat faces stay flat and sharp edges and corners stay
sharp.  ``method="nets"`` (surface nets) uses the mass point: smooth and
robust, rounding sharp features by O(h).

Work happens in a frame centred on the bounds so float32 keeps its precision
far from the origin.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import trimesh

from ..backends.taichi_backend import evaluate_taichi
from ..sdf.node import SDF

_TOP = 32  # cells per top-level block side
_SUB = 4  # cells per sub-block side


class _Field:
    """The shape in the local frame, counting evaluations."""

    def __init__(self, shape: SDF, centre: np.ndarray, dtype: str):
        self.local = shape.translate(-centre)
        self.dtype = dtype
        self.evaluations = 0

    def __call__(self, pts: np.ndarray) -> np.ndarray:
        self.evaluations += len(pts)
        if not len(pts):
            return np.zeros(0)
        return evaluate_taichi(self.local, pts, self.dtype).astype(np.float64)


def _check_bounds(shape: SDF, bounds: Any) -> tuple[np.ndarray, np.ndarray]:
    if bounds is None:
        if not shape.bounded:
            raise ValueError("mesh: the shape is unbounded; pass bounds=((x0, y0, z0), (x1, y1, z1)) to mesh it")
        lo, hi = (np.asarray(b, float) for b in shape.bounds)
    else:
        try:
            lo, hi = (np.asarray(b, float).reshape(3) for b in bounds)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bounds must be ((x0, y0, z0), (x1, y1, z1)), got {bounds!r}") from exc
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ValueError(f"bounds must be finite with hi > lo on every axis, got {bounds!r}")
    return lo, hi


def _active_blocks(field: _Field, lo: np.ndarray, h: float, n: np.ndarray, lipschitz: float) -> np.ndarray:
    """Integer coordinates (M, 3) of the sub-blocks that may hold surface."""
    slack = 1.001
    nb = -(-n // _TOP)
    top = np.stack(np.meshgrid(*(np.arange(k) for k in nb), indexing="ij"), -1).reshape(-1, 3)
    half = math.sqrt(3) * _TOP * h / 2
    f = field(lo + (top + 0.5) * _TOP * h)
    top = top[np.abs(f) <= lipschitz * half * slack + 1e-6 * h]
    per = _TOP // _SUB
    off = np.stack(np.meshgrid(*(np.arange(per),) * 3, indexing="ij"), -1).reshape(-1, 3)
    subs = (top[:, None, :] * per + off[None]).reshape(-1, 3)
    subs = subs[np.all(subs * _SUB < n, axis=1)]
    half = math.sqrt(3) * _SUB * h / 2
    f = field(lo + (subs + 0.5) * _SUB * h)
    return subs[np.abs(f) <= lipschitz * half * slack + 1e-6 * h]


def mesh(
    shape: SDF,
    resolution: int = 256,
    method: str = "dc",
    bounds: Any = None,
    *,
    dtype: str = "f32",
) -> trimesh.Trimesh:
    """Triangle mesh of the surface of ``shape`` (see the module notes).

    ``resolution``: cells along the longest side of ``bounds`` (default the
    shape's bounds; required for unbounded shapes).  Returns a watertight,
    outward-wound ``trimesh.Trimesh`` in world coordinates (metres);
    ``mesh.metadata`` holds ``evaluations`` (field evaluations spent) and
    ``cell_size``.  A shape with no surface inside the bounds gives an empty
    mesh and a warning.
    """
    if not isinstance(shape, SDF):
        raise ValueError(f"mesh: expected an SDF shape, got {type(shape).__name__}")
    if method not in ("dc", "nets"):
        raise ValueError(f"mesh: method must be 'dc' or 'nets', got {method!r}")
    if not isinstance(resolution, (int, np.integer)) or isinstance(resolution, bool) or not 2 <= resolution <= 8192:
        raise ValueError(f"mesh: resolution must be an integer in [2, 8192], got {resolution!r}")
    lo, hi = _check_bounds(shape, bounds)
    centre = (lo + hi) / 2
    h = float(np.max(hi - lo)) / int(resolution)
    # one padding cell all round so a surface on the bounds still closes
    n = np.ceil((hi - lo) / h - 1e-9).astype(np.int64) + 2
    lo_local = (lo - centre) - h
    field = _Field(shape, centre, dtype)
    subs = _active_blocks(field, lo_local, h, n, shape.lipschitz)
    faces, verts = _contour(field, subs, lo_local, h, n, method)
    out = trimesh.Trimesh(verts + centre, faces, process=False)
    out.metadata.update(evaluations=field.evaluations, cell_size=h, method=method)
    if not len(faces):
        warnings.warn("mesh: the shape has no surface inside the bounds; returning an empty mesh", stacklevel=2)
    return out


def _contour(
    field: _Field, subs: np.ndarray, lo: np.ndarray, h: float, n: np.ndarray, method: str
) -> tuple[np.ndarray, np.ndarray]:
    if not len(subs):
        return np.zeros((0, 3), np.int64), np.zeros((0, 3))
    stride = np.array([(n[1] + 1) * (n[2] + 1), n[2] + 1, 1], np.int64)
    # --- lattice samples of the kept sub-blocks --------------------------
    r = np.arange(_SUB + 1)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    pts = (subs[:, None, :] * _SUB + off[None]).reshape(-1, 3)
    keys = np.unique(pts @ stride)
    coords = np.stack([keys // stride[0], (keys // stride[1]) % (n[1] + 1), keys % (n[2] + 1)], 1)
    values = field(lo + coords * h)
    inside = values < 0

    # --- sign-changing lattice edges ---------------------------------------
    edge_key, edge_axis, a_val, b_val, a_in = [], [], [], [], []
    for axis in range(3):
        nxt = keys + stride[axis]
        j = np.searchsorted(keys, nxt)
        ok = (j < len(keys)) & (keys[np.minimum(j, len(keys) - 1)] == nxt)
        ok &= coords[:, axis] < n[axis]
        i = np.flatnonzero(ok)
        j = j[i]
        cross = inside[i] != inside[j]
        i, j = i[cross], j[cross]
        edge_key.append(keys[i])
        edge_axis.append(np.full(len(i), axis))
        a_val.append(values[i])
        b_val.append(values[j])
        a_in.append(inside[i])
    ek = np.concatenate(edge_key)
    ax = np.concatenate(edge_axis)
    fa, fb = np.concatenate(a_val), np.concatenate(b_val)
    ain = np.concatenate(a_in)
    if not len(ek):
        return np.zeros((0, 3), np.int64), np.zeros((0, 3))
    ec = np.stack([ek // stride[0], (ek // stride[1]) % (n[1] + 1), ek % (n[2] + 1)], 1)
    unit = np.eye(3)[ax]
    p0 = lo + ec * h
    # crossing: linear interpolation, then one secant step on the bracket
    t = np.clip(fa / (fa - fb), 0.0, 1.0)
    ft = field(p0 + (t * h)[:, None] * unit)
    same_a = (ft < 0) == ain
    t_lo = np.where(same_a, t, 0.0)
    f_lo = np.where(same_a, ft, fa)
    t_hi = np.where(same_a, 1.0, t)
    f_hi = np.where(same_a, fb, ft)
    denom = f_lo - f_hi
    t2 = np.where(np.abs(denom) > 0, t_lo + (t_hi - t_lo) * f_lo / np.where(denom == 0, 1, denom), t)
    t = np.clip(t2, t_lo, t_hi)
    xp = p0 + (t * h)[:, None] * unit
    normals = _gradient(field, xp, 0.05 * h)

    # --- one vertex per cell touching a crossing edge ------------------------
    b_axis = (ax + 1) % 3
    c_axis = (ax + 2) % 3
    ring = [(0, 0), (1, 0), (1, 1), (0, 1)]  # counter-clockwise seen from +axis
    quad_cells = []
    for db, dc in ring:
        c = ec.copy()
        c[np.arange(len(c)), b_axis] -= db
        c[np.arange(len(c)), c_axis] -= dc
        quad_cells.append(c @ stride)
    quad_cells = np.stack(quad_cells, 1)  # (E, 4) cell keys (lower corner)
    cells, inverse = np.unique(quad_cells.reshape(-1), return_inverse=True)
    quads = inverse.reshape(-1, 4)
    owner = quads.reshape(-1)
    count = np.bincount(owner, minlength=len(cells)).astype(float)
    xp4 = np.repeat(xp, 4, axis=0)
    mass = np.stack([np.bincount(owner, xp4[:, k], len(cells)) for k in range(3)], 1) / count[:, None]
    cell_lo = lo + np.stack([cells // stride[0], (cells // stride[1]) % (n[1] + 1), cells % (n[2] + 1)], 1) * h
    if method == "dc":
        verts = _qef(owner, np.repeat(normals, 4, axis=0), xp4, mass, len(cells))
        verts = np.clip(verts, cell_lo, cell_lo + h)
    else:
        verts = mass

    # --- faces: two triangles per quad, outward, split on the shorter diagonal
    q = np.where(ain[:, None], quads, quads[:, ::-1])
    d02 = np.linalg.norm(verts[q[:, 0]] - verts[q[:, 2]], axis=1)
    d13 = np.linalg.norm(verts[q[:, 1]] - verts[q[:, 3]], axis=1)
    split = d02 <= d13
    t1 = np.where(split[:, None], q[:, [0, 1, 2]], q[:, [0, 1, 3]])
    t2 = np.where(split[:, None], q[:, [0, 2, 3]], q[:, [1, 2, 3]])
    faces = np.concatenate([t1, t2])
    return faces.astype(np.int64), verts


def _gradient(field: _Field, p: np.ndarray, eps: float) -> np.ndarray:
    """Unit gradients at ``p`` from four tetrahedral samples."""
    k = np.array([[1, -1, -1], [-1, -1, 1], [-1, 1, -1], [1, 1, 1]], float)
    vals = field((p[:, None, :] + eps * k[None]).reshape(-1, 3)).reshape(-1, 4)
    g = vals @ k
    norm = np.linalg.norm(g, axis=1, keepdims=True)
    return g / np.where(norm > 0, norm, 1.0)


def _qef(owner: np.ndarray, normals: np.ndarray, points: np.ndarray, mass: np.ndarray, n_cells: int) -> np.ndarray:
    """Per-cell minimiser of sum (n . (x - p))^2 about the mass point, with
    eigenvalues below 10% of the largest truncated (a flat cell stays at its
    mass point along the face)."""
    ata = np.zeros((n_cells, 3, 3))
    atb = np.zeros((n_cells, 3))
    rel = points - mass[owner]
    d = np.einsum("ij,ij->i", normals, rel)
    for i in range(3):
        atb[:, i] = np.bincount(owner, normals[:, i] * d, n_cells)
        for j in range(i, 3):
            ata[:, i, j] = np.bincount(owner, normals[:, i] * normals[:, j], n_cells)
            ata[:, j, i] = ata[:, i, j]
    w, v = np.linalg.eigh(ata)
    keep = w > 0.1 * w[:, -1:]
    inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    x = np.einsum("nij,nj,nkj,nk->ni", v, inv, v, atb)
    return mass + x
