"""The gallery: a small build loads in headless Chromium with no console
errors, every image present and the live WebGL2 canvas drawn."""

from pathlib import Path

import numpy as np
import pytest

from sdf_fracture.apps import browser, gallery


@pytest.fixture(scope="module")
def small_gallery(tmp_path_factory):
    out = tmp_path_factory.mktemp("gallery")
    cases = tuple(c for c in gallery.SHOWCASES if c.script in ("brick_wall.py", "clustered_rubble.py"))
    index = gallery.build_gallery(out, size=(96, 72), frames=3, spp=1, showcases=cases, meshes=False, progress=None)
    return out, index


def test_gallery_files_are_written(small_gallery):
    out, index = small_gallery
    assert index == out / "index.html"
    for name in ("patterns/brick_wall.png", "patterns/clustered_rubble.png", "break.gif", "collapse.gif", "scene.glsl"):
        assert (out / name).is_file(), name
    html = index.read_text()
    assert "mainImage" in html and "patterns/brick_wall.png" in html and "collapse.gif" in html
    assert not list(out.rglob("*.tmp*"))  # atomic writes leave nothing behind


def test_gallery_page_loads_cleanly_in_chromium(small_gallery, tmp_path):
    if browser.find_chromium() is None:
        pytest.skip("no chromium on PATH (apt-get install chromium)")
    out, index = small_gallery
    shot = tmp_path / "page.png"
    report = browser.check_page(index, screenshot=shot, timeout=120.0)
    assert report.console_errors == []
    loaded, total = report.images
    assert total >= 3 and loaded == total
    assert report.canvas == "rendered"
    assert report.canvas_std > 0.02  # the live shader drew a scene, not a flat colour
    import imageio.v3 as iio

    assert np.asarray(iio.imread(shot)).std() > 5


def test_bad_gallery_arguments(tmp_path):
    with pytest.raises(ValueError, match="frames"):
        gallery.build_gallery("unused", frames=1)
    # its inputs come from a folder it is given (or the working directory), never from beside the package
    with pytest.raises(FileNotFoundError, match="no patterns/ folder"):
        gallery.build_gallery(tmp_path / "out", source=tmp_path)
    assert not (tmp_path / "out").exists()


def test_the_committed_gallery_shows_the_benchmarks_current_plots():
    # the gallery copies benchmarks/results/*.png into gallery/bench; a bench
    # rerun without `make gallery` would leave the page showing stale plots
    root = gallery.source_dir(Path(__file__).resolve().parents[2])  # the checkout
    shown = sorted((root / "gallery" / "bench").glob("*.png"))
    if not shown:
        pytest.skip("no committed gallery")
    plots = sorted(p.name for p in (root / "benchmarks" / "results").glob("*.png"))
    assert [p.name for p in shown] == plots, "the gallery misses a benchmark plot: run `make gallery`"
    for p in shown:
        source = root / "benchmarks" / "results" / p.name
        assert source.is_file(), f"{p.name}: no such plot in benchmarks/results"
        assert p.read_bytes() == source.read_bytes(), f"gallery/bench/{p.name} is stale: run `make gallery`"
