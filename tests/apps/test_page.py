"""The gallery page in headless Chromium: images load, the live WebGL2 shader
draws something, and broken shaders or files are reported."""

import numpy as np
import pytest

from sdf_fracture.apps.browser import check_page, find_chromium
from sdf_fracture.apps.page import write_index

imageio = pytest.importorskip("imageio.v3")

# A gradient sky behind a sphere-traced, lit sphere.
SPHERE = """
float sdScene(vec3 p) { return length(p) - 1.0; }

void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    vec2 uv = (2.0 * fragCoord - iResolution.xy) / iResolution.y;
    vec3 ro = vec3(0.0, 0.0, 3.0), rd = normalize(vec3(uv, -1.5));
    vec3 col = vec3(0.1, 0.12, 0.15) + 0.2 * uv.y;
    float t = 0.0;
    for (int i = 0; i < 64; i++) {
        vec3 p = ro + rd * t;
        float d = sdScene(p);
        if (d < 1e-3) {
            col = vec3(0.8, 0.5, 0.3) * max(dot(normalize(p), normalize(vec3(1.0))), 0.1);
            break;
        }
        t += d;
        if (t > 10.0) break;
    }
    fragColor = vec4(col, 1.0);
}
"""

BROKEN = """
void mainImage(out vec4 fragColor, in vec2 fragCoord) {
    fragColor = vec4(1.0, 0.0, 0.0 1.0);
}
"""


@pytest.fixture(scope="module")
def chromium():
    path = find_chromium()
    if path is None:
        reason = "no Chromium: SF_CHROMIUM unset or not executable, none of chromium, chromium-browser, google-chrome on PATH"
        print(reason)
        pytest.skip(reason)
    return path


def _pngs(out_dir):
    ramp = np.linspace(0, 255, 48, dtype=np.uint8)
    red = np.zeros((32, 48, 3), np.uint8)
    red[..., 0] = ramp
    imageio.imwrite(out_dir / "ramp.png", red)
    (out_dir / "sub").mkdir()
    imageio.imwrite(out_dir / "sub" / "inverse.png", 255 - red)
    return [{"src": "ramp.png", "caption": "red ramp"}, {"src": "sub/inverse.png", "caption": "its inverse"}]


def test_page_renders_images_and_shader(chromium, tmp_path):
    items = _pngs(tmp_path)
    index = write_index(tmp_path, [{"title": "Ramps", "items": items}], shader=SPHERE, shader_caption="a sphere")
    assert index == tmp_path / "index.html"
    report = check_page(index, screenshot=tmp_path / "shot.png", size=(800, 900), timeout=30)
    assert report.console_errors == []
    assert report.images == (2, 2)
    assert report.canvas == "rendered"
    assert report.canvas_std > 0.01
    assert report.screenshot == tmp_path / "shot.png"
    shot = imageio.imread(report.screenshot)
    assert shot.shape[:2] == (900, 800)
    assert shot.std() > 1.0
    assert 'id="scene-shader"' in report.dom


def test_broken_shader_is_reported(chromium, tmp_path):
    index = write_index(tmp_path, [], shader=BROKEN)
    report = check_page(index, timeout=30)
    assert report.canvas == "error"
    assert any("syntax error" in message for message in report.console_errors), report.console_errors
    # #line 1 in the page's header: errors point at the caller's line 3, not the wrapped source's
    assert any("0:3:" in message for message in report.console_errors), report.console_errors
    assert report.images == (0, 0)


def test_undecodable_image_is_counted_and_logged(chromium, tmp_path):
    imageio.imwrite(tmp_path / "good.png", np.full((8, 8, 3), 200, np.uint8))
    (tmp_path / "garbage.png").write_bytes(b"not a png")
    items = [{"src": "good.png", "caption": ""}, {"src": "garbage.png", "caption": ""}]
    report = check_page(write_index(tmp_path, [{"title": "Shots", "items": items}]), timeout=30)
    assert report.images == (1, 2)
    assert report.canvas == "absent"
    assert any("image failed to load: garbage.png" in message for message in report.console_errors)


def test_timeout_is_a_clear_error(chromium, tmp_path):
    with pytest.raises(RuntimeError, match="did not finish"):
        check_page(write_index(tmp_path, [], shader=SPHERE), timeout=0.01)


def test_missing_image_raises_and_writes_nothing(tmp_path):
    imageio.imwrite(tmp_path / "there.png", np.zeros((4, 4, 3), np.uint8))
    sections = [{"title": "Shots", "items": [{"src": "there.png", "caption": ""}, {"src": "gone.png", "caption": ""}]}]
    with pytest.raises(ValueError, match="gone.png"):
        write_index(tmp_path, sections)
    assert not (tmp_path / "index.html").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["there.png"]  # no temporary file left either


@pytest.mark.parametrize("src", ["../outside.png", "/tmp/abs.png", "clip.webm"])
def test_bad_sources_are_refused(tmp_path, src):
    with pytest.raises(ValueError, match="src|unsupported"):
        write_index(tmp_path, [{"title": "x", "items": [{"src": src, "caption": ""}]}])


def test_video_items_and_escaping(tmp_path):
    (tmp_path / "clip.mp4").write_bytes(b"")  # only its presence is checked
    html = write_index(
        tmp_path, [{"title": "A & B", "items": [{"src": "clip.mp4", "caption": "<drop>"}]}], title="t < u"
    ).read_text()
    assert '<video src="clip.mp4" autoplay loop muted playsinline></video>' in html
    assert "A &amp; B" in html and "&lt;drop&gt;" in html and "<title>t &lt; u</title>" in html
    assert 'id="scene-shader"' not in html and "<canvas" not in html


def test_missing_chromium_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("SF_CHROMIUM", str(tmp_path / "no-such-browser"))
    assert find_chromium() is None
    index = write_index(tmp_path, [])
    with pytest.raises(RuntimeError, match="SF_CHROMIUM"):
        check_page(index)
