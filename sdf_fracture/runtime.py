"""Taichi runtime: one place that initialises Taichi and owns its arch.

Taichi compiles kernels only on the thread that called ``ti.init``;
:func:`init` records that thread so the fracture service can route all Taichi
work to it.

Compile effort.  Taichi's own IR passes (control-flow optimisation at
``opt_level=1``, the "advanced" simplifications) cost more than LLVM on our
kernels, which inline whole SDF programs at many call sites.  Measured on 2
cores with ``python benchmarks/bench_speed.py --sections cold [--optimize
full]``, README's "Break something" in a new process with an empty Taichi
cache took 63.9 s with Taichi's passes and 14.5 s without; the same
fracture again in the process (cells, fragments, hulls) took 2.7 s with them
and 3.1-3.4 s without, within this machine's noise.  So
``optimize="fast-compile"`` is the default; ``"full"`` restores Taichi's
passes for long offline runs.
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

_OPTIMIZE = {
    "fast-compile": dict(opt_level=0, advanced_optimization=False),
    "full": dict(opt_level=1, advanced_optimization=True),
}

_state: dict[str, Any] = {"arch": None, "thread": None, "generation": 0}


def init(
    arch: str = "cpu",
    *,
    offline_cache: bool = True,
    debug: bool = False,
    optimize: str = "fast-compile",
    **kwargs: Any,
) -> str:
    """Initialise Taichi for sdf_fracture.

    Parameters
    ----------
    arch:
        ``"cpu"``, ``"gpu"`` (the best GPU backend available), ``"cuda"``,
        ``"vulkan"``, ``"metal"``, ``"opengl"`` or ``"auto"`` (a GPU when there
        is one, else the CPU).
    offline_cache:
        Keep compiled kernels on disk between processes.
    optimize:
        ``"fast-compile"`` (default: Taichi's IR optimisation passes off,
        about 3x faster first calls, same run time on our kernels) or
        ``"full"``.  ``opt_level`` / ``advanced_optimization`` in ``kwargs``
        override it.

    Returns the name of the arch Taichi actually runs on.  Calling it again
    re-initialises Taichi and drops every compiled kernel.
    """
    name = str(arch).lower()
    if name == "auto":
        name = "gpu"
    if name not in _ARCHES:
        raise ValueError(f"unknown arch {arch!r}: expected one of {sorted(_ARCHES) + ['auto']}")
    if optimize not in _OPTIMIZE:
        raise ValueError(f"unknown optimize {optimize!r}: expected one of {sorted(_OPTIMIZE)}")
    kwargs = {**_OPTIMIZE[optimize], **kwargs}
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
