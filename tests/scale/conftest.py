"""Fixtures shared by the batch tests: small assets, jobs on them and one local run."""

import json
from pathlib import Path

import pytest

import sdf_fracture as sf
from sdf_fracture.scale import Job, fracture_batch

SHAPE = """
import sdf_fracture as sf
def shape():
    return sf.sphere(0.5) & sf.box(0.8)
"""

PATTERN = """
import sdf_fracture as sf
def pattern(n=4, seed=0):
    return sf.voronoi(sf.uniform_seeds(n, (-0.4, -0.4, -0.4), (0.4, 0.4, 0.4), seed=seed))
"""


def _small_jobs(d: Path, n: int = 8) -> list[Job]:
    """``n`` small jobs: half from a script, half from an SDF JSON; one asks for a simulation."""
    jobs = []
    for k in range(n):
        obj = d / ("shape.py" if k % 2 == 0 else "box.json")
        outputs = ("meshes", "simulation") if k == 1 else ("meshes",)
        jobs.append(
            Job(
                f"job{k}",
                str(obj),
                str(d / "pattern.py"),
                params=dict(n=3 + k % 3),
                resolution=16,
                seed=k,
                outputs=outputs,
                seconds=0.2,
            )
        )
    return jobs


def _files_of(folder: Path) -> dict[str, bytes]:
    """Every result file's bytes but run.json (where and when it ran)."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in ("run.json", "batch.json")
    }


@pytest.fixture(scope="session")
def assets(tmp_path_factory):
    d = tmp_path_factory.mktemp("assets")
    (d / "shape.py").write_text(SHAPE)
    (d / "pattern.py").write_text(PATTERN)
    (d / "box.json").write_text(json.dumps(sf.patterns.io.to_json(sf.box(0.6))))
    return d


@pytest.fixture(scope="session")
def jobs_of():
    return _small_jobs


@pytest.fixture(scope="session")
def files_of():
    return _files_of


@pytest.fixture(scope="session")
def local_run(assets, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    missing = Job("missing", str(assets / "nope.py"), str(assets / "pattern.py"))
    report = fracture_batch(_small_jobs(assets) + [missing], out, workers=2, retries=1, progress=False)
    return out, report
