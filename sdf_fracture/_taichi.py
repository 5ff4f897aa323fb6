"""Taichi as the package's kernel modules import it (``from .._taichi import ti``).

Every ``@ti.func`` and ``@ti.kernel`` asks, when it decorates, whether it
sits in a class body: Taichi 1.7 reads the caller's source line with
``inspect.getframeinfo``, which looks the frame's module up by scanning
``sys.modules`` (some 2 ms a decorator with numpy, scipy and trimesh loaded;
about 0.4 s of a new process's imports for our ~160 decorators).  Importing
Taichi from here first puts in the same test read straight from
``linecache`` (the line ``getframeinfo`` returns, from the same cache), so
the decorators decide the same, cheaply.  Other Taichi versions are left as
they are.
"""

from __future__ import annotations

import linecache
import sys

import taichi as ti
from taichi.lang import kernel_impl as _kernel_impl

_TAICHI_INSIDE_CLASS = getattr(_kernel_impl, "_inside_class", None)
_PATTERNS = getattr(_kernel_impl, "_KERNEL_CLASS_STACKFRAME_STMT_RES", None)


def _inside_class(level_of_class_stackframe: int) -> bool:
    """Taichi's test (is the frame ``level_of_class_stackframe`` above this
    call a class body?) without ``inspect``: the frame's current line from
    ``linecache``, matched against Taichi's own patterns."""
    try:
        frame = sys._getframe(level_of_class_stackframe)
    except ValueError:  # no such frame
        return False
    line = linecache.getline(frame.f_code.co_filename, frame.f_lineno, frame.f_globals).strip()
    return any(p.match(line) for p in _PATTERNS)


if _TAICHI_INSIDE_CLASS is not None and _PATTERNS is not None and tuple(ti.__version__[:2]) == (1, 7):
    _kernel_impl._inside_class = _inside_class

__all__ = ["ti"]
