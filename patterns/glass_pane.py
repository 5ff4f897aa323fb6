"""Glass pane: radial shatter, rings of wedge shards around the impact.

Thin rings near the impact and wide ones outside, more wedges per ring
outward, jittered so no two shards are alike.  Rings lie in the xy plane
(the pane), extruded along the impact normal z.
"""

import sdf_fracture as sf


def pattern(rings: int = 5, sectors: int = 7, radius: float = 1.0, jitter: float = 0.4, seed: int = 0) -> sf.Pattern:
    """``rings`` rings out to ``radius`` metres; ring k has ``sectors + 2k`` wedges."""
    per_ring = [sectors + 2 * k for k in range(rings)]
    return sf.radial(rings, per_ring, radius=radius, center_radius=0.06 * radius, jitter=jitter, seed=seed)
