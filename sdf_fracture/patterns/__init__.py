"""Fracture patterns: partitions of space into cells (see base.py)."""

from .base import Pattern, Placed, Refined, Warped, Within
from .cells import NO_WALL
from .cutout import Cutout, cutout
from .io import from_json, load_pattern, save_pattern, to_json
from .kinds import BoxCells, Sectors, box_cells, bricks, radial, slices
from .seeds import clustered_seeds, impact_seeds, seeds_in, uniform_seeds
from .voronoi import Voronoi, voronoi

__all__ = [
    "NO_WALL",
    "BoxCells",
    "Cutout",
    "Pattern",
    "Placed",
    "Refined",
    "Sectors",
    "Voronoi",
    "Warped",
    "Within",
    "box_cells",
    "bricks",
    "clustered_seeds",
    "cutout",
    "from_json",
    "load_pattern",
    "save_pattern",
    "to_json",
    "impact_seeds",
    "radial",
    "seeds_in",
    "slices",
    "uniform_seeds",
    "voronoi",
]
