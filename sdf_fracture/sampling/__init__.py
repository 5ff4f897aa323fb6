"""Sampling by sphere tracing: rays, hits and inside intervals."""

from .mass import FragmentMassProperties, MassProperties, fragment_mass_properties, mass_properties
from .trace import Hits, Intervals, first_hit, inside_intervals

__all__ = [
    "FragmentMassProperties",
    "Hits",
    "Intervals",
    "MassProperties",
    "first_hit",
    "fragment_mass_properties",
    "inside_intervals",
    "mass_properties",
]
