"""Sparse meshing of an SDF's surface: marching cubes, dual contouring,
surface nets.

All three share the sparse lattice of ``sparse.py``: field evaluations and
memory follow the surface area, never the volume.

- ``"mc"`` (default, robust): one vertex per crossing edge (refined by a
  secant step, so it lies on the surface to second order), triangles from
  generated marching-cubes tables whose face rule makes every mesh closed
  and manifold.  Rounds sharp edges by O(h).
- ``"dc"``: dual contouring.  One vertex per marching-cubes loop of a cell
  (so two sheets through one cell stay apart and the mesh stays manifold),
  placed at the minimiser of the quadric error of the crossing planes:
  flat faces stay flat, sharp edges and corners stay sharp.  Where the
  minimisers form a line or a plane, the vertex slides along them toward
  its cell rather than past the end of the feature.
- ``"nets"``: surface nets, the same topology with vertices at the loops'
  mass points: smooth, rounds features by O(h).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import trimesh

from ..sdf.node import SDF, ArgumentTypeError
from ..sdf.primitives import box
from .sparse import SUB, Lattice

METHODS = ("mc", "dc", "nets")


def check_bounds(shape: SDF, bounds: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` from ``bounds`` or the shape's own bounds (ValueError if
    neither is finite)."""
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


def check_resolution(resolution: Any) -> int:
    if not isinstance(resolution, (int, np.integer)) or isinstance(resolution, bool) or not 2 <= resolution <= 8192:
        raise ValueError(f"mesh: resolution must be an integer in [2, 8192], got {resolution!r}")
    return int(resolution)


def lattice(shape: SDF, pattern: Any, resolution: int, bounds: Any, dtype: str) -> tuple[Lattice, np.ndarray]:
    """The lattice for ``shape`` (clipped to ``bounds`` where it pokes out,
    so the mesh still closes) and the local frame's centre (metres)."""
    lo, hi = check_bounds(shape, bounds)
    if dtype not in ("f32", "f64"):
        raise ValueError(f"mesh: dtype must be 'f32' or 'f64', got {dtype!r}")
    centre = (lo + hi) / 2
    h = float(np.max(hi - lo)) / resolution
    # a padding cell all round so a surface on the bounds still closes, one
    # more for the shift below, then whole sub-blocks
    ext = hi - lo
    n = np.ceil(ext / h - 1e-9).astype(np.int64) + 3
    n = -(-n // SUB) * SUB
    # the shape is always clipped to a box, whose size is a run-time
    # parameter of the compiled kernels: to the bounds where it pokes out of
    # them, else to twice the lattice (which changes no sample: inside the
    # shape its distance bound is at most the distance to its bounds), so
    # meshing a piece over a box of its own (a thin cell) reuses the
    # kernels of the whole lattice instead of compiling its own (~2 s)
    slo, shi = shape.bounds
    clip = bounds is not None and not (np.all(slo >= lo) and np.all(shi <= hi))
    local = shape.translate(-centre) & box(hi - lo if clip else 2.0 * n * h)
    # default bounds are the shape's own: keep its flat faces there off the
    # lattice planes (samples of exactly zero on a face cost marching cubes
    # 3.0e-4 of the CSG scene's volume at 256, against 1.8e-4 half a cell off)
    off = (n - ext / h) / 2  # cells from the lattice's first plane to the face
    near = (np.abs(off - np.round(off)) < 0.25) & (bounds is None)
    lo_local = -(n * h) / 2 - np.where(near, 0.5 * h, 0.0)
    lat = Lattice(local, pattern.placed(at=-centre) if pattern is not None else None, lo_local, h, n, dtype)
    return lat, centre


def mesh(
    shape: SDF,
    resolution: int = 256,
    method: str = "mc",
    bounds: Any = None,
    *,
    dtype: str = "f32",
) -> trimesh.Trimesh:
    """Triangle mesh of the surface of ``shape`` (see the module notes).

    ``resolution``: cells along the longest side of ``bounds`` (default the
    shape's bounds, padded so that its flat faces there fall half a cell
    off the lattice planes; required for unbounded shapes).  A shape that
    pokes out of ``bounds`` is clipped to them.  ``method``: ``"mc"``, ``"dc"`` or
    ``"nets"``.  Returns a watertight, outward-wound ``trimesh.Trimesh`` in
    world coordinates (metres); ``mesh.metadata`` holds ``evaluations``
    (field evaluations spent), ``cell_size`` (metres) and ``method``.  A
    shape with no surface inside the bounds gives an empty mesh and a
    warning.
    """
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"mesh: expected an SDF shape, got {type(shape).__name__}")
    if method not in METHODS:
        raise ValueError(f"mesh: method must be one of {METHODS}, got {method!r}")
    resolution = check_resolution(resolution)
    lat, centre = lattice(shape, None, resolution, bounds, dtype)
    lat.sample(lat.cull())
    lat.edges(normals=method == "dc", mc=method == "mc")
    if method == "mc":
        verts, faces, missing = lat.marching_cubes()
    else:
        verts, _, faces, _, missing = lat.dual(use_qef=method == "dc", per_loop=True)
        faces = faces[faces[:, 0] >= 0]
    if missing:
        warnings.warn(f"mesh: {missing} lattice lookups found no samples; the mesh may have holes", stacklevel=2)
    v64 = verts.astype(np.float64)
    v64 += centre
    out = trimesh.Trimesh(v64, faces.astype(np.int64), process=False)
    out.metadata.update(evaluations=lat.evaluations, cell_size=lat.h, method=method)
    if not len(faces):
        warnings.warn(
            "mesh: no surface found inside the bounds at this resolution; returning an empty mesh", stacklevel=2
        )
    return out
