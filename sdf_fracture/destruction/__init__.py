"""Destruction: breaking during the simulation.

``materials.py`` names what objects are made of (glass, ceramic, stone,
concrete, wood presets), ``stress.py`` holds the support graph of a
fracture's chunks and bonds and its stress solver, and ``world.py`` runs a
pybullet world in which anchored structures stand, hits and hard contacts
damage bonds, overloaded bonds break, clusters that lose their anchors
fall, lone chunks re-fracture, and debris is budgeted."""

from .materials import MATERIALS, Material, material
from .stress import BondStress, StressSolver, SupportGraph
from .world import EVENT_KINDS, DestructionEvent, DestructionWorld

__all__ = [
    "EVENT_KINDS",
    "MATERIALS",
    "BondStress",
    "DestructionEvent",
    "DestructionWorld",
    "Material",
    "StressSolver",
    "SupportGraph",
    "material",
]
