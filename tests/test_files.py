"""Atomic writes: the usual file mode, nothing left behind on failure."""

import os

import pytest

from sdf_fracture._files import atomic_write


def test_written_files_get_the_umask_mode(tmp_path):
    umask = os.umask(0o022)
    try:
        path = atomic_write(tmp_path / "a.bin", b"abc")
    finally:
        os.umask(umask)
    assert path.read_bytes() == b"abc"
    assert (path.stat().st_mode & 0o777) == 0o644


def test_failure_leaves_nothing(tmp_path):
    with pytest.raises(TypeError):
        atomic_write(tmp_path / "b.bin", "not bytes")
    assert list(tmp_path.iterdir()) == []
