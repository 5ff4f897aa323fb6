"""The mesh that travels between the lattice mesher, its refinements and the
fragment meshes: its arrays agree in length, or it refuses them by name."""

import numpy as np
import pytest

from sdf_fracture.meshing.lattice_mesh import LatticeMesh


def _mesh(nv=4, nf=2):
    return LatticeMesh(
        np.zeros((nv, 3)),
        np.zeros(nv, np.int32),
        np.zeros((nf, 3), np.int64),
        np.zeros(nf, np.int32),
        np.full(nf, -1, np.int32),
        np.arange(nf),
        np.zeros((nv, 3), np.int64),
    )  # noqa: E501


def test_lengths_are_checked_and_copies_are_checked_again():
    m = _mesh()
    with pytest.raises(ValueError, match="flab has 3 rows, expected 2"):
        m.with_(flab=np.zeros(3, np.int32))
    with pytest.raises(ValueError, match="vcell has 2 rows, expected 4"):
        LatticeMesh(m.verts, m.vlab, m.faces, m.flab, m.other, m.fedge, np.zeros((2, 3)))
    grown = m.with_(verts=np.zeros((5, 3)), vlab=np.zeros(5, np.int32), vcell=np.full(5, -1))
    assert len(grown.verts) == 5 and m.verts.shape == (4, 3)  # frozen: the original is untouched
