"""Fracture: impacts place patterns on objects (``impact.py``), the lazy
pipeline from cells to fragments and bonds (``pipeline.py``), pybullet
animation (``physics.py``), animated glTF export (``animation.py``) and a
non-blocking service for real-time loops (``service.py``)."""

from .animation import export_animation
from .impact import Impact
from .physics import PhysicsWorld, Simulation, simulate
from .pipeline import Bond, Fracture, FractureOptions, Fragment, cull_cells, fracture
from .service import FractureEvent, FractureService, WorkerDiedError

__all__ = [
    "Bond",
    "Fracture",
    "FractureEvent",
    "FractureOptions",
    "FractureService",
    "Fragment",
    "Impact",
    "PhysicsWorld",
    "Simulation",
    "WorkerDiedError",
    "cull_cells",
    "export_animation",
    "fracture",
    "simulate",
]
