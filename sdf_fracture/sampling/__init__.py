"""Sampling by sphere tracing: rays, hits and inside intervals."""

from .mass import MassProperties, mass_properties
from .trace import Hits, Intervals, first_hit, inside_intervals

__all__ = ["Hits", "Intervals", "MassProperties", "first_hit", "inside_intervals", "mass_properties"]
