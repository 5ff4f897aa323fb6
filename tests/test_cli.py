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
