"""Rigid-body animation of fragments in pybullet.

Each fragment is a body whose frame sits at its centre of mass along its
principal axes, so pybullet's diagonal inertia is exact.  Its collision
shape is its convex hull, inset by the collision margin (pybullet pads every
hull by about a millimetre: fragments that touch exactly would start 2 mm
interpenetrated and be pushed apart faster than free fall, docs/DESIGN.md); a
fragment whose hull is more than ``concave_tolerance`` larger than itself is
cut into convex parts first (``collision.py``) and cut to its cell.  Pieces
whose hulls still start interpenetrated by more than ``OVERLAP_DEPTH`` (a
hull of a piece of a non-convex cell, two islands of one cell) do not
collide with each other until they have come apart, so nothing is pushed
apart at rest.

The impact gives the detached fragments an impulse: its magnitude comes from
the energy (|J| = sqrt(2 m E) over their mass m), shared by mass times a
falloff with distance from the impact, aimed along the impact direction
inside a random cone, with an optional spin; velocities are set exactly, so
the total momentum equals the impulse.  Glued neighbours (partial fracture)
are held by fixed constraints that break when the force through them
exceeds ``bond_strength`` (N/m^2) times their contact area; bodies at rest
sleep.  Same inputs, same trajectory.
"""

from __future__ import annotations

import io
import os
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from ..sdf.node import check_scalar, check_seed
from .collision import CONCAVE_TOLERANCE, MARGIN, BodyShape
from .pipeline import Fracture

OVERLAP_DEPTH = 5e-5
"""Initial interpenetration (m) beyond which two pieces do not collide until they have come apart."""


def quaternion_matrices(quats: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices of quaternions (n, 4; x, y, z, w, any
    length): scipy's ``Rotation.from_quat(q).as_matrix()``, the same
    arithmetic (bit for bit), without its per-call cost (a simulation asks
    for every body's pose each frame)."""
    q = np.asarray(quats, float).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if not (np.isfinite(norm).all() and (norm > 0).all()):
        raise ValueError("quaternion_matrices: every quaternion must be finite and nonzero")
    q = q / norm
    x, y, z, w = q.T
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.empty((len(q), 3, 3))
    m[:, 0, 0] = x2 - y2 - z2 + w2
    m[:, 1, 0] = 2 * (xy + zw)
    m[:, 2, 0] = 2 * (xz - yw)
    m[:, 0, 1] = 2 * (xy - zw)
    m[:, 1, 1] = -x2 + y2 - z2 + w2
    m[:, 2, 1] = 2 * (yz + xw)
    m[:, 0, 2] = 2 * (xz + yw)
    m[:, 1, 2] = 2 * (yz - xw)
    m[:, 2, 2] = -x2 - y2 + z2 + w2
    return m


def matrix_quaternions(matrices: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4; x, y, z, w) of rotation matrices (n, 3, 3):
    scipy's ``Rotation.from_matrix(m).as_quat()`` (the largest of the
    trace and the diagonal picks the formula; bit for bit the same).  The
    batched form of :func:`collision.quaternion`, which stays for a single
    matrix (several times faster there: a body's shape is built one at a time)."""
    m = np.asarray(matrices, float).reshape(-1, 3, 3)
    d = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]], axis=1)
    k = np.argmax(d, axis=1)
    q = np.empty((len(m), 4))
    t = k == 3
    mt = m[t]
    q[t] = np.stack([mt[:, 2, 1] - mt[:, 1, 2], mt[:, 0, 2] - mt[:, 2, 0], mt[:, 1, 0] - mt[:, 0, 1], 1 + d[t, 3]], 1)
    for i in range(3):
        s = k == i
        if s.any():
            j, l, ms, tr = (i + 1) % 3, (i + 2) % 3, m[s], d[s, 3]
            qs = np.empty((len(ms), 4))
            qs[:, i] = 1 - tr + 2 * ms[:, i, i]
            qs[:, j] = ms[:, j, i] + ms[:, i, j]
            qs[:, l] = ms[:, l, i] + ms[:, i, l]
            qs[:, 3] = ms[:, l, j] - ms[:, j, l]
            q[s] = qs
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@dataclass
class Simulation:
    """Poses per frame: ``positions[f, i]`` (m) and ``quaternions[f, i]``
    (x, y, z, w) map fragment ``i``'s rest-pose vertices ``v`` to
    ``R(q) v + t`` at frame ``f``; ``times`` (s).  ``events`` lists bond
    breaks (frame, a, b, force in N)."""

    positions: np.ndarray
    quaternions: np.ndarray
    times: np.ndarray
    fps: float
    events: list[dict] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def transforms(self, frame: int) -> np.ndarray:
        """(n, 4, 4) rigid transforms of every fragment at ``frame``."""
        n = self.positions.shape[1]
        out = np.tile(np.eye(4), (n, 1, 1))
        out[:, :3, :3] = quaternion_matrices(self.quaternions[frame])
        out[:, :3, 3] = self.positions[frame]
        return out

    def save(self, path: str | os.PathLike) -> None:
        """Write the poses to ``path`` (.npz) atomically."""
        from .._files import atomic_write

        buf = io.BytesIO()
        np.savez_compressed(
            buf, positions=self.positions, quaternions=self.quaternions, times=self.times, fps=np.array(self.fps)
        )
        atomic_write(path, buf.getvalue())


def _check_options(
    fps,
    substeps,
    impulse_scale,
    cone_deg,
    spin,
    falloff,
    gravity_scale,
    ground,
    bond_strength,
    friction,
    restitution,
    concave_tolerance,
    seed,
) -> int:
    check_scalar("fps", fps, positive=True)
    for name, v in (
        ("impulse_scale", impulse_scale),
        ("gravity_scale", gravity_scale),
        ("friction", friction),
        ("restitution", restitution),
        ("concave_tolerance", concave_tolerance),
    ):
        check_scalar(name, v, nonneg=True)
    cone = check_scalar("cone_deg", cone_deg, nonneg=True)
    if cone > 90:
        raise ValueError(f"cone_deg must be within [0, 90] degrees, got {cone_deg!r}")
    check_scalar("spin", spin)
    if falloff is not None:
        check_scalar("falloff", falloff, positive=True)
    if ground is not None and not np.isnan(ground):
        check_scalar("ground", ground)
    check_scalar("bond_strength", bond_strength, positive=True)
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    return check_seed(seed)


_SPARE: list[tuple[int, int]] = []  # (process id, client) opened ahead by preconnect
_SPARE_LOCK = threading.Lock()


def preconnect(count: int = 1) -> None:
    """Open ``count`` pybullet clients (DIRECT) now for the next
    :class:`PhysicsWorld` objects to take: connecting costs some 20 ms,
    which a real-time loop pays in an idle frame instead of the frame its
    fragments arrive in.  A world takes a spare client if there is one and
    connects otherwise; the spare clients are as fresh as new ones."""
    if not isinstance(count, int) or isinstance(count, bool) or not 0 <= count <= 64:
        raise ValueError(f"preconnect: count must be an integer in [0, 64], got {count!r}")
    with _SPARE_LOCK:
        _SPARE[:] = [(pid, c) for pid, c in _SPARE if pid == os.getpid()]  # a forked child's are not its own
        while len(_SPARE) < count:
            _SPARE.append((os.getpid(), pb.connect(pb.DIRECT)))


def _connect() -> int:
    with _SPARE_LOCK:
        while _SPARE:
            pid, client = _SPARE.pop()
            if pid == os.getpid() and pb.isConnected(physicsClientId=client):
                return client
    return pb.connect(pb.DIRECT)


def create_body(
    client: int, mass: float, shape: BodyShape, friction: float, restitution: float, sleep: bool = True
) -> int:
    """A pybullet body of ``mass`` kg (0: static) from ``shape`` (its
    principal frame and inset convex parts, :class:`collision.BodyShape`):
    one hull, or a compound whose parts hang off the base on fixed,
    massless links.  Returns its body id."""
    com, diag, quat = shape.center_of_mass, shape.moments, shape.orientation
    shapes = [pb.createCollisionShape(pb.GEOM_MESH, vertices=h.tolist(), physicsClientId=client) for h in shape.hulls]
    if len(shapes) == 1:
        body = pb.createMultiBody(
            mass, shapes[0], basePosition=com.tolist(), baseOrientation=quat.tolist(), physicsClientId=client
        )
    else:
        # a compound: massless-joint links would be heavier; attach the parts to one base
        n = len(shapes) - 1
        body = pb.createMultiBody(
            mass,
            shapes[0],
            basePosition=com.tolist(),
            baseOrientation=quat.tolist(),
            linkMasses=[0.0] * n,
            linkCollisionShapeIndices=shapes[1:],
            linkVisualShapeIndices=[-1] * n,
            linkPositions=[[0, 0, 0]] * n,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n,
            linkJointAxis=[[0, 0, 1]] * n,
            physicsClientId=client,
        )
    dyn = dict(lateralFriction=friction, restitution=restitution, linearDamping=0.0, angularDamping=0.0)
    if mass > 0:
        dyn["localInertiaDiagonal"] = diag.tolist()
    pb.changeDynamics(body, -1, physicsClientId=client, **dyn)
    if shape.margins[0] != MARGIN:  # a thin base's own, smaller margin (links keep the full one)
        pb.changeDynamics(body, -1, collisionMargin=shape.margins[0], physicsClientId=client)
    if not sleep:
        pb.changeDynamics(body, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client)
    return body


class PhysicsWorld:
    """A live pybullet world holding the fragments of ``fracture`` (options
    as for :func:`simulate`): call :meth:`step` once per frame of ``1 / fps``
    seconds and read :meth:`transforms`.  For real-time loops; close it (or
    use it as a context manager) to free the pybullet client."""

    def __init__(
        self,
        fracture: Fracture,
        fps: float = 60.0,
        *,
        substeps: int = 4,
        impulse_scale: float = 1.0,
        cone_deg: float = 15.0,
        spin: float = 0.0,
        falloff: float | None = None,
        gravity_scale: float = 1.0,
        ground: float | None = None,
        bond_strength: float = 2e5,
        friction: float = 0.6,
        restitution: float = 0.1,
        concave_tolerance: float = CONCAVE_TOLERANCE,
        sleep: bool = True,
        seed: int = 0,
    ):
        seed = _check_options(
            fps,
            substeps,
            impulse_scale,
            cone_deg,
            spin,
            falloff,
            gravity_scale,
            ground,
            bond_strength,
            friction,
            restitution,
            concave_tolerance,
            seed,
        )
        frs = fracture.fragments
        if not frs:
            raise ValueError("simulate: the fracture has no fragments")
        self.fracture, self.fragments = fracture, frs
        self.fps, self.substeps = float(fps), substeps
        self.frame = 0
        self.events: list[dict] = []
        self._client = _connect()
        try:
            self._build(
                np.random.default_rng(seed),
                impulse_scale,
                cone_deg,
                spin,
                falloff,
                gravity_scale,
                ground,
                bond_strength,
                friction,
                restitution,
                concave_tolerance,
                sleep,
            )
        except BaseException:
            self.close()
            raise

    def _build(
        self,
        rng,
        impulse_scale,
        cone_deg,
        spin,
        falloff,
        gravity_scale,
        ground,
        bond_strength,
        friction,
        restitution,
        concave_tolerance,
        sleep,
    ) -> None:
        fracture, frs, client = self.fracture, self.fragments, self._client
        pb.setTimeStep(1.0 / (self.fps * self.substeps), physicsClientId=client)
        pb.setGravity(0, 0, -9.81 * gravity_scale, physicsClientId=client)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=client)
        lo, _ = fracture.shape.bounds
        z0 = float(lo[2]) if ground is None else float(ground)
        self.ground = z0 if np.isfinite(z0) else None
        if np.isfinite(z0):
            plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
            floor = pb.createMultiBody(0, plane, basePosition=[0, 0, z0], physicsClientId=client)
            pb.changeDynamics(floor, -1, lateralFriction=friction, restitution=restitution, physicsClientId=client)
        bodies, rest = [], []
        bodies_of = fracture.body_shapes(concave_tolerance)  # cached (a service computes them in its worker)
        for fr in frs:
            shape = bodies_of[fr.index]
            com, axes, diag = shape.center_of_mass, shape.axes, shape.moments
            body = create_body(client, fr.mass, shape, friction, restitution, sleep)
            bodies.append(body)
            rest.append((com, axes, diag))
        # glue between bonded, glued neighbours (which do not collide)
        constraints = {}
        for b in fracture.bonds:
            fa, fb = frs[b.a], frs[b.b]
            if fa.detached or fb.detached:
                continue
            pb.setCollisionFilterPair(bodies[b.a], bodies[b.b], -1, -1, 0, physicsClientId=client)
            pa, qa = pb.getBasePositionAndOrientation(bodies[b.a], physicsClientId=client)
            pbb, qb = pb.getBasePositionAndOrientation(bodies[b.b], physicsClientId=client)
            mid = 0.5 * (np.array(pa) + np.array(pbb))
            ra = Rotation.from_quat(qa)
            rb = Rotation.from_quat(qb)
            cid = pb.createConstraint(
                bodies[b.a],
                -1,
                bodies[b.b],
                -1,
                pb.JOINT_FIXED,
                [0, 0, 0],
                parentFramePosition=ra.inv().apply(mid - np.array(pa)).tolist(),
                childFramePosition=rb.inv().apply(mid - np.array(pbb)).tolist(),
                parentFrameOrientation=ra.inv().as_quat().tolist(),
                childFrameOrientation=rb.inv().as_quat().tolist(),
                physicsClientId=client,
            )
            pb.changeConstraint(cid, maxForce=1e12, physicsClientId=client)
            constraints[(b.a, b.b)] = (cid, bond_strength * b.area)
        # pieces whose hulls start interpenetrated (the hull of a piece of a
        # non-convex cell covers some of its neighbours'; two islands of one
        # cell) would be pushed apart at once: such pairs do not collide
        # until they have come apart (``step``)
        pb.performCollisionDetection(physicsClientId=client)
        index = {body: i for i, body in enumerate(bodies)}
        ghosts = set()
        for c in pb.getContactPoints(physicsClientId=client):
            a, b = index.get(c[1]), index.get(c[2])
            if a is None or b is None or c[8] >= -OVERLAP_DEPTH or (min(a, b), max(a, b)) in constraints:
                continue
            ghosts.add((c[1], c[2], c[3], c[4]) if c[1] < c[2] else (c[2], c[1], c[4], c[3]))
        self._ghosts = sorted(ghosts)
        self._overlapping = len(self._ghosts)
        for a, b, la, lb in self._ghosts:
            pb.setCollisionFilterPair(a, b, la, lb, 0, physicsClientId=client)
        impulses = _impulses(fracture, frs, rng, impulse_scale, cone_deg, falloff)
        for i, (j, point) in impulses.items():
            fr = frs[i]
            if not fr.mass > 0:  # a static body takes no push
                continue
            v = j / fr.mass
            com, axes, diag = rest[i]
            torque = np.cross(point - com, j)
            w = axes @ ((axes.T @ torque) / diag)
            if spin:
                w = w + spin * np.linalg.norm(v) * (j / max(np.linalg.norm(j), 1e-30))
            pb.resetBaseVelocity(bodies[i], v.tolist(), w.tolist(), physicsClientId=client)
        self._bodies, self._rest, self._constraints = bodies, rest, constraints
        self._impulse = float(np.linalg.norm(sum((j for j, _ in impulses.values()), np.zeros(3))))

    def step(self) -> None:
        """Advance one frame (``substeps`` pybullet steps), breaking overloaded glue."""
        client = self._client
        if client is None:
            raise RuntimeError("the physics world is closed")
        self.frame += 1
        for _ in range(self.substeps):
            pb.stepSimulation(physicsClientId=client)
            for key, (cid, limit) in list(self._constraints.items()):
                force = np.linalg.norm(pb.getConstraintState(cid, physicsClientId=client)[:3])
                if force > limit:
                    pb.removeConstraint(cid, physicsClientId=client)
                    del self._constraints[key]
                    self.events.append(dict(frame=self.frame, a=key[0], b=key[1], force_n=float(force)))
        if self._ghosts:  # pairs that started interpenetrated collide again once apart
            apart = [
                g for g in self._ghosts if not pb.getClosestPoints(g[0], g[1], 0.0, g[2], g[3], physicsClientId=client)
            ]
            for a, b, la, lb in apart:
                pb.setCollisionFilterPair(a, b, la, lb, 1, physicsClientId=client)
            self._ghosts = [g for g in self._ghosts if g not in apart]

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) and quaternions (n, 4; x, y, z, w) mapping every
        fragment's rest-pose vertices ``v`` to ``R(q) v + t`` now."""
        n = len(self._bodies)
        if not n:
            return np.zeros((0, 3)), np.zeros((0, 4))
        got = [pb.getBasePositionAndOrientation(body, physicsClientId=self._client) for body in self._bodies]
        p = np.array([g[0] for g in got], float)
        com = np.array([r[0] for r in self._rest], float)
        axes = np.array([r[1] for r in self._rest], float)
        # rest pose -> now, for all bodies in one pass each
        r = quaternion_matrices(np.array([g[1] for g in got], float)) @ axes.transpose(0, 2, 1)
        return p - np.einsum("nij,nj->ni", r, com), matrix_quaternions(r)

    def transforms(self) -> np.ndarray:
        """(n, 4, 4) rigid transforms of every fragment now (world from rest)."""
        pos, quat = self.poses()
        out = np.tile(np.eye(4), (len(pos), 1, 1))
        out[:, :3, :3] = quaternion_matrices(quat)
        out[:, :3, 3] = pos
        return out

    @property
    def stats(self) -> dict[str, Any]:
        return dict(
            bodies=len(self._bodies),
            bonds_left=len(self._constraints),
            bonds_broken=len(self.events),
            impulse_ns=self._impulse,
            overlapping_pairs=self._overlapping,
            overlapping_left=len(self._ghosts),
        )

    def close(self) -> None:
        if self._client is not None:
            pb.disconnect(self._client)
            self._client = None

    def __enter__(self) -> PhysicsWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def simulate(
    fracture: Fracture,
    seconds: float = 2.0,
    fps: float = 60.0,
    *,
    substeps: int = 4,
    impulse_scale: float = 1.0,
    cone_deg: float = 15.0,
    spin: float = 0.0,
    falloff: float | None = None,
    gravity_scale: float = 1.0,
    ground: float | None = None,
    bond_strength: float = 2e5,
    friction: float = 0.6,
    restitution: float = 0.1,
    concave_tolerance: float = CONCAVE_TOLERANCE,
    sleep: bool = True,
    seed: int = 0,
) -> Simulation:
    """Animate the fragments of ``fracture`` for ``seconds`` at ``fps`` frames
    per second (see the module notes; :class:`PhysicsWorld` steps live).

    ``impulse_scale``: multiplies the impulse from the impact's energy (0: no
    push).  ``cone_deg``: half-angle of the random spread of directions.
    ``spin`` (rad/s per m/s): angular velocity about the axis of the hit.
    ``falloff`` (m, > 0): the impulse share decays as exp(-d / falloff) with
    the distance d from the impact (None: no decay).  ``ground``: height of the
    ground plane (m; default the object's lowest point; ``float('nan')`` for
    none).  ``bond_strength``: glue strength in N per m^2 of contact.
    """
    seconds = check_scalar("seconds", seconds, positive=True)
    with PhysicsWorld(
        fracture,
        fps,
        substeps=substeps,
        impulse_scale=impulse_scale,
        cone_deg=cone_deg,
        spin=spin,
        falloff=falloff,
        gravity_scale=gravity_scale,
        ground=ground,
        bond_strength=bond_strength,
        friction=friction,
        restitution=restitution,
        concave_tolerance=concave_tolerance,
        sleep=sleep,
        seed=seed,
    ) as world:
        n_frames = int(round(seconds * fps)) + 1
        pos = np.zeros((n_frames, len(world.fragments), 3))
        quat = np.zeros((n_frames, len(world.fragments), 4))
        for f in range(n_frames):
            if f:
                world.step()
            pos[f], quat[f] = world.poses()
        return Simulation(pos, quat, np.arange(n_frames) / fps, fps, list(world.events), world.stats)


def _impulses(fracture, frs, rng, scale, cone_deg, falloff) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Impulse (N s) and the point it acts at (the fragment's centre: the hit
    pushes, ``spin`` turns), per detached fragment."""
    imp = fracture.impact
    if imp is None or scale == 0:
        return {}
    det = [fr for fr in frs if fr.detached]
    if not det:
        return {}
    p = imp.point_array
    d = imp.direction_array
    mass = np.array([fr.mass for fr in det])
    dist = np.array([np.linalg.norm(fr.center_of_mass - p) for fr in det])
    weight = mass * (np.exp(-dist / falloff) if falloff is not None else 1.0)
    total = scale * np.sqrt(2.0 * mass.sum() * imp.energy)
    out = {}
    cone = np.deg2rad(cone_deg)
    for fr, w in zip(det, weight / weight.sum(), strict=True):
        # a direction inside the cone about the impact direction
        a = rng.normal(size=3)
        a -= (a @ d) * d
        a /= max(np.linalg.norm(a), 1e-12)
        theta = cone * np.sqrt(rng.uniform())
        u = np.cos(theta) * d + np.sin(theta) * a
        out[fr.index] = (total * w * u, fr.center_of_mass)
    return out
