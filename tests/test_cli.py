"""The demo command writes its outputs."""

import json

import imageio.v3 as iio

from sdf_fracture.cli import main


def test_demo_writes_report_shader_and_image(tmp_path):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["max_abs_taichi_f32_vs_numpy_f64"] < 1e-5
    assert "float sdf(vec3 v0)" in (tmp_path / "csg_scene.glsl").read_text()
    img = iio.imread(tmp_path / "slice_z0.3.png")
    assert img.shape == (512, 512, 3) and img.std() > 10
    frag = iio.imread(tmp_path / "fragments_z0.3.png")
    assert frag.shape == (512, 512, 3) and report["fragments_on_slice"] >= 3
    import sdf_fracture as sf

    assert sf.load_pattern(tmp_path / "pattern.json").n_cells == report["pattern_cells"] == 32
    mp = report["mass_properties"]
    assert abs(mp["volume_relative_error"]) <= 4 * mp["volume_stderr_m3"] / mp["volume_m3"] + 1e-9
    assert abs(mp["fragments_total_relative_error"]) <= 1e-2
    assert mp["fragments"] >= 10 and len(mp["fragment_volumes_m3"]) == 32
    assert not list(tmp_path.glob(".*.tmp"))
    fr = report["fracture"]
    assert fr["fragments"] >= 10 and abs(fr["total_volume_relative_error"]) <= 5e-3
    assert fr["frames"] == 61 and (tmp_path / "fracture.glb").stat().st_size > 0
    import numpy as np

    assert np.load(tmp_path / "poses.npz")["positions"].shape == (61, fr["fragments"], 3)


def test_fracture_and_simulate_commands(tmp_path):
    import sdf_fracture as sf

    sf.save_pattern(sf.voronoi(sf.uniform_seeds(8, (-0.75,) * 3, (0.75,) * 3, seed=3)), tmp_path / "p.json")
    out = tmp_path / "frac"
    assert (
        main(["fracture", "csg", "--pattern", str(tmp_path / "p.json"), "--out", str(out), "--resolution", "32"]) == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fragments"] >= 6 and len(summary["bond_list"]) == summary["bonds"] > 0
    assert (out / "fragments.glb").exists()
    assert not summary["refine"] and summary["refined_regions"] == 0
    # --refine: the crowded cells of a box's 8 Voronoi cells re-meshed exactly
    box = tmp_path / "box.py"
    box.write_text("import sdf_fracture as sf\n\ndef shape():\n    return sf.box((1.0, 0.7, 0.5))\n")
    sf.save_pattern(
        sf.voronoi(sf.uniform_seeds(8, (-0.5, -0.35, -0.25), (0.5, 0.35, 0.25), seed=0)), tmp_path / "p8.json"
    )
    refined = tmp_path / "refined"
    args = [
        "fracture",
        str(box),
        "--pattern",
        str(tmp_path / "p8.json"),
        "--out",
        str(refined),
        "--resolution",
        "32",
        "--refine",
    ]
    assert main(args) == 0
    summary = json.loads((refined / "summary.json").read_text())
    assert summary["refine"] and summary["refined_regions"] >= 1
    script = tmp_path / "scene.py"
    script.write_text("import sdf_fracture as sf\n\ndef shape():\n    return sf.box((1.0, 1.0, 0.2))\n")
    sim = tmp_path / "sim"
    args = [
        "simulate",
        str(script),
        "--pattern",
        "patterns/brick_wall.py",
        "--out",
        str(sim),
        "--resolution",
        "24",
        "--impact",
        "0",
        "0",
        "0.1",
        "--seconds",
        "0.2",
        "--fps",
        "20",
    ]
    assert main(args) == 0
    assert json.loads((sim / "summary.json").read_text())["frames"] == 5 and (sim / "animation.glb").exists()


def test_commands_fail_cleanly(tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["fracture", "csg", "--pattern", str(tmp_path / "missing.json"), "--out", str(out)]) == 2
    assert "error" in capsys.readouterr().err
    assert (
        main(["fracture", "csg", "--pattern", "patterns/brick_wall.py", "--out", str(out), "--impact", "9", "9", "9"])
        == 2
    )
    assert not out.exists() or not any(out.iterdir())
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["fracture", "csg", "--pattern", "patterns/brick_wall.py", "--out", str(afile)]) == 2
    assert main(["simulate", "csg", "--pattern", "patterns/brick_wall.py", "--out", str(out), "--fps", "0"]) == 2
    assert "fps" in capsys.readouterr().err


def test_ctrl_c_while_writing_leaves_the_old_outputs(tmp_path, monkeypatch):
    import importlib

    import pytest

    import sdf_fracture as sf

    exporter = importlib.import_module("sdf_fracture.meshing.export")

    sf.save_pattern(sf.voronoi(sf.uniform_seeds(4, (-0.75,) * 3, (0.75,) * 3, seed=3)), tmp_path / "p.json")
    out = tmp_path / "frac"
    out.mkdir()
    (out / "summary.json").write_text("the old summary")
    real = exporter.export

    def interrupted(meshes, path, *a, **k):
        real(meshes, path, *a, **k)  # the meshes are written, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(exporter, "export", interrupted)
    with pytest.raises(KeyboardInterrupt):
        main(["fracture", "csg", "--pattern", str(tmp_path / "p.json"), "--out", str(out), "--resolution", "16"])
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # no partial outputs, no staging folder
    assert (out / "summary.json").read_text() == "the old summary"


def test_fracture_command_takes_a_mesh_file_and_refuses_bad_ones(tmp_path, capsys):
    import os

    import pytest
    import trimesh

    import sdf_fracture as sf

    pybullet_data = pytest.importorskip("pybullet_data")
    duck = os.path.join(pybullet_data.getDataPath(), "duck.obj")
    sf.save_pattern(sf.voronoi(sf.uniform_seeds(4, (-0.9, 0.1, -0.5), (0.7, 1.6, 0.6), seed=1)), tmp_path / "p.json")
    out = tmp_path / "duck"
    args = ["fracture", duck, "--pattern", str(tmp_path / "p.json"), "--out", str(out), "--resolution", "24"]
    assert main([*args, "--interior", "10,20,30"]) == 0
    scene = trimesh.load(out / "fragments.glb")
    mats = {name.rsplit("_", 1)[1]: g.visual.material for name, g in scene.geometry.items()}
    assert mats["exterior"].baseColorTexture is not None
    assert list(mats["interior"].baseColorFactor[:3]) == [10, 20, 30]
    # bad mesh files: a clear error, nothing written
    (tmp_path / "broken.obj").write_text("v 0 0 0\nf 1 1 1\n")
    for bad in (tmp_path / "missing.obj", tmp_path / "broken.obj"):
        target = tmp_path / f"out_{bad.stem}"
        assert main(["fracture", str(bad), "--pattern", str(tmp_path / "p.json"), "--out", str(target)]) == 2
        assert not target.exists()
    err = capsys.readouterr().err
    assert "does not exist" in err and ("flat" in err or "empty" in err or "no triangles" in err)
    bad_interior = ["fracture", duck, "--pattern", str(tmp_path / "p.json"), "--out", str(tmp_path / "x")]
    assert main([*bad_interior, "--resolution", "16", "--interior", "1,2"]) == 2
    assert "a colour is R,G,B[,A]" in capsys.readouterr().err and not (tmp_path / "x").exists()
    assert main([*bad_interior, "--resolution", "16", "--interior", "no/such"]) == 2  # neither colour nor name
    assert "interior" in capsys.readouterr().err and not (tmp_path / "x").exists()
    assert main(["demo", "--object", duck]) == 2
