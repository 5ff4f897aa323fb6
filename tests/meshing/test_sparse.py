"""The sparse lattice's crossing edges: dual contouring's crossings taken
from lattice differences (one evaluation) are as good as refined ones."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.meshing.surface import lattice


@pytest.fixture(scope="module")
def csg_edges():
    shape = sf.csg_scene()
    lat, centre = lattice(shape, None, 128, sf.scenes.CSG_SCENE_DOMAIN, "f32")
    lat.sample(lat.cull())
    lat.edges(normals=True)
    a = lat.arrays
    e = len(a["eq"])
    x = a["xp"][:e].astype(np.float64) + centre
    return shape, lat.h, x, a["nrm"][:e].astype(np.float64), a["edge_evals"][:e].copy()


def _normal_error_deg(shape, x, n, h):
    """Angle (degrees) between ``n`` and the float64 gradient at ``x``, or
    the nearest of the gradients just beside it (a crossing on a crease has
    one per side, and either is right)."""
    best = np.full(len(x), 180.0)
    for off in [np.zeros(3)] + [s * 0.02 * h * u for u in np.eye(3) for s in (-1, 1)]:
        p = x + off
        g = np.stack([shape(p + 1e-6 * u) - shape(p - 1e-6 * u) for u in np.eye(3)], 1)
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        best = np.minimum(best, np.degrees(np.arccos(np.clip(np.abs((g * n).sum(1)), 0, 1))))
    return best


def test_lattice_crossings_are_as_good_as_refined_ones(csg_edges):
    shape, h, x, n, evals = csg_edges
    cheap = evals == 1  # Hermite fit on lattice differences, one Newton evaluation
    # measured: 80% of the crossings at 128 (the rest lie near creases)
    assert cheap.mean() > 0.6
    f = np.abs(shape(x)) / h
    # measured 8.0e-5 h (lattice) and 3.7e-5 h (refined to 1e-4 h)
    assert f[cheap].max() <= 2e-4 and f[~cheap].max() <= 2e-4
    # lattice normals: measured within 0.71 degrees everywhere
    assert _normal_error_deg(shape, x[cheap], n[cheap], h).max() <= 1.5


def test_a_crease_along_a_lattice_line_takes_the_refined_path():
    # a wedge whose crease is the lattice line x = y = 0, its two faces
    # mirror images across x = y: at a point on the crease, the one-sided
    # differences toward -x and toward -y see different faces, and a
    # gradient mixed from them (8 degrees off both) must not be used
    shape = sf.box(1.0) & sf.plane((0.6, 0.8, 0.0)) & sf.plane((0.8, 0.6, 0.0))
    lat, centre = lattice(shape, None, 32, ((-0.75,) * 3, (0.75,) * 3), "f32")
    assert np.allclose(centre, 0) and lat.n[0] % 2 == 0  # lattice points at multiples of h
    lat.sample(lat.cull())
    lat.edges(normals=True)
    a = lat.arrays
    e = len(a["eq"])
    x = a["xp"][:e].astype(np.float64)
    cheap = a["edge_evals"][:e] == 1
    err = _normal_error_deg(shape, x, a["nrm"][:e].astype(np.float64), lat.h)
    assert cheap.mean() > 0.5
    assert err[cheap].max() <= 0.1  # planar faces (a mixed gradient would be 8 degrees off)
    # crossing edges with an end on the crease line
    q = a["eq"][:e] - lat.n // 2
    d = np.eye(3, dtype=int)[a["eax"][:e]]
    on = ((q[:, 0] == 0) & (q[:, 1] == 0)) | (((q + d)[:, 0] == 0) & ((q + d)[:, 1] == 0))
    on &= np.abs(x[:, 2]) < 0.4  # away from the box's faces
    assert on.sum() >= 10 and not cheap[on].any()


def _csg_fragments(resolution):
    pattern = sf.voronoi(sf.uniform_seeds(32, (-0.7,) * 3, (0.7,) * 3, seed=1))
    return lattice(sf.csg_scene(), pattern, resolution, None, "f32")[0]


def test_block_bytes_bound_what_meshing_allocates():
    import tracemalloc

    from sdf_fracture.meshing import sparse

    pattern = sf.voronoi(sf.uniform_seeds(32, (-0.7,) * 3, (0.7,) * 3, seed=1))
    kept = []
    real = sparse.Lattice.cull
    try:
        sparse.Lattice.cull = lambda self, *a: kept.append(real(self, *a)) or kept[-1]
        sf.mesh_fragments(sf.csg_scene(), pattern, 128)  # compiles, fills the scratch pool
        sparse._SCRATCH.__init__()  # drop the pool so the peak counts it
        tracemalloc.start()
        sf.mesh_fragments(sf.csg_scene(), pattern, 128)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    finally:
        sparse.Lattice.cull = real
    m = len(kept[-1])
    assert 0.6 * sparse.BLOCK_BYTES["fragments"] * m < peak < sparse.BLOCK_BYTES["fragments"] * m


def test_a_lattice_over_this_machines_memory_is_refused_before_it_is_sampled():
    from sdf_fracture import _memory
    from sdf_fracture.meshing import sparse

    # the resolution whose fragment meshing would just fill the budget here
    # (the need grows with its square; 42,819 sub-blocks at 256)
    budget = _memory.HEADROOM * _memory.available_bytes()
    limit = 256 * (budget / (42_819 * sparse.BLOCK_BYTES["fragments"])) ** 0.5
    under = _csg_fragments(int(0.7 * limit) // 4 * 4)
    kept = under.cull()  # every culling level passes
    assert under.memory_need(len(kept)) < budget  # so sampling would go ahead
    over = _csg_fragments(int(1.6 * limit) // 4 * 4)
    with pytest.raises(sf.MemoryBudgetError, match=r"would need about .* GiB.*lower the resolution to about \d+"):
        over.cull()  # refused at a culling level: nothing of its size is allocated
