"""Space transforms: translate, rotate, scale, orient, twist, bend, repeat.

A transform maps the query point into the child's frame (a point
instruction) and, where the map is not an isometry, corrects the distance on
the way back.  Rigid maps and uniform scale keep exactness; per-axis scale,
twist and bend give bounds with a proven Lipschitz constant.
"""

import math
from typing import Any

import numpy as np

from .._taichi import ti
from .._ti_math import dot3
from .node import (
    SDF,
    ArgumentTypeError,
    Vec3,
    check_axis,
    check_scalar,
    check_vec3,
    sdf_methods,
    unit_vector,
)
from .primitives import Orient
from .program import SCALAR, VEC, Builder, instruction


# ---------------------------------------------------------------------------
# point and distance instructions
# ---------------------------------------------------------------------------
def _np_translate(p, t):
    return p - t


@ti.func
def ti_translate(p, t):
    return p - t


def _np_linear(p, r0, r1, r2):
    return np.stack([p @ r0, p @ r1, p @ r2], axis=1)


@ti.func
def ti_linear(p, r0, r1, r2):
    return ti.Vector([dot3(p, r0), dot3(p, r1), dot3(p, r2)])


def _np_mul_point(p, s):
    return p * s


@ti.func
def ti_mul_point(p, s):
    return p * s


def _np_mul(d, s):
    return d * s


@ti.func
def ti_mul(d, s):
    return d * s


instruction(
    "translate", args=[VEC], params=[3], result=VEC, numpy=_np_translate, taichi=ti_translate, glsl="pTranslate"
)
instruction("linear", args=[VEC], params=[3, 3, 3], result=VEC, numpy=_np_linear, taichi=ti_linear, glsl="pLinear")
instruction("mul_point", args=[VEC], params=[3], result=VEC, numpy=_np_mul_point, taichi=ti_mul_point, glsl="pScale")
instruction("mul", args=[SCALAR], params=[1], numpy=_np_mul, taichi=ti_mul, glsl="fScale")


# ---------------------------------------------------------------------------
# translate
# ---------------------------------------------------------------------------
class Translate(SDF):
    __slots__ = ()

    def enter(self, b: Builder, p: int):
        return [(self.children[0], b.emit("translate", [p], self.params))]

    def exit(self, b, p, values):
        return values[0]

    def _metadata(self):
        c = self.children[0]
        t = np.array(self.params)
        lo, hi = c.bounds
        return c.exact, c.lipschitz, (lo + t, hi + t), c.growth


def translate(shape: SDF, offset: Vec3) -> SDF:
    """Move ``shape`` by ``offset`` metres.  Consecutive translations merge."""
    _check_shape("translate", shape)
    t = check_vec3("offset", offset)
    if isinstance(shape, Translate):
        t = t + np.array(shape.params)
        shape = shape.children[0]
    return Translate((shape,), tuple(t))


# ---------------------------------------------------------------------------
# rotate
# ---------------------------------------------------------------------------
def rotation_matrix(
    angle: float | None = None, axis: Vec3 | str = "z", *, quaternion: Vec3 | None = None, matrix: Any = None
) -> np.ndarray:
    """A proper 3x3 rotation from an angle (radians, right-handed about
    ``axis``), a unit quaternion ``(w, x, y, z)`` or a matrix (checked)."""
    given = sum(x is not None for x in (angle, quaternion, matrix))
    if given != 1:
        raise ValueError("rotate needs exactly one of angle, quaternion or matrix")
    if matrix is not None:
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (3, 3) or not np.all(np.isfinite(m)):
            raise ValueError(f"rotation matrix must be a finite 3x3 array, got shape {m.shape}")
        if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
            raise ValueError("matrix is not a proper rotation (orthonormal with determinant +1)")
        return m
    if quaternion is not None:
        q = np.asarray(quaternion, dtype=np.float64)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise ValueError("quaternion must be 4 finite numbers (w, x, y, z)")
        n = np.linalg.norm(q)
        if n == 0:
            raise ValueError("quaternion must be non-zero")
        q = q / np.max(np.abs(q))  # no overflow for huge inputs
        w, x, y, z = q / np.linalg.norm(q)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    a = check_scalar("angle", angle)
    if isinstance(axis, str):
        u = np.eye(3)[check_axis(axis)]
    else:
        u = unit_vector("rotation axis", axis)
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * (k @ k)


def _abs_times(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """|m| @ v with 0 * inf = 0 (interval extents of a rotated box)."""
    with np.errstate(invalid="ignore"):  # the 0 * inf products are replaced by 0 just below
        prod = np.where(m == 0, 0.0, np.abs(m) * v[None, :])
    return prod.sum(axis=1)


class Rotate(SDF):
    """Child evaluated at ``R^T p`` (params: the rows of R^T)."""

    __slots__ = ()

    @property
    def matrix(self) -> np.ndarray:
        """The rotation R (world from local)."""
        return np.array(self.params).reshape(3, 3).T

    def enter(self, b, p):
        return [(self.children[0], b.emit("linear", [p], self.params))]

    def exit(self, b, p, values):
        return values[0]

    def _metadata(self):
        c = self.children[0]
        lo, hi = c.bounds
        r = self.matrix
        finite = np.isfinite(lo) & np.isfinite(hi)
        centre = np.where(finite, (np.where(finite, lo, 0) + np.where(finite, hi, 0)) / 2, 0.0)
        half = np.where(finite, (np.where(finite, hi, 0) - np.where(finite, lo, 0)) / 2, np.inf)
        ctr = r @ centre
        ext = _abs_times(r, half)
        return c.exact, c.lipschitz, (ctr - ext, ctr + ext), c.growth


def rotate(
    shape: SDF,
    angle: float | None = None,
    axis: Vec3 | str = "z",
    *,
    quaternion: Vec3 | None = None,
    matrix: Any = None,
) -> SDF:
    """Rotate ``shape`` about the origin.  Exact when the shape is."""
    _check_shape("rotate", shape)
    r = rotation_matrix(angle, axis, quaternion=quaternion, matrix=matrix)
    if isinstance(shape, Rotate):
        r = r @ shape.matrix
        shape = shape.children[0]
    return Rotate((shape,), tuple(r.T.reshape(-1)))


# ---------------------------------------------------------------------------
# scale
# ---------------------------------------------------------------------------
class Scale(SDF):
    """Child at ``p / s``, distance times ``min(s)`` (params: s).  Uniform
    scale is exact; per-axis scale is a bound with the child's Lipschitz
    constant, since ``|grad| <= L min(s) / min(s)``."""

    __slots__ = ()

    def enter(self, b, p):
        s = np.array(self.params)
        return [(self.children[0], b.emit("mul_point", [p], tuple(1.0 / s)))]

    def exit(self, b, p, values):
        return b.emit("mul", [values[0]], (min(self.params),))

    def _metadata(self):
        c = self.children[0]
        s = np.array(self.params)
        lo, hi = c.bounds
        uniform = bool(np.all(s == s[0]))
        growth = c.growth * s.min() / s.max()
        return c.exact and uniform, c.lipschitz, (lo * s, hi * s), growth


def scale(shape: SDF, factor: float | Vec3) -> SDF:
    """Scale ``shape`` about the origin by ``factor`` > 0 (scalar: exact;
    3-vector: a bound)."""
    _check_shape("scale", shape)
    s = check_vec3("factor", factor, positive=True)
    if isinstance(shape, Scale):
        s = s * np.array(shape.params)
        shape = shape.children[0]
    return Scale((shape,), tuple(s))


def orient(shape: SDF, axis: str) -> SDF:
    """Map the shape's z axis onto ``axis`` by a cyclic axis permutation
    (a proper rotation, so exactness is kept)."""
    _check_shape("orient", shape)
    a = check_axis(axis)
    return shape if a == 2 else Orient((shape,), (), (a,))


# ---------------------------------------------------------------------------
# twist and bend: rotations about z by an angle that varies along z (twist)
# or x (bend).  Both preserve r = |p.xy| and z, so the child stays in the
# cylinder r <= R of its bounds.  Inside it the map's Jacobian norm is at most
# Lc, so f(T(p)) / Lc is a bound.  Outside it, with p_c the radial projection
# of p onto the cylinder (non-expansive, and |p - q|^2 >= |p - p_c|^2 +
# |p_c - q|^2 for q in it), sqrt((r - R)^2 + max(f(T(p_c)) / Lc, 0)^2) is a
# bound; the two agree on r = R and the result keeps Lipschitz max(1, L).
# ---------------------------------------------------------------------------
def _np_radial_clamp(p, radius):
    r = np.hypot(p[:, 0], p[:, 1])
    f = radius / np.maximum(np.maximum(r, radius), 1e-30)
    return np.stack([p[:, 0] * f, p[:, 1] * f, p[:, 2]], axis=1)


def _np_rot_xy(p, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)


def _np_twist(p, rate, radius):
    q = _np_radial_clamp(p, radius)
    return _np_rot_xy(q, rate * q[:, 2])


def _np_bend(p, rate, radius):
    q = _np_radial_clamp(p, radius)
    return _np_rot_xy(q, rate * q[:, 0])


def _np_warp_post(d, p, radius, lc):
    r = np.hypot(p[:, 0], p[:, 1])
    inner = d / lc
    return np.where(r <= radius, inner, np.hypot(r - radius, np.maximum(inner, 0.0)))


@ti.func
def _ti_radial_clamp(p, radius):
    r = ti.sqrt(p[0] * p[0] + p[1] * p[1])
    # 1 inside the cylinder; written without a literal so f64 kernels stay f64
    f = radius / ti.max(r, radius, 1e-30)
    return ti.Vector([p[0] * f, p[1] * f, p[2]])


@ti.func
def _ti_rot_xy(p, angle):
    c = ti.cos(angle)
    s = ti.sin(angle)
    return ti.Vector([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])


@ti.func
def ti_twist(p, rate, radius):
    q = _ti_radial_clamp(p, radius)
    return _ti_rot_xy(q, rate * q[2])


@ti.func
def ti_bend(p, rate, radius):
    q = _ti_radial_clamp(p, radius)
    return _ti_rot_xy(q, rate * q[0])


@ti.func
def ti_warp_post(d, p, radius, lc):
    r = ti.sqrt(p[0] * p[0] + p[1] * p[1])
    inner = d / lc
    out = inner
    if r > radius:
        a = r - radius
        b = ti.max(inner, 0.0)
        out = ti.sqrt(a * a + b * b)
    return out


instruction("twist", args=[VEC], params=[1, 1], result=VEC, numpy=_np_twist, taichi=ti_twist, glsl="pTwist")
instruction("bend", args=[VEC], params=[1, 1], result=VEC, numpy=_np_bend, taichi=ti_bend, glsl="pBend")
instruction(
    "warp_post", args=[SCALAR, VEC], params=[1, 1], numpy=_np_warp_post, taichi=ti_warp_post, glsl="fRadialBound"
)


class _RadialWarp(SDF):
    """Shared by twist and bend (params: rate, R, Lc)."""

    __slots__ = ()
    point_op = ""

    def enter(self, b, p):
        rate, radius, _ = self.params
        return [(self.children[0], b.emit(self.point_op, [p], (rate, radius)))]

    def exit(self, b, p, values):
        _, radius, lc = self.params
        return b.emit("warp_post", [values[0], p], (radius, lc))

    def _metadata(self):
        c = self.children[0]
        _, radius, lc = self.params
        lo, hi = c.bounds
        box = (np.array([-radius, -radius, lo[2]]), np.array([radius, radius, hi[2]]))
        return False, max(1.0, c.lipschitz), box, min(1.0, c.growth / lc)


class Twist(_RadialWarp):
    __slots__ = ()
    point_op = "twist"


class Bend(_RadialWarp):
    __slots__ = ()
    point_op = "bend"


def _xy_radius(shape: SDF, what: str) -> float:
    lo, hi = shape.bounds
    if not shape.bounded:
        raise ValueError(f"{what} needs a bounded shape (bounds are {lo.tolist()}..{hi.tolist()})")
    corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    return float(np.max(np.hypot(corners[:, 0], corners[:, 1])))


def twist(shape: SDF, rate: float) -> SDF:
    """Twist ``shape`` about the z axis by ``rate`` radians per metre of z.

    The Jacobian of ``(x, y, z) -> (Rot(rate z) (x, y), z)`` at radius r has
    norm ``|rate| r / 2 + sqrt(1 + rate^2 r^2 / 4)``; it is evaluated at the
    shape's radius R.  A bound with Lipschitz ``max(1, L)``."""
    _check_shape("twist", shape)
    k = check_scalar("rate", rate)
    radius = _xy_radius(shape, "twist")
    lc = abs(k) * radius / 2 + math.sqrt(1 + (k * radius) ** 2 / 4)
    return Twist((shape,), (k, radius, lc))


def bend(shape: SDF, rate: float) -> SDF:
    """Bend ``shape`` in the xy plane: rotate about z by ``rate * x`` radians.

    The Jacobian ``Rot (I + rate (-y, x) e_x^T)`` has norm at most
    ``1 + |rate| R`` on the shape's radius R.  A bound with Lipschitz
    ``max(1, L)``."""
    _check_shape("bend", shape)
    k = check_scalar("rate", rate)
    radius = _xy_radius(shape, "bend")
    return Bend((shape,), (k, radius, 1 + abs(k) * radius))


# ---------------------------------------------------------------------------
# repeat: for a point in cell c with offset u, the nearest copy is among the
# 2^k cells c + {0, sign(u_i)} of the repeated axes (per axis, every other
# cell is farther from every point of its copy), so the minimum over them is
# exact when the child fits in one cell.
# ---------------------------------------------------------------------------
def _np_repeat(p, period, lo, hi, corner):
    c = np.round(p / period)
    u = p - c * period
    bits = np.array([(corner >> a) & 1 for a in range(3)], dtype=np.float64)
    m = c + bits * np.where(u >= 0, 1.0, -1.0)
    m = np.clip(m, lo, hi)
    return p - m * period


@ti.func
def ti_repeat(p, period, lo, hi, corner: ti.template()):
    c = ti.round(p / period)
    u = p - c * period
    m = c
    for a in ti.static(range(3)):
        if ti.static((corner >> a) & 1):
            s = 1.0
            if u[a] < 0:
                s = -1.0
            m[a] += s
    m = ti.math.clamp(m, lo, hi)
    return p - m * period


instruction(
    "repeat", args=[VEC], params=[3, 3, 3], result=VEC, static=1, numpy=_np_repeat, taichi=ti_repeat, glsl="pRepeat"
)


class Repeat(SDF):
    """params: period, lowest and highest cell index per axis; static: the
    mask of repeated axes."""

    __slots__ = ()

    def enter(self, b, p):
        mask = self.static[0]
        axes = [a for a in range(3) if (mask >> a) & 1]
        corners = sorted({sum(((c >> i) & 1) << a for i, a in enumerate(axes)) for c in range(1 << len(axes))})
        return [(self.children[0], b.emit("repeat", [p], self.params, [c])) for c in corners]

    def exit(self, b, p, values):
        acc = values[0]
        for v in values[1:]:
            acc = b.emit("min", [acc, v])
        return acc

    def _metadata(self):
        c = self.children[0]
        period = np.array(self.params[:3])
        lo_i = np.array(self.params[3:6])
        hi_i = np.array(self.params[6:9])
        lo, hi = c.bounds
        inf = np.abs(lo_i) >= _INFINITE
        new_lo = np.where(inf, -np.inf, lo + lo_i * period)
        new_hi = np.where(inf, np.inf, hi + hi_i * period)
        return c.exact, c.lipschitz, (new_lo, new_hi), c.growth


_INFINITE = 1e9  # cell index standing for "no limit" (finite, so float32 and GLSL agree)


def repeat(shape: SDF, period: float | Vec3, count: int | Vec3 | None = None) -> SDF:
    """Repeat ``shape`` on a grid of cell size ``period`` (metres, per axis).

    ``count`` is the number of extra copies on each side per axis (0: that
    axis is not repeated; ``None``: infinitely many).  The shape must fit in
    one cell along every repeated axis, which keeps the result exact.
    """
    _check_shape("repeat", shape)
    per = check_vec3("period", period, positive=True)
    if count is None:
        n = np.full(3, _INFINITE)
    else:
        n = check_vec3("count", count)
        if np.any(n < 0) or np.any(n != np.round(n)):
            raise ValueError(f"count must be non-negative integers, got {n.tolist()}")
    mask = int(sum(1 << a for a in range(3) if n[a] > 0))
    if mask == 0:
        return shape
    lo, hi = shape.bounds
    for a in range(3):
        if n[a] > 0 and (lo[a] < -per[a] / 2 - 1e-12 or hi[a] > per[a] / 2 + 1e-12):
            raise ValueError(
                f"repeat: the shape spans [{lo[a]:.6g}, {hi[a]:.6g}] along axis {'xyz'[a]}, "
                f"which does not fit in a cell of period {per[a]:.6g} centred at 0"
            )
    return Repeat((shape,), (*per, *(-n), *n), (mask,))


def _check_shape(what: str, shape: Any) -> None:
    if not isinstance(shape, SDF):
        raise ArgumentTypeError(f"{what}: expected an SDF shape, got {type(shape).__name__}")


sdf_methods(translate=translate, rotate=rotate, scale=scale, orient=orient, twist=twist, bend=bend, repeat=repeat)
