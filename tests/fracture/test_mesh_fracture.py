"""Breaking a user's triangle mesh (sf.from_mesh through sf.fracture):
volume, closed fragments, the look carried over, export."""

import os

import numpy as np
import pytest
import trimesh

import sdf_fracture as sf
from sdf_fracture.meshing.appearance import SourceLook, sample_texture

pybullet_data = pytest.importorskip("pybullet_data")
DATA = pybullet_data.getDataPath()
BUNNY_VOLUME = 0.8324  # trimesh's volume of pybullet_data/bunny.obj (m^3)


def test_bunny_in_24_fragments_conserves_its_mesh_volume():
    mesh = trimesh.load(os.path.join(DATA, "bunny.obj"), force="mesh")
    assert abs(mesh.volume - BUNNY_VOLUME) < 1e-4
    shape = sf.from_mesh(mesh, 64)
    frac = sf.fracture(shape, sf.voronoi(sf.seeds_in(shape, 24, seed=1)), resolution=64, rtol=1e-3)
    frags = frac.fragments
    assert len(frags) >= 24
    volume = sum(f.volume for f in frags)
    assert abs(volume / mesh.volume - 1) < 5e-3, f"volume {volume:.5f} vs {mesh.volume:.5f}"
    assert all(f.mesh.is_watertight for f in frags)
    assert abs(sum(f.mesh.volume for f in frags) / mesh.volume - 1) < 1e-2


def colour_error(frac, samples_per_fragment=200, seed=0):
    """Per sample point on the fragments' outer faces: the mean absolute RGB
    difference (0-255) between the texture read through the fragment's UVs
    and the source's texture at the source surface point closest to it."""
    look = frac._source_look[0]
    rng = np.random.default_rng(seed)
    errs = []
    for f in frac.fragments:
        outer = np.flatnonzero(f.material == 0)
        if not len(outer):
            continue
        pick = rng.choice(outer, size=min(samples_per_fragment, len(outer)))
        b = rng.dirichlet([1, 1, 1], size=len(pick))
        pts = np.einsum("nk,nkj->nj", b, f.mesh.vertices[f.mesh.faces[pick]])
        uv = np.einsum("nk,nkj->nj", b, np.asarray(f.uv[pick], float))
        errs.append(np.abs(sample_texture(look.material, uv) - look.color_at(frac.world_to_source(pts)))[:, :3].mean(1))
    return np.concatenate(errs)


@pytest.fixture(scope="module")
def duck_fracture():
    duck = sf.from_mesh(os.path.join(DATA, "duck.obj"), 48)
    placed = duck.rotate(0.7, "z").translate((0.5, -0.2, 0.1))  # the look follows the graph's transforms
    return sf.fracture(
        placed, sf.voronoi(sf.seeds_in(placed, 8, seed=2)), resolution=48, rtol=3e-3, interior=(30, 200, 40)
    )


def test_textured_duck_keeps_its_texture_on_the_outer_surface(duck_fracture):
    err = colour_error(duck_fracture)
    assert len(err) > 1000
    # closest-point transfer: texture colours at the same surface points agree
    assert np.median(err) < 1.0 and np.mean(err < 10.0) > 0.98, (np.median(err), np.mean(err < 10.0))


def test_cut_faces_use_the_interior_material_and_export_carries_both(duck_fracture, tmp_path):
    exterior, interior = duck_fracture.look
    assert exterior is not None and interior.baseColorFactor.tolist()[:3] == [30, 200, 40]
    written = duck_fracture.export(tmp_path / "duck.glb")
    scene = trimesh.load(written[0])
    kinds = {name.rsplit("_", 1)[1] for name in scene.geometry}
    assert kinds == {"exterior", "interior"}
    for name, g in scene.geometry.items():
        mat = g.visual.material
        if name.endswith("_exterior"):
            assert mat.baseColorTexture is not None and mat.baseColorTexture.size == (512, 512)
        else:
            assert list(mat.baseColorFactor[:3]) == [30, 200, 40]
    files = {p.name for p in duck_fracture.export(tmp_path / "obj" / "duck.obj")}
    assert {"duck.obj", "duck.mtl"} <= files and any(f.endswith(".png") for f in files)
    mtl = (tmp_path / "obj" / "duck.mtl").read_text()
    assert "map_Kd" in mtl and "newmtl interior" in mtl


def test_vertex_colours_carry_over():
    box = trimesh.creation.box((1.0, 0.6, 0.4))
    box = box.subdivide().subdivide()
    colors = np.zeros((len(box.vertices), 4), np.uint8)
    colors[:, 0] = np.clip((box.vertices[:, 0] + 0.5) * 255, 0, 255)
    colors[:, 3] = 255
    box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=colors)
    look = SourceLook.of(box)
    assert look is not None and look.colors is not None
    shape = sf.from_mesh(box, 24)
    frac = sf.fracture(shape, sf.slices(3, 0.34, "x"), resolution=24, rtol=3e-2)
    for f in frac.fragments:
        outer = np.flatnonzero(f.material == 0)
        assert f.colors is not None
        x = f.mesh.vertices[f.mesh.faces[outer]][..., 0]
        red = f.colors[outer][..., 0].astype(float)
        assert np.abs(red - np.clip((x + 0.5) * 255, 0, 255)).max() < 8.0


def test_fracture_takes_a_mesh_or_a_path_and_bad_interior_fails_first(tmp_path):
    with pytest.raises(ValueError, match="interior"):
        sf.fracture(os.path.join(DATA, "bunny.obj"), sf.slices(2, 0.5), resolution=16, interior="no such/name")
    with pytest.raises(sf.ArgumentTypeError, match="mesh file"):
        sf.fracture(42, sf.slices(2, 0.5))
    with pytest.raises(ValueError, match="does not exist"):
        sf.fracture(tmp_path / "gone.obj", sf.slices(2, 0.5))


def test_csg_surface_cut_into_a_mesh_exports_plain_not_textured(tmp_path):
    duck = sf.from_mesh(os.path.join(DATA, "duck.obj"), 32)
    cut = duck - sf.sphere(0.6).translate((0.0, 0.9, 0.5))
    frac = sf.fracture(cut, sf.voronoi(sf.seeds_in(cut, 3, seed=0)), resolution=32, rtol=1e-2)
    frags = frac.fragments
    off = sum(int(np.sum((f.material == 0) & ~f.on_source)) for f in frags)
    on = sum(int(np.sum(f.on_source)) for f in frags)
    assert off > 50 and on > 500  # the crater's faces are outer faces off the duck
    scene = trimesh.load(frac.export(tmp_path / "cut.glb")[0])
    kinds = {name.rsplit("_", 1)[1]: g.visual.material for name, g in scene.geometry.items()}
    assert set(kinds) == {"exterior", "interior", "surface"}
    assert kinds["exterior"].baseColorTexture is not None and kinds["surface"].baseColorTexture is None
