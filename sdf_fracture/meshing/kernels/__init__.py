"""Taichi kernels of the sparse mesher (see ``surface.py`` for the method).

Storage follows the surface.  The lattice is cut into sub-blocks of 4^3
lattice points; a two-level table (top blocks of 8^3 sub-blocks, then the
sub-blocks of each kept top block) maps a sub-block to its slot, so memory
grows with the number of kept sub-blocks, never with the volume.  A lattice
point ``q`` lives in sub-block ``q // 4`` at local index ``q % 4``; a cell
is named by its lower corner, so cells and points share slots.

Each lattice point carries a label: -1 outside the object, otherwise 0 (one
object) or the id of the pattern cell it lies in (fragments).  An edge
whose ends have different labels is a crossing edge; every kernel below
counts, then writes after a prefix sum, so outputs are exact in size and
identical from run to run whatever the thread schedule.

The kernels come in stages, a module each, so that a factory fits in a
reader's head: ``storage.py`` (the tables, slot lookups and constants),
``topology.py`` (labels, crossing edges, cases; never the field),
``vertices.py`` (quadric vertices and faces), ``field.py`` (sampling the
object and the pattern) and ``crossings.py`` (crossing points and normals,
projection, completion).  The first three compile once per dtype, the last
two once per shape and pattern structure; :func:`build` puts them together.
"""

from typing import Any

from ...backends.taichi_backend import KERNELS, compiled
from .crossings import crossing_kernels
from .field import field_kernels
from .storage import (
    COMPLETE_MARGIN,
    COMPLETE_STEPS,
    COMPLETE_TOL,
    CURVED_TOL,
    I3,
    KINK_TOL,
    NORMAL_EPS,
    OCTANT_RADIUS,
    QEF_MARGIN,
    QEF_SLIDE_STEPS,
    QEF_TRUNCATE,
    QEF_TRUNCATE_STEPS,
    ROOT_TOL,
    SMOOTH_STEP,
    SMOOTH_TOL,
    SUB,
    TOP,
    WALL_NORMAL_TRIES,
    corner,
    edge_id,
    local,
    nslot,
    octant,
    ring_cell,
    slot,
    table_arrays,
)
from .topology import topology_kernels
from .vertices import vertex_kernels


def build(shape, pattern, dtype: str) -> dict[str, Any]:
    """Kernels for one shape structure (and pattern structure, for
    fragments) and dtype, cached: the field-evaluating ones are compiled per
    structure, the rest once per dtype."""
    entry = compiled(shape, dtype)
    pentry = compiled(pattern, dtype) if pattern is not None else None
    key = ("meshing", entry.key, dtype, pentry.key if pentry else None)
    hit = KERNELS.get(key)
    if hit is not None:
        return hit
    f = entry.func
    has_pattern = pentry is not None
    g = pentry.func if has_pattern else f
    topo, vert = topology_kernels(dtype), vertex_kernels(dtype)
    field = field_kernels(f, g, has_pattern, dtype)
    out = {k: v for k, v in {**topo, **vert}.items() if k != "funcs"}
    out["funcs"] = {**topo["funcs"], **vert["funcs"]}
    out.update(sample=field["sample"])
    out.update(crossing_kernels(f, g, has_pattern, dtype, field["funcs"]))
    return KERNELS.put(key, out)


__all__ = [
    "COMPLETE_MARGIN",
    "COMPLETE_STEPS",
    "COMPLETE_TOL",
    "CURVED_TOL",
    "I3",
    "KINK_TOL",
    "NORMAL_EPS",
    "OCTANT_RADIUS",
    "QEF_MARGIN",
    "QEF_SLIDE_STEPS",
    "QEF_TRUNCATE",
    "QEF_TRUNCATE_STEPS",
    "ROOT_TOL",
    "SMOOTH_STEP",
    "SMOOTH_TOL",
    "SUB",
    "TOP",
    "WALL_NORMAL_TRIES",
    "build",
    "corner",
    "crossing_kernels",
    "edge_id",
    "field_kernels",
    "local",
    "nslot",
    "octant",
    "ring_cell",
    "slot",
    "table_arrays",
    "topology_kernels",
    "vertex_kernels",
]
