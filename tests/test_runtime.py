"""Taichi's runtime as sdf_fracture sets it up: the cheap frontend snippets
still name the file, line and source of an error."""

import pytest
import taichi as ti
from taichi.lang import kernel_impl
from taichi.lang.ast import ast_transformer_utils as ast_utils

from sdf_fracture import runtime


def test_init_swaps_in_the_short_frontend_and_debug_puts_taichis_back():
    def swapped() -> bool:
        return (
            ast_utils.ASTTransformerContext.get_pos_info is runtime._short_pos_info
            and kernel_impl._get_tree_and_ctx is runtime._tree_and_ctx
        )

    assert swapped()
    runtime._fast_frontend(False)
    try:
        assert ast_utils.ASTTransformerContext.get_pos_info is runtime._TAICHI_FRONTEND["get_pos_info"]
        assert kernel_impl._get_tree_and_ctx is runtime._TAICHI_FRONTEND["get_tree_and_ctx"]
    finally:
        runtime._fast_frontend(True)
    assert swapped()


@ti.func
def _broken(x):
    return x + not_defined_anywhere  # noqa: F821 - the error under test


@ti.kernel
def _calls_broken(a: ti.f32) -> ti.f32:
    return _broken(a)


def test_a_compile_error_names_file_line_and_source():
    with pytest.raises(ti.TaichiNameError) as err:
        _calls_broken(1.0)
    msg = str(err.value)
    assert "test_runtime.py" in msg
    assert "in _broken:" in msg and "return x + not_defined_anywhere" in msg
    assert "in _calls_broken:" in msg
    assert 'Name "not_defined_anywhere" is not defined' in msg


def test_source_is_read_once_per_function():
    def f(x):
        return x + 1

    a = runtime._source(f)
    b = runtime._source(f)
    assert a == b and a[3].startswith("def f(x):")
    assert f in runtime._SOURCES
    a[1].append("mutated")  # callers get a copy of the lines
    assert runtime._source(f)[1] == b[1]


_RUN = """
import numpy as np
import sdf_fracture as sf
sf.init("cpu")
p = np.random.default_rng(0).uniform(-1, 1, (500, 3))
print("max error", float(np.abs(sf.csg_scene().evaluate(p, backend="taichi") - sf.csg_scene()(p)).max()))
"""


def test_a_corrupt_offline_cache_is_rebuilt_not_fatal(tmp_path):
    import hashlib
    import os
    import subprocess
    import sys

    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(tmp_path))

    def run():
        return subprocess.run([sys.executable, "-c", _RUN], env=env, capture_output=True, text=True, timeout=600)

    first = run()
    assert first.returncode == 0 and "max error" in first.stdout, first.stderr[-2000:]
    index = tmp_path / "ticache.tcb"
    digest = hashlib.sha256(index.read_bytes()).hexdigest()
    assert (tmp_path / runtime.CACHE_STAMP).read_text().strip() == digest  # stamped at exit
    # the index a process of ours left is opened without a probe
    assert runtime.check_cache(tmp_path)
    # a sound index no process of ours stamped (another Taichi program wrote it) is probed and kept
    (tmp_path / runtime.CACHE_STAMP).unlink()
    assert runtime.check_cache(tmp_path) and index.is_file()
    assert (tmp_path / runtime.CACHE_STAMP).read_text().strip() == digest
    # 64 flipped bytes in the index made Taichi 1.7 abort the process on its first compile
    data = bytearray(index.read_bytes())
    for i in range(len(data) // 3, min(len(data), len(data) // 3 + 64)):
        data[i] ^= 0xFF
    index.write_bytes(bytes(data))
    second = run()
    assert second.returncode == 0 and "max error" in second.stdout, second.stderr[-2000:]
    assert "could not be read" in second.stderr and "it is rebuilt" in second.stderr
    assert (tmp_path / runtime.CACHE_STAMP).read_text().strip() == hashlib.sha256(index.read_bytes()).hexdigest()
    assert float(second.stdout.split()[-1]) < 1e-5
