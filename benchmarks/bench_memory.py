"""Peak memory of the main stages, and what the memory guards assume.

1. ``stages``: README's "Break something" (CSG scene, 32 impact seeds,
   resolution 64, rtol 1e-3) in a new process: the resident set's peak
   above what it was when each stage began (sampled every 2 ms), for the
   cells (rays), islands, fragments (meshes), hulls, a 2 s simulation, a
   640x480 render and the animated glTF export.
2. ``cells``: uniform Voronoi cells of the CSG scene (exact chords) and of
   a smooth blend (sphere tracing), 2,500 to 20,000 of them, real-time
   fracture (``meshes=False``): the peak of polytopes + cells + islands +
   hulls above the process before, per cell, beside ``CELL_BYTES``, which
   ``sampling/mass.py`` refuses a request by (``MemoryBudgetError``).

    python benchmarks/bench_memory.py [--sections stages,cells] [--quick]

writes benchmarks/results/memory_stages.csv and memory_cells.csv.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]

_SAMPLER = r"""
import threading, time

def rss():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0

class Peak:
    '''The resident set's peak above its size when entered (bytes), sampled every 2 ms.'''
    def __enter__(self):
        self.base = self.peak = rss()
        self.stop = False
        def run():
            while not self.stop:
                self.peak = max(self.peak, rss())
                time.sleep(0.002)
        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        self.t = time.perf_counter()
        return self
    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t
        self.stop = True
        self.thread.join()
        self.peak = max(self.peak, rss())
        self.extra = self.peak - self.base
"""

_STAGES = (
    _SAMPLER
    + r"""
import json, tempfile
import sdf_fracture as sf
from sdf_fracture.fracture.animation import export_animation
sf.init("cpu")
shape = sf.csg_scene()
seeds = sf.impact_seeds(32, 1.0, falloff=1.5, inner_radius=0.1, seed=0)
hit = sf.Impact(point=(0.55, 0.2, 0.75), direction=(0, 0, -1), energy=150.0)
frac = sf.fracture(shape, sf.voronoi(seeds), hit, resolution=64, density=2500.0, rtol=1e-3, seed=0)
rows = []
def stage(name, fn):
    with Peak() as p:
        out = fn()
    rows.append(dict(stage=name, peak_above_start_mib=round(p.extra / 2**20, 1), resident_mib=round(p.peak / 2**20, 1),
                     seconds=round(p.seconds, 3)))
    return out
stage("cells (mass properties, rays)", lambda: frac.cells)
stage("islands", lambda: frac.islands)
stage("fragments (meshes at 64)", lambda: frac.fragments)
stage("collision hulls", lambda: frac.collision_parts)
sim = stage("simulate 2 s at 30 fps", lambda: sf.simulate(frac, seconds=2.0, fps=30))
stage("render 640x480", lambda: sf.render(frac, size=(640, 480)))
with tempfile.TemporaryDirectory() as tmp:
    stage("export animated glTF", lambda: export_animation(frac, sim, tmp + "/a.glb"))
print("RESULT " + json.dumps(rows))
"""
)

_CELLS = (
    _SAMPLER
    + r"""
import json, os
import sdf_fracture as sf
sf.init("cpu")
n = int(os.environ["BENCH_CELLS"])
shape = sf.csg_scene() if os.environ["BENCH_PATH"] == "chords" else sf.union(sf.sphere(0.6), sf.box(0.9), k=0.1)
lo, hi = shape.bounds
seeds = sf.uniform_seeds(n, lo, hi, seed=0)
frac = sf.fracture(shape, sf.voronoi(seeds), None, meshes=False, rtol=1e-2)
with Peak() as p:
    frac.cell_polytopes
    frac.cells
    frac.fragments
print("RESULT " + json.dumps(dict(cells=int(len(frac.cell_ids)), fragments=len(frac.fragments), extra=p.extra,
                                  seconds=p.seconds)))
"""
)


def _child(code: str, **env: str) -> dict | list:
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=dict(os.environ, **env),
        cwd=ROOT,
        timeout=3600,
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"benchmark child failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return json.loads(line[7:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="stages,cells")
    ap.add_argument("--quick", action="store_true", help="cells: 2,500 and 5,000 only")
    args = ap.parse_args()
    sections = set(args.sections.split(","))
    if "stages" in sections:
        rows = _child(_STAGES)
        print(f"{'stage':34s} {'peak above start':>17s} {'resident':>10s} {'seconds':>8s}")
        for r in rows:
            print(
                f"{r['stage']:34s} {r['peak_above_start_mib']:13.1f} MiB {r['resident_mib']:6.0f} MiB {r['seconds']:8.2f}"
            )
        write_csv(OUT / "memory_stages.csv", rows)
    if "cells" in sections:
        from sdf_fracture.sampling.mass import CELL_BYTES

        counts = (2500, 5000) if args.quick else (2500, 5000, 10000, 20000)
        rows = []
        print(
            f"\n{'path':7s} {'seeds':>7s} {'cells kept':>10s} {'peak above start':>17s} {'per cell':>10s} {'guard assumes':>14s} {'s':>6s}"
        )
        for path in ("chords", "trace"):
            for n in counts:
                r = _child(_CELLS, BENCH_CELLS=str(n), BENCH_PATH=path)
                per = r["extra"] / max(r["cells"], 1)
                rows.append(
                    dict(
                        path=path,
                        seeds=n,
                        cells=r["cells"],
                        fragments=r["fragments"],
                        peak_above_start_mib=round(r["extra"] / 2**20, 1),
                        kib_per_cell=round(per / 1024, 1),
                        guard_kib_per_cell=round(CELL_BYTES / 1024, 1),
                        seconds=round(r["seconds"], 2),
                    )
                )
                print(
                    f"{path:7s} {n:7d} {r['cells']:10d} {r['extra'] / 2**20:13.1f} MiB {per / 1024:6.1f} KiB "
                    f"{CELL_BYTES / 1024:10.1f} KiB {r['seconds']:6.1f}"
                )
        write_csv(OUT / "memory_cells.csv", rows)


if __name__ == "__main__":
    main()
