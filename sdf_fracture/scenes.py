"""Embedded scenes shared by the demo, tests and benchmarks."""

from __future__ import annotations

from .sdf import SDF, box, cylinder, sphere

CSG_SCENE_VOLUME = 0.98878955720
"""Volume of :func:`csg_scene` (m^3, by quadrature; docs/DESIGN.md)."""

CSG_SCENE_DOMAIN = ((-0.825, -0.825, -0.825), (0.825, 0.825, 0.825))
"""The evaluation domain the peers were measured on (metres)."""


def csg_scene() -> SDF:
    """The classic CSG example: ``sphere(1) & box(1.5) - (three cylinders of radius 0.5)``."""
    return (sphere(1.0) & box(1.5)) - (cylinder(0.5, axis="x") | cylinder(0.5, axis="y") | cylinder(0.5, axis="z"))
