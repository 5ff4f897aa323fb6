"""Export meshes and fragments through trimesh: OBJ (+ MTL), PLY, GLB.

Fragments keep their material groups: in OBJ and GLB each fragment becomes
two objects, ``fragment_NNNN_exterior`` and ``fragment_NNNN_interior``, with
the materials ``exterior`` and ``interior`` and their UVs; in PLY (which has
no materials) all fragments go into one mesh whose faces carry the
attributes ``material`` (0 exterior, 1 interior) and ``fragment`` (the cell).
Files are written atomically: a failed export leaves nothing half-written.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

from .._files import atomic_write
from .appearance import texture_image
from .fragments import MATERIALS, FragmentMesh, material_part

FORMATS = (".obj", ".ply", ".glb")
# base colours (RGBA 0-255) of the two materials; renderers and artists replace them
COLOURS = {"exterior": [200, 200, 205, 255], "interior": [190, 95, 70, 255]}


def _materials() -> dict[str, PBRMaterial]:
    return {name: PBRMaterial(name=name, baseColorFactor=COLOURS[name], roughnessFactor=0.8) for name in MATERIALS}


def materials(exterior: Any = None, interior: Any = None) -> dict[str, Any]:
    """The two materials by name: the defaults, or the ones given."""
    mats = _materials()
    if exterior is not None:
        mats["exterior"] = exterior
    if interior is not None:
        mats["interior"] = interior
    return mats


def styled_parts(
    mesh: trimesh.Trimesh,
    material: np.ndarray,
    uv: np.ndarray,
    colors: np.ndarray | None,
    mats: dict[str, Any],
    on_source: np.ndarray | None = None,
) -> list[tuple[str, trimesh.Trimesh]]:
    """A fragment's faces split by material, each part with its visuals:
    the material and UVs, or (outer faces with vertex colours and no
    exterior texture) the colours.  With ``on_source`` (per face: carries a
    source mesh's look), outer faces off the source form a third part,
    ``"surface"``, in the plain exterior material (their UVs are planar,
    in metres, and mean nothing in the source's texture)."""
    textured = texture_image(mats["exterior"]) is not None
    out = []
    groups = [("exterior", 0, on_source), ("interior", 1, None)]
    if on_source is not None:
        groups.append(("surface", 0, ~np.asarray(on_source, bool)))
    for name, m, where in groups:
        chosen = material == m
        if where is not None:
            chosen = chosen & where
        if not np.any(chosen):
            continue
        part = material_part(mesh, material, uv, m, colors, where)
        vertex_colors = part.metadata.pop("vertex_colors", None)
        if name == "exterior" and vertex_colors is not None and not textured:
            part.visual = trimesh.visual.ColorVisuals(part, vertex_colors=vertex_colors)
        else:
            plain = _materials()["exterior"] if name == "surface" else mats[name]
            part.visual = trimesh.visual.TextureVisuals(uv=part.visual.uv, material=plain)
        out.append((name, part))
    return out


def _scene(items: list[FragmentMesh], exterior: Any = None, interior: Any = None) -> trimesh.Scene:
    mats = materials(exterior, interior)
    scene = trimesh.Scene()
    for fr in items:
        for name, part in styled_parts(fr.mesh, fr.material, fr.uv, fr.colors, mats, fr.on_source):
            label = f"fragment_{fr.cell:04d}_{name}"
            scene.add_geometry(part, geom_name=label, node_name=label)
    return scene


def _combined(items: list[FragmentMesh]) -> trimesh.Trimesh:
    verts, faces, material, fragment = [], [], [], []
    offset = 0
    for fr in items:
        verts.append(fr.mesh.vertices)
        faces.append(fr.mesh.faces + offset)
        offset += len(fr.mesh.vertices)
        material.append(fr.material.astype(np.uint8))
        fragment.append(np.full(len(fr.mesh.faces), fr.cell, np.int32))
    out = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    out.face_attributes["material"] = np.concatenate(material)
    out.face_attributes["fragment"] = np.concatenate(fragment)
    return out


def export(
    meshes: trimesh.Trimesh | FragmentMesh | Sequence[FragmentMesh],
    path: str | os.PathLike,
    *,
    exterior: Any = None,
    interior: Any = None,
) -> list[Path]:
    """Write ``meshes`` (one mesh, one fragment or a list of fragments) to
    ``path``, its format taken from the suffix (``.obj``, ``.ply``,
    ``.glb``).  Returns the files written (an OBJ brings its ``.mtl`` and
    textures).  ``exterior``, ``interior``: trimesh materials replacing the
    default colours (``Fracture.look`` gives a fracture's: the source
    mesh's material and texture, and the cut faces' ``interior=``);
    fragments with vertex colours and no exterior texture export them."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"export: unknown format {path.suffix!r}; expected one of {FORMATS}")
    if isinstance(meshes, FragmentMesh):
        items: list[FragmentMesh] | None = [meshes]
    elif isinstance(meshes, trimesh.Trimesh):
        items = None
    else:
        items = list(meshes)
        if not items or not all(isinstance(m, FragmentMesh) for m in items):
            raise ValueError("export: expected a trimesh.Trimesh, a FragmentMesh or a non-empty list of FragmentMesh")
    if items is None and not len(meshes.faces):
        raise ValueError("export: the mesh is empty")
    if suffix == ".ply":
        data = (meshes if items is None else _combined(items)).export(file_type="ply")
        return [atomic_write(path, data)]
    if items is None:
        single = meshes.copy()
        single.visual = trimesh.visual.TextureVisuals(material=_materials()["exterior"])
        scene = trimesh.Scene()
        scene.add_geometry(single, geom_name="mesh", node_name="mesh")
    else:
        scene = _scene(items, exterior, interior)
    if suffix == ".glb":
        return [atomic_write(path, scene.export(file_type="glb"))]
    mtl = path.with_suffix(".mtl").name
    text, extra = trimesh.exchange.obj.export_obj(scene, include_texture=True, return_texture=True, mtl_name=mtl)
    written = []
    try:
        for name, data in extra.items():
            written.append(atomic_write(path.parent / name, data))
        written.append(atomic_write(path, text.encode()))
    except BaseException:
        for p in written:
            p.unlink(missing_ok=True)
        raise
    return written
