"""Noisy impact: a dense crater of chips refined inside a coarse break.

A coarse Voronoi break of the whole object; the cells nearest the impact are
refined by a fine impact-focused pattern, and everything is warped for
irregular cracks.  Shows hierarchical refinement.
"""

import numpy as np

import sdf_fracture as sf


def pattern(
    coarse: int = 12, fine: int = 40, radius: float = 1.2, roughness: float = 0.025, seed: int = 0
) -> sf.Pattern:
    """``coarse`` big cells over ``radius`` metres; the cells holding the
    points nearest the impact are split into ``fine`` small ones."""
    big = sf.voronoi(sf.uniform_seeds(coarse, (-radius,) * 3, (radius,) * 3, seed=seed))
    near = np.unique(big.cell_of(sf.impact_seeds(64, 0.25 * radius, inner_radius=0.02, seed=seed + 1)))
    small = sf.voronoi(sf.impact_seeds(fine, 0.5 * radius, falloff=2.0, inner_radius=0.05, seed=seed + 2))
    return big.refine([int(c) for c in near], small).warp(sf.noise(0.3, octaves=3, seed=seed), roughness)
