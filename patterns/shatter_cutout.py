"""Shatter from a cutout image: the label image shatter.png, one shard per colour.

Draw your own shatter map in any paint program (flat colours, no
anti-aliasing) and pass its path as ``image``.  The image spans ``size``
metres in the xy plane and is extruded along z.
"""

from pathlib import Path

import sdf_fracture as sf

HERE = Path(__file__).resolve().parent


def pattern(image: str | None = None, size: float = 1.6) -> sf.Pattern:
    """Cutout of ``image`` (default: shatter.png beside this script), ``size`` metres wide."""
    return sf.cutout(image or HERE / "shatter.png", size=size)
