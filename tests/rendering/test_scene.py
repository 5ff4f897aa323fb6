"""Render scenes of a fracture: a piece's walls and box from the fracture's
cell polytopes (what a service's worker ships) match clipping each cell anew."""

import numpy as np

import sdf_fracture as sf
from sdf_fracture.rendering.scene import _clip_rows, fracture_scene


def test_cell_walls_from_the_polytopes_match_clipping_anew():
    shape = sf.csg_scene()
    pattern = sf.voronoi(sf.impact_seeds(24, 1.0, falloff=1.5, inner_radius=0.1, seed=0))
    frac = sf.fracture(shape, pattern, sf.Impact((0.55, 0.2, 0.75), (0, 0, -1)), rtol=1e-2, meshes=False)
    lo, hi = (np.asarray(v, float) for v in shape.bounds)
    polys = frac.cell_polytopes
    assert polys is not None
    rng = np.random.default_rng(0)
    drawn = 0
    for c in range(len(frac.cell_ids)):
        a = _clip_rows(frac.pattern, c, lo, hi, dict, polytopes=polys)
        b = _clip_rows(frac.pattern, c, lo, hi, dict)
        assert isinstance(a[0], str) == isinstance(b[0], str)
        if isinstance(a[0], str):
            continue
        drawn += 1
        assert np.allclose(a[1], b[1], atol=1e-9) and np.allclose(a[2], b[2], atol=1e-9)
        # the same region inside the piece's box: every sample on the same side of both wall sets
        p = rng.uniform(a[1], a[2], (2000, 3))
        inside_a = (p @ a[0][:, :3].T <= a[0][:, 3] + 1e-9).all(axis=1)
        inside_b = (p @ b[0][:, :3].T <= b[0][:, 3] + 1e-9).all(axis=1)
        assert (inside_a == inside_b).all()
    assert drawn >= 10
    # and a whole scene builds from them
    _ = frac.fragments
    assert len(fracture_scene(frac, fragments=True).labels) == len(frac.fragments)


def test_a_fragment_its_cells_sampled_box_misses_is_still_posed():
    # a `within` pattern's cells are no polytopes: their boxes come from samples,
    # which missed a small fragment of this random case (sdf_fracture/fuzz.py)
    from sdf_fracture import fuzz

    case = fuzz.random_case(806)
    assert case.pattern_kind == "within" and not case.options["meshes"]
    frac = sf.fracture(case.shape, case.pattern, case.impact, **case.options)
    sim = sf.simulate(frac, seconds=0.1, fps=30)
    scene = fracture_scene(frac, transforms=sim.transforms(sim.n_frames - 1))
    assert len(scene.pieces) == len(frac.fragments)
