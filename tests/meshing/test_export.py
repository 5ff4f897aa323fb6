"""Export: OBJ with its MTL, PLY with face attributes, GLB with materials;
atomic writes and clear errors."""

import numpy as np
import pytest
import trimesh

import sdf_fracture as sf


@pytest.fixture(scope="module")
def fragments():
    pattern = sf.voronoi(sf.uniform_seeds(5, (-0.5,) * 3, (0.5,) * 3, seed=4))
    return sf.mesh_fragments(sf.sphere(0.5), pattern, 24)


def test_glb_keeps_one_node_per_fragment_and_material(fragments, tmp_path):
    (path,) = sf.export_meshes(fragments, tmp_path / "frag.glb")
    scene = trimesh.load(path)
    names = sorted(scene.geometry)
    assert len(names) == 2 * len(fragments)
    for fr in fragments:
        ext = scene.geometry[f"fragment_{fr.cell:04d}_exterior"]
        intr = scene.geometry[f"fragment_{fr.cell:04d}_interior"]
        assert ext.visual.material.name == "exterior" and intr.visual.material.name == "interior"
        assert len(ext.faces) + len(intr.faces) == len(fr.mesh.faces)
        assert intr.visual.uv.shape == (len(intr.vertices), 2)


def test_obj_writes_its_mtl_and_material_groups(fragments, tmp_path):
    files = sf.export_meshes(fragments, tmp_path / "frag.obj")
    assert {p.suffix for p in files} == {".obj", ".mtl"}
    text = (tmp_path / "frag.obj").read_text()
    assert text.count("usemtl exterior") == len(fragments) and "usemtl interior" in text
    assert "newmtl interior" in (tmp_path / "frag.mtl").read_text()
    back = trimesh.load(tmp_path / "frag.obj", group_material=False)
    assert len(back.geometry) == 2 * len(fragments)


def test_ply_carries_material_and_fragment_per_face(fragments, tmp_path):
    (path,) = sf.export_meshes(fragments, tmp_path / "frag.ply")
    back = trimesh.load(path, process=False)
    raw = back.metadata["_ply_raw"]["face"]["data"]
    assert len(back.faces) == sum(len(f.mesh.faces) for f in fragments)
    assert set(np.unique(raw["fragment"])) == {f.cell for f in fragments}
    assert np.array_equal(raw["material"], np.concatenate([f.material for f in fragments]))


def test_single_mesh_and_errors(tmp_path):
    m = sf.mesh(sf.sphere(0.5), 16)
    for suffix in (".glb", ".obj", ".ply"):
        assert sf.export_meshes(m, tmp_path / f"m{suffix}")[0].exists()
    with pytest.raises(ValueError, match="format"):
        sf.export_meshes(m, tmp_path / "m.stl")
    with pytest.raises(ValueError, match="FragmentMesh"):
        sf.export_meshes([m], tmp_path / "m.glb")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError):
        sf.export_meshes(m, blocker / "m.glb")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["file", "m.glb", "m.obj", "m.mtl", "m.ply"])
