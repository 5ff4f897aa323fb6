"""The fracture service: futures, a worker process, callbacks from poll()."""

import time

import numpy as np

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
        polls = []
        while not events:
            t = time.perf_counter()
            service.poll()
            polls.append(time.perf_counter() - t)
            time.sleep(0.01)
            assert time.perf_counter() - t0 < 300
        frac, seconds = fut.result()
    (ev,) = events
    assert len(ev.fragments) == len(frac.fragments) >= 4 and seconds > 0
    assert np.allclose(ev.point, (0.0, 0.0, 0.1)) and ev.energy == 5.0
    assert max(polls) < 0.1  # polling never waits for the worker
    # the result simulates straight away: its collision parts came from the worker
    assert len(frac.collision_parts) == len(frac.fragments)
    sim = sf.simulate(frac, 0.1, 30)
    assert sim.n_frames == 4
