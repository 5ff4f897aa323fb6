"""The mesh rasteriser of the gallery (apps/meshview.py) and its user-mesh entry."""

import numpy as np
import pytest
import trimesh

from sdf_fracture.apps import gallery, meshview
from sdf_fracture.backends import gl

GL_OK, GL_REASON = gl.gl_available()
pytestmark = pytest.mark.skipif(not GL_OK, reason=f"no headless GL 3.3 (EGL): {GL_REASON}")


def test_texture_lands_where_its_uvs_say():
    quad = trimesh.Trimesh([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], [[0, 1, 2], [0, 2, 3]], process=False)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    tex = np.zeros((8, 8, 3), np.uint8)
    tex[:, :4] = (255, 0, 0)  # u < 0.5: red
    tex[:, 4:] = (0, 0, 255)  # u > 0.5: blue
    img = meshview.render_parts(
        [dict(vertices=quad.vertices, faces=quad.faces, uv=uv, texture=tex)],
        (64, 48),
        eye=(0.0, -6.0, 0.0),
        target=(0.0, 0.0, 0.0),
    )
    left, right = img[24, 22].astype(int), img[24, 42].astype(int)
    assert left[0] > left[2] + 40, left
    assert right[2] > right[0] + 40, right


def test_mesh_showcase_renders_the_textured_duck():
    img, caption = gallery.mesh_showcase((96, 72), cells=4, resolution=24)
    assert img.shape == (72, 96, 3) and "fragments" in caption
    sky = np.asarray(img[0, 0], int)
    assert np.mean(np.abs(img.astype(int) - sky).sum(axis=2) > 30) > 0.05  # something was drawn
