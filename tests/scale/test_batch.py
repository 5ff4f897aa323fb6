"""Batches on local worker processes: results land whole, once, the same
bytes for the same jobs; reruns skip; a failing job is reported after its
retries; a worker killed mid-job loses nothing; bad manifests are refused."""

import json
import os
from pathlib import Path

import pytest

from sdf_fracture.cli import main
from sdf_fracture.scale import fracture_batch, load_manifest


def test_batch_of_eight_jobs(local_run):
    out, report = local_run
    assert [j["status"] for j in report.jobs[:8]] == ["done"] * 8
    for k in range(8):
        folder = out / f"job{k}"
        assert (folder / "summary.json").is_file() and (folder / "fragments.glb").is_file()
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["fragments"] == report.jobs[k]["fragments"] >= 1
        assert "timings_s" not in summary  # the summary's bytes do not depend on the run
    assert (out / "job1" / "animation.glb").is_file() and (out / "job1" / "poses.npz").is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging folder left
    assert "9 jobs: 8 done, 0 skipped, 1 failed" in report.table()


def test_same_jobs_same_bytes_and_reruns_skip(assets, local_run, tmp_path, jobs_of, files_of):
    out, _ = local_run
    again = fracture_batch(jobs_of(assets)[:3], tmp_path, workers=1, progress=False)
    assert not again.failed
    for k in range(3):
        assert files_of(tmp_path / f"job{k}") == files_of(out / f"job{k}")
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    rerun = fracture_batch(jobs_of(assets)[:3], tmp_path, workers=1, progress=False)
    assert [j["status"] for j in rerun.jobs] == ["skipped"] * 3
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before


def test_a_bad_job_is_reported_and_the_others_finish(local_run):
    out, report = local_run
    bad = report.failed
    assert [j["id"] for j in bad] == ["missing"] and bad[0]["tries"] == 2  # tried again, then reported
    assert "does not exist" in bad[0]["error"]
    assert not (out / "missing").exists()
    assert sum(j["status"] == "done" for j in report.jobs) == 8


def test_a_worker_killed_mid_job_loses_nothing(assets, tmp_path, jobs_of):
    events = []

    def on_event(kind, job_id, worker):
        events.append((kind, job_id))
        if kind == "started" and job_id == "job2" and ("lost", "job2") not in events:
            worker.kill()  # this job's worker dies while running it (the first time)

    report = fracture_batch(jobs_of(assets, 4), tmp_path, workers=2, progress=False, on_event=on_event)
    assert [j["status"] for j in report.jobs] == ["done"] * 4
    assert ("lost", "job2") in events
    assert sum(1 for e in events if e == ("done", "job2")) == 1  # once, not twice
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"job{k}" for k in range(4)]
    run = json.loads((tmp_path / "job2" / "run.json").read_text())
    assert run["lost_workers"] == 1 and run["tries"] == 1


def test_manifest_expands_seeds_and_impacts(assets, tmp_path):
    manifest = tmp_path / "m.json"
    entry = dict(
        id="ball",
        object="shape.py",
        pattern="pattern.py",
        resolution=16,
        seeds=[0, 1],
        impacts=[dict(point=[0, 0, 0.3], energy=5.0), dict(point=[0.2, 0, 0.2])],
    )
    for name in ("shape.py", "pattern.py"):
        (tmp_path / name).write_text((assets / name).read_text())
    manifest.write_text(json.dumps(dict(jobs=[entry])))
    jobs = load_manifest(manifest)
    assert [j.id for j in jobs] == ["ball-i0-s0", "ball-i0-s1", "ball-i1-s0", "ball-i1-s1"]
    assert jobs[2].impact == dict(point=[0.2, 0, 0.2]) and jobs[1].seed == 1
    assert Path(jobs[0].object) == tmp_path / "shape.py"


@pytest.mark.parametrize(
    "data, match",
    [
        ("{not json", "malformed JSON"),
        (json.dumps({"jobs": []}), "at least one job"),
        (json.dumps({"jobs": [{"id": "a", "object": "x.py"}]}), "missing 'pattern'"),
        (json.dumps({"jobs": [{"id": "a b", "object": "x.py", "pattern": "p.py"}]}), "job id 'a b'"),
        (json.dumps({"jobs": [{"id": "a", "object": "x.py", "pattern": "p.py", "colour": 1}]}), "unknown keys"),
        (json.dumps({"jobs": [{"id": "a", "object": "x.py", "pattern": "p.py", "outputs": ["video"]}]}), "outputs"),
        (
            json.dumps(
                {"jobs": [{"id": "a", "object": "x", "pattern": "p"}, {"id": "a", "object": "x", "pattern": "p"}]}
            ),
            "appears twice",
        ),
    ],
)
def test_bad_manifests_are_refused(tmp_path, data, match):
    m = tmp_path / "m.json"
    m.write_text(data)
    with pytest.raises(ValueError, match=match):
        load_manifest(m)
    out = tmp_path / "out"
    assert main(["batch", str(m), "--out", str(out)]) == 2
    assert not out.exists()  # nothing written


def test_cli_batch_and_an_unreachable_cluster(assets, tmp_path):
    m = tmp_path / "m.json"
    m.write_text(
        json.dumps(
            dict(
                jobs=[
                    dict(id="one", object=str(assets / "box.json"), pattern=str(assets / "pattern.py"), resolution=16)
                ]
            )
        )
    )
    out = tmp_path / "out"
    assert main(["batch", str(m), "--out", str(out), "--workers", "1"]) == 0
    assert (out / "one" / "fragments.glb").is_file() and (out / "batch.json").is_file()
    far = tmp_path / "far"
    assert main(["batch", str(m), "--out", str(far), "--ray", "127.0.0.1:1"]) == 2
    assert not far.exists()
    with pytest.raises(ValueError, match="workers"):
        fracture_batch(load_manifest(m), tmp_path / "w", workers=0)


def test_the_core_does_not_import_ray():
    import subprocess
    import sys

    code = "import sdf_fracture as sf, sdf_fracture.scale, sys; sf.fracture_batch; print('ray' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ | {})
    assert r.stdout.strip() == "False", r.stderr[-2000:]


def test_a_script_without_the_main_guard_is_told(tmp_path):
    import subprocess
    import sys

    import sdf_fracture as sf

    script = tmp_path / "noguard.py"
    script.write_text(
        "import sdf_fracture as sf\n"
        f"jobs = [sf.Job('a', 'csg', {str(Path(sf.__file__).parents[1] / 'patterns' / 'rock.py')!r}, resolution=16)]\n"
        f"sf.fracture_batch(jobs, {str(tmp_path / 'out')!r}, workers=1, progress=False)\n"
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode != 0 and 'needs the `if __name__ == "__main__":` guard' in r.stderr
    assert not (tmp_path / "out").exists()  # nothing left behind
