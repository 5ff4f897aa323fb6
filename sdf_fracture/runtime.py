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

Frontend.  Before any pass, Taichi turns each kernel's Python into IR in every
new process, offline cache or not, and for every AST node it formats an
error-message snippet (the source line with a ``^^^`` marker, wrapped by
``textwrap``) whether or not an error comes: more than half of that step on our
meshing kernels.  Taichi also re-reads the source of a ``ti.func`` at each of
its call sites.  Unless ``debug=True``, :func:`init` swaps in a short snippet
(file, line, function and the line itself) and remembers each function's
source lines.  ``python benchmarks/bench_speed.py --sections frontend`` times
both on the README fracture's kernels: 2.55x less time in that step
(BENCHMARKS.md, "speed").

Offline cache.  Taichi 1.7 aborts the process on the first compile when its
cache index is corrupt (measured: 64 flipped bytes in ``ticache.tcb``,
``std::length_error``; a corrupt kernel file is recompiled).  A process of
ours records the digest of the index it leaves (``CACHE_STAMP``, written at
exit after Taichi's own write); at a process's first :func:`init`, an index
with another digest is opened in a child process first, and removed with the
cache's kernels if the child fails (:func:`check_cache`).
"""

from __future__ import annotations

import ast
import atexit
import hashlib
import logging
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import weakref
from pathlib import Path
from typing import Any

from taichi.lang import kernel_impl as _kernel_impl
from taichi.lang.ast import ast_transformer_utils as _ast_utils

from ._taichi import ti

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

_TAICHI_FRONTEND = dict(
    get_pos_info=getattr(_ast_utils.ASTTransformerContext, "get_pos_info", None),
    get_tree_and_ctx=getattr(_kernel_impl, "_get_tree_and_ctx", None),
    getsourcelines=getattr(_kernel_impl, "getsourcelines", None),
    getsourcefile=getattr(_kernel_impl, "getsourcefile", None),
    get_global_vars=getattr(_kernel_impl, "_get_global_vars", None),
)
_SOURCES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _short_pos_info(self, node) -> str:
    """Where an AST node is, for Taichi's error messages: file, line,
    function and the source line (Taichi's own adds a wrapped ``^^^`` marker
    line, formatted for every node of every kernel)."""
    line = node.lineno - 1
    text = self.src[line] if 0 <= line < len(self.src) else ""
    return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n{text}\n'


def _source(func) -> tuple[str, list[str], int, str]:
    """File, tab-expanded source lines, first line number and dedented text
    of ``func``, as Taichi reads them, once per function object."""
    try:
        hit = _SOURCES.get(func)
    except TypeError:  # not weakly referenceable
        hit = None
    if hit is None:
        file = _TAICHI_FRONTEND["getsourcefile"](func)
        lines, start = _TAICHI_FRONTEND["getsourcelines"](func)
        src = [textwrap.fill(line, tabsize=4, width=9999) for line in lines]
        hit = (file, tuple(src), start, textwrap.dedent("\n".join(src)))
        try:
            _SOURCES[func] = hit
        except TypeError:
            pass
    return hit[0], list(hit[1]), hit[2], hit[3]


def _tree_and_ctx(
    self,
    excluded_parameters=(),
    is_kernel=True,
    arg_features=None,
    args=None,
    ast_builder=None,
    is_real_function=False,
):
    """Taichi 1.7's ``_get_tree_and_ctx`` with the source read once per
    function (the tree is parsed anew: Taichi writes into it)."""
    file, src, start_lineno, text = _source(self.func)
    tree = ast.parse(text)
    tree.body[0].decorator_list = []
    global_vars = _TAICHI_FRONTEND["get_global_vars"](self.func)
    if is_kernel or is_real_function:
        # inject template parameters into globals
        for i in self.template_slot_locations:
            global_vars[self.arguments[i].name] = args[i]
    return tree, _ast_utils.ASTTransformerContext(
        excluded_parameters=excluded_parameters,
        is_kernel=is_kernel,
        func=self,
        arg_features=arg_features,
        global_vars=global_vars,
        argument_data=args,
        src=src,
        start_lineno=start_lineno,
        file=file,
        ast_builder=ast_builder,
        is_real_function=is_real_function,
    )


def _fast_frontend(enable: bool) -> None:
    """Swap Taichi's per-node error snippets and source reads for cheap
    ones (``enable``) or put Taichi's own back.  Only Taichi 1.7's frontend
    is known; with another one nothing is changed."""
    if None in _TAICHI_FRONTEND.values() or tuple(ti.__version__[:2]) != (1, 7):
        return
    _ast_utils.ASTTransformerContext.get_pos_info = _short_pos_info if enable else _TAICHI_FRONTEND["get_pos_info"]
    _kernel_impl._get_tree_and_ctx = _tree_and_ctx if enable else _TAICHI_FRONTEND["get_tree_and_ctx"]


CACHE_STAMP = "sdf_fracture.verified"
"""File beside Taichi's offline-cache index holding the digest of the index
a process of ours last wrote (or a probe last read without harm)."""
_CACHE_INDEX = "ticache.tcb"
_LOG = logging.getLogger("sdf_fracture.runtime")
_PROBE = """
import os, sys
import taichi as ti  # a script of its own: no package to import from
ti.init(arch=ti.cpu, offline_cache=True, offline_cache_file_path=sys.argv[1], log_level=ti.ERROR)
@ti.kernel
def probe(x: ti.i32) -> ti.i32:
    return x + 1
ok = probe(1) == 2
os._exit(0 if ok else 1)  # no cache dump: the probe leaves the cache as it found it
"""


def _cache_folder(kwargs: dict[str, Any]) -> Path:
    """Where Taichi keeps its offline cache for these ``ti.init`` arguments."""
    given = kwargs.get("offline_cache_file_path") or os.environ.get("TI_OFFLINE_CACHE_FILE_PATH")
    if given:
        return Path(given)
    home = os.environ.get("TI_CACHE_HOME")
    return (Path(home) if home else Path.home() / ".cache" / "taichi") / "ticache"


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_cache(folder: str | os.PathLike) -> bool:
    """Make Taichi's offline cache in ``folder`` safe to open: Taichi 1.7
    aborts the whole process (``std::length_error``) on the first compile
    when its index (``ticache.tcb``) is corrupt, so an index that no process
    of ours wrote (its digest is not the one in ``CACHE_STAMP``) is first
    opened in a child process; if the child fails, the cache's files are
    removed and Taichi rebuilds them.  Returns False when it removed them."""
    folder = Path(folder)
    index = folder / _CACHE_INDEX
    if not index.is_file():
        return True
    stamp = folder / CACHE_STAMP
    digest = _digest(index)
    if stamp.is_file() and stamp.read_text().strip() == digest:
        return True
    # a file, not ``python -c``: Taichi reads a kernel's source through inspect
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "probe.py"
        script.write_text(_PROBE)
        probe = subprocess.run([sys.executable, str(script), str(folder)], capture_output=True, timeout=600)
    if probe.returncode == 0:
        _write_stamp(folder, digest)
        return True
    _LOG.warning("the Taichi offline cache in %s could not be read (a corrupt index); it is rebuilt", folder)
    for f in [index, stamp, *folder.glob("T*.tic")]:
        f.unlink(missing_ok=True)
    return False


def _write_stamp(folder: Path, digest: str) -> None:
    from ._files import atomic_write

    try:
        atomic_write(folder / CACHE_STAMP, (digest + "\n").encode())
    except OSError:  # a read-only cache: the next start probes again
        pass


_STAMPING: dict[str, Path | None] = {"folder": None}
_CHECKED: set[str] = set()


def _stamp_at_exit() -> None:
    """Let Taichi write its cache now, then record its index as ours."""
    folder = _STAMPING["folder"]
    try:
        ti.reset()
    except Exception:  # noqa: BLE001 - exiting: nothing to report to
        return
    if folder is not None and (folder / _CACHE_INDEX).is_file():
        _write_stamp(folder, _digest(folder / _CACHE_INDEX))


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
    _fast_frontend(not debug)
    if offline_cache:
        folder = _cache_folder(kwargs)
        if str(folder) not in _CHECKED:  # once a process: later writes of the index are this process's own
            check_cache(folder)
            _CHECKED.add(str(folder))
    ti.init(
        arch=_ARCHES[name](),
        default_fp=ti.f32,
        offline_cache=offline_cache,
        debug=debug,
        log_level=ti.WARN,
        **kwargs,
    )
    actual = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    if offline_cache:
        if _STAMPING["folder"] is None:
            atexit.register(_stamp_at_exit)
        elif (_STAMPING["folder"] / _CACHE_INDEX).is_file():
            # re-initialising wrote the last program's cache: that index is ours too
            _write_stamp(_STAMPING["folder"], _digest(_STAMPING["folder"] / _CACHE_INDEX))
        _STAMPING["folder"] = Path(ti.lang.impl.current_cfg().offline_cache_file_path)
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
