"""Pinhole camera: eye, target, up (z up), vertical field of view."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..sdf.node import check_scalar, check_vec3


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at ``eye`` looking at ``target`` (metres), ``up`` the
    world direction that appears up in the image, ``fov`` the vertical field
    of view in degrees.  Image rows run top to bottom."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = 40.0

    def __post_init__(self) -> None:
        for name in ("eye", "target", "up"):
            object.__setattr__(self, name, tuple(float(v) for v in check_vec3(name, getattr(self, name))))
        fov = check_scalar("fov", self.fov, positive=True)
        if fov >= 179.0:
            raise ValueError(f"fov must be below 179 degrees, got {fov}")
        object.__setattr__(self, "fov", fov)
        fwd = np.subtract(self.target, self.eye)
        if np.linalg.norm(fwd) == 0:
            raise ValueError("camera eye and target coincide")
        if np.linalg.norm(np.cross(fwd, self.up)) <= 1e-9 * np.linalg.norm(fwd) * np.linalg.norm(self.up):
            raise ValueError("camera up is parallel to the viewing direction")

    @classmethod
    def framing(
        cls, lo, hi, *, azimuth: float = -55.0, elevation: float = 28.0, fov: float = 40.0, margin: float = 1.08
    ) -> Camera:
        """A camera that sees the whole box ``lo``..``hi`` from ``azimuth``
        degrees (about z, from +x) and ``elevation`` degrees above the
        horizon; ``margin`` > 1 leaves room around it."""
        lo, hi = check_vec3("lo", lo), check_vec3("hi", hi)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("cannot frame an unbounded box: give finite bounds or a Camera")
        centre = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-9)
        a, e = math.radians(azimuth), math.radians(elevation)
        view = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        dist = margin * radius / math.sin(math.radians(fov) / 2)
        return cls(tuple(centre + dist * view), tuple(centre), (0.0, 0.0, 1.0), fov)

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit forward, right and up vectors (world)."""
        f = np.subtract(self.target, self.eye)
        f = f / np.linalg.norm(f)
        r = np.cross(f, self.up)
        r = r / np.linalg.norm(r)
        return f, r, np.cross(r, f)

    def directions(self, size: tuple[int, int], x: Any, y: Any) -> np.ndarray:
        """Unit ray directions (..., 3) through image points ``(x, y)``
        (pixels from the top left of a ``size`` = (w, h) image; pixel
        centres at +0.5; arrays broadcast)."""
        w, h = size
        f, r, u = self.basis()
        th = math.tan(math.radians(self.fov) / 2)
        sx = (2 * np.asarray(x, np.float64) / w - 1) * th * w / h
        sy = (1 - 2 * np.asarray(y, np.float64) / h) * th
        d = f + sx[..., None] * r + sy[..., None] * u
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def rays(self, size: tuple[int, int]) -> np.ndarray:
        """Unit ray directions (h, w, 3) through pixel centres (row 0 at the top)."""
        w, h = size
        return self.directions(size, (np.arange(w) + 0.5)[None, :], (np.arange(h) + 0.5)[:, None])
