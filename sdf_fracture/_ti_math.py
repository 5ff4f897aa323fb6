"""Vector arithmetic for Taichi scope, written out component by component.

Taichi 1.7 implements ``Vector.dot``, ``norm``, ``norm_sqr``,
``outer_product`` and ``sum`` as Python functions that its frontend turns
into IR again at every call site, a reduction built from ``ti.static`` loops
several nested calls deep.  The meshing kernels inline the object's and the
pattern's SDF at 27 call sites, so those reductions were paid hundreds of
times in a process's first fracture.  These helpers do the same arithmetic
in the same order (``(x0 y0 + x1 y1) + x2 y2``, then ``sqrt``), so they give
the same numbers bit for bit (README's example: the same meshes, volumes and
hulls); with the pasted SDF bodies (``backends/taichi_backend.py``) the
meshing kernels' IR step with a warm cache fell from about 1.07 s to 0.82 s
(``python benchmarks/bench_speed.py --sections frontend``).  Use them in ``@ti.func`` and
``@ti.kernel`` code instead of those methods.
"""

from __future__ import annotations

from ._taichi import ti


@ti.func
def dot3(a, b):
    """``a.dot(b)`` of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@ti.func
def norm_sqr3(v):
    """``v.norm_sqr()`` of a 3-vector."""
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


@ti.func
def norm3(v):
    """``v.norm()`` of a 3-vector."""
    return ti.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@ti.func
def outer3(a, b):
    """``a.outer_product(b)`` of two 3-vectors (the 3x3 matrix ``a_i b_j``)."""
    return ti.Matrix(
        [
            [a[0] * b[0], a[0] * b[1], a[0] * b[2]],
            [a[1] * b[0], a[1] * b[1], a[1] * b[2]],
            [a[2] * b[0], a[2] * b[1], a[2] * b[2]],
        ]
    )


__all__ = ["dot3", "norm3", "norm_sqr3", "outer3"]
