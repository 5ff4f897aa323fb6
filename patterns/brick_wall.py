"""Brick wall: running-bond bricks in the xz plane, depth along y.

Every other row is shifted by half a brick; joints are jittered slightly.
"""

import sdf_fracture as sf


def pattern(
    rows: int = 8, columns: int = 6, width: float = 0.4, height: float = 0.2, jitter: float = 0.1, seed: int = 0
) -> sf.Pattern:
    """``rows`` x ``columns`` bricks of ``width`` x ``height`` metres."""
    return sf.bricks(rows, columns, size=(width, height), stagger=0.5, jitter=jitter, seed=seed)
