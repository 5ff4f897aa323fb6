"""Meshing: sparse, surface-following marching cubes, dual contouring and
surface nets of SDFs (``surface.py``), all fragments of a pattern with shared
seams (``fragments.py``) and export (``export.py``)."""

from .export import export as export_meshes
from .fragments import FragmentMesh, mesh_fragments
from .surface import mesh

__all__ = ["FragmentMesh", "export_meshes", "mesh", "mesh_fragments"]
