"""Taichi runtime: one place that initialises Taichi and owns its arch.

Taichi compiles kernels only on the thread that called ``ti.init`` (see
DESIGN.md); :func:`init` records that thread so the fracture service can route
all Taichi work to it.
"""

from __future__ import annotations

import threading
from typing import Any

import taichi as ti

_ARCHES = {
    "cpu": lambda: ti.cpu,
    "gpu": lambda: ti.gpu,
    "cuda": lambda: ti.cuda,
    "vulkan": lambda: ti.vulkan,
    "metal": lambda: ti.metal,
    "opengl": lambda: ti.opengl,
}

_state: dict[str, Any] = {"arch": None, "thread": None, "generation": 0}


def init(arch: str = "cpu", *, offline_cache: bool = True, debug: bool = False, **kwargs: Any) -> str:
    """Initialise Taichi for sdf_fracture.

    Parameters
    ----------
    arch:
        ``"cpu"``, ``"gpu"`` (the best GPU backend available), ``"cuda"``,
        ``"vulkan"``, ``"metal"``, ``"opengl"`` or ``"auto"`` (a GPU when there
        is one, else the CPU).
    offline_cache:
        Keep compiled kernels on disk between processes.

    Returns the name of the arch Taichi actually runs on.  Calling it again
    re-initialises Taichi and drops every compiled kernel.
    """
    name = str(arch).lower()
    if name == "auto":
        name = "gpu"
    if name not in _ARCHES:
        raise ValueError(f"unknown arch {arch!r}: expected one of {sorted(_ARCHES) + ['auto']}")
    ti.init(
        arch=_ARCHES[name](),
        default_fp=ti.f32,
        offline_cache=offline_cache,
        debug=debug,
        log_level=ti.WARN,
        **kwargs,
    )
    actual = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    _state.update(arch=actual, thread=threading.get_ident(), generation=_state["generation"] + 1)
    return actual


def ensure_init() -> int:
    """Initialise on the CPU if nobody has; returns the init generation
    (kernels compiled under an older generation are gone)."""
    if _state["arch"] is None:
        init("cpu")
    return _state["generation"]


def current_arch() -> str | None:
    """The arch Taichi runs on, or None before initialisation."""
    return _state["arch"]


def taichi_thread() -> int | None:
    """Identity of the thread that initialised Taichi (the only one that may compile)."""
    return _state["thread"]
