"""The fracture pipeline: culling, fragments against exact polyhedra,
islands, bonds, partial fracture, refracture, bad input."""

import sys
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import sdf_fracture as sf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from references import csg_scene_manifold, fragment_volumes, m3, voronoi_cell_manifold  # noqa: E402


@pytest.fixture(scope="module")
def csg():
    shape = sf.csg_scene()
    lo, hi = shape.bounds
    seeds = sf.uniform_seeds(32, lo, hi, seed=1)
    return shape, seeds, sf.fracture(shape, sf.voronoi(seeds), resolution=128, rtol=3e-4)


@pytest.mark.skipif(m3 is None, reason="manifold3d is not installed (pip install manifold3d)")
def test_fragments_match_exact_polyhedra(csg):
    shape, seeds, frac = csg
    ref = fragment_volumes(csg_scene_manifold, seeds)
    solid = csg_scene_manifold(256)
    total = ref.sum()
    by_cell: dict[int, list] = {}
    for fr in frac.fragments:
        by_cell.setdefault(fr.cell, []).append(fr)
    for i in range(len(seeds)):
        frs = by_cell.get(i, [])
        vol = sum(f.volume for f in frs)
        if ref[i] == 0:
            assert not frs
            continue
        # volumes come from sphere tracing at rtol 3e-4 (tested to 1e-4 in
        # tests/sampling); 4 sigma, islands of a cell sharing its volume
        if ref[i] >= 1e-3 * total:
            assert abs(vol / ref[i] - 1) <= 4 * 3e-4, i
        if ref[i] >= 1e-4 * total:
            assert len(frs) == len((solid ^ voronoi_cell_manifold(seeds, i)).decompose()), i
    # the total within its error bars (4 sigma) and rtol
    total_se = float(np.sqrt((frac.cells.volume_stderr**2).sum()))
    miss = abs(sum(f.volume for f in frac.fragments) - sf.scenes.CSG_SCENE_VOLUME)
    assert miss <= 4 * total_se + 1e-9 and miss <= 3e-4 * sf.scenes.CSG_SCENE_VOLUME


def test_fragments_do_not_overlap(csg):
    shape, seeds, frac = csg
    rng = np.random.default_rng(0)
    lo, hi = shape.bounds
    pts = rng.uniform(lo, hi, size=(20000, 3))
    inside = shape(pts) < 0
    # every inside point belongs to exactly one fragment's SDF
    count = np.zeros(len(pts), int)
    for fr in {f.cell: f for f in frac.fragments}.values():
        count += fr.sdf(pts) < 0
    assert np.all(count[inside] == 1) and np.all(count[~inside] == 0)


def test_bonds_join_neighbours_with_their_contact_area(csg):
    _, _, frac = csg
    bonds = frac.bonds
    assert len(bonds) > 40
    assert all(b.a < b.b and b.area > 0 for b in bonds)
    # a bond's area matches the interior faces on both sides
    b = max(bonds, key=lambda b: b.area)
    fa, fb = frac.fragments[b.a], frac.fragments[b.b]
    area_a = fa.mesh.area_faces[fa.neighbor == fb.cell].sum()
    area_b = fb.mesh.area_faces[fb.neighbor == fa.cell].sum()
    assert area_a == pytest.approx(area_b, rel=1e-9) and b.area <= area_a * (1 + 1e-9)


def test_bonds_pair_every_seam_triangle_with_its_twin_as_a_face_by_face_search_does(csg):
    # the reference: each seam triangle (corners in any order) looked up in
    # the neighbour cell's fragments one by one, trimesh's normals and areas
    from sdf_fracture.fracture.pipeline import _bond_geometry

    _, _, frac = csg
    frs = frac.fragments
    kept = {int(c): i for i, c in enumerate(frac.cell_ids)}
    owner = {}
    for fr in frs:
        for fi in np.flatnonzero(fr.neighbor >= 0):
            owner[(kept[fr.cell], frozenset(map(tuple, fr.mesh.vertices[fr.mesh.faces[fi]])))] = fr.index
    faces = {}
    for fr in frs:
        for fi in np.flatnonzero(fr.neighbor >= 0):
            key = frozenset(map(tuple, fr.mesh.vertices[fr.mesh.faces[fi]]))
            other = owner.get((int(fr.neighbor[fi]), key))
            if other is not None and other > fr.index:
                faces.setdefault((fr.index, other), []).append(fi)
    want = []
    for (a, b), fis in sorted(faces.items()):
        m = frs[a].mesh
        want.append(_bond_geometry(a, b, m.vertices[m.faces[fis]], m.face_normals[fis], m.area_faces[fis]))
    got = [b for b in frac.bonds if (b.a, b.b) in faces]
    assert len(got) == len(want) > 40
    for g, w in zip(got, want, strict=True):
        assert (g.a, g.b, g.area) == (w.a, w.b, w.area)
        for name in ("center", "normal", "second_moment", "corners"):
            assert np.array_equal(getattr(g, name), getattr(w, name)), name


def test_unique_rows_match_numpy_unique():
    from sdf_fracture.fracture.pipeline import _unique_rows

    rng = np.random.default_rng(3)
    pts = rng.integers(-3, 4, size=(500, 3)).astype(float) * 0.25
    pts[::7] = -0.0 * pts[::7]  # signed zeros are one value, as for np.unique
    assert np.array_equal(_unique_rows(pts), np.unique(pts, axis=0))
    assert _unique_rows(np.zeros((0, 3))).shape == (0, 3)


def test_broad_phase_culls_far_cells_without_changing_the_partition():
    shape = sf.sphere(0.2, center=(0.3, 0.3, 0.3))
    seeds = sf.uniform_seeds(2000, (-1, -1, -1), (1, 1, 1), seed=5)
    pattern = sf.voronoi(seeds)
    frac = sf.fracture(shape, pattern, resolution=32, rtol=1e-3)
    assert frac.culled_broad_phase > 1500
    lo, hi = shape.bounds
    pts = np.random.default_rng(1).uniform(lo, hi, size=(5000, 3))
    full, _ = pattern.evaluate(pts)
    reduced, _ = frac.pattern.evaluate(pts)
    assert np.array_equal(frac.cell_ids[reduced], full)


def test_partial_fracture_detaches_near_the_impact_and_refractures():
    slab = sf.box((1.0, 1.0, 0.1))
    seeds = sf.uniform_seeds(24, (-0.5, -0.5, -0.05), (0.5, 0.5, 0.05), seed=2)
    impact = sf.Impact((0.2, 0.0, 0.05), (0, 0, -1), 5.0, rotation=None)
    frac = sf.fracture(
        slab, sf.voronoi(seeds - np.array([0.2, 0.0, 0.05])), impact, partial_radius=0.3, resolution=48, rtol=1e-3
    )
    near = [f for f in frac.fragments if f.detached]
    far = [f for f in frac.fragments if not f.detached]
    assert near and far
    assert all(np.linalg.norm(f.center_of_mass - impact.point_array) <= 0.3 for f in near)
    clusters = frac.glued_clusters()
    assert sum(len(c) for c in clusters) == len(far)
    again = frac.refracture(near[0], sf.voronoi(sf.uniform_seeds(6, *near[0].sdf.bounds, seed=3)))
    assert again.depth == 1
    assert sum(f.volume for f in again.fragments) == pytest.approx(near[0].volume, rel=2e-3)


def test_a_sliver_cell_too_thin_for_the_lattice_is_meshed_on_its_own():
    # a sliver cell: the middle of three seeds 2 mm apart owns a 2 mm slab; h = 62 mm
    shape = sf.box((1.0, 1.0, 1.0))
    seeds = [[-0.2, 0.0, 0.0], [0.300, 0.0, 0.0], [0.302, 0.0, 0.0], [0.304, 0.0, 0.0]]
    frac = sf.fracture(shape, sf.voronoi(seeds), resolution=16, rtol=1e-3)
    frs = frac.fragments
    assert len(frac.remeshed["cells"]) == 1 and frac.remeshed["volume_m3"] > 0
    assert sum(f.volume for f in frs) == pytest.approx(1.0, rel=1e-3)
    sliver = next(f for f in frs if f.cell == frac.remeshed["cells"][0])
    # the slab itself (2 mm x 1 m x 1 m, measured 1.999e-3 m^3), a lattice of its own resolving it
    assert sorted(sliver.mesh.extents) == pytest.approx([0.002, 1.0, 1.0], rel=0.02)
    assert sliver.mesh.is_watertight and sliver.mesh.volume == pytest.approx(0.002, rel=0.02)
    assert len(frac.collision_parts) == len(frs)


def test_bad_input():
    shape = sf.sphere(0.5)
    pattern = sf.voronoi(sf.uniform_seeds(4, (-0.5,) * 3, (0.5,) * 3, seed=0))
    with pytest.raises(ValueError, match="outside the object"):
        sf.fracture(shape, pattern, sf.Impact((3.0, 0, 0)))
    with pytest.raises(ValueError, match="energy"):
        sf.Impact((0, 0, 0), energy=0)
    with pytest.raises(ValueError, match="energy"):
        sf.Impact((0, 0, 0), energy=-1)
    with pytest.raises(ValueError, match="point"):
        sf.Impact((np.nan, 0, 0))
    with pytest.raises(ValueError, match="density"):
        sf.fracture(shape, pattern, density=0)
    with pytest.raises(ValueError, match="rtol"):
        sf.fracture(shape, pattern, rtol=-1)
    with pytest.raises(ValueError, match="partial_radius"):
        sf.fracture(shape, pattern, partial_radius=0.2)
    with pytest.raises(ValueError, match="refine"):
        sf.fracture(shape, pattern, refine=1)
    with pytest.raises(ValueError, match="pattern"):
        sf.fracture(shape, shape)
    # patterns fill space: a far-away pattern leaves the object whole, in one cell
    whole = sf.fracture(shape, sf.voronoi([[10.0, 10, 10], [11.0, 10, 10]]), resolution=16, rtol=1e-3)
    assert len(whole.fragments) == 1 and whole.culled["broad_phase"] == 1


def test_refine_reaches_the_meshes_and_refractures():
    # off by default (fracture is interactive); on, the fragments' meshes
    # are refined, and a refracture keeps it
    box = sf.box((1.0, 0.7, 0.5))
    pattern = sf.voronoi(sf.uniform_seeds(8, (-0.5, -0.35, -0.25), (0.5, 0.35, 0.25), seed=0))
    frac = sf.fracture(box, pattern, resolution=32, rtol=1e-3, refine=True)
    assert frac._meshes[0].metadata["refined_regions"] >= 1
    plain = sf.fracture(box, pattern, resolution=32)
    assert not plain.refine and plain._meshes[0].metadata["refined_regions"] == 0
    piece = SimpleNamespace(sdf=frac.cell_sdf(0))  # all refracture reads of a fragment
    again = frac.refracture(piece, sf.voronoi(sf.uniform_seeds(3, *piece.sdf.bounds, seed=1)))
    assert again.refine and not plain.refracture(piece, again.pattern).refine


def test_cells_thinner_than_the_lattice_still_become_fragments():
    # at 16 cells across, several of 64 impact cells are too thin for the shared lattice
    shape = sf.csg_scene()
    seeds = sf.impact_seeds(64, 1.0, falloff=2.0, inner_radius=0.05, seed=3)
    hit = sf.Impact(point=(0.55, 0.2, 0.75), direction=(0, 0, -1))
    frac = sf.fracture(shape, sf.voronoi(seeds), hit, resolution=16, rtol=1e-2)
    frs = frac.fragments
    assert len(frac.remeshed["cells"]) >= 2
    kept = frac.cells.volume[~frac.cells.empty]
    assert sum(f.volume for f in frs) == pytest.approx(kept.sum(), rel=1e-12)
    assert {f.cell for f in frs} == set(frac.cell_ids[~frac.cells.empty].tolist())
    for f in frs:
        assert f.mesh.is_watertight and f.mesh.volume > 0
        assert len(f.material) == len(f.neighbor) == len(f.uv) == len(f.mesh.faces)
    assert frac.summary()["remeshed"]["volume_m3"] > 0


def test_the_real_time_path_has_hulls_from_the_rays_and_no_meshing():
    shape = sf.csg_scene()
    seeds = sf.impact_seeds(64, 1.0, falloff=2.0, seed=0)
    hit = sf.Impact(point=(0.55, 0.2, 0.75), direction=(0, 0, -1))
    fast = sf.fracture(shape, sf.voronoi(seeds), hit, resolution=48, rtol=1e-2, meshes=False)
    frs = fast.fragments
    cells = fast.cells
    # every non-empty cell, split into its islands (from the SDF and the rays)
    per_cell = Counter(f.cell for f in frs)
    assert set(per_cell) == set(fast.cell_ids[~cells.empty].tolist()) and fast.bonds == []
    assert max(per_cell.values()) >= 2 and len(frs) > int((~cells.empty).sum())
    assert sum(f.volume for f in frs) == pytest.approx(cells.volume.sum(), rel=1e-9)
    full = fast.meshed(rtol=1e-3)
    assert full.meshes and not fast.meshes and "meshing_s" not in fast.timings
    # each cell's whole piece (debris islands too) meshed finely
    hull_of = {
        int(fast.cell_ids[fm.cell]): fm.mesh.convex_hull.volume
        for fm in sf.mesh_fragments(shape, fast.pattern, 96, refine=False)
    }
    ratios = []
    for f in frs:
        assert f.mesh.is_watertight and f.mesh.is_convex
        assert len(fast.collision_parts[f.index]) == 1
        exact = hull_of.get(f.cell)
        if exact is None:  # a crumb the exact chords found and the lattice at 96 did not
            assert f.volume <= 1e-4 * cells.volume.sum(), f.cell
            continue
        ratios.append(f.mesh.volume / exact)
        assert ratios[-1] <= 1.0 + 1e-3  # an island's hull lies inside its cell's
        if per_cell[f.cell] == 1 and f.volume >= 1e-2 * cells.volume.sum():
            # the rays' boundary points lie on the piece: their hull is inside its hull
            assert 0.7 <= ratios[-1] <= 1.0 + 1e-3, f.cell
    single = [f.mesh.volume / hull_of[f.cell] for f in frs if per_cell[f.cell] == 1 and f.cell in hull_of]
    assert np.median(single) >= 0.85
    assert abs(sum(f.volume for f in full.fragments) / sum(f.volume for f in frs) - 1) <= 2e-2
    sim = sf.simulate(fast, 0.2, 30)
    assert sim.n_frames == 7
    with pytest.raises(ValueError, match="partial_radius needs meshes"):
        sf.fracture(shape, sf.voronoi(seeds), hit, 0.3, meshes=False)
    with pytest.raises(ValueError, match="meshes must be"):
        sf.fracture(shape, sf.voronoi(seeds), hit, meshes="no")


def test_islands_match_the_exact_pipeline_with_and_without_meshes():
    # the CSG scene in 32 uniform cells: at a lattice as coarse as 48 the
    # meshes alone cut cell 4 in three at necks and miss cell 8's crumb;
    # the islands come from the SDF and the rays, so each cell's count is
    # manifold3d's connected pieces (a piece within 2x of MIN_ISLAND may go
    # either way: crumbs below it join their nearest piece)
    from sdf_fracture.fracture.pipeline import MIN_ISLAND

    shape = sf.csg_scene()
    lo, hi = shape.bounds
    seeds = sf.uniform_seeds(32, lo, hi, seed=1)
    solid = csg_scene_manifold(256)
    thr = MIN_ISLAND * solid.volume()
    vols = [[p.volume() for p in (solid ^ voronoi_cell_manifold(seeds, i)).decompose()] for i in range(32)]
    least = [sum(v >= 2 * thr for v in vs) for vs in vols]
    most = [sum(v >= thr / 2 for v in vs) for vs in vols]
    assert max(most) >= 2  # a cell holds two pieces
    for meshes in (True, False):
        frac = sf.fracture(shape, sf.voronoi(seeds), resolution=48, rtol=1e-2, meshes=meshes)
        count = Counter(f.cell for f in frac.fragments)
        got = [count.get(i, 0) for i in range(32)]
        assert all(a <= g <= b for a, g, b in zip(least, got, most, strict=True)), (meshes, got, least, most)
        assert sum(f.volume for f in frac.fragments) == pytest.approx(frac.cells.total_volume, rel=1e-9)
        assert frac.timings["islands_s"] > 0


def test_separate_parts_in_one_cell_become_one_fragment_each():
    # 20 balls 0.1 m across in one cell, meshed at 32 (lattice cells of
    # 0.06 m; the mesher counts 19 as debris): each is its own fragment,
    # with its own mesh and centre
    rng = np.random.default_rng(2)
    centres = rng.uniform(-1, 1, (20, 3))
    shape = sf.union(*[sf.sphere(0.05, tuple(p)) for p in centres])
    frac = sf.fracture(shape, sf.voronoi([[0.0, 0, 0], [50.0, 0, 0]]), resolution=32, rtol=1e-2)
    frs = frac.fragments
    assert len(frs) == 20
    near = [np.linalg.norm(centres - f.center_of_mass, axis=1).min() for f in frs]
    assert max(near) < 0.02
    assert all(len(f.mesh.split(only_watertight=False)) == 1 for f in frs)
    fast = sf.fracture(shape, sf.voronoi([[0.0, 0, 0], [50.0, 0, 0]]), rtol=1e-2, meshes=False)
    assert len(fast.fragments) == 20


def test_a_loose_lipschitz_bound_takes_the_pieces_from_the_mesh():
    shape = sf.displace(sf.torus(1.0, 0.3), sf.noise(scale=0.3, octaves=3, seed=1), 0.2)
    assert shape.lipschitz > 2
    pattern = sf.voronoi(np.random.default_rng(7).uniform(-1, 1, (6, 3)))
    frac = sf.fracture(shape, pattern, resolution=24, rtol=1e-2)
    frs = frac.fragments
    assert "islands_s" not in frac.timings and len(frs) >= 6
    assert sum(f.volume for f in frs) == pytest.approx(frac.cells.total_volume, rel=1e-9)


def test_options_travel_together_and_read_as_attributes():
    shape = sf.box((1.0, 1.0, 0.2))
    frac = sf.fracture(shape, sf.voronoi([[-0.2, 0, 0], [0.2, 0, 0]]), resolution=16, rtol=1e-2, seed=4, meshes=False)
    assert frac.options == sf.FractureOptions(resolution=16, rtol=1e-2, seed=4, meshes=False)
    assert (frac.resolution, frac.rtol, frac.seed, frac.meshes, frac.depth) == (16, 1e-2, 4, False, 0)
    again = frac.meshed(rtol=5e-3)
    assert again.options == frac.options.__class__(resolution=16, rtol=5e-3, seed=4, meshes=True)
    with pytest.raises(AttributeError):
        frac.rtol = 1e-4  # options are fixed once the fracture is made


def test_a_cell_whose_lattice_mesh_came_out_inside_out_is_meshed_again():
    shape = sf.box(0.8)
    frac = sf.fracture(shape, sf.voronoi([[-0.2, 0, 0], [0.2, 0, 0], [0, 0.3, 0]]), resolution=16, rtol=3e-2)
    bad = frac._meshes[0]
    bad.mesh.faces = bad.mesh.faces[:, ::-1]  # as the lattice left a crumb of a cell at 16
    assert bad.mesh.volume < 0
    frs = frac.fragments
    assert all(fr.mesh.is_watertight and fr.mesh.volume > 0 for fr in frs)
    assert int(frac.cell_ids[bad.cell]) in frac.remeshed["cells"]
    assert sum(fr.mass_properties.volume for fr in frs) == pytest.approx(frac.cells.volume.sum())


def test_no_collision_hull_pokes_out_of_its_cell():
    from sdf_fracture.fracture.collision import CLIP_TOLERANCE

    # at 16 the lattice's meshes stray from their cells where walls meet; the hulls must not
    shape = sf.sphere(0.7)
    seeds = sf.uniform_seeds(12, (-0.7,) * 3, (0.7,) * 3, seed=3)
    frac = sf.fracture(shape, sf.voronoi(seeds), resolution=16, rtol=3e-2)
    kept = {int(c): i for i, c in enumerate(frac.cell_ids)}
    planes = frac.cell_polytopes[0]
    size = 1.4
    for fr, parts in zip(frac.fragments, frac.collision_parts, strict=True):
        pl = planes[kept[fr.cell]]
        for p in parts:
            assert (p @ pl[:, :3].T - pl[:, 3]).max() <= CLIP_TOLERANCE + 1e-9 * size
