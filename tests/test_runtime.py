"""Taichi's runtime as sdf_fracture sets it up: the cheap frontend snippets
still name the file, line and source of an error."""

import pytest
import taichi as ti
from taichi.lang.ast import ast_transformer_utils as ast_utils

from sdf_fracture import runtime


def test_init_swaps_in_the_short_error_snippets_and_debug_puts_taichis_back():
    assert ast_utils.ASTTransformerContext.get_pos_info is runtime._short_pos_info
    runtime._fast_frontend(False)
    try:
        assert ast_utils.ASTTransformerContext.get_pos_info is runtime._TAICHI_FRONTEND["get_pos_info"]
    finally:
        runtime._fast_frontend(True)
    assert ast_utils.ASTTransformerContext.get_pos_info is runtime._short_pos_info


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


def test_source_lines_are_read_once_per_function():
    def f(x):
        return x + 1

    a = runtime._cached_sourcelines(f)
    b = runtime._cached_sourcelines(f)
    assert a == b and a[0][0].strip().startswith("def f")
    assert f in runtime._SOURCES
    a[0].append("mutated")  # callers get a copy
    assert runtime._cached_sourcelines(f)[0] == b[0]
