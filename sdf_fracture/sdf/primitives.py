"""Primitive shapes.

Each primitive is defined here once: its node (metadata: exactness, Lipschitz
constant, bounds), its numpy float64 form and its Taichi form side by side, and
the name of its GLSL form in ``shaders/sdf.glsl``.  Primitives with an axis are
built along z and mapped onto x or y by an exact cyclic permutation.
"""

from typing import Any

import numpy as np

from .._taichi import ti
from .._ti_math import dot3, norm3
from .node import (
    INF3,
    SDF,
    Vec3,
    check_axis,
    check_scalar,
    check_vec3,
    unit_vector,
)
from .program import VEC, Builder, instruction

# ---------------------------------------------------------------------------
# sphere
# ---------------------------------------------------------------------------


def _np_sphere(p, c, r):
    return np.linalg.norm(p - c, axis=1) - r


@ti.func
def ti_sphere(p, c, r):
    return norm3(p - c) - r


instruction("sphere", args=[VEC], params=[3, 1], numpy=_np_sphere, taichi=ti_sphere, glsl="fSphere")


class Sphere(SDF):
    """Ball of radius r about c.  Exact."""

    __slots__ = ()
    emits = "sphere"

    def _metadata(self):
        c = np.array(self.params[:3])
        r = self.params[3]
        return True, 1.0, (c - r, c + r), 1.0


def sphere(radius: float, center: Vec3 = (0.0, 0.0, 0.0)) -> SDF:
    """Sphere of ``radius`` metres about ``center``.  Exact."""
    r = check_scalar("radius", radius, positive=True)
    c = check_vec3("center", center)
    return Sphere((), (*c, r))


# ---------------------------------------------------------------------------
# box and rounded box (size = full edge lengths)
# ---------------------------------------------------------------------------


def _np_round_box(p, c, h, r):
    q = np.abs(p - c) - h + r
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside - r


@ti.func
def ti_round_box(p, c, h, r):
    q = ti.abs(p - c) - h + r
    return norm3(ti.max(q, 0.0)) + ti.min(ti.max(q[0], q[1], q[2]), 0.0) - r


instruction("round_box", args=[VEC], params=[3, 3, 1], numpy=_np_round_box, taichi=ti_round_box, glsl="fRoundBox")


class Box(SDF):
    """Axis-aligned box (centre, half extents, corner radius).  Exact."""

    __slots__ = ()
    emits = "round_box"

    def _metadata(self):
        c = np.array(self.params[:3])
        h = np.array(self.params[3:6])
        return True, 1.0, (c - h, c + h), 1.0


def box(size: float | Vec3, center: Vec3 = (0.0, 0.0, 0.0)) -> SDF:
    """Axis-aligned box with full edge lengths ``size`` (scalar or 3-vector)
    centred at ``center``.  Exact."""
    s = check_vec3("size", size, positive=True)
    c = check_vec3("center", center)
    return Box((), (*c, *(s / 2.0), 0.0))


def rounded_box(size: float | Vec3, radius: float, center: Vec3 = (0.0, 0.0, 0.0)) -> SDF:
    """Box of full edge lengths ``size`` whose edges are rounded by ``radius``
    (0 <= radius <= half the smallest edge).  Exact."""
    s = check_vec3("size", size, positive=True)
    r = check_scalar("radius", radius, nonneg=True)
    if r > s.min() / 2.0:
        raise ValueError(f"radius {r} exceeds half the smallest edge {s.min() / 2.0}")
    c = check_vec3("center", center)
    return Box((), (*c, *(s / 2.0), r))


# ---------------------------------------------------------------------------
# axis permutation (exact): maps a z-aligned shape onto x or y
# ---------------------------------------------------------------------------


def _np_permute(p, axis):
    # local q such that q.z = p[axis]; cyclic, so a proper rotation
    if axis == 0:
        return p[:, [1, 2, 0]]
    if axis == 1:
        return p[:, [2, 0, 1]]
    return p


@ti.func
def ti_permute(p, axis: ti.template()):
    q = p
    if ti.static(axis == 0):
        q = ti.Vector([p[1], p[2], p[0]])
    elif ti.static(axis == 1):
        q = ti.Vector([p[2], p[0], p[1]])
    return q


instruction("permute", args=[VEC], result=VEC, static=1, numpy=_np_permute, taichi=ti_permute, glsl="pPermute")


class Orient(SDF):
    """Child evaluated in a cyclically permuted frame: its z axis lies along
    ``axis``.  Exact when the child is."""

    __slots__ = ()

    def enter(self, b: Builder, p: int):
        q = b.emit("permute", [p], static=[self.static[0]])
        return [(self.children[0], q)]

    def exit(self, b: Builder, p: int, values: list[int]) -> int:
        return values[0]

    def _metadata(self):
        c = self.children[0]
        lo, hi = c.bounds
        axis = self.static[0]
        # world coordinate w = local index perm[w]
        perm = {0: [2, 0, 1], 1: [1, 2, 0], 2: [0, 1, 2]}[axis]
        return c.exact, c.lipschitz, (lo[perm], hi[perm]), c.growth


def _oriented(shape: SDF, axis: Any) -> SDF:
    a = check_axis(axis)
    return shape if a == 2 else Orient((shape,), (), (a,))


# ---------------------------------------------------------------------------
# cylinders
# ---------------------------------------------------------------------------


def _np_cylinder(p, r):
    return np.hypot(p[:, 0], p[:, 1]) - r


@ti.func
def ti_cylinder(p, r):
    return ti.sqrt(p[0] * p[0] + p[1] * p[1]) - r


instruction("cylinder", args=[VEC], params=[1], numpy=_np_cylinder, taichi=ti_cylinder, glsl="fCylinderInf")


class Cylinder(SDF):
    """Infinite cylinder of radius r along z.  Exact."""

    __slots__ = ()
    emits = "cylinder"

    def _metadata(self):
        r = self.params[0]
        return True, 1.0, (np.array([-r, -r, -np.inf]), np.array([r, r, np.inf])), 1.0


def cylinder(radius: float, axis: str = "z") -> SDF:
    """Infinite cylinder of ``radius`` along ``axis`` through the origin.  Exact."""
    r = check_scalar("radius", radius, positive=True)
    return _oriented(Cylinder((), (r,)), axis)


def _np_capped_cylinder(p, r, hh):
    dx = np.abs(np.hypot(p[:, 0], p[:, 1])) - r
    dz = np.abs(p[:, 2]) - hh
    return np.minimum(np.maximum(dx, dz), 0.0) + np.hypot(np.maximum(dx, 0.0), np.maximum(dz, 0.0))


@ti.func
def ti_capped_cylinder(p, r, hh):
    dx = ti.sqrt(p[0] * p[0] + p[1] * p[1]) - r
    dz = ti.abs(p[2]) - hh
    mx = ti.max(dx, 0.0)
    mz = ti.max(dz, 0.0)
    return ti.min(ti.max(dx, dz), 0.0) + ti.sqrt(mx * mx + mz * mz)


instruction(
    "capped_cylinder", args=[VEC], params=[1, 1], numpy=_np_capped_cylinder, taichi=ti_capped_cylinder, glsl="fCylinder"
)


class CappedCylinder(SDF):
    """Cylinder of radius r and half-height hh along z, centred.  Exact."""

    __slots__ = ()
    emits = "capped_cylinder"

    def _metadata(self):
        r, hh = self.params
        return True, 1.0, (np.array([-r, -r, -hh]), np.array([r, r, hh])), 1.0


def capped_cylinder(radius: float, height: float, axis: str = "z") -> SDF:
    """Solid cylinder of ``radius`` and full ``height`` along ``axis``, centred
    at the origin.  Exact."""
    r = check_scalar("radius", radius, positive=True)
    h = check_scalar("height", height, positive=True)
    return _oriented(CappedCylinder((), (r, h / 2.0)), axis)


# ---------------------------------------------------------------------------
# capsule
# ---------------------------------------------------------------------------


def _np_capsule(p, a, bb, r):
    pa = p - a
    ba = bb - a
    h = np.clip(pa @ ba / max(float(np.dot(ba, ba)), 1e-30), 0.0, 1.0)
    return np.linalg.norm(pa - h[:, None] * ba, axis=1) - r


@ti.func
def ti_capsule(p, a, bb, r):
    pa = p - a
    ba = bb - a
    # a == b gives pa . ba = 0, hence h = 0 (no literal-typed variable: f64 stays f64)
    h = ti.math.clamp(dot3(pa, ba) / ti.max(dot3(ba, ba), 1e-30), 0.0, 1.0)
    return norm3(pa - h * ba) - r


instruction("capsule", args=[VEC], params=[3, 3, 1], numpy=_np_capsule, taichi=ti_capsule, glsl="fCapsule")


class Capsule(SDF):
    """Points within r of the segment a-b.  Exact."""

    __slots__ = ()
    emits = "capsule"

    def _metadata(self):
        a = np.array(self.params[:3])
        bb = np.array(self.params[3:6])
        r = self.params[6]
        return True, 1.0, (np.minimum(a, bb) - r, np.maximum(a, bb) + r), 1.0


def capsule(a: Vec3, b: Vec3, radius: float) -> SDF:
    """Capsule: all points within ``radius`` of the segment from ``a`` to ``b``.  Exact."""
    pa = check_vec3("a", a)
    pb = check_vec3("b", b)
    r = check_scalar("radius", radius, positive=True)
    return Capsule((), (*pa, *pb, r))


# ---------------------------------------------------------------------------
# torus (in the XY plane)
# ---------------------------------------------------------------------------


def _np_torus(p, major, minor):
    q = np.hypot(p[:, 0], p[:, 1]) - major
    return np.hypot(q, p[:, 2]) - minor


@ti.func
def ti_torus(p, major, minor):
    q = ti.sqrt(p[0] * p[0] + p[1] * p[1]) - major
    return ti.sqrt(q * q + p[2] * p[2]) - minor


instruction("torus", args=[VEC], params=[1, 1], numpy=_np_torus, taichi=ti_torus, glsl="fTorus")


class Torus(SDF):
    """Torus about z (major radius R, tube radius r).  Exact for r <= R; a
    self-intersecting spindle torus (r > R) is exact only outside."""

    __slots__ = ()
    emits = "torus"

    def _metadata(self):
        big, small = self.params
        e = big + small
        return small <= big, 1.0, (np.array([-e, -e, -small]), np.array([e, e, small])), 1.0


def torus(major: float, minor: float) -> SDF:
    """Torus in the XY plane about the z axis: ring radius ``major``, tube
    radius ``minor`` (both metres).  Exact when ``minor <= major``."""
    big = check_scalar("major", major, positive=True)
    small = check_scalar("minor", minor, positive=True)
    return Torus((), (big, small))


# ---------------------------------------------------------------------------
# plane (half-space)
# ---------------------------------------------------------------------------


def _np_plane(p, n, offset):
    return p @ n - offset


@ti.func
def ti_plane(p, n, offset):
    return dot3(p, n) - offset


instruction("plane", args=[VEC], params=[3, 1], numpy=_np_plane, taichi=ti_plane, glsl="fPlane")


class Plane(SDF):
    """Half-space ``n . p < offset`` (unit n).  Exact."""

    __slots__ = ()
    emits = "plane"

    def _metadata(self):
        n = np.array(self.params[:3])
        off = self.params[3]
        lo, hi = -INF3.copy(), INF3.copy()
        nz = np.flatnonzero(n)
        if len(nz) == 1:  # axis-aligned: bounded on one side
            a = nz[0]
            if n[a] > 0:
                hi[a] = off / n[a]
            else:
                lo[a] = off / n[a]
        return True, 1.0, (lo, hi), 1.0


def plane(normal: Vec3 = (0.0, 0.0, 1.0), offset: float = 0.0) -> SDF:
    """Half-space below the plane ``normal . p = offset``; ``normal`` (any
    length, normalised here) points out of the solid.  Exact."""
    n = unit_vector("normal", normal)
    off = check_scalar("offset", offset)
    return Plane((), (*n, off))


# ---------------------------------------------------------------------------
# ellipsoid (a bound)
# ---------------------------------------------------------------------------


def _np_ellipsoid(p, radii):
    return (np.linalg.norm(p / radii, axis=1) - 1.0) * radii.min()


@ti.func
def ti_ellipsoid(p, radii):
    return (norm3(p / radii) - 1.0) * ti.min(radii[0], radii[1], radii[2])


instruction("ellipsoid", args=[VEC], params=[3], numpy=_np_ellipsoid, taichi=ti_ellipsoid, glsl="fEllipsoid")


class Ellipsoid(SDF):
    """Ellipsoid ``|p / radii| < 1`` as ``(|p / radii| - 1) * min(radii)``: a
    1-Lipschitz bound (never above the true distance), not exact."""

    __slots__ = ()
    emits = "ellipsoid"

    def _metadata(self):
        r = np.array(self.params)
        # outside the box, p lies on the (1+e)-scaled ellipsoid, inside the
        # (1+e)-scaled box, so dist(p, box) <= e |r| while f = e min(r)
        return False, 1.0, (-r, r), float(r.min() / np.linalg.norm(r))


def ellipsoid(radii: Vec3) -> SDF:
    """Axis-aligned ellipsoid with semi-axes ``radii`` (metres).  A bound."""
    r = check_vec3("radii", radii, positive=True)
    return Ellipsoid((), tuple(r))


# ---------------------------------------------------------------------------
# cone (capped; exact)
# ---------------------------------------------------------------------------


def _np_cone(p, r1, r2, hh):
    qx = np.hypot(p[:, 0], p[:, 1])
    qy = p[:, 2]
    k1x, k1y = r2, hh
    k2x, k2y = r2 - r1, 2.0 * hh
    cax = qx - np.minimum(qx, np.where(qy < 0.0, r1, r2))
    cay = np.abs(qy) - hh
    t = np.clip(((k1x - qx) * k2x + (k1y - qy) * k2y) / (k2x * k2x + k2y * k2y), 0.0, 1.0)
    cbx = qx - k1x + k2x * t
    cby = qy - k1y + k2y * t
    s = np.where((cbx < 0.0) & (cay < 0.0), -1.0, 1.0)
    return s * np.sqrt(np.minimum(cax * cax + cay * cay, cbx * cbx + cby * cby))


@ti.func
def ti_cone(p, r1, r2, hh):
    qx = ti.sqrt(p[0] * p[0] + p[1] * p[1])
    qy = p[2]
    k1x, k1y = r2, hh
    k2x, k2y = r2 - r1, 2.0 * hh
    rr = r2
    if qy < 0.0:
        rr = r1
    cax = qx - ti.min(qx, rr)
    cay = ti.abs(qy) - hh
    t = ti.math.clamp(((k1x - qx) * k2x + (k1y - qy) * k2y) / (k2x * k2x + k2y * k2y), 0.0, 1.0)
    cbx = qx - k1x + k2x * t
    cby = qy - k1y + k2y * t
    s = 1.0
    if cbx < 0.0 and cay < 0.0:
        s = -1.0
    return s * ti.sqrt(ti.min(cax * cax + cay * cay, cbx * cbx + cby * cby))


instruction("cone", args=[VEC], params=[1, 1, 1], numpy=_np_cone, taichi=ti_cone, glsl="fCappedCone")


class Cone(SDF):
    """Capped cone along z: radius r1 at z = -hh, r2 at z = +hh.  Exact."""

    __slots__ = ()
    emits = "cone"

    def _metadata(self):
        r1, r2, hh = self.params
        r = max(r1, r2)
        return True, 1.0, (np.array([-r, -r, -hh]), np.array([r, r, hh])), 1.0


def cone(radius: float, height: float, top_radius: float = 0.0, axis: str = "z") -> SDF:
    """Cone (or frustum) of full ``height`` along ``axis``, centred at the
    origin: base ``radius`` at the low end, ``top_radius`` at the high end
    (0 for a pointed cone).  Exact."""
    r1 = check_scalar("radius", radius, positive=True)
    h = check_scalar("height", height, positive=True)
    r2 = check_scalar("top_radius", top_radius, nonneg=True)
    return _oriented(Cone((), (r1, r2, h / 2.0)), axis)


# ---------------------------------------------------------------------------
# everything (all of space): the cell of a one-seed pattern
# ---------------------------------------------------------------------------
EVERYTHING = -(2.0**99)  # about -6.3e29; a power of two, so float32, float64 and GLSL agree exactly


def _np_constant(p, c):
    return np.full(len(p), c)


@ti.func
def ti_constant(p, c):
    return 0.0 * p[0] + c


instruction("constant", args=[VEC], params=[1], numpy=_np_constant, taichi=ti_constant, glsl="fConstant")


class Everything(SDF):
    """All of space: the constant -2^99 (no surface anywhere)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return b.emit("constant", [p], (EVERYTHING,))

    def _metadata(self):
        return False, 1.0, (-INF3.copy(), INF3.copy()), 1.0


def everything() -> SDF:
    """The shape that fills all of space (value -2^99, about -6.3e29, everywhere)."""
    return Everything((), ())


PRIMITIVES = {
    "sphere": lambda: sphere(0.7, center=(0.1, -0.05, 0.02)),
    "box": lambda: box((1.2, 0.8, 0.6), center=(0.05, 0.0, -0.1)),
    "rounded_box": lambda: rounded_box((1.0, 0.9, 0.7), 0.15),
    "cylinder": lambda: cylinder(0.4, axis="x"),
    "capped_cylinder": lambda: capped_cylinder(0.5, 1.2, axis="y"),
    "capsule": lambda: capsule((-0.4, 0.1, 0.0), (0.5, -0.2, 0.3), 0.3),
    "torus": lambda: torus(0.6, 0.2),
    "plane": lambda: plane((0.3, -0.2, 1.0), 0.1),
    "ellipsoid": lambda: ellipsoid((0.8, 0.5, 0.3)),
    "cone": lambda: cone(0.6, 1.0, axis="x"),
    "frustum": lambda: cone(0.6, 1.0, top_radius=0.25),
}
"""One instance of every primitive, used by the conformance suite and docs."""
