"""Rock: impact-focused Voronoi chunks with gently warped walls.

Fragments are small near the impact and large far away; noise bends the
flat Voronoi walls into rough rock faces.  Units: metres; epicenter at the
origin, impact normal along +z.
"""

import sdf_fracture as sf


def pattern(
    cells: int = 48, radius: float = 1.2, falloff: float = 1.5, roughness: float = 0.03, seed: int = 0
) -> sf.Pattern:
    """``cells`` seeds within ``radius`` of the impact, density falling as
    r^-falloff; ``roughness`` is the wall warp amplitude in metres."""
    seeds = sf.impact_seeds(cells, radius, falloff=falloff, inner_radius=0.1 * radius, seed=seed)
    return sf.voronoi(seeds).warp(sf.noise(0.35 * radius, octaves=3, seed=seed), roughness)
