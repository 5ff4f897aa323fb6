"""Materials: what a destructible object is made of, as small named presets.

A :class:`Material` says how heavy a solid is, how much energy its cracks
take, how much stress its glue holds and how it slides and bounces:

- ``toughness`` (J/m^2) is the fracture energy: breaking a bond of contact
  area ``A`` takes ``toughness * A`` joules (accumulated over hits), so an
  impact's energy decides how much breaks (``world.py``).
- ``tensile_strength``, ``compressive_strength``, ``shear_strength`` (Pa) are
  the peak stresses a bond holds (``stress.py``): a bond whose face is
  pulled, crushed or sheared past them breaks.
- ``break_speed`` (m/s): a contact whose impulse over the bodies' reduced
  mass is below it does no damage (a vase set down does not crack); above
  it, the energy ``m_eff (v^2 - break_speed^2) / 2`` damages the bonds
  around the contact point.
- ``friction`` and ``restitution`` go to pybullet, ``pattern`` names the
  pattern family that breaks it (:meth:`Material.pattern_for`).

The presets' values are textbook orders of magnitude (fracture energies
from about 10 J/m^2 for glass to thousands for wood across the grain;
concrete's tensile strength a tenth of its compressive; masonry's is its
mortar's, a hundredth of its compressive), rounded; they are
starting points for artists, who tune with :meth:`Material.replace`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..sdf.node import check_scalar

PATTERN_FAMILIES = ("voronoi", "radial", "slices", "bricks")
"""Pattern families a material can name."""


@dataclass(frozen=True)
class Material:
    """A destructible material (see the module notes for each field's role).

    ``density`` kg/m^3; ``toughness`` J/m^2; strengths Pa; ``break_speed``
    m/s; ``friction`` (>= 0) and ``restitution`` (within [0, 1]) dimensionless;
    ``pattern`` one of :data:`PATTERN_FAMILIES`.
    """

    name: str
    density: float
    toughness: float
    tensile_strength: float
    compressive_strength: float
    shear_strength: float
    break_speed: float
    friction: float = 0.6
    restitution: float = 0.1
    pattern: str = "voronoi"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"material: name must be a non-empty string, got {self.name!r}")
        for f in ("density", "toughness", "tensile_strength", "compressive_strength", "shear_strength"):
            object.__setattr__(self, f, check_scalar(f"material {self.name!r}: {f}", getattr(self, f), positive=True))
        for f in ("break_speed", "friction", "restitution"):
            object.__setattr__(self, f, check_scalar(f"material {self.name!r}: {f}", getattr(self, f), nonneg=True))
        if self.restitution > 1:
            raise ValueError(
                f"material {self.name!r}: restitution must be within [0, 1] (above 1 bounces add energy), "
                f"got {self.restitution!r}"
            )
        if self.pattern not in PATTERN_FAMILIES:
            raise ValueError(
                f"material {self.name!r}: pattern must be one of {', '.join(PATTERN_FAMILIES)}, got {self.pattern!r}"
            )

    def replace(self, **changes: object) -> Material:
        """A copy with ``changes`` (checked as at construction)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"material: no field {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def pattern_for(self, lo: np.ndarray, hi: np.ndarray, pieces: int = 12, seed: int = 0):
        """A pattern of this material's family cutting the box ``lo``..``hi``
        (world m) into about ``pieces`` cells, centred on the box (place it
        at an impact with :meth:`Pattern.placed`)."""
        from .. import patterns as pt

        if not isinstance(pieces, (int, np.integer)) or pieces < 2:
            raise ValueError(f"pattern_for: pieces must be an integer >= 2, got {pieces!r}")
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        size = np.maximum(hi - lo, 1e-9)
        centre = 0.5 * (lo + hi)
        rng = np.random.default_rng(seed)
        if self.pattern == "voronoi":
            return pt.voronoi(lo + rng.uniform(size=(int(pieces), 3)) * size)
        if self.pattern == "radial":
            sectors = max(3, int(round(np.sqrt(pieces * 2))))
            rings = max(1, int(pieces) // sectors)
            radius = float(np.linalg.norm(size)) / 2
            return pt.radial(rings, sectors, radius=radius, center_radius=0.1 * radius, seed=seed).placed(at=centre)
        if self.pattern == "slices":
            axis = int(np.argmax(size))
            t = float(size[axis]) / int(pieces)
            return pt.slices(int(pieces), t, axis="xyz"[axis], jitter=0.3, seed=seed).placed(at=centre)
        cols = max(1, int(round(np.sqrt(pieces * size[0] / size[2]))))
        rows = max(1, int(pieces) // cols)
        return pt.bricks(rows, cols, size=(float(size[0]) / cols, float(size[2]) / rows), seed=seed).placed(at=centre)


MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material("glass", 2500, 10, 40e6, 400e6, 30e6, 1.5, 0.4, 0.2, "radial"),
        Material("ceramic", 2300, 20, 30e6, 300e6, 25e6, 2.5, 0.5, 0.15, "voronoi"),
        Material("stone", 2600, 60, 8e6, 100e6, 12e6, 6.0, 0.7, 0.1, "voronoi"),
        Material("concrete", 2400, 100, 3e6, 30e6, 4e6, 5.0, 0.7, 0.05, "voronoi"),
        Material("wood", 600, 2000, 10e6, 30e6, 8e6, 10.0, 0.5, 0.2, "slices"),
        Material("masonry", 1900, 20, 0.1e6, 10e6, 0.3e6, 3.0, 0.7, 0.05, "bricks"),
    )
}
"""The presets by name."""


def material(spec: str | Material) -> Material:
    """A preset by name (:data:`MATERIALS`), or ``spec`` itself."""
    if isinstance(spec, Material):
        return spec
    if not isinstance(spec, str) or spec not in MATERIALS:
        raise ValueError(f"unknown material {spec!r}; presets: {', '.join(sorted(MATERIALS))}")
    return MATERIALS[spec]


__all__ = ["MATERIALS", "PATTERN_FAMILIES", "Material", "material"]
