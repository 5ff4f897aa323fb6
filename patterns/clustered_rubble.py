"""Clustered rubble: chunks made of smaller chips (clustered Voronoi)."""

import sdf_fracture as sf


def pattern(
    clusters: int = 10, per_cluster: int = 6, extent: float = 1.0, spread: float = 0.08, seed: int = 0
) -> sf.Pattern:
    """``clusters`` centres in a cube of half-size ``extent`` metres, each with
    ``per_cluster`` seeds scattered by ``spread`` metres."""
    seeds = sf.clustered_seeds(clusters, per_cluster, (-extent,) * 3, (extent,) * 3, spread, seed=seed)
    return sf.voronoi(seeds)
