"""Meshing: sparse, surface-following dual contouring of SDFs."""

from .dual import mesh

__all__ = ["mesh"]
