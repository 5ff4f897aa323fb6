"""The Taichi sphere tracer: hits against analytic surfaces and the numpy
scene reference, piece ids, cut-face material, culling cost, poses, errors."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.rendering.scene import scene_of
from sdf_fracture.rendering.tracer import default_camera

SIZE = (96, 72)


@pytest.fixture(scope="module")
def csg_fracture():
    seeds = sf.impact_seeds(16, 1.0, falloff=1.0, inner_radius=0.1, seed=0)
    hit = sf.Impact(point=(0.55, 0.2, 0.75), direction=(0, 0, -1), energy=150.0, rotation=0.0)
    return sf.fracture(sf.csg_scene(), sf.voronoi(seeds), hit, resolution=32)


def _footprint(camera, depth):
    """Width (m) of one pixel at ``depth``: the renderer's hit tolerance is half of it."""
    return 2 * np.tan(np.radians(camera.fov / 2)) / SIZE[1] * depth


def _hits(renderer, camera):
    buf = renderer.buffers
    dirs = camera.rays(renderer.size)
    mask = buf["piece"] >= 0
    points = np.asarray(camera.eye) + buf["depth"][..., None] * dirs
    return buf, mask, points


def test_sphere_depth_matches_the_analytic_intersection():
    cam = sf.Camera((0.3, -4.0, 0.8), (0, 0, 0), fov=35)
    r = sf.Renderer(SIZE)
    img = r.render(scene_of(sf.sphere(1.0)), cam, ground=False)
    assert img.shape == (72, 96, 3) and img.dtype == np.uint8
    d = cam.rays(SIZE)
    o = np.asarray(cam.eye)
    b = d @ o
    disc = b**2 - (o @ o - 1.0)
    t_exact = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    buf = r.buffers
    hit = buf["piece"] == 0
    exact_hit = np.isfinite(t_exact)
    # only silhouette pixels may disagree: rays passing within a pixel's footprint of the surface
    closest = np.sqrt(np.maximum(o @ o - b**2, 0.0)) - 1.0
    pix = 2 * np.tan(np.radians(35 / 2)) / SIZE[1] * np.linalg.norm(o)
    assert np.all(np.abs(closest[hit != exact_hit]) < pix)
    both = hit & exact_hit
    assert both.sum() > 1500
    # hits lie within a third of a pixel's footprint of the surface ...
    p = o + buf["depth"][both][:, None] * d[both]
    assert np.max(np.abs(np.linalg.norm(p, axis=1) - 1.0)) < pix / 3
    # ... and, where the ray meets it at less than 60 degrees from the normal, at the right depth
    frontal = both & (np.sqrt(np.maximum(disc, 0)) > 0.5)
    assert np.max(np.abs(buf["depth"][frontal] - t_exact[frontal])) < 0.1 * pix
    assert np.all(buf["piece"][~exact_hit & ~hit] == -1)  # sky, no ground


def test_hits_lie_on_the_scene_surface_and_name_their_cell(csg_fracture):
    scene = scene_of(csg_fracture, explode=0.3)
    cam = default_camera(scene)
    r = sf.Renderer(SIZE)
    r.render(scene, cam)
    buf, mask, points = _hits(r, cam)
    assert mask.sum() > 800
    d, piece, interior = scene.distance(points[mask])
    assert np.all(np.abs(d) <= 0.5 * _footprint(cam, buf["depth"][mask]))
    agree = piece == buf["piece"][mask]
    assert agree.mean() > 0.98
    # cut faces are where a wall, not the object's surface, is active
    assert (interior == buf["interior"][mask])[agree].mean() > 0.97
    assert 0.05 < buf["interior"][mask].mean() < 0.95
    # every piece is one kept cell; its hits are in that cell (in its rest frame)
    cells = scene.sources[buf["piece"][mask], 0]
    rows = scene.pieces[buf["piece"][mask]]
    rest = np.einsum("nij,nj->ni", rows[:, 0:9].reshape(-1, 3, 3), points[mask] - rows[:, 9:12])
    ids, walls = csg_fracture.pattern.evaluate(rest)
    clear = walls > _footprint(cam, buf["depth"][mask])
    assert clear.mean() > 0.5
    assert np.mean(ids[clear] == cells[clear]) > 0.99


def test_render_only_use_never_meshes(csg_fracture):
    sf.render(csg_fracture, size=(32, 24))
    assert "fragments" not in csg_fracture.__dict__
    assert "cells" not in csg_fracture.__dict__  # no mass properties either


def test_culling_keeps_the_cost_per_ray_nearly_flat():
    shape = sf.box((2.0, 2.0, 0.5))
    r = sf.Renderer((64, 48))
    cam = sf.Camera((2.5, -3.5, 2.5), (0, 0, 0))
    cost = {}
    for n in (16, 256):
        pat = sf.voronoi(sf.uniform_seeds(n, (-1, -1, -0.25), (1, 1, 0.25), seed=1))
        frac = sf.fracture(shape, pat, resolution=16)
        scene = scene_of(frac)
        assert scene.n_pieces == n
        r.render(scene, cam, shadows=False, ao=False)
        buf = r.buffers
        hit = buf["piece"] >= 0
        cost[n] = buf["evaluations"][hit].mean()
    # 16x the pieces, each 16x smaller: a ray meets about 16^(1/3) = 2.5x as many
    # (measured 2.9x); evaluating every piece at every step would cost 16x
    assert cost[256] < 4.0 * cost[16], cost


def test_simulation_frames_move_the_fragments():
    seeds = sf.uniform_seeds(8, (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5), seed=2)
    frac = sf.fracture(sf.sphere(0.5), sf.voronoi(seeds), sf.Impact((0, 0, 0.5), (0, 0, -1), 80.0), resolution=24)
    sim = sf.simulate(frac, seconds=0.4, fps=10)
    a = sf.render(frac, size=(64, 48), simulation=sim, frame=0)
    b = sf.render(frac, size=(64, 48), simulation=sim, frame=sim.n_frames - 1)
    assert "fragments" in frac.__dict__
    assert np.mean(np.abs(a.astype(int) - b.astype(int))) > 1.0


def test_same_inputs_same_image(csg_fracture):
    a = sf.render(csg_fracture, size=(48, 36), explode=0.2, spp=2)
    b = sf.render(csg_fracture, size=(48, 36), explode=0.2, spp=2)
    assert np.array_equal(a, b)


def test_generic_cells_use_the_pattern_function():
    glass = sf.load_pattern("patterns/glass_pane.py", rings=3, sectors=5)
    pane = sf.box((2.0, 2.0, 0.05))
    frac = sf.fracture(pane, glass, sf.Impact((0.1, 0.0, 0.025), (0, 0, -1), 10.0, rotation=0.0), resolution=32)
    scene = scene_of(frac, explode=0.2)
    assert scene.pattern is not None and np.all(scene.pieces[:, 23] >= 0)
    cam = sf.Camera((0.5, -2.0, 2.5), (0, 0, 0))
    r = sf.Renderer(SIZE)
    r.render(scene, cam)
    buf, mask, points = _hits(r, cam)
    assert mask.sum() > 500
    d, piece, _ = scene.distance(points[mask])
    assert np.all(np.abs(d) <= 0.5 * _footprint(cam, buf["depth"][mask]))
    assert np.mean(piece == buf["piece"][mask]) > 0.97


def test_bad_input_is_refused(csg_fracture):
    with pytest.raises(ValueError, match="size"):
        sf.render(sf.sphere(1), size=(0, 10))
    with pytest.raises(ValueError, match="spp"):
        sf.render(sf.sphere(1), size=(8, 8), spp=0)
    with pytest.raises(ValueError, match="unbounded"):
        sf.render(sf.plane(), size=(8, 8))
    with pytest.raises(ValueError, match="camera"):
        sf.render(sf.sphere(1), camera="front", size=(8, 8))
    with pytest.raises(ValueError, match="both simulation and frame"):
        sf.render(csg_fracture, size=(8, 8), frame=3)
    with pytest.raises(ValueError, match="explode"):
        sf.render(csg_fracture, size=(8, 8), explode=-1)
    with pytest.raises(ValueError, match="cannot render"):
        sf.render("sphere", size=(8, 8))
    with pytest.raises(ValueError, match="coincide"):
        sf.Camera((1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="parallel"):
        sf.Camera((0, 0, 3), (0, 0, 0))


def test_animation_frames_share_one_scale_and_camera():
    seeds = sf.uniform_seeds(6, (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5), seed=4)
    frac = sf.fracture(sf.sphere(0.5), sf.voronoi(seeds), sf.Impact((0, 0, 0.5), (0, 0, -1), 200.0), resolution=24)
    sim = sf.simulate(frac, seconds=0.5, fps=10)
    from sdf_fracture.rendering.tracer import scene_and_camera

    first, cam0 = scene_and_camera(frac, simulation=sim, frame=0)
    last, cam1 = scene_and_camera(frac, simulation=sim, frame=sim.n_frames - 1)
    assert first.size == last.size == pytest.approx(np.linalg.norm(np.subtract(*sf.sphere(0.5).bounds)))
    assert cam0 == cam1  # framed on every frame, so a loop over frames holds still
    with pytest.raises(ValueError, match="explode"):
        sf.render(frac, size=(8, 8), simulation=sim, frame=1, explode=0.3)
    other = sf.fracture(sf.sphere(0.5), sf.voronoi(seeds[:3]), resolution=24)
    with pytest.raises(ValueError, match="bodies"):
        sf.render(other, size=(8, 8), simulation=sim, frame=1)
    with pytest.raises(ValueError, match="frame must be"):
        sf.render(frac, size=(8, 8), simulation=sim, frame=-1)
    src = sf.to_glsl(frac, shadertoy=True, simulation=sim, frame=2)
    assert "mainImage" in src
