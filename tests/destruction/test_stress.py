"""The support graph's stress solver against statics: a column carries the
weight above each bond, a cantilever the bending moment of the span beyond
it; free clusters carry only self-balanced loads; the CG is bounded."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.destruction import StressSolver, SupportGraph

G = 9.81


@pytest.fixture(scope="module")
def column():
    """Five 0.2 m slabs stacked along z (0.2 m x 0.2 m), the lowest anchored."""
    shape = sf.translate(sf.box((0.2, 0.2, 1.0)), (0, 0, 0.5))
    pattern = sf.slices(5, 0.2, axis="z").placed(at=(0, 0, 0.5), normal=(0, 0, 1))
    frac = sf.fracture(shape, pattern, None, resolution=24, rtol=3e-3)
    z = np.array([f.center_of_mass[2] for f in frac.fragments])
    return SupportGraph.from_fracture(frac, z == z.min()), z


@pytest.fixture(scope="module")
def beam():
    """A 1 m x 0.1 m x 0.1 m beam along x cut into five, held at x = 0."""
    shape = sf.translate(sf.box((1.0, 0.1, 0.1)), (0.5, 0, 0.5))
    pattern = sf.slices(5, 0.2, axis="z").placed(at=(0.5, 0, 0.5), normal=(1, 0, 0))
    frac = sf.fracture(shape, pattern, None, resolution=40, rtol=3e-3)
    x = np.array([f.center_of_mass[0] for f in frac.fragments])
    return SupportGraph.from_fracture(frac, x == x.min()), x


def _gravity(g: SupportGraph) -> tuple[np.ndarray, np.ndarray]:
    f = np.zeros((g.n_nodes, 3))
    f[:, 2] = -G * g.mass
    return f, np.zeros((g.n_nodes, 3))


def test_bond_faces_are_the_cuts(column):
    g, _ = column
    assert g.n_bonds == 4
    np.testing.assert_allclose(g.area, 0.04, rtol=1e-6)
    np.testing.assert_allclose(np.abs(g.normal[:, 2]), 1.0, atol=1e-6)
    # a 0.2 m square's second moment about an in-plane axis: a^4 / 12
    np.testing.assert_allclose(g.second_moment[:, 0, 0], 0.2**4 / 12, rtol=1e-5)


def test_column_carries_the_weight_above(column):
    g, z = column
    res = StressSolver(g).solve(np.arange(g.n_nodes), *_gravity(g), np.ones(g.n_bonds, bool))
    for k, b in enumerate(res.bonds):
        above = G * g.mass[z > g.bond_center[b, 2]].sum()
        assert res.axial[k] == pytest.approx(-above, rel=1e-6)
        assert res.compression[k] == pytest.approx(above / g.area[b], rel=1e-4)
        assert res.tension[k] == pytest.approx(0.0, abs=1e-4 * above / g.area[b])
    assert res.residual < 1e-5


def test_cantilever_root_takes_the_moment(beam):
    g, x = beam
    res = StressSolver(g).solve(np.arange(g.n_nodes), *_gravity(g), np.ones(g.n_bonds, bool))
    for k, b in enumerate(res.bonds):
        xb = g.bond_center[b, 0]
        out = x > xb
        moment = (G * g.mass[out] * (x[out] - xb)).sum()
        section = 0.1 * 0.1**3 / 12
        assert res.tension[k] == pytest.approx(moment * 0.05 / section, rel=1e-3)
        assert res.compression[k] == pytest.approx(moment * 0.05 / section, rel=1e-3)
        assert res.shear[k] == pytest.approx(G * g.mass[out].sum() / g.area[b], rel=1e-3)


def test_free_cluster(column):
    g, _ = column
    nodes = np.arange(g.n_nodes)
    solver = StressSolver(g)
    free = np.zeros(g.n_nodes, bool)
    # falling under gravity alone: no internal stress
    res = solver.solve(nodes, *_gravity(g), np.ones(g.n_bonds, bool), anchored=free)
    scale = G * g.mass.sum() / 0.04
    assert max(res.tension.max(), res.compression.max(), res.shear.max()) < 1e-8 * scale
    # pulled apart at its ends by +-F: tension F in every bond
    f = np.zeros((g.n_nodes, 3))
    lo, hi = np.argmin(g.center[:, 2]), np.argmax(g.center[:, 2])
    f[lo, 2], f[hi, 2] = -100.0, 100.0
    res = solver.solve(nodes, f, np.zeros_like(f), np.ones(g.n_bonds, bool), anchored=free)
    np.testing.assert_allclose(res.axial, 100.0, rtol=1e-5)


def test_bounded_and_deterministic(beam):
    g, _ = beam
    args = (np.arange(g.n_nodes), *_gravity(g), np.ones(g.n_bonds, bool))
    one = StressSolver(g, max_iterations=1).solve(*args)
    assert one.iterations == 1 and one.residual > 1e-3
    a, b = StressSolver(g).solve(*args), StressSolver(g).solve(*args)
    assert a.tension.tobytes() == b.tension.tobytes()
    # warm-started, the second solve of the same loads needs no iteration
    s = StressSolver(g)
    s.solve(*args)
    assert s.solve(*args).iterations == 0
    with pytest.raises(ValueError, match="max_iterations"):
        StressSolver(g, max_iterations=0)


def test_broken_bond_isolates(column):
    g, _ = column
    intact = np.ones(g.n_bonds, bool)
    intact[1] = False
    groups = g.components(np.arange(g.n_nodes), intact)
    assert len(groups) == 2 and sum(len(x) for x in groups) == g.n_nodes
