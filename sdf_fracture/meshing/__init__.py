"""Meshing: sparse, surface-following marching cubes, dual contouring and
surface nets of SDFs (``surface.py``), all fragments of a pattern with shared
seams (``fragments.py``) and export (``export.py``)."""

from .fragments import FragmentMesh, mesh_fragments
from .surface import mesh

__all__ = ["FragmentMesh", "mesh", "mesh_fragments"]
