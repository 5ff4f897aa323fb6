"""Marching-cubes case tables, generated rather than typed in.

For each of the 256 inside/outside configurations of a cube's corners, the
surface inside the cube is a set of closed polygons (loops) through the
crossing points of its sign-changing edges.  On each face the crossing
segments are chosen by one fixed rule that depends only on that face's
corners (an ambiguous face, with diagonal inside corners, cuts off each
inside corner separately), so two cubes sharing a face always agree and the
meshes they make are closed and manifold.

Conventions (used by the kernels in ``kernels/``):

- corner ``c`` sits at offset ``(c & 1, (c >> 1) & 1, (c >> 2) & 1)``; bit
  ``c`` of a configuration is set when that corner is inside (SDF < 0);
- edge ``k = 4 * a + j`` runs along axis ``a`` from the corner with offset
  ``o[a] = 0, o[(a + 1) % 3] = j & 1, o[(a + 2) % 3] = j >> 1``;
- loops are ordered so that a fan ``(l0, li, li+1)`` of their edge points is
  counter-clockwise seen from outside: its normal points from inside to
  outside; the fan's apex is chosen so that no diagonal joins two points on
  one cube face (the neighbouring cube could draw the same diagonal).

Tables: ``LOOP_COUNT[256]``, ``EDGE_LOOP[256, 12]`` (the loop each crossing
edge lies on, -1 for none), ``TRI_COUNT[256]`` and ``TRIS[256, 3 * MAX_TRIS]``
(edge indices of the fan triangles, -1 padded).  Dual methods use
``DUAL_LOOP_COUNT`` and ``DUAL_EDGE_LOOP``, indexed by ``64 * config + join``,
where ``join`` marks ambiguous faces (``AMBIGUOUS[config]``) whose inside
corners are joined because they connect through a cube beside the face
(``CONNECTED[config, face]``): a vertex's loop then never crosses a face
twice on both sides, and every edge of a dual mesh has two faces.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np


def _corner(c: int) -> np.ndarray:
    return np.array([c & 1, (c >> 1) & 1, (c >> 2) & 1])


def _edges() -> list[tuple[int, int]]:
    """(corner_lo, corner_hi) of each edge."""
    out = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        for j in range(4):
            o = np.zeros(3, int)
            o[b], o[c] = j & 1, j >> 1
            lo = int(o[0] + 2 * o[1] + 4 * o[2])
            out.append((lo, lo | (1 << a)))
    return out


EDGES = _edges()


@functools.cache
def _faces() -> list[tuple[np.ndarray, list[int]]]:
    """(outward normal, corners in cyclic order) of each cube face."""
    faces = []
    for f in range(3):
        for s in (0, 1):
            corners = [c for c in range(8) if _corner(c)[f] == s]
            centre = np.mean([_corner(c) for c in corners], axis=0)
            normal = np.zeros(3)
            normal[f] = 1 if s else -1
            # cyclic order by angle about the face centre
            u = np.eye(3)[(f + 1) % 3]
            v = np.cross(normal, u)
            ang = [np.arctan2((_corner(c) - centre) @ v, (_corner(c) - centre) @ u) for c in corners]
            faces.append((normal, [corners[i] for i in np.argsort(ang)]))
    return faces


_EDGE_OF = {frozenset(e): k for k, e in enumerate(EDGES)}


def _edge_of(c0: int, c1: int) -> int:
    return _EDGE_OF[frozenset((c0, c1))]


def _mid(k: int) -> np.ndarray:
    a, b = EDGES[k]
    return (_corner(a) + _corner(b)) / 2


def _loops(config: int, join: int = 0) -> list[list[int]]:
    """Loops of ``config``; bit ``f`` of ``join`` makes an ambiguous face
    ``f`` (index ``2 * axis + side``) join its inside corners instead."""
    inside = [(config >> c) & 1 == 1 for c in range(8)]
    nxt: dict[int, int] = {}
    for fi, (normal, ring) in enumerate(_faces()):
        segs = []
        crossing = [i for i in range(4) if inside[ring[i]] != inside[ring[(i + 1) % 4]]]
        if len(crossing) == 2:
            e0 = _edge_of(ring[crossing[0]], ring[(crossing[0] + 1) % 4])
            e1 = _edge_of(ring[crossing[1]], ring[(crossing[1] + 1) % 4])
            witness = next(c for c in ring if inside[c])
            segs.append((e0, e1, witness))
        elif len(crossing) == 4:  # ambiguous: cut off each inside (or outside) corner
            cut = not (join >> fi) & 1
            witness = next(c for c in ring if inside[c])
            for i in range(4):
                if inside[ring[i]] == cut:
                    e0 = _edge_of(ring[i - 1], ring[i])
                    e1 = _edge_of(ring[i], ring[(i + 1) % 4])
                    segs.append((e0, e1, ring[i] if cut else witness))
        for e0, e1, w in segs:
            p, q = _mid(e0), _mid(e1)
            if np.cross(q - p, _corner(w) - p) @ normal < 0:  # inside corner on the left, seen from outside
                e0, e1 = e1, e0
            if e0 in nxt:
                raise AssertionError(f"inconsistent orientation in case {config}")
            nxt[e0] = e1
    loops, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop, k = [], start
        while k not in seen:
            seen.add(k)
            loop.append(k)
            k = nxt[k]
        if k != start:
            raise AssertionError(f"open loop in case {config}")
        loops.append(loop)
    return loops


def _faces_of_edge(k: int) -> set[tuple[int, int]]:
    """The two cube faces (axis, side) that hold edge ``k``."""
    a, j = divmod(k, 4)
    return {((a + 1) % 3, j & 1), ((a + 2) % 3, j >> 1)}


def _fan_apex(loop: list[int]) -> list[int]:
    """The loop rotated so that no fan diagonal joins two points on one cube
    face: such a diagonal could also be drawn by the neighbouring cube and
    make an edge of four triangles."""
    n = len(loop)
    for apex in range(n):
        rot = loop[apex:] + loop[:apex]
        if all(not (_faces_of_edge(rot[0]) & _faces_of_edge(rot[j])) for j in range(2, n - 1)):
            return rot
    raise AssertionError(f"no safe fan for loop {loop}")


def _build():
    loops = [[_fan_apex(loop) for loop in _loops(c)] for c in range(256)]
    # orientation: one inside corner (case 1) must face away from it
    fan = loops[1][0]
    p0, p1, p2 = (_mid(k) for k in fan[:3])
    flip = np.cross(p1 - p0, p2 - p0) @ ((p0 + p1 + p2) / 3 - _corner(0)) < 0
    if flip:
        loops = [[[loop[0]] + loop[:0:-1] for loop in case] for case in loops]  # keep the apex
    loop_count = np.array([len(case) for case in loops], np.int32)
    edge_loop = np.full((256, 12), -1, np.int32)
    tris: list[list[int]] = []
    for c, case in enumerate(loops):
        t = []
        for i, loop in enumerate(case):
            edge_loop[c, loop] = i
            for j in range(1, len(loop) - 1):
                t += [loop[0], loop[j], loop[j + 1]]
        tris.append(t)
    max_tris = max(len(t) for t in tris) // 3
    tri_table = np.full((256, 3 * max_tris), -1, np.int32)
    for c, t in enumerate(tris):
        tri_table[c, : len(t)] = t
    tri_count = np.array([len(t) // 3 for t in tris], np.int32)
    return loop_count, edge_loop, tri_count, tri_table, max_tris


def _ambiguous_faces(config: int) -> list[int]:
    inside = [(config >> c) & 1 for c in range(8)]
    out = []
    for fi, (_, ring) in enumerate(_faces()):
        if all(inside[ring[i]] != inside[ring[(i + 1) % 4]] for i in range(4)):
            out.append(fi)
    return out


def _connected_through_cube(config: int, fi: int) -> bool:
    """Whether the two inside corners of ambiguous face ``fi`` are joined
    through the cube's other inside corners (along cube edges)."""
    ring = _faces()[fi][1]
    start, goal = (c for c in ring if (config >> c) & 1)
    seen, todo = {start}, [start]
    while todo:
        c = todo.pop()
        for a, b in EDGES:
            for u, v in ((a, b), (b, a)):
                if u == c and (config >> v) & 1 and v not in seen:
                    seen.add(v)
                    todo.append(v)
    return goal in seen


def _build_dual():
    """Tables for dual methods, indexed by ``64 * config + join`` (``join``:
    the ambiguous faces whose inside corners are joined).  A face joins them
    when they are connected through either cube beside it; otherwise a loop
    could cross the face twice in both cubes and its vertices would share an
    edge of four quads."""
    loop_count = np.zeros(256 * 64, np.int32)
    edge_loop = np.full((256 * 64, 12), -1, np.int32)
    connected = np.zeros((256, 6), np.int32)
    for c in range(256):
        amb = _ambiguous_faces(c)
        for fi in amb:
            connected[c, fi] = _connected_through_cube(c, fi)
        for join in range(64):
            if join & ~sum(1 << f for f in amb):
                continue  # bits of unambiguous faces stay 0
            loops = _loops(c, join)
            loop_count[64 * c + join] = len(loops)
            for i, loop in enumerate(loops):
                edge_loop[64 * c + join, loop] = i
    return loop_count, edge_loop, connected


SHIPPED = Path(__file__).with_name("tables.npz")
"""The tables as :func:`build_tables` makes them, shipped with the package:
building them takes some 0.5 s of pure Python, loading them 1 ms (every new
process imports this module).  :func:`write_tables` writes the file
again; the tests check it equals a fresh build."""
NAMES = (
    "LOOP_COUNT",
    "EDGE_LOOP",
    "TRI_COUNT",
    "TRIS",
    "DUAL_LOOP_COUNT",
    "DUAL_EDGE_LOOP",
    "CONNECTED",
    "AMBIGUOUS",
)


def build_tables() -> dict[str, np.ndarray]:
    """Every table (``NAMES``), generated from the rules above."""
    loop_count, edge_loop, tri_count, tris, _ = _build()
    dual_loop_count, dual_edge_loop, connected = _build_dual()
    ambiguous = np.array([sum(1 << f for f in _ambiguous_faces(c)) for c in range(256)], np.int32)
    return dict(
        zip(
            NAMES,
            (loop_count, edge_loop, tri_count, tris, dual_loop_count, dual_edge_loop, connected, ambiguous),
            strict=True,
        )
    )


def _load() -> dict[str, np.ndarray]:
    """The shipped tables, or a fresh build where the file is missing or unreadable."""
    try:
        with np.load(SHIPPED) as z:
            return {k: z[k] for k in NAMES}
    except (OSError, KeyError, ValueError):
        return build_tables()


_T = _load()
LOOP_COUNT, EDGE_LOOP, TRI_COUNT, TRIS = (_T[k] for k in NAMES[:4])
DUAL_LOOP_COUNT, DUAL_EDGE_LOOP, CONNECTED, AMBIGUOUS = (_T[k] for k in NAMES[4:])
MAX_TRIS = TRIS.shape[1] // 3
EDGE_CORNERS = np.array(EDGES, np.int32)


def write_tables() -> Path:
    """Write :data:`SHIPPED` again from :func:`build_tables` (after a change
    to the rules); returns its path."""
    np.savez_compressed(SHIPPED, **build_tables())
    return SHIPPED
