"""Sampling by sphere tracing: rays, hits and inside intervals."""

from .trace import Hits, Intervals, first_hit, inside_intervals

__all__ = ["Hits", "Intervals", "first_hit", "inside_intervals"]
