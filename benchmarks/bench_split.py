"""One huge object split across workers: seconds for one fracture of many
cells in one process and split over local worker processes (and Ray
actors), with a check that every way gives the same fracture.

The fracture: the CSG scene broken by ``--cells`` Voronoi cells (default
2,000) with seeds uniform in its box, meshed at ``--resolution`` (default
64), rtol 1e-2, then the bonds.  Each way runs in a new process with the
Taichi cache warm (a first run fills it):

- ``one``: ``sf.fracture(...)`` with its fragments and bonds;
- ``split-1x2``, ``split-2x2``, ``split-2x4``: :func:`sf.fracture_split`
  on 1 or 2 local worker processes with 2 or 4 groups (the workers'
  start-up and kernel loading included);
- ``ray-2x2``: the same on 2 Ray actors of a local cluster the run starts
  (skipped without ``ray``; the cluster's start-up reported apart).

Each way prints a digest of every fragment's volume, centre, inertia and
mesh and of the bonds; all must equal ``one``'s.

    python benchmarks/bench_split.py [--cells N] [--resolution R]

writes benchmarks/results/split.csv and split.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]

_RUN = textwrap.dedent(
    """
    import hashlib, json, sys, time
    import numpy as np
    import sdf_fracture as sf

    def digest(frac):
        h = hashlib.sha256()
        for f in frac.fragments:
            for a in (f.mass_properties.volume, f.center_of_mass, f.mass_properties.inertia, f.mesh.vertices,
                      f.mesh.faces, f.neighbor):
                h.update(np.ascontiguousarray(a).tobytes())
        for b in frac.bonds:
            h.update(np.array([b.a, b.b, b.area]).tobytes())
        return h.hexdigest()[:16]

    if __name__ == "__main__":
        way, n, res = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
        shape = sf.csg_scene()
        seeds = np.random.default_rng(5).uniform(-0.75, 0.75, (n, 3))
        extra = {}
        if way.startswith("ray"):
            import ray
            t = time.perf_counter()
            ray.init(num_cpus=2, log_to_driver=False)
            extra["cluster_start_s"] = time.perf_counter() - t
        t0 = time.perf_counter()
        if way == "one":
            sf.init("cpu")
            frac = sf.fracture(shape, sf.voronoi(seeds), resolution=res, rtol=1e-2)
            frac.fragments
        else:
            workers, groups = (int(x) for x in way.split("-")[1].split("x"))
            frac = sf.fracture_split(shape, sf.voronoi(seeds), resolution=res, rtol=1e-2, workers=workers,
                                     groups=groups, cluster="auto" if way.startswith("ray") else None,
                                     progress=False)
            extra["group_s"] = frac.timings["group_s"]
        frac.bonds
        seconds = time.perf_counter() - t0
        print("RESULT " + json.dumps(dict(way=way, seconds=seconds, fragments=len(frac.fragments),
                                          bonds=len(frac.bonds), digest=digest(frac), **extra)))
    """
)


def run_way(way: str, n: int, res: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _RUN, way, str(n), str(res)], cwd=ROOT, capture_output=True, text=True, timeout=3600
    )
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{way} failed:\n{out.stdout[-2000:]}\n{out.stderr[-4000:]}")


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def label(way: str) -> str:
        if way == "one":
            return "one process"
        kind, size = way.split("-")
        workers, groups = size.split("x")
        return f"{'Ray' if kind == 'ray' else 'local'}: {workers} worker{'s' * (workers != '1')}, {groups} groups"

    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.barh([label(r["way"]) for r in rows], [float(r["seconds"]) for r in rows], color="#4a7ab0")
    ax.invert_yaxis()
    ax.set_xlabel("seconds (new process, warm Taichi cache)")
    ax.set_title(f"one fracture of {rows[0]['cells']} cells, split or not (same bits)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=2000)
    ap.add_argument("--resolution", type=int, default=64)
    args = ap.parse_args()
    try:
        import ray  # noqa: F401

        have_ray = True
    except ImportError:
        have_ray = False
    run_way("one", 64, 32)  # fills the Taichi cache
    ways = ["one", "split-1x2", "split-2x2", "split-2x4"] + (["ray-2x2"] if have_ray else [])
    rows = []
    for way in ways:
        r = run_way(way, args.cells, args.resolution)
        r["cells"] = args.cells
        rows.append(r)
    base = rows[0]
    print(f"{'way':10s} {'seconds':>8s} {'over one':>9s} {'fragments':>9s} {'bonds':>6s}  same   groups (s)")
    for r in rows:
        r["speedup"] = base["seconds"] / r["seconds"]
        r["same"] = r["digest"] == base["digest"]
        groups = ", ".join(f"{s:.1f}" for s in r.get("group_s", []))
        start = f"  cluster start {r['cluster_start_s']:.1f} s" if "cluster_start_s" in r else ""
        print(
            f"{r['way']:10s} {r['seconds']:8.2f} {r['speedup']:8.2f}x {r['fragments']:9d} {r['bonds']:6d}  "
            f"{str(r['same']):5s}  {groups}{start}"
        )
    if not all(r["same"] for r in rows):
        raise SystemExit("a split fracture differs from the one-process fracture")
    fields = ["way", "cells", "seconds", "speedup", "fragments", "bonds", "same", "digest", "cluster_start_s"]
    write_csv(OUT / "split.csv", [{k: r.get(k, "") for k in fields} for r in rows])
    plot(rows, OUT / "split.png")


if __name__ == "__main__":
    main()
