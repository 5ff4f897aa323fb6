"""Fragment meshes: closed, shared seams, islands and volumes against exact
polyhedral references (manifold3d), materials, UVs, bad input."""

import sys
from pathlib import Path

import numpy as np
import pytest

import sdf_fracture as sf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import csg_scene_manifold, fragment_volumes, m3, voronoi_cell_manifold  # noqa: E402

needs_manifold = pytest.mark.skipif(m3 is None, reason="manifold3d is not installed (pip install manifold3d)")


@pytest.fixture(scope="module")
def csg():
    shape = sf.csg_scene()
    lo, hi = shape.bounds
    seeds = sf.uniform_seeds(32, lo, hi, seed=1)
    return shape, seeds, sf.mesh_fragments(shape, sf.voronoi(seeds), 128)


def _closed(m):
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert np.min(m.area_faces) > 0


def test_every_fragment_is_closed_and_outward(csg):
    _, _, frs = csg
    assert len(frs) >= 30
    for fr in frs:
        _closed(fr.mesh)
        for island in fr.islands():
            _closed(island)


def _triangles(tris):
    """Triangles as byte strings, invariant to the starting corner."""
    return {min(np.roll(t, k, axis=0).tobytes() for k in range(3)) for t in tris}


def test_neighbours_share_their_interface_exactly(csg):
    _, _, frs = csg
    by = {fr.cell: fr for fr in frs}
    pairs = 0
    for fr in frs:
        for j in np.unique(fr.neighbor[fr.neighbor >= 0]).tolist():
            if j < fr.cell:
                continue
            other = by[j]
            mine = fr.mesh.vertices[fr.mesh.faces[fr.neighbor == j]]
            theirs = other.mesh.vertices[other.mesh.faces[other.neighbor == fr.cell]]
            # the same triangles, bit for bit, wound the other way round
            assert len(mine) == len(theirs) > 0
            assert _triangles(mine) == _triangles(theirs[:, ::-1])
            pairs += 1
    assert pairs > 50


@needs_manifold
def test_islands_and_volumes_match_exact_polyhedra(csg):
    _, seeds, frs = csg
    ref = fragment_volumes(csg_scene_manifold, seeds)
    solid = csg_scene_manifold(256)
    by = {fr.cell: fr for fr in frs}
    total = ref.sum()
    for i in range(len(seeds)):
        exact_islands = len((solid ^ voronoi_cell_manifold(seeds, i)).decompose()) if ref[i] > 0 else 0
        fr = by.get(i)
        if ref[i] < 1e-4 * total:
            continue  # below a few cells at this resolution
        assert fr is not None and fr.n_islands == exact_islands, i
        err = abs(fr.mesh.volume / ref[i] - 1)
        # measured at 128: <= 9e-3 for all, < 1e-3 for the fragments above 1% of the total
        assert err <= (2e-3 if ref[i] >= 1e-2 * total else 2e-2), (i, err)
    assert abs(sum(fr.mesh.volume for fr in frs) / sf.scenes.CSG_SCENE_VOLUME - 1) <= 1e-4  # measured 4.7e-5


def test_materials_follow_the_surface_and_the_walls(csg):
    shape, seeds, frs = csg
    pattern = sf.voronoi(seeds)
    h = frs[0].metadata["cell_size"]
    for fr in frs[:8]:
        c = fr.mesh.triangles_center
        ext = fr.material == 0
        assert np.median(np.abs(shape(c[ext]))) <= 0.05 * h
        ids, wall = pattern.evaluate(c[~ext])
        assert np.median(wall) <= 0.05 * h
        assert np.all(fr.neighbor[ext] == -1) and np.all(fr.neighbor[~ext] >= 0)
        # a step inward lands in the fragment's cell, a step outward in the neighbour's
        n = fr.mesh.face_normals[~ext]
        inner, _ = pattern.evaluate(c[~ext] - 0.2 * h * n)
        outer, _ = pattern.evaluate(c[~ext] + 0.2 * h * n)
        assert np.mean(inner == fr.cell) >= 0.9 and np.mean(outer == fr.neighbor[~ext]) >= 0.9  # 0.94-0.96 measured


def test_cut_faces_get_one_planar_uv_frame_per_crack(csg):
    _, _, frs = csg
    by = {fr.cell: fr for fr in frs}
    fr = frs[0]
    j = int(np.unique(fr.neighbor[fr.neighbor >= 0])[0])
    other = by[j]
    # the same point gets the same UV on both sides of the crack
    mine = dict(
        zip(
            map(bytes, fr.mesh.vertices[fr.mesh.faces[fr.neighbor == j]].reshape(-1, 3)),
            fr.uv[fr.neighbor == j].reshape(-1, 2).tolist(),
            strict=True,
        )
    )
    theirs = dict(
        zip(
            map(bytes, other.mesh.vertices[other.mesh.faces[other.neighbor == fr.cell]].reshape(-1, 3)),
            other.uv[other.neighbor == fr.cell].reshape(-1, 2).tolist(),
            strict=True,
        )
    )
    common = set(mine) & set(theirs)
    assert len(common) > 3
    assert all(np.allclose(mine[k], theirs[k]) for k in common)
    # planar: UV distances equal 3-D distances on a flat cut face
    tri = fr.mesh.vertices[fr.mesh.faces[fr.neighbor == j]]
    uv = fr.uv[fr.neighbor == j]
    length = np.linalg.norm(tri[:, 0] - tri[:, 1], axis=1)
    ratio = np.linalg.norm(uv[:, 0] - uv[:, 1], axis=1) / length
    # a projection never stretches, up to the rounding of float32 UVs (a few
    # ulps of the largest coordinate, relative to the edge's length)
    slack = 4 * np.finfo(np.float32).eps * np.abs(uv).max() / length
    assert np.median(np.abs(ratio - 1)) <= 1e-4 and np.all(ratio <= 1 + 1e-4 + slack)
    part = fr.part("interior")
    assert len(part.faces) == int((fr.material == 1).sum()) and part.visual.uv.shape == (len(part.vertices), 2)


@needs_manifold
def test_box_fragments_are_exact_polytopes():
    size = np.array([1.0, 0.7, 0.5])
    seeds = sf.uniform_seeds(8, -size / 2, size / 2, seed=3)
    frs = sf.mesh_fragments(sf.box(size), sf.voronoi(seeds), 64, bounds=(-size / 2 - 0.05, size / 2 + 0.05))
    box = m3.Manifold.cube(tuple(size), True)
    assert len(frs) == 8
    for fr in frs:
        _closed(fr.mesh)
        exact = (voronoi_cell_manifold(seeds, fr.cell, 2.0) ^ box).volume()
        assert abs(fr.mesh.volume / exact - 1) <= 1e-5  # measured <= 6.7e-6
        # flat cut faces stay flat: vertices on the exact planes
        d = np.abs((sf.box(size) & sf.voronoi(seeds).cell(fr.cell))(fr.mesh.vertices))
        assert np.median(d) <= 1e-3 * fr.metadata["cell_size"]


def box_hausdorff(seed: int, n: int = 64, count: int = 8, refine: bool = True, volumes: list | None = None) -> float:
    """Worst Hausdorff distance (in cells) of the dual-contoured Voronoi
    fragments of a box to the exact polytopes, both ways (mesh vertices to
    the exact surface, 3000 exact surface samples to the mesh); relative
    volume errors go to ``volumes`` if given."""
    import trimesh

    size = np.array([1.0, 0.7, 0.5])
    seeds = sf.uniform_seeds(count, -size / 2, size / 2, seed=seed)
    frs = sf.mesh_fragments(
        sf.box(size), sf.voronoi(seeds), n, bounds=(-size / 2 - 0.05, size / 2 + 0.05), refine=refine
    )
    box = m3.Manifold.cube(tuple(size), True)
    h = frs[0].metadata["cell_size"]
    worst = 0.0
    for fr in frs:
        _closed(fr.mesh)
        em = (voronoi_cell_manifold(seeds, fr.cell, 2.0) ^ box).to_mesh()
        exact = trimesh.Trimesh(em.vert_properties[:, :3], em.tri_verts)
        d1 = np.abs(trimesh.proximity.signed_distance(exact, fr.mesh.vertices)).max()
        d2 = np.abs(trimesh.proximity.signed_distance(fr.mesh, exact.sample(3000, seed=0))).max()
        worst = max(worst, d1 / h, d2 / h)
        if volumes is not None:
            volumes.append(fr.mesh.volume / exact.volume - 1)
    return worst


@needs_manifold
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_box_fragments_are_within_a_twentieth_of_a_cell(seed):
    # measured 0.003-0.036 h for these configurations of 8 seeds at 64 (see
    # BENCHMARKS.md for the sweep with 16 and 32 seeds)
    pytest.importorskip("rtree")
    assert box_hausdorff(seed) <= 0.05


def test_other_patterns_mesh_closed():
    shape = sf.rounded_box((1.0, 0.6, 0.4), 0.05)
    for pattern in (sf.slices(5, 0.2, axis="x", tilt=0.2), sf.radial(3, 6, radius=0.8)):
        frs = sf.mesh_fragments(shape, pattern, 48)
        assert len(frs) >= 4
        for fr in frs:
            _closed(fr.mesh)
        assert abs(sum(fr.mesh.volume for fr in frs) / sf.mesh(shape, 48, "dc").volume - 1) <= 2e-3


def test_bad_input_and_empty():
    with pytest.raises(ValueError, match="pattern"):
        sf.mesh_fragments(sf.sphere(1), sf.sphere(1))
    with pytest.raises(ValueError, match="method"):
        sf.mesh_fragments(sf.sphere(1), sf.slices(3, 0.3), method="mc")
    with pytest.raises(ValueError, match="uv_scale"):
        sf.mesh_fragments(sf.sphere(1), sf.slices(3, 0.3), uv_scale=0)
    with pytest.warns(UserWarning, match="no surface"):
        assert sf.mesh_fragments(sf.sphere(0.1), sf.slices(3, 0.3), 16, bounds=((2, 2, 2), (3, 3, 3))) == []


def test_same_input_same_fragments():
    shape = sf.sphere(0.5)
    pattern = sf.voronoi(sf.uniform_seeds(6, (-0.5,) * 3, (0.5,) * 3, seed=2))
    a = sf.mesh_fragments(shape, pattern, 32)
    b = sf.mesh_fragments(shape, pattern, 32)
    assert [f.cell for f in a] == [f.cell for f in b]
    for fa, fb in zip(a, b, strict=True):
        assert np.array_equal(fa.mesh.vertices, fb.mesh.vertices) and np.array_equal(fa.mesh.faces, fb.mesh.faces)


@pytest.mark.parametrize("kind", ["voronoi", "radial"])
def test_a_group_of_cells_meshes_as_on_the_whole_lattice(kind):
    # the lattice near a group alone gives its cells the very same meshes, so
    # groups meshed apart share their seams (convex cells narrow the lattice
    # to the group; other patterns keep every block near a wall)
    if kind == "voronoi":
        shape = sf.csg_scene()
        pattern = sf.voronoi(sf.uniform_seeds(48, *shape.bounds, seed=4))
    else:
        shape = sf.box((1.2, 1.2, 0.05))
        pattern = sf.radial(3, 8, radius=0.8)
    full = {fm.cell: fm for fm in sf.mesh_fragments(shape, pattern, 40, refine=False)}
    mid = np.array([fm.mesh.centroid for fm in full.values()])
    cells = np.array(list(full))
    left = cells[mid[:, 0] < np.median(mid[:, 0])]
    got = {fm.cell: fm for fm in sf.mesh_fragments(shape, pattern, 40, refine=False, cells=left)}
    assert sorted(got) == sorted(left.tolist())
    for c in left:
        a, b = full[c], got[c]
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(a.mesh.faces, b.mesh.faces)
        for name in ("material", "neighbor", "island", "uv"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (c, name)
    with pytest.raises(ValueError, match="cell indices"):
        sf.mesh_fragments(shape, pattern, 16, cells=[-1])
