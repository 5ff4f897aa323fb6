"""Batches on a local Ray cluster started by the test: the same bytes as the
local run, an actor killed mid-batch loses and duplicates no job, a bad
job is reported while the others finish."""

import json

import pytest

from sdf_fracture.scale import Job, fracture_batch

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, object_store_memory=80 * 2**20, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def ray_run(cluster, assets, jobs_of, tmp_path_factory):
    out = tmp_path_factory.mktemp("ray")
    events = []

    def on_event(kind, job_id, worker):
        events.append((kind, job_id))
        if kind == "started" and job_id == "job2" and ("lost", "job2") not in events:
            worker.kill()  # the actor running job2 dies mid-job, the first time

    jobs = jobs_of(assets) + [Job("missing", str(assets / "nope.py"), str(assets / "pattern.py"))]
    report = fracture_batch(jobs, out, "auto", workers=2, progress=False, on_event=on_event)
    return out, report, events


def test_ray_batch_matches_the_local_run_byte_for_byte(ray_run, local_run, files_of):
    out, report, _ = ray_run
    local, _ = local_run
    assert report.backend == "ray"
    for k in range(8):
        assert files_of(out / f"job{k}") == files_of(local / f"job{k}"), f"job{k}"


def test_killed_actor_loses_and_duplicates_nothing(ray_run):
    out, report, events = ray_run
    assert ("lost", "job2") in events
    assert [e for e in events if e[0] == "done"].count(("done", "job2")) == 1
    assert sorted(p.name for p in out.iterdir()) == [f"job{k}" for k in range(8)]
    assert json.loads((out / "job2" / "run.json").read_text())["lost_workers"] == 1


def test_bad_job_reported_on_ray(ray_run):
    _, report, _ = ray_run
    assert [j["id"] for j in report.failed] == ["missing"]
    assert sum(j["status"] == "done" for j in report.jobs) == 8


def test_a_rerun_on_ray_after_an_interruption_skips_finished_jobs(
    cluster, assets, jobs_of, local_run, tmp_path, files_of
):
    # the caller dies (here: an exception from its callback) once the first job is written,
    # with the other still running on its actor; the rerun skips the written one only
    jobs = jobs_of(assets)[:2]

    def stop(kind, job_id, worker):
        if kind == "done":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fracture_batch(jobs, tmp_path, "auto", workers=2, progress=False, on_event=stop)
    written = sorted(p.name for p in tmp_path.iterdir())
    assert len(written) == 1  # whole job folders only, no half-written one
    rerun = fracture_batch(jobs, tmp_path, "auto", workers=1, progress=False)
    status = {j["id"]: j["status"] for j in rerun.jobs}
    assert status[written[0]] == "skipped" and sorted(status.values()) == ["done", "skipped"]
    local, _ = local_run
    for job in jobs:
        assert files_of(tmp_path / job.id) == files_of(local / job.id)
