"""Sampling by sphere tracing: rays, hits and inside intervals, mass
properties, and islands (connected pieces) from the fields."""

from .islands import Islands, find_islands
from .mass import FragmentMassProperties, MassProperties, RaySegments, fragment_mass_properties, mass_properties
from .trace import Hits, Intervals, first_hit, inside_intervals

__all__ = [
    "FragmentMassProperties",
    "Hits",
    "Intervals",
    "Islands",
    "MassProperties",
    "RaySegments",
    "find_islands",
    "first_hit",
    "fragment_mass_properties",
    "inside_intervals",
    "mass_properties",
]
