"""Impacts: where and how hard an object is hit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sdf.node import check_scalar, check_vec3, unit_vector


@dataclass(frozen=True)
class Impact:
    """A hit at ``point`` (metres, world) travelling along ``direction`` (any
    length; normalised) with kinetic ``energy`` (joules, > 0).

    ``rotation`` spins the pattern about the impact direction: an angle in
    radians, ``"random"`` (drawn from the fracture's seed) or None.
    """

    point: tuple[float, float, float]
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    energy: float = 10.0
    rotation: float | str | None = "random"

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", tuple(float(x) for x in check_vec3("impact point", self.point)))
        object.__setattr__(self, "direction", tuple(float(x) for x in unit_vector("impact direction", self.direction)))
        object.__setattr__(self, "energy", check_scalar("impact energy", self.energy, positive=True))
        if isinstance(self.rotation, str) and self.rotation != "random":
            raise ValueError(f"impact rotation must be an angle, None or 'random', got {self.rotation!r}")
        if self.rotation is not None and not isinstance(self.rotation, str):
            object.__setattr__(self, "rotation", check_scalar("impact rotation", self.rotation))

    @property
    def point_array(self) -> np.ndarray:
        return np.array(self.point)

    @property
    def direction_array(self) -> np.ndarray:
        return np.array(self.direction)
