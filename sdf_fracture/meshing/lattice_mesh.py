"""The fragment mesh between the lattice mesher and the fragment meshes.

The dual-contouring lattice (``surface.py``) leaves one triangle soup for
every fragment at once, in which each face knows the fragment it belongs to
and the one across it; ``refine.py`` (crowded cells) and ``junctions.py``
(cells holding two junctions) rework it, and ``fragments.py`` splits it into
one mesh a fragment.  This is what travels between them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class LatticeMesh:
    """Every fragment's faces in one mesh.

    ``verts`` (V, 3) positions (m; the lattice's local frame or world, as the
    stage says); ``vlab`` (V,) the fragment of each vertex; ``faces`` (F, 3)
    vertex indices, wound outward from their fragment; ``flab`` / ``other``
    (F,) the fragment a face belongs to and the one across it (-1: the
    outside); ``fedge`` (F,) the lattice crossing edge behind each face (-1
    for faces a stage made); ``vcell`` the lattice cell of each vertex
    ((V, 3) integer cells, or (V,) ids once flattened; a stage's new vertices
    get a cell of their own: -1 entries, or negative ids).
    """

    verts: np.ndarray
    vlab: np.ndarray
    faces: np.ndarray
    flab: np.ndarray
    other: np.ndarray
    fedge: np.ndarray
    vcell: np.ndarray

    def __post_init__(self) -> None:
        nv, nf = len(self.verts), len(self.faces)
        for name, n in (("vlab", nv), ("vcell", nv), ("flab", nf), ("other", nf), ("fedge", nf)):
            if len(getattr(self, name)) != n:
                raise ValueError(f"LatticeMesh: {name} has {len(getattr(self, name))} rows, expected {n}")

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(verts, vlab, faces, flab, other, fedge, vcell), for a stage that
        works on the arrays themselves."""
        return self.verts, self.vlab, self.faces, self.flab, self.other, self.fedge, self.vcell

    def with_(self, **changes: np.ndarray) -> LatticeMesh:
        """A copy with some arrays replaced (checked again)."""
        return replace(self, **changes)
