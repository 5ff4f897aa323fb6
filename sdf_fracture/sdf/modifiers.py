"""Modifiers of the distance value or of the domain: round, shell, displace, warp.

These are what noisy crack surfaces are made of: ``displace`` adds a noise
field to the distance, ``warp`` moves the query point by a vector noise.
Both are bounds whose Lipschitz constants grow by ``amplitude *
noise.lipschitz`` (times sqrt(3) for the three channels of a warp).
"""

import math

import numpy as np

from .._taichi import ti
from .node import SDF, ArgumentTypeError, Field, box_expand, check_scalar, sdf_methods
from .noise import Noise
from .program import SCALAR, VEC, instruction


def _np_offset(d, r):
    return d - r


@ti.func
def ti_offset(d, r):
    return d - r


def _np_shell(d, h):
    return np.abs(d) - h


@ti.func
def ti_shell(d, h):
    return ti.abs(d) - h


def _np_add_scaled(d, n, a):
    return d + a * n


@ti.func
def ti_add_scaled(d, n, a):
    return d + a * n


def _np_add_point(p, v, a):
    return p + a * v


@ti.func
def ti_add_point(p, v, a):
    return p + a * v


instruction("offset", args=[SCALAR], params=[1], numpy=_np_offset, taichi=ti_offset, glsl="fOffset")
instruction("shell", args=[SCALAR], params=[1], numpy=_np_shell, taichi=ti_shell, glsl="fShell")
instruction(
    "add_scaled", args=[SCALAR, SCALAR], params=[1], numpy=_np_add_scaled, taichi=ti_add_scaled, glsl="fAddScaled"
)
instruction(
    "add_point", args=[VEC, VEC], params=[1], result=VEC, numpy=_np_add_point, taichi=ti_add_point, glsl="pAddScaled"
)


class Round(SDF):
    """Child minus r: the surface offset outward by r (params: r)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return b.emit("offset", values, self.params)

    def _metadata(self):
        c = self.children[0]
        return c.exact and self.params[0] == 0, c.lipschitz, c.sublevel_bounds(self.params[0]), c.growth


class Shell(SDF):
    """|child| - h: a shell of thickness 2h about the surface (params: h)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return b.emit("shell", values, self.params)

    def _metadata(self):
        c = self.children[0]
        return False, c.lipschitz, c.sublevel_bounds(self.params[0]), c.growth


class Displace(SDF):
    """child + a * noise (children: shape, noise; params: a)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return b.emit("add_scaled", values, self.params)

    def _metadata(self):
        c, n = self.children
        a = abs(self.params[0])
        return False, c.lipschitz + a * n.lipschitz, c.sublevel_bounds(a * n.amplitude), c.growth


class Warp(SDF):
    """child(p + a * noise3(p)) (children: shape, noise; params: a)."""

    __slots__ = ()

    def enter(self, b, p):
        shape, n = self.children
        v = b.emit("fbm3", [p], n.params, n.static)
        return [(shape, b.emit("add_point", [p, v], self.params))]

    def exit(self, b, p, values):
        return values[0]

    def _metadata(self):
        c, n = self.children
        a = abs(self.params[0])
        # the map p -> p + a v(p) is (1 + a sqrt(3) Ln)-Lipschitz and moves
        # points by at most a sqrt(3) An
        lip = c.lipschitz * (1.0 + a * math.sqrt(3.0) * n.lipschitz)
        return False, lip, box_expand(c.bounds, a * math.sqrt(3.0) * n.amplitude), c.growth


def _check(what: str, shape) -> None:
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"{what}: expected an SDF shape, got {type(shape).__name__}")


def round_(shape: SDF, radius: float) -> SDF:
    """Offset ``shape`` outward by ``radius`` >= 0 metres (rounds convex edges)."""
    _check("round", shape)
    return Round((shape,), (check_scalar("radius", radius, nonneg=True),))


def shell(shape: SDF, thickness: float) -> SDF:
    """Hollow shell of total ``thickness`` > 0 metres centred on the surface."""
    _check("shell", shape)
    return Shell((shape,), (check_scalar("thickness", thickness, positive=True) / 2.0,))


def _check_noise(what: str, noise) -> None:
    if not isinstance(noise, Noise):
        raise ArgumentTypeError(f"{what}: expected a noise field (sf.noise(...)), got {type(noise).__name__}")


def displace(shape: SDF, noise: Field, amplitude: float) -> SDF:
    """Add ``amplitude * noise(p)`` (metres) to the distance of ``shape``."""
    _check("displace", shape)
    _check_noise("displace", noise)
    return Displace((shape, noise), (check_scalar("amplitude", amplitude),))


def warp(shape: SDF, noise: Field, amplitude: float) -> SDF:
    """Evaluate ``shape`` at ``p + amplitude * v(p)``, ``v`` three channels of ``noise``."""
    _check("warp", shape)
    _check_noise("warp", noise)
    return Warp((shape, noise), (check_scalar("amplitude", amplitude),))


sdf_methods(round=round_, shell=shell, displace=displace, warp=warp)
