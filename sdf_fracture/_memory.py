"""Memory budgets: refuse a request that would not fit before it allocates.

Each stage that grows with its inputs estimates what it needs from what it
knows before the big allocations (the meshing lattice: its kept sub-blocks
after culling) and calls :func:`check_budget`, which compares it with the
memory the machine has available now and raises :class:`MemoryBudgetError`
naming the need, the memory there is and what to lower.
"""

from __future__ import annotations

import os

HEADROOM = 0.8
"""Fraction of the available memory a request may plan to use (the rest is
left to the process's other arrays and the system)."""


class MemoryBudgetError(MemoryError, ValueError):
    """A request would need more memory than the machine has available; it
    was refused before allocating.  A ``MemoryError`` that is also a
    ``ValueError`` (the request's size is the bad input)."""


def available_bytes() -> int:
    """Memory available to new allocations now (bytes): Linux's
    ``MemAvailable``, else free physical pages."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 62  # unknown: do not refuse


def gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB"


def check_budget(
    need: float, what: str, advice: str, scale: float | None = None, per_item: float | None = None
) -> None:
    """Raise :class:`MemoryBudgetError` when ``need`` bytes exceed
    ``HEADROOM`` of :func:`available_bytes`; ``what`` names the request,
    ``advice`` what to lower.  ``advice`` may use ``{scaled}``: ``scale`` (a
    quantity the need grows with the square of, such as a resolution)
    times the square root of the share of the need that fits; and ``{fit}``:
    how many items of ``per_item`` bytes fit (a need linear in a count)."""
    budget = HEADROOM * available_bytes()
    if need <= budget:
        return
    fraction = (budget / need) ** 0.5
    raise MemoryBudgetError(
        f"{what} would need about {gib(need)}, but {gib(budget)} of memory is available to it "
        f"({gib(available_bytes())} free); "
        + advice.format(
            scaled=int(scale * fraction) if scale else None, fit=int(budget / per_item) if per_item else None
        )
    )
