"""Fracture: impacts place patterns on objects (``impact.py``), the lazy
pipeline from cells to fragments and bonds (``pipeline.py``), pybullet
animation (``physics.py``) and animated glTF export (``animation.py``)."""

from .animation import export_animation
from .impact import Impact
from .physics import Simulation, simulate
from .pipeline import Bond, Fracture, Fragment, cull_cells, fracture

__all__ = ["Bond", "Fracture", "Fragment", "Impact", "Simulation", "cull_cells", "export_animation", "fracture",
           "simulate"]  # fmt: skip
