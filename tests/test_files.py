"""Atomic writes: the usual file mode, nothing left behind on failure."""

import errno
import os

import pytest

from sdf_fracture import _files as files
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


class _FailingFile:
    """A file that takes half the bytes, then fails as ``exc`` says."""

    def __init__(self, fh, exc):
        self.fh, self.exc = fh, exc

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.fh.close()

    def write(self, data):
        self.fh.write(data[: len(data) // 2])
        raise self.exc


@pytest.mark.parametrize(
    "exc",
    [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()],
    ids=["disk full", "interrupted"],
)
def test_a_write_that_fails_midway_keeps_the_old_file(tmp_path, monkeypatch, exc):
    target = atomic_write(tmp_path / "c.bin", b"old contents")
    real = os.fdopen
    monkeypatch.setattr(files.os, "fdopen", lambda fd, mode: _FailingFile(real(fd, mode), exc))
    with pytest.raises(type(exc)):
        atomic_write(target, b"new contents, longer than the old")
    assert target.read_bytes() == b"old contents"
    assert [p.name for p in tmp_path.iterdir()] == ["c.bin"]


def test_a_read_only_destination_keeps_the_old_file(tmp_path, monkeypatch):
    target = atomic_write(tmp_path / "d.bin", b"old")

    def refuse(src, dst):
        raise OSError(errno.EROFS, "Read-only file system", str(dst))

    monkeypatch.setattr(files.os, "replace", refuse)
    with pytest.raises(OSError, match="Read-only"):
        atomic_write(target, b"new")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["d.bin"]


def test_a_staged_set_lands_whole_or_not_at_all(tmp_path):
    out = tmp_path / "out"
    with files.staged_folder(out) as stage:
        atomic_write(stage / "a.txt", b"1")
        atomic_write(stage / "sub" / "b.txt", b"2")
        assert not (out / "a.txt").exists()  # nothing lands before the block ends
    assert (out / "a.txt").read_bytes() == b"1" and (out / "sub" / "b.txt").read_bytes() == b"2"
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "sub"]  # no staging folder left
    with pytest.raises(KeyboardInterrupt):
        with files.staged_folder(out) as stage:
            atomic_write(stage / "a.txt", b"new")
            raise KeyboardInterrupt
    assert (out / "a.txt").read_bytes() == b"1" and sorted(p.name for p in out.iterdir()) == ["a.txt", "sub"]
    fresh = tmp_path / "fresh"
    with pytest.raises(OSError):
        with files.staged_folder(fresh) as stage:
            raise OSError(errno.ENOSPC, "No space left on device")
    assert not fresh.exists()  # a folder it made for a failed set goes again
