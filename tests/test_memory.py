"""Memory budgets: a need over what is available is refused with the figures
and what to lower; a need under it passes."""

import pytest

from sdf_fracture import _memory


def test_budget_refuses_over_and_passes_under(monkeypatch):
    monkeypatch.setattr(_memory, "available_bytes", lambda: 10 * 2**30)
    budget = _memory.HEADROOM * 10 * 2**30
    _memory.check_budget(0.99 * budget, "a request", "lower it")
    with pytest.raises(_memory.MemoryBudgetError) as err:
        _memory.check_budget(4.0 * budget, "meshing at 1000", "lower the resolution to about {scaled}", scale=1000)
    msg = str(err.value)
    assert "meshing at 1000 would need about 32.0 GiB" in msg and "8.0 GiB" in msg and "about 500" in msg
    assert isinstance(err.value, MemoryError) and isinstance(err.value, ValueError)


def test_available_memory_is_read():
    assert 2**26 < _memory.available_bytes() < 2**62
