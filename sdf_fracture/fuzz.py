"""Random end-to-end cases and the properties every one of them must keep.

A :class:`Case` is a random CSG object (:func:`testing.random_shape`: every
node kind, transforms, smooth blends, noise), a random pattern of any kind
or composition, a random impact (or none) and random options.
:func:`run_case` takes it through the whole pipeline (cells, fragments,
collision hulls, two short simulations, an animated glTF export, a small
render) and checks:

* nothing raises but a documented ``ValueError`` (``REFUSALS``: an empty
  object, an impact that misses it, a request too big for the memory);
* nothing is NaN or infinite (mass properties, meshes, hulls, poses, pixels);
* the fragment volumes add up to the object's volume (measured apart)
  within ``VOLUME_SIGMAS`` of their combined standard errors;
* every fragment mesh is watertight, consistently wound and outward;
* numpy (float64), Taichi (float32) and GLSL agree on the object's and a
  fragment's SDF at sampled points within ``BACKEND_ATOL`` of the size;
* the same case gives the same bytes when run again (every
  ``DETERMINISM_EVERY``-th case: it costs a second run);
* physics: with no impulse and no gravity nothing moves; the mechanical
  energy never exceeds the impact's energy plus the potential energy at the
  start; no piece moves faster than that energy allows.

Kernels are compiled per graph structure, so a case draws its structure
(node kinds, pattern kind, which options are set) from ``index %
structures`` and its numbers (sizes, seeds, points, energies) from
``index``: a run of many cases compiles each structure once.  ``python
benchmarks/stress.py`` runs 1,000 cases and prints what it tried;
``tests/test_fuzz.py`` runs a bounded subset.
"""

from __future__ import annotations

import hashlib
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .fracture.collision import project
from .fracture.impact import Impact
from .patterns import base as _pattern_base
from .sdf import primitives as _prim
from .sdf.node import SDF
from .sdf.noise import noise as _noise
from .testing import random_shape

STRUCTURES = 50
"""Distinct graph structures a run of cases cycles through."""
VOLUME_SIGMAS = 5.0
"""How many combined standard errors the fragments' total volume may be off the object's."""
VOLUME_FLOOR = 1e-3
"""... plus this fraction of the object's volume (the meshing floor's share of thin cells)."""
BACKEND_ATOL = 1e-4
"""Largest |Taichi f32 - numpy f64| and |GLSL - numpy f64| allowed, as a fraction of the object's size."""
REST_TOL = 1e-3
"""Largest motion (fraction of the object's size) with no impulse and no gravity."""
ENERGY_SLACK = 0.1
"""Share of the energy budget the finite-difference energy may exceed it by (frame sampling)."""
REFUSALS = (
    "the impact point is outside the object",
    "has no volume inside its bounds",
    "would need about",  # a MemoryBudgetError
)
"""What the refusals of valid-looking input say; any other ValueError is a failure."""
DETERMINISM_EVERY = 5
"""Every this many cases is run twice and compared byte for byte."""
PATTERN_KINDS = (
    "voronoi",
    "voronoi_impact",
    "voronoi_clustered",
    "voronoi_in_object",
    "slices",
    "bricks",
    "radial",
    "cutout",
    "within",
    "refined",
    "warped",
)
RESOLUTIONS = (16, 20, 24, 32)
MAX_DRAWS = 5
"""Draws of a case's numbers until its object is not empty (an empty one is refused, which tests little)."""
SIMULATED_SECONDS = 0.5
FPS = 30.0
RENDER_SIZE = (32, 24)
GRAVITY = 9.81


@dataclass(frozen=True)
class Case:
    """One random scene: ``shape`` broken by ``pattern`` at ``impact`` (None:
    the pattern as placed) with :func:`fracture` keyword ``options``."""

    index: int
    structure: int
    shape: SDF
    pattern: _pattern_base.Pattern
    pattern_kind: str
    impact: Impact | None
    options: dict[str, Any]

    def describe(self) -> str:
        """A line saying what the case is."""
        imp = "no impact" if self.impact is None else f"impact E={self.impact.energy:.0f} J"
        opts = ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.options.items())
        return (
            f"case {self.index} (structure {self.structure}): {self.shape.node_count()} nodes, "
            f"{self.pattern_kind} ({self.pattern.n_cells} cells), {imp}, {opts}"
        )


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _pattern(kind: str, pick: np.random.Generator, num: np.random.Generator, centre: np.ndarray, size: float, shape):
    """A pattern of ``kind`` about ``centre`` spanning about ``size`` (m)."""
    from . import patterns as P

    lo, hi = centre - size / 2, centre + size / 2
    count = int(num.integers(2, 25))
    seed = int(num.integers(0, 2**31))
    if kind == "voronoi":
        return P.voronoi(P.uniform_seeds(count, lo, hi, seed=seed))
    if kind == "voronoi_impact":
        return P.voronoi(
            P.impact_seeds(
                count, 0.6 * size, center=centre, falloff=float(num.uniform(1, 3)), inner_radius=0.05 * size, seed=seed
            )
        )
    if kind == "voronoi_clustered":
        clusters, per = int(num.integers(2, 5)), int(num.integers(2, 6))
        return P.voronoi(P.clustered_seeds(clusters, per, lo, hi, 0.1 * size, seed=seed))
    if kind == "voronoi_in_object":
        try:
            return P.voronoi(P.seeds_in(shape, count, seed=seed))
        except ValueError:  # an object too thin for seeds inside: seeds in its box
            return P.voronoi(P.uniform_seeds(count, lo, hi, seed=seed))
    if kind == "slices":
        n = int(num.integers(2, 7))
        axis = "xyz"[int(pick.integers(0, 3))]
        pat = P.slices(
            n, size / n, axis=axis, jitter=float(num.uniform(0, 0.5)), tilt=float(num.uniform(0, 0.3)), seed=seed
        )
        return pat.placed(at=centre)
    if kind == "bricks":
        rows, cols = int(num.integers(2, 5)), int(num.integers(2, 5))
        pat = P.bricks(rows, cols, (size / cols, size / rows), jitter=float(num.uniform(0, 0.3)), seed=seed)
        return pat.placed(at=centre)
    if kind == "radial":
        rings = int(num.integers(1, 4))
        sectors = [int(x) for x in num.integers(3, 9, rings)]
        return P.radial(rings, sectors, radius=0.6 * size, center_radius=0.05 * size, seed=seed).placed(at=centre)
    if kind == "cutout":
        image = num.integers(0, 4, (8, 8))
        return P.cutout(image, size).placed(at=centre)
    vor = P.voronoi(P.uniform_seeds(count, lo, hi, seed=seed))
    if kind == "within":
        return vor.within(_prim.sphere(float(num.uniform(0.2, 0.5)) * size, center=centre))
    if kind == "refined":
        return vor.refine([0], P.slices(2, 0.2 * size, seed=seed).placed(at=centre))
    if kind == "warped":
        noise = _noise(float(num.uniform(0.3, 1.0)) * size, octaves=int(pick.integers(1, 3)), seed=seed % 1000)
        return vor.warp(noise, float(num.uniform(0.02, 0.1)) * size)
    raise ValueError(f"unknown pattern kind {kind!r}")


def random_case(index: int, structures: int = STRUCTURES, seed: int = 0) -> Case:
    """Case ``index``: its structure from ``index % structures`` (and
    ``seed``), its numbers from ``index`` (see the module notes)."""
    if not isinstance(index, int) or index < 0:
        raise ValueError(f"index must be a non-negative integer, got {index!r}")
    if not isinstance(structures, int) or structures < 1:
        raise ValueError(f"structures must be a positive integer, got {structures!r}")
    structure = index % structures
    depth = int(np.random.default_rng([seed, structure]).integers(2, 5))
    for attempt in range(MAX_DRAWS):  # numbers that leave something of the object (same structure)
        pick = np.random.default_rng([seed, structure])
        pick.integers(2, 5)
        num = np.random.default_rng([seed, index, 1, attempt])
        shape = random_shape(pick, depth=depth, numbers=num)
        if not shape.bounded:
            shape = shape & _prim.box(3.0)
        lo, hi = shape.bounds
        if np.any(shape.evaluate(num.uniform(lo, hi, (512, 3))) < 0):
            break
    size = float(np.max(hi - lo))
    kind = PATTERN_KINDS[int(pick.integers(0, len(PATTERN_KINDS)))]
    hit = pick.random() < 0.7
    rotation_kind = int(pick.integers(0, 3))
    meshes = pick.random() >= 0.15
    partial = hit and meshes and pick.random() < 0.25  # bonds come from the meshes' seams
    impact = None
    if hit:
        # a point near the surface: the sample with the smallest |distance|
        # a point near the surface: a sample inside nearest to it, moved onto it
        pts = num.uniform(lo, hi, (512, 3))
        d = shape.evaluate(pts)
        start = pts[np.argmax(np.where(d < 0, d, -np.inf))] if np.any(d < 0) else pts[np.argmin(np.abs(d))]
        near = project(shape.evaluate, start[None], steps=8)[0]
        if not shape.evaluate(near[None])[0] <= 0.01 * size:  # the projection strayed: the sample itself
            near = start
        rotation = ("random", None, float(num.uniform(0, 2 * np.pi)))[rotation_kind]
        impact = Impact(tuple(near), tuple(_unit(num)), float(num.uniform(5, 300)), rotation=rotation)
    centre = np.zeros(3) if hit else (lo + hi) / 2
    pattern = _pattern(kind, pick, num, centre, size, shape)
    options: dict[str, Any] = dict(
        resolution=int(num.choice(RESOLUTIONS)),
        rtol=float(num.choice([3e-2, 1e-2])),
        density=float(num.uniform(200, 5000)),
        seed=index,
        meshes=meshes,
    )
    if partial:
        options["partial_radius"] = float(num.uniform(0.2, 0.7)) * size
    return Case(index, structure, shape, pattern, kind, impact, options)


@dataclass
class Outcome:
    """What :func:`run_case` found: ``status`` is "ok", "refused" (a
    ValueError, ``reason`` its message) or "failed" (``failures`` says
    which properties broke); ``seconds`` per stage."""

    case: Case
    status: str = "ok"
    reason: str = ""
    failures: list[str] = field(default_factory=list)
    fragments: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    digest: str = ""

    def row(self) -> dict[str, Any]:
        """A flat record for a table or CSV."""
        c = self.case
        return dict(
            index=c.index,
            structure=c.structure,
            nodes=c.shape.node_count(),
            pattern=c.pattern_kind,
            cells=c.pattern.n_cells,
            impact=c.impact is not None,
            meshes=c.options["meshes"],
            partial="partial_radius" in c.options,
            resolution=c.options["resolution"],
            fragments=self.fragments,
            status=self.status,
            detail="; ".join(self.failures) if self.failures else self.reason,
            seconds=round(sum(self.seconds.values()), 3),
        )


def _finite(name: str, values: Any, failures: list[str]) -> None:
    arr = np.asarray(values, dtype=np.float64)
    if arr.size and not np.all(np.isfinite(arr)):
        failures.append(f"{name}: {int(np.sum(~np.isfinite(arr)))} non-finite values")


def _centres(frac, sim) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and fragment its centre of mass (m), and the rotations (F, n, 3, 3)."""
    from scipy.spatial.transform import Rotation

    com = np.array([fr.mass_properties.center_of_mass for fr in frac.fragments])
    f, n = sim.quaternions.shape[:2]
    rot = Rotation.from_quat(sim.quaternions.reshape(-1, 4)).as_matrix().reshape(f, n, 3, 3)
    return np.einsum("fnij,nj->fni", rot, com) + sim.positions, rot


def _energies(frac, sim) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame interval the mechanical energy (J: kinetic, translational
    and rotational, from finite differences, plus potential), and per
    interval and fragment its speed (m/s); the masses (kg)."""
    from scipy.spatial.transform import Rotation

    frs = frac.fragments
    mass = np.array([fr.mass_properties.mass for fr in frs])
    centres, rot = _centres(frac, sim)
    v = np.diff(centres, axis=0) * sim.fps  # (F-1, n, 3): each interval's mean velocity
    kinetic = 0.5 * np.einsum("n,fni,fni->f", mass, v, v)
    # angular velocity of each interval: the rotation from one frame to the next
    step = np.einsum("fnij,fnkj->fnik", rot[1:], rot[:-1]).reshape(-1, 3, 3)
    omega = Rotation.from_matrix(step).as_rotvec().reshape(v.shape) * sim.fps
    frames = [fr.mass_properties.principal_frame() for fr in frs]
    axes = np.array([a for _, a, _ in frames])
    moments = np.array([m for _, _, m in frames])
    world_axes = np.einsum("fnij,njk->fnik", rot[:-1], axes)  # principal axes at each interval's start
    w_body = np.einsum("fnji,fnj->fni", world_axes, omega)
    kinetic += 0.5 * np.einsum("nk,fnk,fnk->f", moments, w_body, w_body)
    # at each interval's middle, as the mean velocity is (at its start, free fall would gain energy)
    potential = GRAVITY * np.einsum("n,fn->f", mass, 0.5 * (centres[:-1, :, 2] + centres[1:, :, 2]))
    return kinetic + potential, np.linalg.norm(v, axis=2), mass


def _physics(case: Case, frac, sim, failures: list[str], seconds: dict[str, float]) -> None:
    from .fracture.physics import simulate

    lo, hi = case.shape.bounds
    size = float(np.max(hi - lo))
    t = time.perf_counter()
    rest = simulate(frac, seconds=0.3, fps=FPS, impulse_scale=0.0, gravity_scale=0.0, seed=case.index)
    seconds["rest"] = time.perf_counter() - t
    moved, _ = _centres(frac, rest)
    drift = float(np.max(np.linalg.norm(moved - moved[0], axis=2))) if moved.size else 0.0
    if drift > REST_TOL * size:
        failures.append(
            f"rest: a piece moved {drift:.3g} m with no impulse and no gravity (allowed {REST_TOL * size:.3g})"
        )
    energy, speed, mass = _energies(frac, sim)
    if not len(energy):
        return
    # the most energy there is: the impact's, and the potential energy of
    # falling through the object's height
    kick = case.impact.energy if case.impact is not None else 0.0
    budget = kick + GRAVITY * float(mass.sum()) * float(hi[2] - lo[2])
    start = GRAVITY * float(np.sum(mass * _centres(frac, sim)[0][0, :, 2]))
    worst = int(np.argmax(energy))
    if energy[worst] > start + kick + ENERGY_SLACK * budget:
        failures.append(
            f"energy: {energy[worst] - start:.4g} J above the start in frame {worst}, "
            f"more than the impact's {kick:.4g} J (+{ENERGY_SLACK:.0%} of {budget:.4g} J) explains"
        )
    allowed = np.sqrt(2.0 * (1.0 + ENERGY_SLACK) * budget / np.maximum(mass, 1e-300))
    fast = speed / allowed[None, :]
    if fast.size and float(fast.max()) > 1.0:
        f, i = np.unravel_index(int(np.argmax(fast)), fast.shape)
        failures.append(
            f"speed: fragment {i} at {speed[f, i]:.3g} m/s in frame {f}, more than the "
            f"{allowed[i]:.3g} m/s all the energy there is would give it"
        )


def _backends(case: Case, frac, failures: list[str]) -> None:
    from .backends import gl

    lo, hi = case.shape.bounds
    size = float(np.max(hi - lo))
    pts = np.random.default_rng([case.index, 2]).uniform(lo, hi, (200, 3))
    shapes = [("object", case.shape)]
    if frac.fragments:
        shapes.append(("fragment 0", frac.fragments[0].sdf))
    ok, _ = gl.gl_available()
    for name, sdf in shapes:
        ref = np.asarray(sdf.evaluate(pts, backend="numpy"), np.float64)
        got = {"taichi f32": sdf.evaluate(pts, backend="taichi", dtype="f32")}
        if ok:
            from .backends.glsl import to_glsl

            got["GLSL"] = gl.evaluate_glsl(to_glsl(sdf), pts)
        for backend, vals in got.items():
            err = np.abs(np.asarray(vals, np.float64) - ref)
            # far outside, both sides may clamp differently; compare where the field is near
            near = np.abs(ref) < size
            worst = float(err[near].max()) if near.any() else 0.0
            if not np.isfinite(worst) or worst > BACKEND_ATOL * size:
                failures.append(
                    f"backends: {name}: max |{backend} - numpy| = {worst:.3g} (allowed {BACKEND_ATOL * size:.3g})"
                )


def _run(case: Case, failures: list[str], seconds: dict[str, float]) -> tuple[Any, str]:
    """The pipeline on ``case``, checking as it goes; the fracture and a digest of its outputs."""
    from .fracture.animation import export_animation
    from .fracture.physics import simulate
    from .fracture.pipeline import fracture
    from .rendering.tracer import render
    from .sampling.mass import mass_properties

    digest = hashlib.sha256()
    opts = dict(case.options)
    t = time.perf_counter()
    frac = fracture(case.shape, case.pattern, case.impact, **opts)
    cells = frac.cells
    seconds["cells"] = time.perf_counter() - t
    t = time.perf_counter()
    frs = frac.fragments
    seconds["fragments"] = time.perf_counter() - t
    t = time.perf_counter()
    parts = frac.collision_parts
    seconds["hulls"] = time.perf_counter() - t
    for fr in frs:
        mp = fr.mass_properties
        if not mp.mass > 0:  # pybullet would make it a static body
            failures.append(f"fragment {fr.index} has no mass ({mp.mass:.3g} kg, volume {mp.volume:.3g} m^3)")
        _finite(
            f"fragment {fr.index} mass properties",
            [mp.volume, mp.mass, *mp.center_of_mass, *mp.inertia.ravel()],
            failures,
        )
        _finite(f"fragment {fr.index} mesh", fr.mesh.vertices, failures)
        digest.update(np.array([mp.volume, *mp.center_of_mass, *mp.inertia.ravel()]).tobytes())
        digest.update(np.asarray(fr.mesh.vertices).tobytes() + np.asarray(fr.mesh.faces).tobytes())
    for i, ps in enumerate(parts):
        for p in ps:
            _finite(f"fragment {i} hull", p, failures)
    if case.options["meshes"]:
        for fr in frs:
            m = fr.mesh
            if not (m.is_watertight and m.is_winding_consistent):
                failures.append(f"mesh: fragment {fr.index} is not watertight and consistently wound")
            elif not m.volume > 0:
                failures.append(f"mesh: fragment {fr.index} is not outward (volume {m.volume:.3g})")
    # the fragments add up to the object
    t = time.perf_counter()
    whole = mass_properties(case.shape, rtol=case.options["rtol"], seed=case.index)
    seconds["object volume"] = time.perf_counter() - t
    total = float(sum(fr.mass_properties.volume for fr in frs))
    err = float(np.sqrt(sum(fr.mass_properties.volume_stderr**2 for fr in frs) + whole.volume_stderr**2))
    allowed = VOLUME_SIGMAS * err + VOLUME_FLOOR * whole.volume
    if abs(total - whole.volume) > allowed:
        failures.append(
            f"volume: fragments add up to {total:.6g} m^3, the object is {whole.volume:.6g} m^3 "
            f"(off by {abs(total - whole.volume):.3g}, allowed {allowed:.3g})"
        )
    del cells
    t = time.perf_counter()
    sim = simulate(frac, seconds=SIMULATED_SECONDS, fps=FPS, seed=case.index)
    seconds["simulate"] = time.perf_counter() - t
    _finite("simulation poses", np.concatenate([sim.positions.ravel(), sim.quaternions.ravel()]), failures)
    digest.update(sim.positions.tobytes() + sim.quaternions.tobytes())
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = export_animation(frac, sim, Path(tmp) / "animation.glb")
        digest.update(path.read_bytes())
    seconds["export"] = time.perf_counter() - t
    t = time.perf_counter()
    img = render(frac, size=RENDER_SIZE, simulation=sim, frame=sim.n_frames - 1)
    seconds["render"] = time.perf_counter() - t
    _finite("render", img, failures)
    digest.update(np.ascontiguousarray(img).tobytes())
    t = time.perf_counter()
    _physics(case, frac, sim, failures, seconds)
    _backends(case, frac, failures)
    seconds["checks"] = time.perf_counter() - t
    return frac, digest.hexdigest()


def run_case(case: Case, determinism: bool | None = None) -> Outcome:
    """Run ``case`` through the pipeline and check its properties (module
    notes).  ``determinism``: run it twice and compare the outputs' bytes
    (default: every ``DETERMINISM_EVERY``-th case)."""
    out = Outcome(case)
    if determinism is None:
        determinism = case.index % DETERMINISM_EVERY == 0
    try:
        frac, out.digest = _run(case, out.failures, out.seconds)
        out.fragments = len(frac.fragments)
        if determinism:
            again: list[str] = []
            _, digest = _run(case, again, {})
            if digest != out.digest:
                out.failures.append("determinism: a second run gave other bytes")
    except ValueError as exc:  # a refusal, if it is one of the documented ones
        text = f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
        if out.failures or not any(r in str(exc) for r in REFUSALS):
            out.failures.append(f"raised {text}")
        else:
            out.status, out.reason = "refused", text
            return out
    except Exception as exc:  # anything else is a bug
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        text = " ".join(str(exc).split())[:300]  # one line, however long the message
        out.failures.append(f"raised {type(exc).__name__}: {text} ({Path(tb.filename).name}:{tb.lineno})")
    if out.failures:
        out.status = "failed"
    return out


__all__ = [
    "BACKEND_ATOL",
    "DETERMINISM_EVERY",
    "PATTERN_KINDS",
    "STRUCTURES",
    "Case",
    "Outcome",
    "random_case",
    "run_case",
]
