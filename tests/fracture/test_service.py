"""The fracture service: futures, a worker process, callbacks from poll()."""

import time

import numpy as np
import pytest

import sdf_fracture as sf


def test_service_returns_futures_and_fires_callbacks():
    shape = sf.box((1.0, 1.0, 0.2))
    pattern = sf.voronoi(sf.uniform_seeds(8, (-0.5, -0.5, -0.1), (0.5, 0.5, 0.1), seed=1))
    events = []
    with sf.FractureService() as service:
        service.on_fracture(events.append)
        t0 = time.perf_counter()
        fut = service.submit(shape, pattern, sf.Impact((0.0, 0.0, 0.1), energy=5.0), resolution=24, rtol=1e-3)
        assert time.perf_counter() - t0 < 0.5  # returns at once
        polls = []  # the polls that found nothing ready (the one that delivers also unpickles the result)
        while not events:
            t = time.perf_counter()
            got = service.poll()
            if not got:
                polls.append(time.perf_counter() - t)
            time.sleep(0.01)
            assert time.perf_counter() - t0 < 300
        frac, seconds = fut.result()
    (ev,) = events
    assert len(ev.fragments) == len(frac.fragments) >= 4 and seconds > 0
    assert np.allclose(ev.point, (0.0, 0.0, 0.1)) and ev.energy == 5.0
    assert len(polls) > 5 and max(polls) < 0.1  # polling never waits for the worker
    # the result simulates straight away: its collision parts, rigid-body shapes
    # and cell polytopes (what the caller's physics and renderer use) came from the worker
    assert len(frac.collision_parts) == len(frac.fragments)
    assert len(frac._bodies) == 1 and len(next(iter(frac._bodies.values()))) == len(frac.fragments)
    assert "cell_polytopes" in frac.__dict__ and len(frac.cell_polytopes[1]) == len(frac.cell_ids)
    sim = sf.simulate(frac, 0.1, 30)
    assert sim.n_frames == 4


def test_a_failed_request_is_raised_once_and_does_not_block_the_others():
    shape = sf.sphere(0.5)
    pattern = sf.voronoi(sf.uniform_seeds(4, (-0.5,) * 3, (0.5,) * 3, seed=1))
    events = []
    with sf.FractureService(threads=1) as service:
        service.on_fracture(events.append)
        good = service.submit(shape, pattern, resolution=16, rtol=1e-2)
        bad = service.submit(shape, pattern, sf.Impact((3.0, 3.0, 3.0)), resolution=16, rtol=1e-2)
        good.result(timeout=300)
        bad.exception(timeout=300)
        with pytest.raises(ValueError, match="outside the object"):
            service.poll()
        # the good one was delivered before the error was raised, and nothing is left
        assert len(events) == 1 and events[0].request == 0
        assert service.poll() == [] and not service.busy


def test_warm_up_runs_a_coarse_fracture_of_the_same_structure_first():
    shape = sf.box((1.0, 1.0, 0.2))
    pattern = sf.voronoi(sf.uniform_seeds(8, (-0.5, -0.5, -0.1), (0.5, 0.5, 0.1), seed=1))
    with sf.FractureService() as service:
        warm = service.warm_up(shape, pattern)
        fut = service.submit(shape, pattern, sf.Impact((0.1, 0.0, 0.1)), resolution=24, rtol=1e-2)
        assert warm.result(timeout=300) > 0
        frac, _ = fut.result(timeout=300)
        assert len(frac.fragments) >= 4
        assert service.poll()[0].request == 0  # the warm-up is not an event
        with pytest.raises(ValueError, match="warm_up"):
            service.warm_up(shape, "not a pattern")


def test_a_killed_worker_fails_its_request_clearly_and_the_next_one_works():
    import os
    import signal

    shape = sf.sphere(0.5)
    pattern = sf.voronoi(sf.uniform_seeds(4, (-0.5,) * 3, (0.5,) * 3, seed=1))
    with sf.FractureService(threads=1) as service:
        doomed = service.submit(shape, pattern, resolution=16, rtol=1e-2)
        t0 = time.perf_counter()
        while not service._pool._processes:  # the worker is spawned with the first request
            time.sleep(0.01)
            assert time.perf_counter() - t0 < 60
        for pid in list(service._pool._processes):
            os.kill(pid, signal.SIGKILL)
        with pytest.raises(sf.WorkerDiedError, match="worker process died while it held request 0"):
            doomed.result(timeout=120)
        with pytest.raises(sf.WorkerDiedError):
            service.poll()  # reported there once too
        frac, seconds = service.submit(shape, pattern, resolution=16, rtol=1e-2).result(timeout=300)
        assert len(frac.fragments) >= 2 and seconds > 0 and service.restarts == 1
        assert [ev.request for ev in service.poll()] == [1]


def test_service_breaks_a_mesh_sdf_in_its_worker():
    import os

    pybullet_data = pytest.importorskip("pybullet_data")
    shape = sf.from_mesh(os.path.join(pybullet_data.getDataPath(), "bunny.obj"), 24)
    pattern = sf.voronoi(sf.seeds_in(shape, 6, seed=0))
    with sf.FractureService() as service:
        fut = service.submit(shape, pattern, resolution=24, rtol=1e-2, meshes=False)
        t0 = time.perf_counter()
        while not fut.done():
            service.poll()
            time.sleep(0.01)
            assert time.perf_counter() - t0 < 300
        frac, _ = fut.result()
    assert len(frac.fragments) >= 6
    assert abs(sum(f.volume for f in frac.fragments) / shape.grid.source.volume - 1) < 0.05


def test_warm_up_puts_what_the_worker_holds_out_of_the_collectors_sight():
    import gc
    import importlib

    service = importlib.import_module("sdf_fracture.fracture.service")
    shape = sf.box((1.0, 1.0, 0.2))
    pattern = sf.voronoi(sf.uniform_seeds(4, (-0.5, -0.5, -0.1), (0.5, 0.5, 0.1), seed=2))
    gc.unfreeze()
    try:
        assert gc.get_freeze_count() == 0
        assert service._warm_up(shape, pattern, None, dict(meshes=False)) > 0
        # a full collection in a request then scans only what requests made
        assert gc.get_freeze_count() > 1000
    finally:
        gc.unfreeze()
