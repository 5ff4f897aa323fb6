"""One huge object split across workers: the merged fracture is the one a
single process computes (fragments, volumes, meshes, seams, bonds)."""

import pickle

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.scale import groups as groups_mod
from sdf_fracture.scale import split
from sdf_fracture.scale.groups import GroupTask, spatial_groups
from sdf_fracture.scale.split import fracture_split


def _same(one, two, bonds: bool = True) -> int:
    """Assert that two fractures have the same fragments (and bonds), bit for bit."""
    fa, fb = one.fragments, two.fragments
    assert len(fa) == len(fb)
    for x, y in zip(fa, fb, strict=True):
        assert (x.index, x.cell, x.island, x.detached) == (y.index, y.cell, y.island, y.detached)
        assert x.volume == y.volume and x.mass == y.mass
        assert np.array_equal(x.center_of_mass, y.center_of_mass)
        assert np.array_equal(x.mass_properties.inertia, y.mass_properties.inertia)
        assert np.array_equal(x.mesh.vertices, y.mesh.vertices) and np.array_equal(x.mesh.faces, y.mesh.faces)
        for name in ("material", "neighbor", "uv"):
            assert np.array_equal(getattr(x, name), getattr(y, name)), (x.index, name)
        assert x.source[2] == y.source[2]
    if bonds:
        ba, bb = one.bonds, two.bonds
        assert [(b.a, b.b, b.area) for b in ba] == [(b.a, b.b, b.area) for b in bb]
        assert all(np.array_equal(p.center, q.center) for p, q in zip(ba, bb, strict=True))
    return len(fa)


def test_2000_cells_over_two_workers_match_one_process():
    shape = sf.csg_scene()
    seeds = np.random.default_rng(5).uniform(-0.75, 0.75, (2000, 3))
    kw = dict(resolution=64, rtol=1e-2)
    one = sf.fracture(shape, sf.voronoi(seeds), **kw)
    two = fracture_split(shape, sf.voronoi(seeds), workers=2, progress=False, **kw)
    # identical meshes and neighbours make identical bonds (the smaller split below compares them too)
    fragments = _same(one, two, bonds=False)
    assert fragments > 900
    assert np.array_equal(one.cells.volume, two.cells.volume)
    assert one.remeshed == two.remeshed and one.remeshed["cells"]  # cells too thin for the lattice too
    assert two.timings["groups"] == 2 and len(two.timings["group_s"]) == 2
    # the seams between the two groups are shared: cut faces of one group's fragments facing a
    # cell of the other, the very triangles one process gives (the bonds are built from them;
    # the traced split below and bench_split.py compare the bonds themselves)
    groups = spatial_groups(groups_mod.cell_centres(two), 2)
    side = np.zeros(len(two.cell_ids), int)
    side[groups[1]] = 1
    kept = {int(c): i for i, c in enumerate(two.cell_ids)}
    across = sum(
        int(np.sum((fr.neighbor >= 0) & (side[np.maximum(fr.neighbor, 0)] != side[kept[fr.cell]])))
        for fr in two.fragments
    )
    assert across > 500


def test_a_traced_object_and_a_partial_fracture_in_this_process():
    # a torus is sphere traced: the caller estimates every cell once and the
    # groups get their rows; partial fracture detaches the same fragments
    shape = sf.torus(0.8, 0.3)
    seeds = np.random.default_rng(2).uniform(-1, 1, (60, 3)) * [1.1, 1.1, 0.35]
    hit = sf.Impact((0.8, 0.0, 0.3), (0, 0, -1))
    kw = dict(resolution=32, rtol=1e-2, partial_radius=0.5)
    one = sf.fracture(shape, sf.voronoi(seeds), hit, **kw)
    two = fracture_split(shape, sf.voronoi(seeds), hit, groups=3, workers=0, progress=False, **kw)
    _same(one, two)
    assert 0 < sum(f.detached for f in two.fragments) < len(two.fragments)
    assert two.glued_clusters() == one.glued_clusters()


class _FlakyPool:
    """A pool whose first run of each task loses its worker, and whose task
    ``bad`` always fails."""

    def __init__(self):
        self.runs: list[str] = []
        self.pending: list = []

    def idle(self):
        return True

    def busy(self):
        return bool(self.pending)

    def submit(self, task):
        self.runs.append(task.id)
        first = self.runs.count(task.id) == 1
        outcome = ("lost", None) if first else ("error", "boom") if task.id == "bad" else ("ok", (task.payload, {}))
        self.pending.append((task, None, outcome))

    def wait(self):
        out, self.pending = self.pending, []
        return out

    def close(self):
        pass


def test_a_lost_group_runs_again_and_a_failing_one_is_reported():
    pool = _FlakyPool()
    good = GroupTask("good", pickle.dumps(dict(x=1)))
    assert split._drive(pool, [good], retries=1, progress=False) == {"good": dict(x=1)}
    assert pool.runs == ["good", "good"]  # lost once, not counted as a try
    pool = _FlakyPool()
    pool.submit = lambda task: pool.pending.append((task, None, ("lost", None)))  # it kills every worker
    with pytest.raises(RuntimeError, match="lost its worker 4 times"):
        split._drive(pool, [good], retries=1, progress=False)
    pool = _FlakyPool()
    with pytest.raises(RuntimeError, match="bad failed 2 times: boom"):
        split._drive(pool, [GroupTask("bad", b"")], retries=1, progress=False)
    assert pool.runs == ["bad"] * 3


def test_bad_input_is_refused_before_any_work():
    shape, pattern = sf.sphere(0.5), sf.voronoi(sf.uniform_seeds(8, (-0.5,) * 3, (0.5,) * 3, seed=1))
    with pytest.raises(ValueError, match="meshes=False"):
        fracture_split(shape, pattern, meshes=False)
    with pytest.raises(ValueError, match="workers"):
        fracture_split(shape, pattern, workers=-1)
    with pytest.raises(ValueError, match="groups"):
        fracture_split(shape, pattern, groups=0)
    with pytest.raises(ValueError, match="meshes=False"):
        fracture_split(shape, pattern, meshes=np.False_)
    with pytest.raises(ValueError, match="resolution"):
        fracture_split(shape, pattern, resolution=2, workers=0)
    with pytest.raises(ValueError, match="workers=0"):
        fracture_split(shape, pattern, cluster="127.0.0.1:9", workers=0)
    with pytest.raises(ValueError, match="cannot reach the Ray cluster"):
        fracture_split(shape, pattern, cluster="127.0.0.1:9", workers=1)
    # a group whose cells all miss the object (the corners of a sphere's box) is no error
    four = sf.voronoi(np.array([[0.2, 0.2, 0.2], [-0.3, 0.0, 0.0], [0.0, -0.3, 0.1], [0.49, 0.49, 0.49]]))
    a = sf.fracture(shape, four, resolution=24, rtol=1e-2)
    b = fracture_split(shape, four, resolution=24, rtol=1e-2, groups=4, workers=0, progress=False)
    assert a.cells.empty[3] and _same(a, b) == 3
    # seeds far off: one cell holds the whole object, one group however many are asked for
    far = sf.voronoi(sf.uniform_seeds(4, (5, 5, 5), (6, 6, 6), seed=1))
    one = fracture_split(shape, far, resolution=24, groups=3, workers=0, progress=False)
    assert len(one.fragments) == 1 and one.timings["groups"] == 1
