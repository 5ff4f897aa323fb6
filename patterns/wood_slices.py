"""Wood slices: planks split along the grain, with splintery walls.

Parallel cuts along x, jittered in spacing, slightly tilted, and warped by
fine noise so the splits look torn rather than sawn.
"""

import sdf_fracture as sf


def pattern(
    count: int = 7, thickness: float = 0.15, tilt: float = 0.08, splinter: float = 0.015, seed: int = 0
) -> sf.Pattern:
    """``count`` slices ``thickness`` metres thick, tilted by ``tilt`` radians;
    ``splinter`` is the warp amplitude in metres."""
    cuts = sf.slices(count, thickness, axis="x", jitter=0.6, tilt=tilt, seed=seed)
    return cuts.warp(sf.noise(0.12, octaves=4, seed=seed, gain=0.6), splinter)
