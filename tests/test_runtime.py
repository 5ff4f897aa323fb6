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
