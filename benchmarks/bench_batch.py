"""Batches: jobs per minute on 1 and 2 local workers (and Ray actors), and
the overhead per job against a plain loop.

The jobs: ``--jobs`` fractures (default 32) of a sphere-box (a script) and
a box (SDF JSON) with 4 to 9 Voronoi cells (a pattern script with
parameters), meshed at 32, each writing its summary and fragment GLB.  Each
way starts from a new process with the Taichi cache warm (a first run
fills it):

- ``loop``: one process running the jobs one after the other
  (``scale.batch.run_job`` and ``write_job``), no workers;
- ``local-1``, ``local-2``: :func:`sf.fracture_batch` on 1 and 2 worker
  processes (their start-up and kernel loading included);
- ``ray-2``: the same on 2 Ray actors of a local cluster the run starts
  (skipped without ``ray``; the cluster's start-up is reported apart).

    python benchmarks/bench_batch.py [--jobs N]

writes benchmarks/results/batch.csv and batch.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]

SHAPE = "import sdf_fracture as sf\n\ndef shape():\n    return sf.sphere(0.5) & sf.box(0.8)\n"
PATTERN = (
    "import sdf_fracture as sf\n\ndef pattern(n=4, seed=0):\n"
    "    return sf.voronoi(sf.uniform_seeds(n, (-0.4, -0.4, -0.4), (0.4, 0.4, 0.4), seed=seed))\n"
)

_RUN = textwrap.dedent(
    """
    import json, sys, time
    t0 = time.perf_counter()
    from pathlib import Path
    import sdf_fracture as sf
    from sdf_fracture.scale.batch import Job, fracture_batch, run_job, write_job
    way, assets, out, n = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
    jobs = [
        Job(f"job{k}", str(assets / ("shape.py" if k % 2 == 0 else "box.json")), str(assets / "pattern.py"),
            params=dict(n=4 + k % 6), resolution=32, seed=k)
        for k in range(n)
    ]
    extra = {}
    if way == "loop":
        sf.init("cpu")
        out.mkdir(parents=True, exist_ok=True)
        for job in jobs:
            t = time.perf_counter()
            write_job(out, job, run_job(job), dict(seconds=time.perf_counter() - t))
    elif way.startswith("local"):
        report = fracture_batch(jobs, out, workers=int(way.split("-")[1]), progress=False)
        assert not report.failed, report.table()
    else:
        import ray
        t = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        extra["cluster_start_s"] = time.perf_counter() - t
        t0 += extra["cluster_start_s"]  # the cluster's start is reported apart
        report = fracture_batch(jobs, out, "auto", workers=int(way.split("-")[1]), progress=False)
        assert not report.failed, report.table()
    print(json.dumps(dict(seconds=time.perf_counter() - t0, **extra)))
    """
)


def run_way(way: str, assets: Path, n: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        r = subprocess.run(
            [sys.executable, "-c", _RUN, way, str(assets), str(Path(tmp) / "out"), str(n)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=1800,
        )
        if r.returncode:
            raise RuntimeError(f"{way} failed:\n{r.stderr[-3000:]}")
        return json.loads(r.stdout.strip().splitlines()[-1])


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    ax.bar([r["way"] for r in rows], [r["jobs_per_minute"] for r in rows], color="tab:blue")
    ax.set_ylabel("jobs per minute")
    ax.set_title(f"fracture_batch, {rows[0]['jobs']} small jobs (2 cores)")
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=32)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        assets = Path(tmp)
        (assets / "shape.py").write_text(SHAPE)
        (assets / "pattern.py").write_text(PATTERN)
        sys.path.insert(0, str(ROOT))
        from sdf_fracture.patterns.io import to_json
        from sdf_fracture.sdf import box

        (assets / "box.json").write_text(json.dumps(to_json(box(0.6))))
        run_way("loop", assets, 2)  # fills the Taichi cache
        ways = ["loop", "local-1", "local-2"]
        try:
            import ray  # noqa: F401

            ways.append("ray-2")
        except ImportError:
            print("no ray: ray-2 skipped")
        rows = []
        for way in ways:
            got = run_way(way, assets, args.jobs)
            rows.append(
                dict(
                    way=way,
                    jobs=args.jobs,
                    seconds=round(got["seconds"], 2),
                    jobs_per_minute=round(60 * args.jobs / got["seconds"], 1),
                    cluster_start_s=round(got.get("cluster_start_s", 0.0), 2),
                )
            )
            print(rows[-1], flush=True)
        loop = rows[0]["seconds"]
        for r in rows:
            r["overhead_per_job_s"] = round((r["seconds"] - loop) / args.jobs, 3)
            r["speedup_over_loop"] = round(loop / r["seconds"], 2)
    write_csv(OUT / "batch.csv", rows)
    plot(rows, OUT / "batch.png")
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
