"""The support graph and its stress solver.

Nodes are a fracture's fragments (chunks: mass, centre of mass), edges its
bonds (the shared cut faces: area, centroid, normal, second moment of
area); some nodes are anchored to the world.  The stress solver carries
loads (gravity, contacts, inertia) through the bonds to the anchors in the
manner of NVIDIA Blast's: every bond is an elastic joint between the two
chunks' rigid motions, and the graph's equilibrium ``K u = f`` is solved by
conjugate gradients, warm-started from the last solution and capped at
``max_iterations`` (bounded time per step, deterministic).

A bond of face area ``A``, area tensor ``S`` about its centroid ``c``,
normal ``n`` (from ``a`` into ``b``) and length ``L`` (between the chunks'
centres) joins the rigid motions ``(u, theta)`` of its chunks.  The face
point ``x`` of chunk b moves ``u_b + theta_b x (x - x_b)`` relative to the
same point of a by ``delta + dtheta x (x - c)``; its normal strain is
``(delta + dtheta x (x - c)) . n / L`` and the shear strain ``|delta_t| / L``
plus the twist's.  Integrating ``E strain^2 / 2`` over the face gives the
bond's stiffness: axial ``E A / L``, shear ``G A / L``, bending
``E [n]x S [n]x^T / L``, torsion ``G tr(S) / L`` (``G = 0.4 E``, a Poisson
ratio of 0.25).  Stresses follow from the strains (tension positive): the
peak normal stress over the face's corners, the peak compression, and the
mean shear plus the twist's at the farthest corner.  A statically
determinate structure (a column, a cantilever) gets its exact internal
forces whatever the stiffness; Young's modulus cancels, so none is asked for.

A free cluster (no anchor) carries no load unless something pushes it:
its loads less the rigid acceleration they cause (inertia relief) are
self-equilibrated and solved with one chunk held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

SHEAR_MODULUS = 0.4
"""G / E (a Poisson ratio of 0.25); E is 1 (it cancels)."""

MAX_ITERATIONS = 200
"""Conjugate-gradient iterations per solve (per cluster and step)."""

REGULARISATION = 1e-9
"""Stiffness floor per dof, as a fraction of the mean diagonal of its kind (moves, turns)."""

MAX_SYSTEMS = 64
"""Assembled cluster systems (and warm starts) kept for reuse."""

TOLERANCE = 1e-5
"""Relative residual at which a solve stops early."""


def _pcg(a, b, x, diag, tol, maxiter) -> tuple[np.ndarray, int]:
    """Jacobi-preconditioned conjugate gradients on the SPD ``a`` from ``x``:
    (solution, iterations); stops at ``|r| <= tol |b|`` or ``maxiter``."""
    inv = 1.0 / np.where(diag > 0, diag, 1.0)
    x = x.copy()
    r = b - a @ x
    bn = float(np.linalg.norm(b))
    if bn == 0:
        return np.zeros_like(b), 0
    z = inv * r
    p = z.copy()
    rz = float(r @ z)
    it = 0
    while it < maxiter and float(np.linalg.norm(r)) > tol * bn:
        ap = a @ p
        pap = float(p @ ap)
        if not pap > 0:  # no descent left (round-off at convergence)
            break
        alpha = rz / pap
        x += alpha * p
        r -= alpha * ap
        z = inv * r
        rz_new = float(r @ z)
        p = z + (rz_new / rz) * p
        rz = rz_new
        it += 1
    return x, it


def _cross(v: np.ndarray) -> np.ndarray:
    """(k, 3, 3) matrices ``[v]x`` with ``[v]x w = v x w``."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


@dataclass
class SupportGraph:
    """Chunks and bonds of a fracture (rest pose, world m).

    ``mass`` (n,) kg, ``center`` (n, 3) centres of mass, ``volume`` (n,)
    m^3; per bond ``a``, ``b`` (m,) chunk indices, ``area`` (m,) m^2,
    ``bond_center`` (m, 3), ``normal`` (m, 3) from a into b,
    ``second_moment`` (m, 3, 3) m^4 and ``corners`` (list of (k, 3));
    ``anchored`` (n,) bool."""

    mass: np.ndarray
    center: np.ndarray
    volume: np.ndarray
    a: np.ndarray
    b: np.ndarray
    area: np.ndarray
    bond_center: np.ndarray
    normal: np.ndarray
    second_moment: np.ndarray
    corners: list[np.ndarray]
    anchored: np.ndarray

    @property
    def n_nodes(self) -> int:
        return len(self.mass)

    @property
    def n_bonds(self) -> int:
        return len(self.a)

    @classmethod
    def from_fracture(cls, fracture, anchored: np.ndarray | None = None) -> SupportGraph:
        """The graph of ``fracture``'s fragments and bonds (it needs
        ``meshes=True``: bonds come from the shared seams)."""
        frs = fracture.fragments
        bonds = fracture.bonds
        n = len(frs)
        if anchored is None:
            anchored = np.zeros(n, bool)
        if bonds:
            a = np.array([b.a for b in bonds], np.int64)
            bb = np.array([b.b for b in bonds], np.int64)
            area = np.array([b.area for b in bonds])
            cen = np.array([b.center for b in bonds])
            nrm = np.array([b.normal for b in bonds])
            sec = np.array([b.second_moment for b in bonds])
            corners = [np.asarray(b.corners) for b in bonds]
        else:
            a = bb = np.zeros(0, np.int64)
            area = np.zeros(0)
            cen = nrm = np.zeros((0, 3))
            sec = np.zeros((0, 3, 3))
            corners = []
        return cls(
            np.array([f.mass for f in frs]),
            np.array([f.center_of_mass for f in frs]).reshape(n, 3),
            np.array([f.volume for f in frs]),
            a,
            bb,
            area,
            cen,
            nrm,
            sec,
            corners,
            np.asarray(anchored, bool),
        )

    def components(self, nodes: np.ndarray, intact: np.ndarray) -> list[np.ndarray]:
        """The connected groups of ``nodes`` (sorted chunk indices) through
        the bonds where ``intact`` is True, each sorted, in order of their
        smallest chunk."""
        nodes = np.asarray(nodes, np.int64)
        pos = np.full(self.n_nodes, -1, np.int64)
        pos[nodes] = np.arange(len(nodes))
        keep = intact & (pos[self.a] >= 0) & (pos[self.b] >= 0)
        g = sp.coo_matrix(
            (np.ones(int(keep.sum())), (pos[self.a[keep]], pos[self.b[keep]])), shape=(len(nodes), len(nodes))
        )
        k, lab = connected_components(g, directed=False)
        groups = [nodes[lab == i] for i in range(k)]
        return sorted(groups, key=lambda g_: int(g_[0]))


@dataclass
class BondStress:
    """Stresses (Pa) in the bonds ``bonds`` (indices into the graph) of one
    solve: ``tension`` peak tensile normal stress (>= 0), ``compression``
    peak compressive (>= 0), ``shear`` peak shear (>= 0), ``axial`` the
    bond's normal force (N, tension positive); ``iterations`` spent and
    the final relative ``residual``."""

    bonds: np.ndarray
    tension: np.ndarray
    compression: np.ndarray
    shear: np.ndarray
    axial: np.ndarray
    iterations: int
    residual: float

    def overload(self, tensile: float, compressive: float, shear: float) -> np.ndarray:
        """Per bond, its largest stress over the matching strength (> 1: it breaks)."""
        return np.maximum.reduce([self.tension / tensile, self.compression / compressive, self.shear / shear])


class StressSolver:
    """Bond stresses of clusters of ``graph`` under loads (module notes).

    ``max_iterations`` caps each solve's conjugate-gradient iterations;
    solutions are kept per cluster (its sorted chunks) to warm-start the
    next step's."""

    def __init__(self, graph: SupportGraph, max_iterations: int = MAX_ITERATIONS, tolerance: float = TOLERANCE):
        if not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
            raise ValueError(f"stress solver: max_iterations must be a positive integer, got {max_iterations!r}")
        self.graph = graph
        self.max_iterations = int(max_iterations)
        self.tolerance = float(tolerance)
        self._warm: dict[bytes, np.ndarray] = {}
        self._corners: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._systems: dict[bytes, tuple] = {}
        g = graph
        if g.n_bonds:
            self._length = np.maximum(np.linalg.norm(g.center[g.b] - g.center[g.a], axis=1), 1e-9)
        else:
            self._length = np.zeros(0)

    def _system(self, nodes: np.ndarray, held: np.ndarray, bonds: np.ndarray, pos: np.ndarray):
        """The cluster's assembled stiffness over its free dofs and the maps
        back to the bonds (cached by cluster, held chunks and bonds: a
        cluster whose bonds did not change reuses it)."""
        key = nodes.tobytes() + held.tobytes() + bonds.tobytes()
        got = self._systems.get(key)
        if got is not None:
            return got
        g = self.graph
        bmat, bth, kc, kr = self._element(bonds, g.center, g.bond_center[bonds], g.normal[bonds])
        ke = np.einsum("kji,kjl,klm->kim", bmat, kc, bmat) + np.einsum("kji,kjl,klm->kim", bth, kr, bth)
        # assemble over 6 dofs per node (u, theta), held nodes' dofs removed
        dof = np.concatenate(
            [6 * pos[g.a[bonds]][:, None] + np.arange(6), 6 * pos[g.b[bonds]][:, None] + np.arange(6)], 1
        )
        free = np.repeat(~held, 6)
        index = np.full(6 * len(nodes), -1, np.int64)
        index[free] = np.arange(int(free.sum()))
        d = index[dof]
        rows = np.broadcast_to(d[:, :, None], ke.shape)
        cols = np.broadcast_to(d[:, None, :], ke.shape)
        ok = (rows >= 0) & (cols >= 0)
        nf = int(free.sum())
        kmat = sp.csr_matrix((ke[ok], (rows[ok], cols[ok])), shape=(nf, nf))
        # a floor under every dof's stiffness (1e-9 of the mean, separately for
        # moves and turns): a chunk held by one tiny face has next to no
        # stiffness about some axis, and the system must stay definite
        diag = kmat.diagonal()
        floor = np.zeros(nf)
        kinds = np.tile(np.arange(6) >= 3, len(nodes))[free]
        for k in (False, True):
            sel = kinds == k
            if sel.any():
                floor[sel] = REGULARISATION * max(float(diag[sel].mean()), 1e-30)
        kmat = (kmat + sp.diags(floor)).tocsr()
        if len(self._systems) >= MAX_SYSTEMS:
            self._systems.pop(next(iter(self._systems)))
        self._systems[key] = (kmat, dof, free, bmat, bth)
        return self._systems[key]

    def _corner_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every bond's corners about its centre, padded: (m, k, 3), their
        mask (m, k) and the farthest corner's distance (m,)."""
        if self._corners is None:
            g = self.graph
            k = max((len(c) for c in g.corners), default=1)
            y = np.zeros((g.n_bonds, k, 3))
            mask = np.zeros((g.n_bonds, k), bool)
            for i, c in enumerate(g.corners):
                y[i, : len(c)] = c - g.bond_center[i]
                mask[i, : len(c)] = True
            reach = np.where(mask, np.linalg.norm(y, axis=2), 0.0).max(1) if g.n_bonds else np.zeros(0)
            self._corners = (y, mask, reach)
        return self._corners

    def _element(self, bonds: np.ndarray, centers: np.ndarray, bond_centers: np.ndarray, normals: np.ndarray):
        """Per bond: B (3, 12) and Bt (3, 12) maps from the two chunks'
        (u, theta) to (delta, dtheta), and the stiffness blocks Kc, Kr."""
        g = self.graph
        a, b = g.a[bonds], g.b[bonds]
        k = len(bonds)
        ra = bond_centers - centers[a]
        rb = bond_centers - centers[b]
        eye = np.broadcast_to(np.eye(3), (k, 3, 3))
        # displacement of the face point: u + theta x r = u - [r]x theta
        bmat = np.concatenate([-eye, _cross(ra), eye, -_cross(rb)], axis=2)
        zero = np.zeros((k, 3, 3))
        bth = np.concatenate([zero, -eye, zero, eye], axis=2)
        length = self._length[bonds]
        area = g.area[bonds]
        nn = np.einsum("ki,kj->kij", normals, normals)
        kc = (area / length)[:, None, None] * (nn + SHEAR_MODULUS * (eye - nn))
        cn = _cross(normals)
        sec = g.second_moment[bonds]
        kr = (
            np.einsum("kij,kjl,kml->kim", cn, sec, cn)
            + SHEAR_MODULUS * np.trace(sec, axis1=1, axis2=2)[:, None, None] * nn
        ) / length[:, None, None]
        return bmat, bth, kc, kr

    def solve(
        self,
        nodes: np.ndarray,
        forces: np.ndarray,
        torques: np.ndarray,
        intact: np.ndarray,
        *,
        anchored: np.ndarray | None = None,
        rotation: np.ndarray | None = None,
        direct: bool = False,
    ) -> BondStress:
        """Stresses in the intact bonds among ``nodes`` (chunk indices of one
        cluster) under ``forces`` and ``torques`` (n_nodes, 3; N and N m,
        world axes, about each chunk's centre of mass).  ``anchored``
        (default the graph's) marks chunks held by the world; with none the
        loads are relieved by the cluster's rigid acceleration.
        ``rotation`` (3, 3): the cluster's rotation from rest to now (the
        loads are turned into the rest frame the graph is stored in).
        ``direct``: solve by scipy's sparse LU instead (the reference the
        benchmark measures the CG against; unbounded time)."""
        g = self.graph
        nodes = np.asarray(nodes, np.int64)
        held = (g.anchored if anchored is None else np.asarray(anchored, bool))[nodes]
        pos = np.full(g.n_nodes, -1, np.int64)
        pos[nodes] = np.arange(len(nodes))
        bonds = np.flatnonzero(intact & (pos[g.a] >= 0) & (pos[g.b] >= 0))
        f = np.asarray(forces, float)[nodes]
        t = np.asarray(torques, float)[nodes]
        if rotation is not None:
            f, t = f @ rotation, t @ rotation  # R^T v for each row
        if not len(bonds):
            z = np.zeros(0)
            return BondStress(bonds, z, z, z, z, 0, 0.0)
        x = g.center[nodes]
        if not held.any():
            # inertia relief: subtract the rigid acceleration the loads give
            m = g.mass[nodes]
            mt = m.sum()
            com = (m[:, None] * x).sum(0) / mt
            r = x - com
            acc = f.sum(0) / mt
            tau = t.sum(0) + np.cross(r, f).sum(0)
            inertia = np.einsum(
                "k,kij->ij", m, (r * r).sum(1)[:, None, None] * np.eye(3) - np.einsum("ki,kj->kij", r, r)
            )
            inertia += 1e-12 * max(np.trace(inertia), 1e-30) * np.eye(3)
            alpha = np.linalg.solve(inertia, tau)
            f = f - m[:, None] * (acc + np.cross(alpha, r))
            # chunks' own rotational inertia is left out: their size is the lattice's
            held = np.zeros(len(nodes), bool)
            held[int(np.argmax(m))] = True
        system = self._system(nodes, held, bonds, pos)
        kmat, dof, free, bmat, bth = system
        nf = kmat.shape[0]
        rhs = np.concatenate([f, t], 1).reshape(-1)[free]
        key = nodes.tobytes() + held.tobytes()
        x0 = self._warm.get(key)
        if x0 is None or len(x0) != nf:
            x0 = np.zeros(nf)
        if direct:
            from scipy.sparse.linalg import spsolve

            sol, iters = spsolve(kmat.tocsc(), rhs), 0
        else:
            sol, iters = _pcg(kmat, rhs, x0, kmat.diagonal(), self.tolerance, self.max_iterations)
        if key not in self._warm and len(self._warm) >= MAX_SYSTEMS:
            self._warm.pop(next(iter(self._warm)))
        self._warm[key] = sol
        scale = float(np.linalg.norm(rhs))
        residual = float(np.linalg.norm(kmat @ sol - rhs) / scale) if scale else 0.0
        q = np.zeros(6 * len(nodes))
        q[free] = sol
        qe = q[dof]  # (k, 12)
        delta = np.einsum("kij,kj->ki", bmat, qe)
        dth = np.einsum("kij,kj->ki", bth, qe)
        return self._stresses(bonds, delta, dth, iters, residual)

    def _stresses(self, bonds, delta, dth, iters, residual) -> BondStress:
        g = self.graph
        length = self._length[bonds]
        n = g.normal[bonds]
        dn = (delta * n).sum(1)
        y, mask, reach = self._corner_table()
        y, mask, reach = y[bonds], mask[bonds], reach[bonds]
        # normal stress at each corner: (delta . n + (dtheta x y) . n) / L
        sigma = (dn[:, None] + np.einsum("kj,kcj->kc", np.cross(n, dth), y)) / length[:, None]
        tension = np.maximum(np.where(mask, sigma, -np.inf).max(1), 0.0)
        compression = np.maximum(np.where(mask, -sigma, -np.inf).max(1), 0.0)
        dt = delta - dn[:, None] * n
        shear = SHEAR_MODULUS * (np.linalg.norm(dt, axis=1) + np.abs((dth * n).sum(1)) * reach) / length
        axial = g.area[bonds] * dn / length
        return BondStress(bonds, tension, compression, shear, axial, iters, residual)


__all__ = ["BondStress", "MAX_ITERATIONS", "StressSolver", "SupportGraph"]
