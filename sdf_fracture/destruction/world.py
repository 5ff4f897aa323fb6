"""Breaking during the simulation: a pybullet world of destructible clusters.

A pre-fractured object (``sf.fracture(..., meshes=True)``: its fragments are
the *chunks*, its bonds the glue) starts whole.  Every connected group of
chunks through intact bonds is one rigid body (an *actor*, a compound of
its chunks' convex hulls); an actor holding an anchored chunk is static, so
anchored structures do not fall.  When bonds break, the actor's graph
splits and each part becomes a body of its own, moving as the parent did
at that instant (the same rigid velocity field: splitting adds no energy).

What breaks bonds:

- **Hits** (:meth:`DestructionWorld.hit`): an impact of energy ``E`` at
  ``p`` deposits ``E k(d)`` joules per m^2 of crack on every intact bond
  whose face centre is ``d`` from ``p``, with
  ``k(d) = s / (4 pi (d^2 + s^2 / 4)^(3/2))`` (``s`` the chunks' mean size);
  a bond breaks when its accumulated damage reaches the material's
  toughness (J/m^2), so the energy and the toughness set how much breaks.
  Where the kernel summed over the structure's bond areas exceeds 1 (large
  structures), it is divided by that sum, so the damage a hit deposits
  never adds up to more than its energy; the sum counts the broken bonds
  too, so it depends on where the hit lands, not on what broke before, and
  damage adds up over hits: two half hits break what one full hit breaks.
  ``radius=`` overrides: every bond within it breaks.
  What the cracks did not take pushes the pieces freed near the hit.
- **Contacts**: after each frame, a contact between bodies whose impulse
  ``J`` over the reduced mass ``m`` (and ``1 + restitution``) says they met at
  more than the material's ``break_speed`` deposits
  ``m (v^2 - break_speed^2) / 2`` the same way around the contact point
  (pieces that break on landing).
- **Stress** (``stress.py``): each frame the loads (gravity, the contact
  forces) are carried through the bonds of every cluster that has any;
  a bond stressed past the material's strengths breaks.

A lone chunk that takes more than ``toughness * volume^(2/3)`` of damage
energy is re-fractured (``refracture_depth`` > 0) with its material's
pattern family: its pieces (the real-time path's hull fragments) replace it
in the running world, up to ``max_fragments`` chunks in all.

Events (:class:`DestructionEvent`, to the callbacks of :meth:`on`) come at
the hit, on damaging contacts, for each broken bond, for every split, when
pieces arrive (refracture) and when debris is frozen or removed.  Debris:
at most ``max_bodies`` moving bodies (the smallest lone chunks go first),
lone chunks under ``min_volume`` are removed, and a body at rest for
``freeze_after`` seconds becomes static.  Same inputs, same run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from ..fracture.collision import MARGIN, BodyShape, quaternion
from ..fracture.impact import Impact
from ..fracture.physics import Simulation, _connect, create_body
from ..fracture.pipeline import Fracture
from ..sampling.mass import principal_axes
from ..sdf.node import check_scalar, check_seed, check_vec3, unit_vector
from .materials import Material
from .materials import material as preset
from .stress import StressSolver, SupportGraph

EVENT_KINDS = ("impact", "contact", "break", "split", "refracture", "frozen", "removed")
"""What :meth:`DestructionWorld.on` can listen to (``"*"``: everything)."""

HIT_REACH = 0.25
"""How far (in chunk sizes) a hit point may lie from the surface of the piece it hits."""

REST_SPEED = 0.05
"""Speed (m/s, and rad/s for spin) under which a body counts as at rest for ``freeze_after``."""

LOAD_TOLERANCE = 0.02
"""A cluster's stresses are solved again when its loads (forces, and torques
over the chunk size) moved by more than this fraction of its weight (L1
over its chunks) since the last solve, or its bonds changed."""

SKIP_OVERLOAD = 0.8
"""A cluster whose last solve left a bond above this fraction of its
strength is solved every frame, whatever its loads did."""

REFRACTURE_RESOLUTION = 24
"""Lattice cells along a re-fractured chunk's longest side (its pieces come from rays)."""


@dataclass
class DestructionEvent:
    """Something that happened at ``time`` (s) of frame ``frame``.

    ``kind``: one of :data:`EVENT_KINDS`.  ``point`` (3,) world m where it
    happened (None for splits without one); ``energy`` J (a hit's, a
    contact's damage energy); ``impulse`` N s (contacts); ``bodies`` the
    actor ids involved; ``chunks`` the chunks involved (a bond's two, the
    pieces that arrived, ...); ``material`` its name; ``cause`` for breaks:
    "impact", "contact", "stress" or "radius"."""

    kind: str
    time: float
    frame: int
    point: np.ndarray | None = None
    energy: float = 0.0
    impulse: float = 0.0
    bodies: tuple[int, ...] = ()
    chunks: tuple[int, ...] = ()
    material: str = ""
    cause: str = ""


@dataclass
class _Actor:
    """One rigid body: ``chunks`` glued by intact bonds, in pybullet as ``body``."""

    id: int
    chunks: np.ndarray
    body: int
    static: bool  # anchored (or frozen): mass 0 in pybullet
    anchored: bool
    mass: float
    com: np.ndarray  # rest-pose centre of mass (world m)
    axes: np.ndarray  # rest-pose principal axes (columns)
    moments: np.ndarray
    link_chunk: list[int]  # chunk of the base (index 0) and of each link (index k + 1)
    rest_time: float = 0.0
    frozen: bool = False


@dataclass
class _Chunk:
    """Rest-pose data of one chunk (level-0 fragment or re-fractured piece)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray  # about com, world axes (kg m^2)
    volume: float
    hulls: list[np.ndarray]  # world rest-pose vertices, inset by ``margins``
    margins: list[float]
    depth: int = 0
    source: Any = None  # (fracture, fragment index) it came from

    @classmethod
    def of(cls, fracture: Fracture, index: int, shape: BodyShape, ratio: float, depth: int = 0) -> _Chunk:
        """Fragment ``index`` of ``fracture`` with its body ``shape``, its mass
        and inertia scaled by ``ratio``."""
        mp = fracture.fragments[index].mass_properties
        hulls = [h @ shape.axes.T + shape.center_of_mass for h in shape.hulls]
        return cls(
            mp.mass * ratio,
            mp.center_of_mass.copy(),
            mp.inertia * ratio,
            mp.volume,
            hulls,
            list(shape.margins),
            depth,
            (fracture, index),
        )


def _check_anchors(anchors: Any, fracture: Fracture, ground: float | None, n: int) -> np.ndarray:
    """The anchored chunks (n,) bool from ``anchors`` (see :class:`DestructionWorld`)."""
    out = np.zeros(n, bool)
    if anchors is None:
        return out
    frs = fracture.fragments
    lo, hi = fracture.shape.bounds
    tol = 0.5 * float(np.max(hi - lo)) / fracture.resolution
    if isinstance(anchors, str):
        if anchors != "ground":
            raise ValueError(f"anchors must be 'ground', chunk indices, points or a plane dict, got {anchors!r}")
        z0 = float(lo[2]) if ground is None else float(ground)
        for fr in frs:
            out[fr.index] = float(fr.mesh.vertices[:, 2].min()) <= z0 + tol
        if not out.any():
            raise ValueError(f"anchors='ground': no chunk reaches the ground at z = {z0:.4g} m (within {tol:.3g} m)")
        return out
    if isinstance(anchors, dict):
        if set(anchors) != {"point", "normal"}:
            raise ValueError(f"an anchor plane is dict(point=..., normal=...), got keys {sorted(anchors)}")
        p = check_vec3("anchor plane point", anchors["point"])
        nrm = unit_vector("anchor plane normal", anchors["normal"])
        for fr in frs:
            out[fr.index] = float(np.abs((fr.mesh.vertices - p) @ nrm).min()) <= tol
        if not out.any():
            raise ValueError(f"anchor plane through {p.tolist()}: it touches no chunk (anchors outside the object)")
        return out
    arr = np.asarray(anchors)
    if arr.dtype.kind == "b" and arr.shape == (n,):
        if not arr.any():
            raise ValueError("anchors: the mask anchors no chunk")
        return arr.astype(bool)
    if arr.dtype.kind in "iu" and arr.ndim == 1:
        if len(arr) and (arr.min() < 0 or arr.max() >= n):
            raise ValueError(f"anchor chunk indices must be in [0, {n}), got {arr.tolist()}")
        if len(np.unique(arr)) != len(arr):
            raise ValueError(
                f"anchor chunk indices repeat ({arr.tolist()}): for a point, give floats, e.g. [[0.0, 0.0, 0.1]]"
            )
        out[arr] = True
        return out
    if arr.dtype.kind == "f" and arr.shape == (3,):
        arr = arr[None]  # one point
    if arr.dtype.kind == "f" and arr.ndim == 2 and arr.shape[1] == 3:
        if not np.isfinite(arr).all():
            raise ValueError("anchor points must be finite")
        for p in arr:
            inside = [fr.index for fr in frs if fr.mesh.contains(p[None])[0]]
            if not inside:
                raise ValueError(f"anchor point {p.tolist()} is outside the object (in no chunk)")
            out[inside[0]] = True
        return out
    raise ValueError(
        "anchors must be None, 'ground', chunk indices (ints), a bool mask over the chunks, "
        "points (floats, (3,) or (k, 3)) or dict(point=, normal=)"
    )


class DestructionWorld:
    """A live pybullet world in which ``fracture``'s chunks break (module notes).

    ``fracture``: a meshed fracture (``meshes=True``; its bonds are the
    glue), at rest where it was fractured.  ``material``: a
    :class:`Material` or a preset name (``materials.MATERIALS``); its
    density replaces the fracture's for every mass.  ``anchors``: None,
    ``"ground"`` (chunks touching the ground plane), chunk indices (ints),
    a bool mask over the chunks, points (floats, (3,) or (k, 3): the chunk
    holding each) or ``dict(point=, normal=)`` (chunks touching that
    plane).  ``ground``: height of the ground plane (m;
    default the object's lowest point; NaN for none).  ``stress``: run the
    stress solver (``stress_iterations`` CG iterations per cluster and
    frame).  ``contact_damage``: contacts damage bonds.  ``max_bodies``:
    moving bodies allowed (>= 1); ``min_volume`` (m^3): lone chunks smaller
    are removed; ``freeze_after`` (s, or None): bodies at rest that long
    become static.  ``refracture_depth``: how many times a lone chunk may
    break again; ``refracture_pieces``: cells of each re-fracture;
    ``max_fragments``: chunks in all.  Step it once per frame of
    ``1 / fps`` s (``substeps`` pybullet steps); close it (or use it as a
    context manager) to free its pybullet client.
    """

    def __init__(
        self,
        fracture: Fracture,
        material: str | Material = "concrete",
        *,
        anchors: Any = None,
        fps: float = 60.0,
        substeps: int = 4,
        ground: float | None = None,
        gravity: float = 9.81,
        stress: bool = True,
        stress_iterations: int = 200,
        contact_damage: bool = True,
        max_bodies: int = 256,
        min_volume: float = 0.0,
        freeze_after: float | None = None,
        refracture_depth: int = 0,
        refracture_pieces: int = 8,
        max_fragments: int = 1024,
        seed: int = 0,
    ):
        if not isinstance(fracture, Fracture):
            raise ValueError(f"DestructionWorld: expected an sf.fracture(...) result, got {type(fracture).__name__}")
        if not fracture.meshes:
            raise ValueError("DestructionWorld: the fracture needs meshes=True (its bonds come from the shared seams)")
        self.material = preset(material)
        check_scalar("fps", fps, positive=True)
        if not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        check_scalar("gravity", gravity, nonneg=True)
        for name, v in (("max_bodies", max_bodies), ("max_fragments", max_fragments)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        for name, v in (("refracture_depth", refracture_depth), ("refracture_pieces", refracture_pieces)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        if refracture_depth and refracture_pieces < 2:
            raise ValueError(f"refracture_pieces must be >= 2 to re-fracture, got {refracture_pieces!r}")
        check_scalar("min_volume", min_volume, nonneg=True)
        if freeze_after is not None:
            check_scalar("freeze_after", freeze_after, positive=True)
        if ground is not None and not (isinstance(ground, float) and math.isnan(ground)):
            check_scalar("ground", ground)
        self.seed = check_seed(seed)
        frs = fracture.fragments
        if not frs:
            raise ValueError("DestructionWorld: the fracture has no fragments")
        self.fracture = fracture
        self.fps, self.substeps = float(fps), int(substeps)
        self.gravity = float(gravity)
        self.stress, self.contact_damage = bool(stress), bool(contact_damage)
        self.max_bodies, self.min_volume, self.freeze_after = int(max_bodies), float(min_volume), freeze_after
        self.refracture_depth, self.refracture_pieces = int(refracture_depth), int(refracture_pieces)
        self.max_fragments = int(max_fragments)
        self.frame = 0
        self.events: list[DestructionEvent] = []
        self._listeners: list[tuple[str, Callable[[DestructionEvent], None]]] = []
        self._rng = np.random.default_rng(self.seed)
        self.timings: dict[str, float] = dict(physics_s=0.0, stress_s=0.0, contacts_s=0.0, breaking_s=0.0)
        lo, _ = fracture.shape.bounds
        z0 = float(lo[2]) if ground is None else float(ground)
        self.ground = z0 if math.isfinite(z0) else None
        anchored = _check_anchors(anchors, fracture, self.ground, len(frs))
        ratio = self.material.density / fracture.density
        shapes = fracture.body_shapes()
        self._chunks = [_Chunk.of(fracture, fr.index, shape, ratio) for fr, shape in zip(frs, shapes, strict=True)]
        self.graph = SupportGraph.from_fracture(fracture, anchored)
        self.graph.mass = self.graph.mass * ratio
        self.solver = StressSolver(self.graph, stress_iterations)
        self.intact = np.ones(self.graph.n_bonds, bool)
        self.damage = np.zeros(self.graph.n_bonds)  # J/m^2 taken, at most the toughness
        vol = float(self.graph.volume.sum())
        self.chunk_size = (vol / len(frs)) ** (1 / 3)
        self.alive = np.ones(len(frs), bool)
        self._actor_of = np.full(len(frs), -1, np.int64)
        self._actors: dict[int, _Actor] = {}
        self._next_id = 0
        self._pose_cache: dict[int, np.ndarray] = {}
        self._prepared: dict[int, Fracture] = {}  # chunk -> its pieces, computed ahead (prefracture)
        self._settled: dict[int, tuple] = {}  # per cluster: (bonds, loads, torques, peak overload) of its last solve
        self._chunk_pose = np.tile(np.eye(4), (len(frs), 1, 1))  # last known pose of every chunk (removed: frozen)
        self._client = _connect()
        try:
            self._setup()
            for group in self.graph.components(np.arange(len(frs)), self.intact):
                self._spawn(group, np.eye(4), np.zeros(3), np.zeros(3), np.zeros(3))
        except BaseException:
            self.close()
            raise

    # -- set-up -------------------------------------------------------------
    def _setup(self) -> None:
        c = self._client
        pb.setTimeStep(1.0 / (self.fps * self.substeps), physicsClientId=c)
        pb.setGravity(0, 0, -self.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        self._floor = -1
        if self.ground is not None:
            plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
            self._floor = pb.createMultiBody(0, plane, basePosition=[0, 0, self.ground], physicsClientId=c)
            m = self.material
            pb.changeDynamics(self._floor, -1, lateralFriction=m.friction, restitution=m.restitution, physicsClientId=c)

    def on(self, kind: str, callback: Callable[[DestructionEvent], None]) -> None:
        """Call ``callback(event)`` for every event of ``kind`` (one of
        :data:`EVENT_KINDS`, or ``"*"`` for all), as it happens."""
        if kind != "*" and kind not in EVENT_KINDS:
            raise ValueError(f"unknown event kind {kind!r}; kinds: {', '.join(EVENT_KINDS)} or '*'")
        if not callable(callback):
            raise ValueError("on: callback must be callable")
        self._listeners.append((kind, callback))

    def _emit(self, kind: str, **kw: Any) -> DestructionEvent:
        ev = DestructionEvent(kind, self.frame / self.fps, self.frame, material=self.material.name, **kw)
        self.events.append(ev)
        for k, cb in self._listeners:
            if k == "*" or k == kind:
                cb(ev)
        return ev

    # -- actors -------------------------------------------------------------
    def _frame_of(self, chunks: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Mass (kg), centre (m), principal axes and moments of a group of chunks (rest pose)."""
        ms = np.array([self._chunks[i].mass for i in chunks])
        cs = np.array([self._chunks[i].com for i in chunks])
        m = float(ms.sum())
        com = (ms[:, None] * cs).sum(0) / m
        inertia = np.zeros((3, 3))
        for i, mi, ci in zip(chunks, ms, cs, strict=True):
            d = ci - com
            inertia += self._chunks[i].inertia + mi * ((d @ d) * np.eye(3) - np.outer(d, d))
        return (m, com, *principal_axes(inertia))

    def _spawn(
        self,
        chunks: np.ndarray,
        pose: np.ndarray,
        v0: np.ndarray,
        w0: np.ndarray,
        c0: np.ndarray,
        static: bool | None = None,
    ) -> _Actor:
        """A body for ``chunks`` (rest-pose data) placed by ``pose`` (4x4,
        world from rest), moving with the rigid field of linear velocity
        ``v0`` at point ``c0`` and angular velocity ``w0``; static if it
        holds an anchor (or if ``static``)."""
        chunks = np.asarray(chunks, np.int64)
        anchored = bool(self.graph.anchored[chunks].any())
        fixed = anchored if static is None else bool(static) or anchored
        m, com, axes, moments = self._frame_of(chunks)
        parts, link_chunk = [], []
        for i in chunks.tolist():
            ch = self._chunks[i]
            for h, mg in zip(ch.hulls, ch.margins, strict=True):
                parts.append(((h - com) @ axes, mg, i))
        # pybullet gives a body's own margin to its base alone: the thickest part is the base
        order = sorted(range(len(parts)), key=lambda k: (-parts[k][1], -float(np.prod(np.ptp(parts[k][0], axis=0)))))
        keep = [order[0]] + [k for k in order[1:] if parts[k][1] >= MARGIN]
        if len(keep) > 1 + 127:  # pybullet's multibody link limit: the largest parts stay
            keep = [keep[0]] + sorted(keep[1:], key=lambda k: -float(np.prod(np.ptp(parts[k][0], axis=0))))[:127]
        hulls = [parts[k][0] for k in keep]
        link_chunk = [parts[k][2] for k in keep]
        rot = pose[:3, :3] @ axes
        pos = pose[:3, :3] @ com + pose[:3, 3]
        shape = BodyShape(pos, rot, moments, quaternion(rot), hulls, [parts[k][1] for k in keep])
        body = create_body(self._client, 0.0 if fixed else m, shape, self.material.friction, self.material.restitution)
        if not fixed:
            v = v0 + np.cross(w0, pos - c0)
            pb.resetBaseVelocity(body, v.tolist(), w0.tolist(), physicsClientId=self._client)
        actor = _Actor(self._next_id, chunks, body, fixed, anchored, m, com, axes, moments, link_chunk)
        self._next_id += 1
        self._actors[actor.id] = actor
        self._actor_of[chunks] = actor.id
        return actor

    def _pose(self, actor: _Actor) -> np.ndarray:
        """(4, 4) world-from-rest transform of ``actor`` now."""
        cached = self._pose_cache.get(actor.id)
        if cached is not None:
            return cached
        p, q = pb.getBasePositionAndOrientation(actor.body, physicsClientId=self._client)
        r = Rotation.from_quat(q).as_matrix() @ actor.axes.T
        out = np.eye(4)
        out[:3, :3] = r
        out[:3, 3] = np.array(p) - r @ actor.com
        self._pose_cache[actor.id] = out
        return out

    def _velocity(self, actor: _Actor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(linear velocity of the centre of mass, angular velocity, centre of mass now)."""
        p, _ = pb.getBasePositionAndOrientation(actor.body, physicsClientId=self._client)
        if actor.static:
            return np.zeros(3), np.zeros(3), np.array(p)
        v, w = pb.getBaseVelocity(actor.body, physicsClientId=self._client)
        return np.array(v), np.array(w), np.array(p)

    def _remove(self, actor: _Actor) -> None:
        pose = self._pose(actor)
        self._chunk_pose[actor.chunks] = pose
        pb.removeBody(actor.body, physicsClientId=self._client)
        del self._actors[actor.id]
        self._pose_cache.pop(actor.id, None)

    def _split(self, touched: set[int], cause_point: np.ndarray | None) -> list[_Actor]:
        """Re-form the actors in ``touched`` whose bonds broke; returns the new actors."""
        new: list[_Actor] = []
        for aid in sorted(touched):
            actor = self._actors.get(aid)
            if actor is None:
                continue
            groups = self.graph.components(actor.chunks, self.intact)
            if len(groups) == 1:
                continue
            pose = self._pose(actor)
            v, w, c = self._velocity(actor)
            self._remove(actor)
            made = [self._spawn(g, pose, v, w, c) for g in groups]
            new.extend(made)
            self._emit(
                "split",
                point=None if cause_point is None else np.array(cause_point),
                bodies=(aid, *[a.id for a in made]),
                chunks=tuple(int(i) for i in actor.chunks),
            )
        return new

    # -- breaking -----------------------------------------------------------
    def _bond_points(self, bonds: np.ndarray) -> np.ndarray:
        """World positions now of the face centres of ``bonds`` (each moves
        with its chunk ``a``'s body, which must be live)."""
        out = np.empty((len(bonds), 3))
        for k, bi in enumerate(bonds.tolist()):
            t = self._pose(self._actors[int(self._actor_of[self.graph.a[bi]])])
            out[k] = t[:3, :3] @ self.graph.bond_center[bi] + t[:3, 3]
        return out

    def _deposit(
        self, point: np.ndarray, energy: float, actors: Sequence[int] | None, cause: str
    ) -> tuple[list[int], float]:
        """Damage from ``energy`` J at ``point`` on the intact bonds (of
        ``actors``, or all): returns the bonds it broke and the energy (J)
        their cracks and the partial damage took.

        The kernel is divided by what it adds up to over the bonds' areas
        when that exceeds 1, so a hit's damage summed over the bonds stays
        within its energy whatever the structure's size.  That sum counts
        the broken bonds too (where they are now: their share is lost), so
        it is the same for every hit at the same place and damage still
        adds up linearly."""
        g = self.graph
        owners = np.asarray([i for i in (self._actors if actors is None else actors) if i in self._actors], np.int64)
        live = np.flatnonzero(np.isin(self._actor_of[g.a], owners))
        if not len(live) or energy <= 0:
            return [], 0.0
        k = self._kernel(np.linalg.norm(self._bond_points(live) - point, axis=1))
        mass = max(float((g.area[live] * k).sum()), 1.0)
        sel = self.intact[live]
        bonds = live[sel]
        dose = energy * k[sel] / mass  # J/m^2
        tough = self.material.toughness
        left = tough - self.damage[bonds]
        taken = np.minimum(dose, left)
        self.damage[bonds] = np.minimum(self.damage[bonds] + dose, tough)
        broken = bonds[dose >= left]
        self._break(broken, cause)
        return broken.tolist(), float((taken * g.area[bonds]).sum())

    def _kernel(self, d: np.ndarray) -> np.ndarray:
        """The damage kernel (1/m^2) at distances ``d`` (m) from a hit."""
        s = self.chunk_size
        return s / (4 * np.pi * (d * d + 0.25 * s * s) ** 1.5)

    def _break(self, bonds: np.ndarray, cause: str) -> None:
        """Break ``bonds`` (all of them, then one event each: a callback
        that raises cannot leave a hit half applied)."""
        g = self.graph
        bonds = np.unique(np.asarray(bonds, np.int64))
        bonds = bonds[self.intact[bonds]]
        if not len(bonds):
            return
        points = self._bond_points(bonds)
        self.intact[bonds] = False
        for bi, pt in zip(bonds.tolist(), points, strict=True):
            self._emit("break", point=pt, chunks=(int(g.a[bi]), int(g.b[bi])), cause=cause)

    def hit(
        self,
        point: Any,
        direction: Any = (0.0, 0.0, -1.0),
        energy: float = 100.0,
        *,
        radius: float | None = None,
        cone_deg: float = 15.0,
    ) -> dict[str, Any]:
        """Shoot the world at ``point`` (world m) along ``direction`` with
        ``energy`` J (or pass an :class:`Impact` as ``point``).  Bonds take
        damage (module notes); with ``radius`` (m) every intact bond within
        it breaks instead.  The energy the cracks did not take pushes the
        bodies freed near the point (and the hit body, if it moves) along
        the direction within a cone of ``cone_deg``.  Returns a summary:
        bonds broken, energy spent, bodies freed."""
        t0 = time.perf_counter()
        if isinstance(point, Impact):
            point, direction, energy = point.point, point.direction, point.energy
        p = check_vec3("hit point", point)
        d = unit_vector("hit direction", direction)
        energy = check_scalar("hit energy", energy, positive=True)
        if radius is not None:
            radius = check_scalar("hit radius", radius, positive=True)
        cone = check_scalar("cone_deg", cone_deg, nonneg=True)
        if cone > 90:
            raise ValueError(f"cone_deg must be within [0, 90] degrees, got {cone_deg!r}")
        self._check_open()
        target, gap = self._chunk_at(p)
        if target is None or gap > HIT_REACH * self.chunk_size:
            far = "no piece is near it" if target is None else f"{gap:.3g} m from the nearest piece's surface"
            raise ValueError(
                f"hit: the point {p.tolist()} is not on a piece ({far}; at most {HIT_REACH:g} chunk sizes, "
                f"{HIT_REACH * self.chunk_size:.3g} m)"
            )
        self._emit("impact", point=p, energy=energy, bodies=(int(self._actor_of[target]),), chunks=(target,))
        before = set(self._actors)
        if radius is not None:
            bonds = np.flatnonzero(self.intact)
            near = bonds[np.linalg.norm(self._bond_points(bonds) - p, axis=1) <= radius] if len(bonds) else bonds
            self._break(near, "radius")
            broken, spent = near.tolist(), float(self.material.toughness * self.graph.area[near].sum())
        else:
            broken, spent = self._deposit(p, energy, None, "impact")
        touched = {int(self._actor_of[self.graph.a[b]]) for b in broken}
        self._pose_cache.clear()
        new = self._split(touched, p)
        hit_actor = self._actors.get(int(self._actor_of[target]))
        if hit_actor is not None and hit_actor.frozen:  # frozen debris that is hit moves again
            pose = self._pose(hit_actor)
            self._remove(hit_actor)
            hit_actor = self._spawn(hit_actor.chunks, pose, np.zeros(3), np.zeros(3), np.zeros(3))
        movers = [a for a in new if not a.static]
        if hit_actor is not None and not hit_actor.static and hit_actor not in movers:
            movers.append(hit_actor)
        left = max(energy - spent, 0.0)
        self._push(movers, p, d, left, np.deg2rad(cone))
        refr = 0
        if hit_actor is not None and self.refracture_depth:
            refr = self._maybe_refracture(hit_actor, p, d, energy)
        self._debris()
        self._pose_cache.clear()
        self.timings["breaking_s"] += time.perf_counter() - t0
        return dict(
            bonds_broken=len(broken),
            energy_spent_j=spent,
            energy_pushed_j=left if movers else 0.0,
            bodies_freed=len([a for a in new if a.id not in before and not a.static]),
            refractured=refr,
        )

    def _chunk_at(self, p: np.ndarray) -> tuple[int | None, float]:
        """The live chunk whose surface (as it stands now) is nearest ``p``
        among those whose centre is within 3 chunk sizes, and that distance
        (m; inf if none is that close)."""
        import trimesh

        best, best_d = None, math.inf
        for actor in self._actors.values():
            t = self._pose(actor)
            inv = np.linalg.inv(t)
            q = inv[:3, :3] @ p + inv[:3, 3]  # the point in the rest pose
            for i in actor.chunks.tolist():
                if np.linalg.norm(self._chunks[i].com - q) > 3 * self.chunk_size:
                    continue
                mesh = self.chunk_mesh(i)
                dist = float(trimesh.proximity.closest_point(mesh, q[None])[1][0])
                if mesh.contains(q[None])[0]:
                    dist = 0.0
                if dist < best_d:
                    best, best_d = i, dist
        return best, best_d

    def _push(self, movers: list[_Actor], p: np.ndarray, d: np.ndarray, energy: float, cone: float) -> None:
        """Share ``energy`` J among ``movers`` by mass and closeness, each
        along ``d`` within ``cone`` radians (the kinetic energy added is
        exactly ``energy``)."""
        if not movers or energy <= 0:
            return
        c = self._client
        pos = np.array([pb.getBasePositionAndOrientation(a.body, physicsClientId=c)[0] for a in movers])
        m = np.array([a.mass for a in movers])
        w = m * np.exp(-np.linalg.norm(pos - p, axis=1) / max(self.chunk_size, 1e-9))
        w = w / w.sum()
        for a, wi in zip(movers, w, strict=True):
            v, om = pb.getBaseVelocity(a.body, physicsClientId=c)
            u = self._rng.normal(size=3)
            u -= (u @ d) * d
            u /= max(np.linalg.norm(u), 1e-12)
            th = cone * math.sqrt(self._rng.uniform())
            u = math.cos(th) * d + math.sin(th) * u
            v = np.array(v)
            # the speed added along u that adds exactly wi * energy of kinetic energy
            b = float(v @ u)
            dv = -b + math.sqrt(b * b + 2 * wi * energy / a.mass)
            pb.resetBaseVelocity(a.body, (v + dv * u).tolist(), list(om), physicsClientId=c)
            a.rest_time = 0.0

    # -- re-fracture --------------------------------------------------------
    def _maybe_refracture(self, actor: _Actor, p: np.ndarray, d: np.ndarray, energy: float) -> int:
        """Break a lone chunk hit with enough energy again; returns the pieces made."""
        if len(actor.chunks) != 1:
            return 0
        i = int(actor.chunks[0])
        ch = self._chunks[i]
        if ch.depth >= self.refracture_depth or energy < self.material.toughness * ch.volume ** (2 / 3):
            return 0
        if len(self._chunks) - 1 + self.refracture_pieces > self.max_fragments:
            return 0
        pose = self._pose(actor)
        inv = np.linalg.inv(pose)
        sub = self._prepared.pop(i, None)
        if sub is None:
            sub = self._sub_fracture(i, inv[:3, :3] @ p + inv[:3, 3], inv[:3, :3] @ d, energy)
        if sub is None:
            return 0
        pieces = sub.fragments
        shapes = sub.body_shapes()
        if len(pieces) < 2:
            return 0
        v, w, c = self._velocity(actor)
        self._remove(actor)
        self.alive[i] = False
        # the pieces weigh what the chunk did (their rays' volumes sum to its
        # within their error), so that moving as it did they carry its momentum
        ratio = ch.mass / sum(pfr.mass for pfr in pieces)
        made = []
        for pfr, shape in zip(pieces, shapes, strict=True):
            self._chunks.append(_Chunk.of(sub, pfr.index, shape, ratio, ch.depth + 1))
            j = len(self._chunks) - 1
            self._grow(self._chunks[j])
            self._chunk_pose = np.concatenate([self._chunk_pose, pose[None]])
            self.alive = np.append(self.alive, True)
            self._actor_of = np.append(self._actor_of, -1)
            made.append(self._spawn(np.array([j]), pose, v, w, c))
        self._emit(
            "refracture",
            point=p,
            energy=energy,
            bodies=tuple(a.id for a in made),
            chunks=tuple(int(a.chunks[0]) for a in made),
        )
        return len(made)

    def _sub_fracture(self, i: int, point: np.ndarray, direction: np.ndarray, energy: float) -> Fracture | None:
        """Chunk ``i`` broken by its material's pattern placed at ``point``
        (rest pose; the chunk's centre if the point is outside it), on the
        real-time path (hull pieces from rays); None if it cannot be."""
        ch = self._chunks[i]
        frac, index = ch.source
        fr = frac.fragments[index]
        lo, hi = fr.mesh.bounds
        mid = 0.5 * (lo + hi)
        try:
            pattern = self.material.pattern_for(lo - mid, hi - mid, self.refracture_pieces, self.seed + i)
        except ValueError:
            return None
        if not float(fr.sdf(np.asarray(point, float)[None])[0]) < 0:
            point = ch.com
        if not np.linalg.norm(direction) > 0:
            direction = np.array([0.0, 0.0, -1.0])
        try:
            sub = frac.refracture(
                fr,
                pattern,
                Impact(tuple(point), tuple(direction), float(max(energy, 1e-9)), rotation=None),
                meshes=False,
                resolution=REFRACTURE_RESOLUTION,
                seed=self.seed + i + 1,
            )
            _ = sub.fragments, sub.body_shapes()
        except ValueError:
            return None
        return sub

    def prefracture(self, progress: Callable[[int, int], None] | None = None) -> int:
        """Compute now, for every live chunk that may still break again
        (``refracture_depth``), its pieces (its material's pattern about its
        centre), so that a re-fracture in the loop costs no fracture work;
        returns how many were prepared.  ``progress(done, total)``."""
        todo = [
            i
            for i in range(self.n_chunks)
            if self.alive[i] and self._chunks[i].depth < self.refracture_depth and i not in self._prepared
        ]
        for k, i in enumerate(todo):
            sub = self._sub_fracture(i, self._chunks[i].com, np.array([0.0, 0.0, -1.0]), 1.0)
            if sub is not None:
                self._prepared[i] = sub
            if progress:
                progress(k + 1, len(todo))
        return len(self._prepared)

    def _grow(self, ch: _Chunk) -> None:
        """A node for the new chunk ``ch`` in the support graph (no bonds)."""
        g = self.graph
        g.mass = np.append(g.mass, ch.mass)
        g.center = np.vstack([g.center, ch.com[None]])
        g.volume = np.append(g.volume, ch.volume)
        g.anchored = np.append(g.anchored, False)

    # -- stepping -----------------------------------------------------------
    def _check_open(self) -> None:
        if self._client is None:
            raise RuntimeError("the destruction world is closed")

    def step(self) -> None:
        """Advance one frame: ``substeps`` pybullet steps, then contact
        damage, stress, splits and debris (module notes)."""
        self._check_open()
        c = self._client
        self.frame += 1
        dt = 1.0 / (self.fps * self.substeps)
        t0 = time.perf_counter()
        impulses: dict[tuple[int, int], list] = {}
        for _ in range(self.substeps):
            pb.stepSimulation(physicsClientId=c)
            t1 = time.perf_counter()
            for cp in pb.getContactPoints(physicsClientId=c):
                fn = cp[9]
                if fn <= 0:
                    continue
                key = (cp[1], cp[3], cp[2], cp[4]) if cp[1] < cp[2] else (cp[2], cp[4], cp[1], cp[3])
                n = np.array(cp[7]) * (1 if cp[1] < cp[2] else -1)  # on the first body, from the second
                pt = 0.5 * (np.array(cp[5]) + np.array(cp[6]))
                rec = impulses.setdefault(key, [0.0, np.zeros(3), np.zeros(3)])
                rec[0] += fn * dt
                rec[1] += fn * dt * pt
                rec[2] += fn * dt * n
            self.timings["contacts_s"] += time.perf_counter() - t1
        self._pose_cache.clear()
        self.timings["physics_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        body_actor = {a.body: a for a in self._actors.values()}
        touched: set[int] = set()
        if self.contact_damage and impulses:
            touched |= self._contact_damage(impulses, body_actor)
        self.timings["breaking_s"] += time.perf_counter() - t0
        if self.stress:
            t0 = time.perf_counter()
            touched |= self._stress(impulses, body_actor)
            self.timings["stress_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        if touched:
            self._split(touched, None)
        self._debris()
        self._pose_cache.clear()
        self.timings["breaking_s"] += time.perf_counter() - t0

    def _contact_damage(self, impulses: dict, body_actor: dict[int, _Actor]) -> set[int]:
        """Damage from this frame's contacts above the break speed; returns the actors whose bonds broke."""
        pairs: dict[tuple[int, int], list] = {}
        for (ba, _, bb, _), (j, jp, _) in impulses.items():
            rec = pairs.setdefault((ba, bb), [0.0, np.zeros(3)])
            rec[0] += j
            rec[1] += jp
        touched: set[int] = set()
        vb = self.material.break_speed
        e = self.material.restitution
        for (ba, bb), (j, jp) in sorted(pairs.items()):
            aa, ab = body_actor.get(ba), body_actor.get(bb)
            side = [a for a in (aa, ab) if a is not None]
            moving = [a for a in side if not a.static]
            if not moving:
                continue
            masses = [a.mass for a in moving]
            m_eff = masses[0] if len(masses) == 1 else masses[0] * masses[1] / (masses[0] + masses[1])
            v = j / (m_eff * (1 + e))
            if v <= vb:
                continue
            point = jp / j
            energy = 0.5 * m_eff * (v * v - vb * vb)
            share = energy / len(side)
            self._emit("contact", point=point, energy=energy, impulse=j, bodies=tuple(a.id for a in side))
            for a in side:
                broken, _ = self._deposit(point, share, [a.id], "contact")
                if broken:
                    touched.add(a.id)
                elif self.refracture_depth and a.id in self._actors and not a.static:
                    self._maybe_refracture(a, point, np.zeros(3) + [0, 0, -1], share)
        return touched

    def _stress(self, impulses: dict, body_actor: dict[int, _Actor]) -> set[int]:
        """Solve every cluster that carries a load; break overloaded bonds."""
        g = self.graph
        n = g.n_nodes
        frame_dt = 1.0 / self.fps
        forces = np.zeros((n, 3))
        torques = np.zeros((n, 3))
        loaded: set[int] = set()
        for (ba, la, bb, lb), (j, jp, jn) in impulses.items():
            point = jp / j
            f = jn / frame_dt  # on the first body (ba), N
            for body, link, sign in ((ba, la, 1.0), (bb, lb, -1.0)):
                a = body_actor.get(body)
                if a is None or len(a.chunks) < 2:
                    continue
                ch = a.link_chunk[link + 1] if link + 1 < len(a.link_chunk) else a.link_chunk[0]
                t = self._pose(a)
                x = t[:3, :3] @ self._chunks[ch].com + t[:3, 3]
                forces[ch] += sign * f
                torques[ch] += np.cross(point - x, sign * f)
                loaded.add(a.id)
        touched: set[int] = set()
        m = self.material
        for a in list(self._actors.values()):
            if len(a.chunks) < 2 or not (a.anchored or a.id in loaded):
                continue
            fa = forces.copy()
            if a.anchored:  # gravity loads the anchored clusters; a moving one falls with it
                fa[a.chunks] += g.mass[a.chunks, None] * np.array([0.0, 0.0, -self.gravity])
            key = a.chunks.tobytes() + self.intact.tobytes()
            last = self._settled.get(a.id)
            weight = self.gravity * float(g.mass[a.chunks].sum())
            if last is not None and last[0] == key and last[3] <= SKIP_OVERLOAD:
                # the bonds are those of the last solve and it left them well
                # below failure: solve again only if the loads moved enough
                df = float(np.abs(fa[a.chunks] - last[1]).sum())
                dt = float(np.abs(torques[a.chunks] - last[2]).sum()) / self.chunk_size
                if df + dt <= LOAD_TOLERANCE * max(weight, 1e-12):
                    continue
            rot = None if a.static else self._pose(a)[:3, :3]
            res = self.solver.solve(a.chunks, fa, torques, self.intact, rotation=rot)
            over = res.overload(m.tensile_strength, m.compressive_strength, m.shear_strength)
            self._settled[a.id] = (key, fa[a.chunks].copy(), torques[a.chunks].copy(), float(over.max(initial=0.0)))
            if not len(res.bonds):
                continue
            over = res.bonds[over > 1.0]
            if len(over):
                self._break(over, "stress")
                touched.add(a.id)
        return touched

    def _debris(self) -> None:
        """Freeze bodies at rest, remove small or surplus debris."""
        c = self._client
        moving = [a for a in self._actors.values() if not a.static]
        if self.min_volume > 0:
            for a in moving:
                if len(a.chunks) == 1 and self._chunks[int(a.chunks[0])].volume < self.min_volume:
                    self._discard(a, "removed")
            moving = [a for a in moving if a.id in self._actors]
        if self.freeze_after is not None:
            for a in moving:
                v, w = pb.getBaseVelocity(a.body, physicsClientId=c)
                if np.linalg.norm(v) < REST_SPEED and np.linalg.norm(w) < REST_SPEED:
                    a.rest_time += 1.0 / self.fps
                else:
                    a.rest_time = 0.0
                if a.rest_time >= self.freeze_after:
                    self._freeze(a)
            moving = [a for a in moving if a.id in self._actors and not self._actors[a.id].static]
        if len(moving) > self.max_bodies:
            order = sorted(moving, key=lambda a: (a.mass, a.id))
            for a in order[: len(moving) - self.max_bodies]:
                self._discard(a, "removed")

    def _discard(self, actor: _Actor, kind: str) -> None:
        self._remove(actor)
        self.alive[actor.chunks] = False
        self._emit(kind, bodies=(actor.id,), chunks=tuple(int(i) for i in actor.chunks))

    def _freeze(self, actor: _Actor) -> None:
        pose = self._pose(actor)
        self._remove(actor)
        frozen = self._spawn(actor.chunks, pose, np.zeros(3), np.zeros(3), np.zeros(3), static=True)
        frozen.frozen = True
        self._emit("frozen", bodies=(actor.id, frozen.id), chunks=tuple(int(i) for i in actor.chunks))

    # -- reading ------------------------------------------------------------
    @property
    def n_chunks(self) -> int:
        """Chunks so far (re-fracture adds some)."""
        return len(self._chunks)

    def transforms(self) -> np.ndarray:
        """(n_chunks, 4, 4) world-from-rest transforms of every chunk now
        (removed and re-fractured chunks keep their last pose; see :attr:`alive`)."""
        self._check_open()
        out = self._chunk_pose.copy()
        for a in self._actors.values():
            out[a.chunks] = self._pose(a)
        self._pose_cache.clear()
        return out

    def chunk_mesh(self, i: int) -> Any:
        """Chunk ``i``'s rest-pose triangle mesh (world m; a re-fractured
        piece's is its hull)."""
        frac, index = self._chunks[i].source
        return frac.fragments[index].mesh

    def pick(self, origin: Any, direction: Any) -> tuple[np.ndarray, int] | None:
        """First point (world m) where the ray ``origin + t direction`` meets
        a live chunk as it stands now, and that chunk; None if it misses."""
        import trimesh

        self._check_open()
        o = check_vec3("ray origin", origin)
        d = unit_vector("ray direction", direction)
        t = self.transforms()
        live = np.flatnonzero(self.alive)
        meshes = []
        for i in live.tolist():
            m = self.chunk_mesh(i)
            meshes.append(trimesh.Trimesh(m.vertices @ t[i, :3, :3].T + t[i, :3, 3], m.faces, process=False))
        owner = np.repeat(live, [len(m.faces) for m in meshes])
        scene = trimesh.util.concatenate(meshes)
        locs, _, tri = scene.ray.intersects_location(o[None], d[None], multiple_hits=True)
        if not len(locs):
            return None
        k = int(np.argmin((locs - o) @ d))
        return locs[k], int(owner[tri[k]])

    def actors(self) -> list[dict[str, Any]]:
        """The bodies now: id, chunks, mass (kg), static, anchored, frozen."""
        return [
            dict(id=a.id, chunks=a.chunks.tolist(), mass=a.mass, static=a.static, anchored=a.anchored, frozen=a.frozen)
            for a in self._actors.values()
        ]

    def energy(self) -> dict[str, float]:
        """Kinetic energy of the moving bodies and potential energy (above
        the ground plane, or z = 0 without one) of every body in the world,
        static ones included, so that a part set free does not add any;
        removed debris takes its share away (J)."""
        self._check_open()
        c = self._client
        kin = pot = 0.0
        z0 = self.ground if self.ground is not None else 0.0
        for a in self._actors.values():
            p, q = pb.getBasePositionAndOrientation(a.body, physicsClientId=c)
            pot += a.mass * self.gravity * (p[2] - z0)
            if a.static:
                continue
            v, w = pb.getBaseVelocity(a.body, physicsClientId=c)
            r = Rotation.from_quat(q).as_matrix()
            wl = r.T @ np.array(w)
            kin += 0.5 * a.mass * float(np.dot(v, v)) + 0.5 * float(wl @ (a.moments * wl))
        return dict(kinetic_j=kin, potential_j=pot, total_j=kin + pot)

    @property
    def stats(self) -> dict[str, Any]:
        acts = list(self._actors.values())
        return dict(
            chunks=self.n_chunks,
            alive=int(self.alive.sum()),
            bodies=len(acts),
            moving=sum(not a.static for a in acts),
            static=sum(a.static for a in acts),
            bonds=self.graph.n_bonds,
            bonds_intact=int(self.intact.sum()),
            events=len(self.events),
        )

    def record(self, seconds: float) -> Simulation:
        """Step for ``seconds`` and return the chunks' poses per frame (the
        frame before the first step included) with the events of these
        frames (kind, frame, cause, chunks, energy; :attr:`events` has them
        all, whole)."""
        seconds = check_scalar("seconds", seconds, positive=True)
        self._check_open()
        first_event = len(self.events)
        n_frames = int(round(seconds * self.fps)) + 1
        frames = []
        for f in range(n_frames):
            if f:
                self.step()
            frames.append(self.transforms())
        n = self.n_chunks
        pos = np.zeros((n_frames, n, 3))
        quat = np.zeros((n_frames, n, 4))
        quat[..., 3] = 1.0
        for f, t in enumerate(frames):
            k = len(t)
            pos[f, :k] = t[:, :3, 3]
            quat[f, :k] = Rotation.from_matrix(t[:, :3, :3]).as_quat()
        events = [
            dict(kind=e.kind, frame=e.frame, cause=e.cause, chunks=list(e.chunks), energy_j=e.energy)
            for e in self.events[first_event:]
        ]
        return Simulation(pos, quat, np.arange(n_frames) / self.fps, self.fps, events, self.stats)

    def close(self) -> None:
        if self._client is not None:
            pb.disconnect(self._client)
            self._client = None

    def __enter__(self) -> DestructionWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["EVENT_KINDS", "DestructionEvent", "DestructionWorld"]
