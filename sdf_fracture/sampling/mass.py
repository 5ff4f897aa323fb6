"""Mass properties by sphere-traced parallel rays, with error bars.

Parallel rays along z cross the shape's bounds on a regular grid with a
random shift (one shift per run).  Along each ray the inside intervals are
exact up to the tracing tolerance, and the moments of 1, x and x x^T over an
interval integrate in closed form, so volume, centre of mass and inertia come
from the same rays.  Each shifted grid is an unbiased estimate; ``runs``
independent shifts give a mean and a standard error, and the grid is refined
(4x the rays) until the volume's standard error meets ``rtol``.  Only what the
requested accuracy needs is spent.

Work happens in a frame centred on the shape's bounds (so objects far from
the origin keep their float precision) and float64 kernels by default.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..sdf.node import SDF, check_scalar, check_seed
from .trace import inside_intervals


@dataclass
class MassProperties:
    """Mass properties of a solid of uniform density.

    Units: metres, kilograms (density in kg/m^3).  ``inertia`` is the 3x3
    inertia tensor about the centre of mass (kg m^2), in world axes.
    ``*_stderr`` are standard errors of the mean over ``runs`` independent
    shifted ray grids of ``rays`` rays each; ``converged`` is False when
    ``max_rays`` stopped the refinement before ``rtol`` was met.
    """

    volume: float
    volume_stderr: float
    mass: float
    center_of_mass: np.ndarray
    center_of_mass_stderr: np.ndarray
    inertia: np.ndarray
    inertia_stderr: np.ndarray
    density: float
    rays: int
    runs: int
    converged: bool


def _moments(local: SDF, half: np.ndarray, m: int, shift: np.ndarray, dtype: str) -> np.ndarray:
    """Moments [V, Sx, Sy, Sz, Sxx, Syy, Szz, Sxy, Sxz, Syz] of ``local`` (the
    shape moved so its bounds are centred on the origin) from one m x m grid
    shifted by ``shift`` in [0, 1)^2."""
    h = 2 * half[:2] / m
    x = -half[0] + (np.arange(m) + shift[0]) * h[0]
    y = -half[1] + (np.arange(m) + shift[1]) * h[1]
    gx, gy = (a.reshape(-1) for a in np.meshgrid(x, y, indexing="ij"))
    z0 = -half[2] * 1.001 - 1e-9
    origins = np.stack([gx, gy, np.full(gx.shape, z0)], axis=1)
    t_max = 2 * abs(z0)
    # rays running along a wall parallel to z creep at min_step the whole way:
    # allow that many steps, so the cap only catches a broken Lipschitz bound
    min_step = 1e-4 * t_max
    iv = inside_intervals(
        local, origins, [0.0, 0.0, 1.0], t_max, dtype=dtype, max_intervals=16, min_step=min_step,
        max_steps=int(1.5 * t_max / min_step) + 256,
    )  # fmt: skip
    if iv.overflow.any():
        raise ValueError("a ray crossed more than 16 inside intervals; the shape is too finely layered")
    if not iv.converged.all():
        raise ValueError("sphere tracing hit its step cap; the shape's Lipschitz bound may be far too loose")
    used = np.arange(iv.starts.shape[1])[None, :] < iv.count[:, None]
    a = np.where(used, iv.starts + z0, 0.0)  # local z of interval ends
    b = np.where(used, iv.ends + z0, 0.0)
    length = (b - a).sum(axis=1)
    s1 = ((b**2 - a**2) / 2).sum(axis=1)
    s2 = ((b**3 - a**3) / 3).sum(axis=1)
    da = h[0] * h[1]
    return da * np.array(
        [
            length.sum(),
            (gx * length).sum(),
            (gy * length).sum(),
            s1.sum(),
            (gx * gx * length).sum(),
            (gy * gy * length).sum(),
            s2.sum(),
            (gx * gy * length).sum(),
            (gx * s1).sum(),
            (gy * s1).sum(),
        ]
    )


def _properties(mom: np.ndarray, centre: np.ndarray, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    vol = mom[0]
    c_local = mom[1:4] / vol
    s = np.array([[mom[4], mom[7], mom[8]], [mom[7], mom[5], mom[9]], [mom[8], mom[9], mom[6]]])
    # second moment about the centre of mass, then I = tr(S) Id - S
    s_c = s - vol * np.outer(c_local, c_local)
    inertia = density * (np.trace(s_c) * np.eye(3) - s_c)
    return vol, c_local + centre, inertia


def mass_properties(
    shape: SDF,
    density: float = 1.0,
    rtol: float = 1e-4,
    *,
    runs: int = 8,
    min_grid: int = 32,
    max_rays: int = 1 << 24,
    seed: int = 0,
    dtype: str = "f64",
) -> MassProperties:
    """Volume, mass, centre of mass and inertia of ``shape`` (finite bounds
    required) with error bars; refines until every standard error meets
    ``rtol`` (see the module notes) or ``max_rays`` rays per run.

    Same arguments and seed give the same result.
    """
    if not isinstance(shape, SDF):
        raise ValueError(f"mass_properties: expected an SDF shape, got {type(shape).__name__}")
    rho = check_scalar("density", density, positive=True)
    tol = check_scalar("rtol", rtol, positive=True)
    seed = check_seed(seed)
    if not isinstance(runs, int) or runs < 2:
        raise ValueError(f"runs must be an integer >= 2 (error bars need two), got {runs!r}")
    if not shape.bounded:
        raise ValueError("mass_properties needs a shape with finite bounds (intersect it with a box)")
    lo, hi = shape.bounds
    centre = (lo + hi) / 2
    half = np.maximum((hi - lo) / 2, 1e-12 * max(float(np.max(hi - lo)), 1e-300))
    local = shape.translate(-centre)
    rng = np.random.default_rng(seed)
    m = int(min_grid)
    size = float(np.max(2 * half))
    while True:
        per_run = np.array([_moments(local, half, m, rng.uniform(0, 1, 2), dtype) for _ in range(runs)])
        vols = per_run[:, 0]
        vol = float(vols.mean())
        err = float(vols.std(ddof=1) / np.sqrt(runs))
        if vol > 0 and np.all(vols > 0):
            each = [_properties(r, centre, rho) for r in per_run]
            com_err = np.std([e[1] for e in each], axis=0, ddof=1) / np.sqrt(runs)
            inertia_err = np.std([e[2] for e in each], axis=0, ddof=1) / np.sqrt(runs)
            scale_i = float(np.max(np.abs(np.mean([e[2] for e in each], axis=0))))
            # every output meets rtol: volume relative to itself, the centre
            # relative to the shape's size, inertia relative to its largest entry
            worst = max(err / vol, float(com_err.max()) / size, float(inertia_err.max()) / scale_i)
            converged = worst <= tol
        else:
            converged, worst = False, float("inf")
        if converged or 4 * m * m > max_rays:
            break
        m *= 2
    if vol <= 0:
        raise ValueError("the shape has no volume inside its bounds (empty shape?)")
    if not converged:
        warnings.warn(
            f"mass_properties: rtol {tol} not met with {m * m} rays per run (reached {worst:.2g})", stacklevel=2
        )
    vol, com, inertia = _properties(per_run.mean(axis=0), centre, rho)
    return MassProperties(
        volume=vol,
        volume_stderr=err,
        mass=rho * vol,
        center_of_mass=com,
        center_of_mass_stderr=com_err,
        inertia=inertia,
        inertia_stderr=inertia_err,
        density=rho,
        rays=m * m,
        runs=runs,
        converged=bool(converged),
    )
