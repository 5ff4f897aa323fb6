"""Writing files atomically: a failed write leaves the old file (or none),
and a set of files written together lands whole or not at all."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np


def read_image(path: str | os.PathLike, what: str) -> np.ndarray:
    """The image at ``path`` (any format imageio reads) as an array;
    ValueError naming ``what`` when the file is missing or unreadable."""
    import imageio.v3 as iio

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} {str(path)!r} does not exist")
    try:
        return iio.imread(path)
    except Exception as exc:  # imageio raises many types for bad files
        raise ValueError(f"cannot read {what} {str(path)!r}: {exc}") from None


def load_script(path: str | os.PathLike, name: str):
    """Run the Python file at ``path`` and return its ``name`` (called, if
    callable): a scene script's ``shape()``; FileNotFoundError if there is
    no file, ValueError if it defines no ``name``."""
    import importlib.util

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    spec = importlib.util.spec_from_file_location(f"sdf_fracture_user_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    obj = getattr(module, name, None)
    if obj is None:
        raise ValueError(f"{path} defines no {name!r}")
    return obj() if callable(obj) else obj


def atomic_write(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder
    and an atomic rename; the temporary file is removed on any failure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file private (0600); give it the usual mode
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


@contextlib.contextmanager
def staged_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """Write a set of files into ``folder`` all or none: the block writes
    into the staging folder this yields (a hidden folder inside ``folder``);
    when it ends, each staged file replaces its namesake in ``folder``.  If
    the block fails or is interrupted (``KeyboardInterrupt`` included),
    the staging folder is removed and ``folder`` is as it was (a folder this
    created is removed again).  Ctrl-C while the files move in waits until
    they are all in."""
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=folder, prefix=".staging-"))
    landed = False
    try:
        yield stage
        with _no_interrupt():
            for f in sorted(p for p in stage.rglob("*") if p.is_file()):
                target = folder / f.relative_to(stage)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(f, target)
        landed = True
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if created and not landed:
            with contextlib.suppress(OSError):
                folder.rmdir()


@contextlib.contextmanager
def _no_interrupt() -> Iterator[None]:
    """Hold back SIGINT (main thread only) until the block is done, then
    raise the ``KeyboardInterrupt`` it would have."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = signal.signal(signal.SIGINT, lambda sig, frame: got.append(sig))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if got:
        raise KeyboardInterrupt
