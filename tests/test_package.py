"""The top-level package: lazy imports, every public name, no shadowing."""

import subprocess
import sys

import pytest

import sdf_fracture as sf


def test_import_loads_no_heavy_dependency():
    code = (
        "import sys, sdf_fracture\n"
        "print(sorted(m for m in ('taichi', 'trimesh', 'pybullet', 'scipy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_public_name_resolves_and_submodules_do_not_shadow_them():
    import sdf_fracture.fracture.pipeline  # noqa: F401 - sets the subpackage on its parent

    for name in sf.__all__:
        assert getattr(sf, name) is not None, name
    assert callable(sf.fracture) and sf.fracture.__name__ == "fracture"
    assert sf.__all__ == sorted(sf.__all__) and "fracture" in dir(sf)
    assert sf.scenes.CSG_SCENE_VOLUME > 0  # a submodule by attribute
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = sf.no_such_name
