"""Sphere-tracing steps and bracketed root finding along rays, shared by the
tracing kernels (``trace.py``'s intervals and hits, ``mass.py``'s moments).

Illinois regula falsi kept at least ``tol / 2`` inside the bracket, with a
bisection every fourth step: a crossing of an SDF needs a few evaluations
(a linear one, such as a Voronoi wall, one secant step), and the bracket
always shrinks to ``tol``.

(No ``from __future__ import annotations`` here: Taichi reads the
``ti.template()`` annotations at compile time.)
"""

from .._taichi import ti


@ti.func
def root_guess(lo, hi, flo, fhi, n, tol):
    """The next point of the bracket ``[lo, hi]`` (values ``flo``, ``fhi``)
    after ``n`` steps: the regula-falsi point kept ``tol / 2`` inside, the
    midpoint every fourth step."""
    m = 0.5 * (lo + hi)
    if n % 4 != 3 and fhi != flo:
        m = (lo * fhi - hi * flo) / (fhi - flo)
        m = ti.min(ti.max(m, lo + 0.5 * tol), hi - 0.5 * tol)
    return m


@ti.func
def root_update(same, m, fm, lo, hi, flo, fhi, last):
    """The bracket after sampling ``fm`` at ``m`` (``same``: on the side of
    ``lo``), with Illinois' halving of the end kept twice running;
    ``last`` says which end moved (-1 lo, 1 hi, 0 none yet)."""
    if same:
        lo, flo = m, fm
        if last == -1:
            fhi *= 0.5
        last = -1
    else:
        hi, fhi = m, fm
        if last == 1:
            flo *= 0.5
        last = 1
    return lo, hi, flo, fhi, last


def bracketed_root(sample):
    """A ``ti.func`` ``root(o, d, prm, a, b, fa, fb, key, tol) -> (lo, hi,
    evaluations)`` narrowing ``[a, b]`` along ``o + t d`` to width ``tol``.

    ``sample(p, prm, key) -> (on_a_side, value)`` says whether ``p`` is on
    the side of ``a`` and gives a value signed like ``fa`` there and like
    ``fb`` (the other sign) beyond the crossing."""

    @ti.func
    def root(o, d, prm: ti.template(), a, b, fa, fb, key, tol):
        lo, hi, flo, fhi = a, b, fa, fb
        n = 0
        last = 0
        while hi - lo > tol and n < 200:
            m = root_guess(lo, hi, flo, fhi, n, tol)
            same, fm = sample(o + m * d, prm, key)
            n += 1
            lo, hi, flo, fhi, last = root_update(same, m, fm, lo, hi, flo, fhi, last)
        return lo, hi, n

    return root


def sign_sampler(f):
    """Sampler for a surface crossing of the SDF ``f``; ``key``: whether the
    ``a`` end is inside."""

    @ti.func
    def sample(p, prm: ti.template(), key):
        v = f(p, prm)
        return (v < 0) == key, v

    return sample


def cell_sampler(g):
    """Sampler for a wall of the pattern ``g`` (value: cell id, wall
    distance); ``key``: the id of the cell at the ``a`` end.  The value is
    the wall distance, negated outside that cell."""

    @ti.func
    def sample(p, prm: ti.template(), key):
        c = g(p, prm)
        same = c[0] == key
        return same, ti.select(same, c[1], -c[1])

    return sample


def march_step(f):
    """A ``ti.func`` ``step(o, d, prm, t, t_eval, v, inside, first, tol) ->
    (v_next, inside_next, crossed, tc, evaluations)``: one sphere-tracing
    step of the SDF ``f`` along ``o + t d``, the one place a kernel's loop
    evaluates ``f`` (each call site inlines the whole SDF).

    It evaluates ``f`` at ``t_eval``.  On the ``first`` step it only reads
    the side; after that, when the side differs from ``inside`` (the side at
    ``t``, where ``f`` was ``v``), it brackets the crossing between ``t`` and
    ``t_eval`` to ``tol`` and returns its middle ``tc`` (``crossed``).  The
    next ``t_eval`` is :func:`next_eval`'s."""
    root = bracketed_root(sign_sampler(f))

    @ti.func
    def step(o, d, prm: ti.template(), t, t_eval, v, inside, first, tol):
        v_next = f(o + t_eval * d, prm)
        now = v_next < 0
        crossed = False
        tc = t_eval
        n = 1
        if not first and now != inside:
            lo, hi, nb = root(o, d, prm, t, t_eval, v, v_next, inside, tol)
            tc = 0.5 * (lo + hi)
            n += nb
            crossed = True
        return v_next, now, crossed, tc, n

    return step


@ti.func
def next_eval(t, v, inv_l, min_step, t_max):
    """Where a sphere-tracing step from ``t`` (SDF value ``v``, Lipschitz
    bound ``1 / inv_l``) evaluates next: ``|v| / L`` further, at least
    ``min_step``, at most ``t_max``."""
    return ti.min(t + ti.max(ti.abs(v) * inv_l, min_step), t_max)
