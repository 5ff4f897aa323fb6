"""The look of fragments cut from a user's mesh: its surface keeps the
source's UVs and colours, cut faces get an interior material.

**Outer surface (transfer by closest point).** Each outer face of a
fragment that lies on the source mesh's surface takes the source triangle
closest to its centroid; each corner takes its own closest source point's
UV (barycentric on that triangle) when that point lies in the same UV chart
as the centroid's triangle, else the UV extrapolated from the centroid's
triangle (its barycentric coordinates in that triangle's plane).  A face
so never straddles a texture seam, where interpolating between two charts
would smear the atlas across it.  Vertex colours are interpolated the same
way, with barycentric weights clipped to the triangle.  Charts are the
connected components of the source's faces through shared vertices (a
textured mesh loaded without merging has its vertices split along seams).

**Cut faces** keep their planar UVs (``meshing/fragments.py``) and get the
interior material: a colour, an image (a texture) or a material name, as the
user chooses (:func:`interior_material`).

Coordinates: the source mesh's own frame (the pipeline maps the fragment
vertices there through the SDF graph's transforms).  UVs are the source's
texture coordinates (0-1 over the image, v up, as in OBJ and trimesh).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from .._files import read_image
from ..backends.numpy_backend import run_program

DEFAULT_INTERIOR = (190, 95, 70, 255)
"""Interior colour (RGBA 0-255) when the user names none."""


@dataclass
class SourceLook:
    """What a source mesh's surface looks like.

    ``uv``: (V, 2) texture coordinates or None; ``colors``: (V, 4) uint8
    vertex colours or None; ``material``: its trimesh material (with the
    texture image) or None; ``chart``: (F,) UV chart of each face.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    colors: np.ndarray | None
    material: Any
    chart: np.ndarray

    @classmethod
    def of(cls, mesh: trimesh.Trimesh) -> SourceLook | None:
        """The look of ``mesh``, or None when it has neither UVs nor real
        vertex colours (nothing to keep)."""
        visual = mesh.visual
        uv = colors = material = None
        if isinstance(visual, trimesh.visual.TextureVisuals):
            if visual.uv is not None and len(visual.uv) == len(mesh.vertices):
                uv = np.asarray(visual.uv, np.float64)
            material = visual.material
        elif isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "vertex":
            colors = np.asarray(visual.vertex_colors, np.uint8)
        if uv is None and colors is None and material is None:
            return None
        faces = np.asarray(mesh.faces, np.int64)
        chart = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(faces))
        return cls(np.asarray(mesh.vertices, np.float64), faces, uv, colors, material, chart)

    def transfer(self, corners: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """UVs (F, 3, 2) and colours (F, 3, 4) uint8 of faces whose corners
        are ``corners`` (F, 3, 3), in the source's frame (module notes)."""
        import igl

        f = len(corners)
        if f == 0:
            return (np.zeros((0, 3, 2)) if self.uv is not None else None), (
                np.zeros((0, 3, 4), np.uint8) if self.colors is not None else None
            )
        flat = corners.reshape(-1, 3)
        _, tri_all, _ = igl.point_mesh_squared_distance(
            np.concatenate([flat, corners.mean(axis=1)]), self.vertices, self.faces
        )
        tri_v, tri_c = tri_all[: 3 * f].reshape(f, 3), tri_all[3 * f :]
        same = self.chart[tri_v] == self.chart[tri_c][:, None]
        tri = np.where(same, tri_v, tri_c[:, None]).reshape(-1)
        triangles = self.vertices[self.faces[tri]]
        bary = trimesh.triangles.points_to_barycentric(triangles, flat)
        bary = np.where(np.isfinite(bary), bary, 1.0 / 3.0)
        ids = self.faces[tri]
        uv = colors = None
        if self.uv is not None:
            uv = np.einsum("nk,nkj->nj", bary, self.uv[ids]).reshape(f, 3, 2)
        if self.colors is not None:
            w = np.clip(bary, 0.0, None)
            w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
            c = np.einsum("nk,nkj->nj", w, self.colors[ids].astype(np.float64))
            colors = np.clip(np.rint(c), 0, 255).astype(np.uint8).reshape(f, 3, 4)
        return uv, colors

    def color_at(self, points: np.ndarray) -> np.ndarray:
        """(N, 4) colours (0-255) of the source at its surface points closest
        to ``points``: the texture at the interpolated UV, or the vertex
        colours (the reference the fragments are measured against)."""
        import igl

        _, tri, closest = igl.point_mesh_squared_distance(np.asarray(points, np.float64), self.vertices, self.faces)
        bary = trimesh.triangles.points_to_barycentric(self.vertices[self.faces[tri]], closest)
        ids = self.faces[tri]
        if self.uv is not None:
            return sample_texture(self.material, np.einsum("nk,nkj->nj", bary, self.uv[ids]))
        w = np.clip(bary, 0.0, None)
        w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
        return np.einsum("nk,nkj->nj", w, self.colors[ids].astype(np.float64))


def texture_image(material: Any) -> np.ndarray | None:
    """The material's base colour image as (H, W, 4) uint8, or None."""
    image = getattr(material, "image", None)
    if image is None:
        image = getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    arr = np.asarray(image.convert("RGBA") if hasattr(image, "convert") else image)
    if arr.ndim == 2:
        arr = np.stack([arr] * 3 + [np.full_like(arr, 255)], axis=-1)
    if arr.shape[2] == 3:
        arr = np.concatenate([arr, np.full(arr.shape[:2] + (1,), 255, arr.dtype)], axis=2)
    return arr.astype(np.uint8)


def sample_texture(material: Any, uv: np.ndarray) -> np.ndarray:
    """(N, 4) float colours (0-255) of the material's texture at ``uv``
    (bilinear, wrapping; v up as in OBJ), or its flat colour."""
    img = texture_image(material)
    if img is None:
        main = getattr(material, "main_color", None)
        return np.tile(np.asarray(main if main is not None else [255] * 4, np.float64), (len(uv), 1))
    h, w = img.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * w - 0.5
    y = (1.0 - np.mod(uv[:, 1], 1.0)) * h - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    tx, ty = (x - x0)[:, None], (y - y0)[:, None]
    px = img.astype(np.float64)

    def at(i, j):
        return px[np.mod(j, h), np.mod(i, w)]

    return (
        at(x0, y0) * (1 - tx) * (1 - ty)
        + at(x0 + 1, y0) * tx * (1 - ty)
        + at(x0, y0 + 1) * (1 - tx) * ty
        + at(x0 + 1, y0 + 1) * tx * ty
    )


def interior_material(spec: Any = None) -> trimesh.visual.material.PBRMaterial:
    """The material of cut faces from the user's ``interior=``: None (the
    default colour), an RGB(A) colour (0-255 integers or 0-1 floats), an
    image (a path, or an (H, W, 3|4) array) used as a texture over the cut
    faces' planar UVs, or a material name (a string that is not an existing
    file: an engine binds its own material by that name; the colour is the
    default).  ValueError for anything else."""
    from trimesh.visual.material import PBRMaterial

    if spec is None:
        return PBRMaterial(name="interior", baseColorFactor=list(DEFAULT_INTERIOR), roughnessFactor=0.9)
    if isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
        if path.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tga", ".webp"):
            return _texture_material(read_image(path, "interior texture"), "interior")
        name = str(spec)
        if not name or not name.replace("_", "").replace("-", "").replace(".", "").isalnum():
            raise ValueError(f"interior material name {name!r} must be letters, digits, '_', '-' or '.'")
        return PBRMaterial(name=name, baseColorFactor=list(DEFAULT_INTERIOR), roughnessFactor=0.9)
    arr = np.asarray(spec)
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        return _texture_material(arr, "interior")
    if arr.ndim == 1 and arr.shape[0] in (3, 4) and np.issubdtype(arr.dtype, np.number):
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError(f"interior colour must be finite and non-negative, got {arr.tolist()}")
        rgba = arr.astype(np.float64)
        if np.issubdtype(arr.dtype, np.floating) and rgba.max() <= 1.0:
            rgba = rgba * 255.0
        if rgba.max() > 255:
            raise ValueError(f"interior colour components must be at most 255, got {arr.tolist()}")
        if len(rgba) == 3:
            rgba = np.append(rgba, 255.0)
        return PBRMaterial(name="interior", baseColorFactor=np.rint(rgba).astype(int).tolist(), roughnessFactor=0.9)
    raise ValueError(
        f"interior must be a colour (r, g, b[, a]), an image (path or array) or a material name, got {spec!r}"
    )


def _texture_material(image: np.ndarray, name: str) -> trimesh.visual.material.PBRMaterial:
    from PIL import Image
    from trimesh.visual.material import PBRMaterial

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        arr = np.clip(arr * (255.0 if arr.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or min(arr.shape[:2]) < 1:
        raise ValueError(f"interior texture must be an (H, W, 3|4) image, got shape {arr.shape}")
    return PBRMaterial(name=name, baseColorTexture=Image.fromarray(arr), roughnessFactor=0.9)


def in_mesh_frame(shape: Any, points: np.ndarray, point_var: int, value_var: int) -> tuple[np.ndarray, np.ndarray]:
    """World ``points`` (N, 3) mapped into a mesh node's frame through the
    graph's transforms, and the mesh node's own value there (m)."""
    pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return pts, np.zeros(0)
    local, value = run_program(shape.program(), pts, outputs=(point_var, value_var))
    return np.asarray(local, np.float64).reshape(-1, 3), np.asarray(value, np.float64)
