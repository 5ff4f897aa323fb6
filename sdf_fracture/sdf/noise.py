"""Seeded 3-D gradient noise (improved Perlin) with fBm octaves.

Deterministic across backends: lattice corners are hashed with 32-bit
integer arithmetic that numpy, Taichi and GLSL compute identically, so a seed
gives the same field everywhere.  The seed is a parameter (not structure):
changing it does not recompile a kernel.

Bounds (per octave of unit frequency), computed by ``_noise_bounds`` below and
checked by the tests against sampled gradients:

* ``|n(p)| <= NOISE_AMPLITUDE``
* ``|grad n(p)| <= NOISE_LIPSCHITZ``

For each position in the unit cell the gradient is ``sum_c J_c(p) g_c`` over
the 8 corners and their hashed gradients g_c; the bound holds for every hash
outcome.  It is maximised over a grid of positions and rounded up by more
than the largest change between neighbouring grid points.
"""

import numpy as np

from .._taichi import ti
from .node import Field, check_scalar
from .program import VEC, instruction

# Perlin's 12 edge gradients, indexed by hash & 15 (4 repeated)
_GRADS = np.array(
    [
        [1, 1, 0],
        [-1, 1, 0],
        [1, -1, 0],
        [-1, -1, 0],
        [1, 0, 1],
        [-1, 0, 1],
        [1, 0, -1],
        [-1, 0, -1],
        [0, 1, 1],
        [0, -1, 1],
        [0, 1, -1],
        [0, -1, -1],
        [1, 1, 0],
        [0, -1, 1],
        [-1, 1, 0],
        [0, -1, -1],
    ],
    dtype=np.float64,
)

NOISE_AMPLITUDE = 1.12  # see _noise_bounds; rounded up
NOISE_LIPSCHITZ = 4.0  # see _noise_bounds; rounded up

_M1, _M2, _M3, _M4 = 0x9E3779B1, 0x85EBCA77, 0xC2B2AE3D, 0x27D4EB2F
_F1, _F2 = 0x7FEB352D, 0x846CA68B


def _np_hash(ix, iy, iz, seed):
    with np.errstate(over="ignore"):
        h = np.uint32(seed) * np.uint32(_M1)
        h = h ^ (ix.astype(np.int64).astype(np.uint32) * np.uint32(_M2))
        h = h ^ (iy.astype(np.int64).astype(np.uint32) * np.uint32(_M3))
        h = h ^ (iz.astype(np.int64).astype(np.uint32) * np.uint32(_M4))
        h = h ^ (h >> np.uint32(16))
        h = h * np.uint32(_F1)
        h = h ^ (h >> np.uint32(15))
        h = h * np.uint32(_F2)
        h = h ^ (h >> np.uint32(16))
    return h


def _fade(t):
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _np_perlin(p, seed):
    fl = np.floor(p)
    i = fl.astype(np.int64)
    f = p - fl
    u = _fade(f)
    out = np.zeros(len(p))
    for corner in range(8):
        o = np.array([(corner >> a) & 1 for a in range(3)])
        h = _np_hash(i[:, 0] + o[0], i[:, 1] + o[1], i[:, 2] + o[2], seed)
        g = _GRADS[(h & np.uint32(15)).astype(np.int64)]
        d = f - o
        w = np.prod(np.where(o == 1, u, 1.0 - u), axis=1)
        out += w * np.einsum("ij,ij->i", g, d)
    return out


def _np_fbm(p, freq, gain, lacunarity, seed, octaves):
    total = np.zeros(len(p))
    amp = 1.0
    f = freq
    s = int(seed)
    for o in range(octaves):
        total += amp * _np_perlin(p * f, s + 101 * o)
        amp *= gain
        f *= lacunarity
    return total


def _np_fbm3(p, freq, gain, lacunarity, seed, octaves):
    return np.stack([_np_fbm(p, freq, gain, lacunarity, seed + 1009 * c, octaves) for c in range(3)], axis=1)


@ti.func
def _ti_hash(ix, iy, iz, seed):
    h = ti.cast(seed, ti.u32) * ti.u32(_M1)
    h = h ^ (ti.cast(ix, ti.u32) * ti.u32(_M2))
    h = h ^ (ti.cast(iy, ti.u32) * ti.u32(_M3))
    h = h ^ (ti.cast(iz, ti.u32) * ti.u32(_M4))
    h = h ^ (h >> ti.u32(16))
    h = h * ti.u32(_F1)
    h = h ^ (h >> ti.u32(15))
    h = h * ti.u32(_F2)
    h = h ^ (h >> ti.u32(16))
    return h


@ti.func
def _ti_grad_dot(h, x, y, z):
    # Perlin's gradient selection, identical to _GRADS[h & 15]
    hh = h & ti.u32(15)
    u = y
    if hh < 8:
        u = x
    v = z
    if hh < 4:
        v = y
    elif hh == 12 or hh == 14:
        v = x
    su = u
    if hh & ti.u32(1):
        su = -u
    sv = v
    if hh & ti.u32(2):
        sv = -v
    return su + sv


@ti.func
def _ti_perlin(p, seed):
    # runtime loops (not ti.static): unrolling 8 corners x octaves x channels
    # made one warp node take 5.5 s to compile; the loops cost little to run
    fl = ti.floor(p)
    i = ti.cast(fl, ti.i32)
    f = p - fl
    u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0)
    out = 0.0 * p[0]
    for corner in range(8):
        ox = corner & 1
        oy = (corner >> 1) & 1
        oz = (corner >> 2) & 1
        h = _ti_hash(i[0] + ox, i[1] + oy, i[2] + oz, seed)
        wx = u[0] * ox + (1.0 - u[0]) * (1 - ox)
        wy = u[1] * oy + (1.0 - u[1]) * (1 - oy)
        wz = u[2] * oz + (1.0 - u[2]) * (1 - oz)
        out += wx * wy * wz * _ti_grad_dot(h, f[0] - ox, f[1] - oy, f[2] - oz)
    return out


@ti.func
def ti_fbm(p, freq, gain, lacunarity, seed, octaves: ti.template()):
    total = 0.0 * p[0]
    amp = 1.0 + 0.0 * p[0]
    f = freq + 0.0 * p[0]
    s = ti.cast(seed, ti.u32)
    for o in range(octaves):
        total += amp * _ti_perlin(p * f, s + ti.cast(101 * o, ti.u32))
        amp *= gain
        f *= lacunarity
    return total


@ti.func
def ti_fbm3(p, freq, gain, lacunarity, seed, octaves: ti.template()):
    s = ti.cast(seed, ti.u32)
    return ti.Vector(
        [
            ti_fbm(p, freq, gain, lacunarity, s, octaves),
            ti_fbm(p, freq, gain, lacunarity, s + ti.u32(1009), octaves),
            ti_fbm(p, freq, gain, lacunarity, s + ti.u32(2018), octaves),
        ]
    )


instruction("fbm", args=[VEC], params=[1, 1, 1, 1], static=1, numpy=_np_fbm, taichi=ti_fbm, glsl="fNoiseFbm")
instruction(
    "fbm3", args=[VEC], params=[1, 1, 1, 1], static=1, result=VEC, numpy=_np_fbm3, taichi=ti_fbm3, glsl="pNoiseFbm3"
)


class Noise(Field):
    """fBm of improved Perlin noise (params: frequency, gain, lacunarity,
    seed; static: octaves).  Not a distance: a scalar field with known
    ``amplitude`` (max |value|) and ``lipschitz`` (max |gradient|, 1/m)."""

    __slots__ = ()

    def exit(self, b, p, values):
        return b.emit("fbm", [p], self.params, self.static)

    @property
    def frequency(self) -> float:
        return self.params[0]

    @property
    def octaves(self) -> int:
        return int(self.static[0])

    def _sums(self) -> tuple[float, float]:
        freq, gain, lac, _ = self.params
        amp = sum(gain**o for o in range(self.octaves))
        lip = sum(gain**o * freq * lac**o for o in range(self.octaves))
        return amp, lip

    @property
    def amplitude(self) -> float:
        return NOISE_AMPLITUDE * self._sums()[0]

    @property
    def lipschitz(self) -> float:
        return NOISE_LIPSCHITZ * self._sums()[1]

    def vector(self, points) -> np.ndarray:
        """Three decorrelated channels at ``points`` (N, 3) -> (N, 3), as used
        by :meth:`SDF.warp`."""
        from .node import check_points

        freq, gain, lac, seed = self.params
        return _np_fbm3(check_points(points), freq, gain, lac, seed, self.octaves)


MAX_SEED = 1 << 23  # seeds (plus channel offsets) travel as float32: integers below 2^24 are exact


def noise(scale: float = 1.0, octaves: int = 4, seed: int = 0, gain: float = 0.5, lacunarity: float = 2.0) -> Noise:
    """Gradient noise field for displacement and warping.

    Parameters
    ----------
    scale:
        Feature size of the first octave in metres (frequency = 1 / scale).
    octaves:
        Number of fBm octaves, 1 to 12.
    seed:
        Integer in [0, 2^23); the same seed gives the same field in every backend.
    gain, lacunarity:
        Amplitude and frequency ratios between octaves (0 < gain <= 1, lacunarity >= 1).
    """
    sc = check_scalar("scale", scale, positive=True)
    if not isinstance(octaves, (int, np.integer)) or isinstance(octaves, bool) or not 1 <= octaves <= 12:
        raise ValueError(f"octaves must be an integer in 1..12, got {octaves!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed < MAX_SEED:
        raise ValueError(f"seed must be an integer in [0, 2^23), got {seed!r}")
    g = check_scalar("gain", gain, positive=True)
    if g > 1:
        raise ValueError(f"gain must be <= 1, got {g}")
    lac = check_scalar("lacunarity", lacunarity)
    if lac < 1:
        raise ValueError(f"lacunarity must be >= 1, got {lac}")
    node = Noise((), (1.0 / sc, g, lac, float(seed)), (int(octaves),))
    try:
        lip = node.lipschitz
    except OverflowError:
        lip = np.inf
    if not np.isfinite(lip):
        raise ValueError(f"noise frequencies overflow: scale={sc}, lacunarity={lac}, octaves={octaves}")
    return node


def _noise_bounds(n: int = 32, k: int = 400) -> tuple[float, float, float]:
    """Worst case of |n| and |grad n| over every hash outcome (module doc).

    Returns (amplitude, lipschitz, largest change of the gradient bound
    between neighbouring grid samples).  For a fixed direction e the maximum
    of ``e . sum_c J_c g_c`` over the gradient choices is the sum of per-corner
    maxima (the choices are independent); the norm is the maximum over e,
    taken over ``k`` spiral directions and divided by the cosine of their
    covering angle.  The amplitude is exact per position for the same reason.
    ``n=32`` gives 3.77 with a neighbour change of 0.20, hence 4.0 above.
    """
    t = (np.arange(n) + 0.5) / n
    f = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    i = np.arange(k) + 0.5
    phi = np.arccos(1 - 2 * i / k)
    th = np.pi * (1 + 5**0.5) * i
    dirs = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
    u = _fade(f)
    du = 30.0 * f * f * (f - 1.0) ** 2
    grads = _GRADS[:12]
    amp = np.zeros(len(f))
    lip = np.zeros((len(f), k))
    for corner in range(8):
        o = np.array([(corner >> a) & 1 for a in range(3)])
        w_axis = np.where(o == 1, u, 1.0 - u)
        dw_axis = np.where(o == 1, du, -du)
        w = np.prod(w_axis, axis=1)
        dw = np.stack([dw_axis[:, a] * np.prod(np.delete(w_axis, a, axis=1), axis=1) for a in range(3)], axis=1)
        gd = (f - o) @ grads.T
        amp += w * np.max(np.abs(gd), axis=1)
        # e . J_c g = (e . dw)(g . d) + w (e . g)
        val = (dw @ dirs.T)[:, None, :] * gd[:, :, None] + w[:, None, None] * (grads @ dirs.T)[None, :, :]
        lip += val.max(axis=1)
    best = lip.max(axis=1) / np.cos(0.75 * np.sqrt(4 * np.pi / k))
    grid = best.reshape(n, n, n)
    change = max(float(np.abs(np.diff(grid, axis=a)).max()) for a in range(3))
    return float(amp.max()), float(best.max()), change
