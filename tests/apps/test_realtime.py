"""The real-time demo: picking rays, input checks, and an offscreen GGUI run
that fractures the object while it keeps drawing frames."""

import json
import subprocess
import sys
import textwrap

import imageio.v3 as iio
import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.apps.realtime import _next_scale, cursor_ray, pick, pixel_of_box_center, run_realtime
from sdf_fracture.rendering.scene import shape_scene
from sdf_fracture.rendering.tracer import default_camera

SIZE = (240, 180)  # the GUI panel is 236 x 84 px at the top left
PANEL_ROWS = 84

# Opening a window crashes or fails outright without Vulkan: probe in a child process.
_PROBE = textwrap.dedent("""
    import numpy as np, taichi as ti
    ti.init(arch=ti.cpu, log_level=ti.ERROR)
    w = ti.ui.Window("probe", (32, 24), show_window=False, vsync=False)
    w.get_canvas().set_image(np.zeros((32, 24, 3), np.float32))
    assert w.get_image_buffer_as_numpy().shape == (32, 24, 4)
    w.destroy()
    print("ggui ok")
""")

_DEMO = textwrap.dedent("""
    import json, sys
    from sdf_fracture.apps.realtime import run_realtime
    summary = run_realtime(size=(240, 180), offscreen=True, frames=5, out=sys.argv[1], stats=sys.argv[2],
                           seconds_timeout=150.0)
    print("SUMMARY " + json.dumps(summary))
""")


@pytest.fixture(scope="module")
def ggui():
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.skip("GGUI probe timed out opening an offscreen window")
    if r.returncode != 0 or "ggui ok" not in r.stdout:
        why = (r.stderr.strip().splitlines() or [f"exit status {r.returncode}"])[-1]
        pytest.skip(f"GGUI cannot open an offscreen window (it needs Vulkan, e.g. Mesa lavapipe): {why}")


def test_cursor_ray_matches_the_camera_pixel_rays():
    cam = sf.Camera((3.0, -2.0, 1.5), (0.1, 0.0, 0.2), fov=37)
    rays = cam.rays(SIZE)
    w, h = SIZE
    for x, y in [(0, 0), (239, 179), (17, 120), (120, 90)]:
        origin, d = cursor_ray(cam, SIZE, (x + 0.5) / w, 1 - (y + 0.5) / h)
        np.testing.assert_allclose(origin, cam.eye)
        np.testing.assert_allclose(d, rays[y, x], atol=1e-12)


def test_pick_finds_the_first_surface_point():
    sphere = sf.sphere(0.8)
    p = pick(sphere, np.array([0.0, -5.0, 0.3]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(p, [0.0, -np.sqrt(0.64 - 0.09), 0.3], atol=1e-5)
    assert pick(sphere, np.array([0.0, -5.0, 0.9]), np.array([0.0, 1.0, 0.0])) is None  # passes above
    assert pick(sphere, np.array([0.0, -5.0, 0.0]), np.array([0.0, -1.0, 0.0])) is None  # looks away
    # the default scripted click (centre of the object's projected box) hits the CSG scene
    shape = sf.csg_scene()
    cam = default_camera(shape_scene(shape))
    x, y = pixel_of_box_center(cam, SIZE, *shape.bounds)
    hit = pick(shape, *cursor_ray(cam, SIZE, (x + 0.5) / SIZE[0], 1 - (y + 0.5) / SIZE[1]))
    assert hit is not None and abs(float(shape(hit[None])[0])) < 1e-4


def test_render_scale_adapts_to_the_budget():
    assert _next_scale(1, 200.0, 150.0) == 2
    assert _next_scale(1, 800.0, 150.0) == 3  # jumps to what fits
    assert _next_scale(4, 900.0, 150.0) == 4
    assert _next_scale(2, 100.0, 150.0) == 2  # 1/1 would take ~400 ms
    assert _next_scale(2, 20.0, 150.0) == 1
    assert _next_scale(1, 20.0, 150.0) == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(size=(0, 120)), "size"),
        (dict(size=(160.0, 120)), "size"),
        (dict(size=(160,)), "size"),
        (dict(frames=0), "frames"),
        (dict(frames=2.5), "frames"),
        (dict(out="last.jpg"), r"\.png"),
        (dict(clicks=[(1, 160, 10)]), "outside"),
        (dict(clicks=[(1, 10, -1)]), "outside"),
        (dict(clicks=[(-1, 10, 10)]), "frame"),
        (dict(clicks=[(1, 10)]), "click"),
        (dict(energy=0.0), "energy"),
        (dict(seconds_timeout=-1.0), "seconds_timeout"),
        (dict(shape=sf.plane((0, 0, 1), 0.0)), "bounded"),
        (dict(pattern="voronoi"), "pattern"),
    ],
)
def test_bad_input_is_refused_before_anything_opens(kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_realtime(**{"size": (160, 120), "offscreen": True, **kwargs})


def test_interactive_mode_without_a_display_raises_instead_of_exiting(monkeypatch):
    # GGUI itself would print "cannot initialize GLFW" and end the process
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux")
    with pytest.raises(RuntimeError, match="offscreen=True"):
        run_realtime(size=(32, 24), offscreen=False)


def test_offscreen_demo_fractures_while_drawing(ggui, tmp_path):
    out, stats = tmp_path / "last.png", tmp_path / "stats.json"
    r = subprocess.run([sys.executable, "-c", _DEMO, str(out), str(stats)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("SUMMARY "))[8:])

    img = iio.imread(out)
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    whole = sf.render(sf.csg_scene(), size=SIZE)
    diff = np.abs(img.astype(float) - whole.astype(float))
    # below the panel: coloured fragments on the move, not the unbroken object
    below = diff[PANEL_ROWS + 4 :]
    assert below.mean() > 4.0, below.mean()
    assert np.mean(below.max(axis=-1) > 30) > 0.05
    # the panel was drawn over the frame read back from GGUI (a dark window with text)
    panel = img[:PANEL_ROWS, :200].astype(float)
    assert panel.mean() < whole[:PANEL_ROWS, :200].mean() - 20
    assert np.mean(panel.min(axis=-1) > 180) > 0.01  # light text

    data = json.loads(stats.read_text())
    frames = data["frames"]
    assert summary == data["summary"]
    assert summary["frames"] == len(frames) and summary["fragments"] > 1
    keys = {"render_ms", "physics_ms", "poll_ms", "total_ms", "pending"}
    assert all(keys <= set(f) for f in frames)
    pending = [f for f in frames if f["pending"] and not f["switched"]]
    # the scripted click waits for the worker's warm-up, then frames are pending until the fragments arrive
    first = next(i for i, f in enumerate(frames) if f["pending"])
    assert first >= 1 and not any(f["pending"] or f["fragments"] for f in frames[:first])
    assert len(pending) >= 1 and all(f["pending"] for f in frames[first:-4])
    # the fragments arrive in a frame that was pending, then physics runs for `frames` frames
    assert frames[-5]["switched"] and frames[-5]["pending"] and sum(f["switched"] for f in frames) == 1
    assert all(f["fragments"] > 0 for f in frames[-5:]) and frames[-6]["fragments"] == 0
    assert summary["pending_frames"] == len(pending) and summary["pending_frame_ms"]["p50"] > 0
    assert summary["switch_frame_ms"] == frames[-5]["total_ms"]
    assert summary["fracture_seconds"] > 0 and summary["fracture_latency_seconds"] >= summary["fracture_seconds"]
    assert summary["first_frame_latency_seconds"] > summary["fracture_latency_seconds"]
    # an unchanged scene is not rendered again (the whole object while pending); the
    # fragments' first frame renders at half resolution at most, moving fragments every frame
    assert all(not f["rendered"] for f in pending[1:])
    assert frames[-5]["rendered"] and frames[-5]["scale"] >= 2 and all(f["rendered"] for f in frames[-4:])
    assert summary["rendered_frames"] == sum(f["rendered"] for f in frames) < len(frames)
    for name in ("frame_ms", "pending_frame_ms", "physics_frame_ms"):
        s = summary[name]
        assert s["p50"] <= s["p95"] <= s["max"]


def test_offscreen_demo_breaks_a_mesh_file(ggui, tmp_path):
    pybullet_data = pytest.importorskip("pybullet_data")
    bunny = f"{pybullet_data.getDataPath()}/bunny.obj"
    out = tmp_path / "bunny.png"
    cmd = [sys.executable, "-m", "sdf_fracture.cli", "demo", "--offscreen", "--object", bunny]
    cmd += ["--out", str(out), "--frames", "3", "--size", "240", "180"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout[r.stdout.index("{") :])
    assert summary["fragments"] > 1 and summary["first_frame_latency_seconds"] > 0
    img = iio.imread(out)
    assert img.shape == (SIZE[1], SIZE[0], 3)
    below = img[PANEL_ROWS + 4 :].astype(float)
    assert below.std() > 10  # the bunny's fragments drawn, not an empty sky


def test_offscreen_destruction_demo_shoots_a_structure(ggui, tmp_path):
    out = tmp_path / "tower.png"
    cmd = [sys.executable, "-m", "sdf_fracture.cli", "demo", "--offscreen", "--structure", "tower"]
    cmd += ["--out", str(out), "--frames", "20", "--size", "240", "180"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout[r.stdout.index("{") :])
    assert summary["structure"] == "tower" and summary["prefracture_seconds"] > 0
    assert summary["events"]["impact"] == 1 and summary["events"]["break"] >= 1
    assert summary["fragments"] >= 1 and summary["first_frame_latency_seconds"] > 0
    img = iio.imread(out)
    assert img.shape == (SIZE[1], SIZE[0], 3) and img[PANEL_ROWS + 4 :].std() > 10


def test_destruction_demo_flags():
    from sdf_fracture.cli import main

    assert main(["demo", "--structure", "wall"]) == 2  # needs --realtime or --offscreen
    assert main(["demo", "--offscreen", "--out", "x.png", "--structure", "wall", "--object", "a.obj"]) == 2
    with pytest.raises(ValueError, match="unknown structure"):
        run_realtime(structure="bridge", offscreen=True)
    with pytest.raises(ValueError, match="leave shape and pattern out"):
        run_realtime(sf.sphere(1.0), structure="wall", offscreen=True)
