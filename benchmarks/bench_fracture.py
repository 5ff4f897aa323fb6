"""The fracture pipeline end to end, broad-phase culling, and a 60 Hz loop
calling the fracture service; peers in the same run.

1. End to end on the CSG scene (docs/DESIGN.md) with 8, 32 and 128 uniform
   Voronoi seeds: volumes (sphere tracing at ``rtol``) + meshes at 128 +
   convex hulls, against an exact mesh pipeline (manifold3d: the scene
   tessellated with 512 segments, intersected with each convex cell, then
   volumes and trimesh hulls).  Error: the worst relative fragment volume
   error over fragments above 1e-3 of the total, against the exact
   Richardson-extrapolated reference of tests/references.py.
2. Culling: 10,000 seeds over [-1, 1]^3 and a sphere covering 1% of it,
   against a pattern of only the seeds whose cells touch the sphere.
3. A 60 Hz loop that polls ``sf.FractureService`` while it fractures the
   CSG scene into 64 pieces: the time each frame's work took (histogram).

    python benchmarks/bench_fracture.py [--quick]

writes benchmarks/results/fracture_end_to_end.csv, fracture_culling.csv,
fracture_frames.csv and fracture.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

import sdf_fracture as sf

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from common import write_csv  # noqa: E402
from references import csg_scene_manifold, fragment_volumes, voronoi_cell_manifold  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def _ours(seeds: np.ndarray, rtol: float):
    shape = sf.csg_scene()
    t0 = time.perf_counter()
    frac = sf.fracture(shape, sf.voronoi(seeds), resolution=128, rtol=rtol)
    frs = frac.fragments
    t1 = time.perf_counter()
    _ = [f.mesh.convex_hull for f in frs]  # the same hulls as the peer (V-HACD parts are timed apart)
    timings = dict(frac.timings, hulls_s=time.perf_counter() - t1)
    t = time.perf_counter() - t0
    vol = np.zeros(len(seeds))
    for f in frs:
        vol[f.cell] += f.volume
    return t, vol, timings


def _exact(seeds: np.ndarray):
    t0 = time.perf_counter()
    solid = csg_scene_manifold(512)
    vol = np.zeros(len(seeds))
    tris = 0
    for i in range(len(seeds)):
        piece = solid ^ voronoi_cell_manifold(seeds, i)
        mesh = piece.to_mesh()
        if len(mesh.tri_verts):
            tm = trimesh.Trimesh(mesh.vert_properties[:, :3], mesh.tri_verts, process=False)
            tm.convex_hull  # noqa: B018 - the hull, as the physics needs
            tris += len(mesh.tri_verts)
        vol[i] = piece.volume()
    return time.perf_counter() - t0, vol, tris


def end_to_end(quick: bool, cases: list[tuple[int, float]] | None = None) -> list[dict]:
    lo, hi = sf.csg_scene().bounds
    rows = []
    if cases is None:
        cases = [(8, 1e-3), (32, 1e-3)] if quick else [(8, 1e-3), (8, 1e-4), (32, 1e-3), (32, 1e-4), (128, 1e-3)]
    _ours(sf.uniform_seeds(4, lo, hi, seed=9), 1e-2)  # compile
    for n, rtol in cases:
        seeds = sf.uniform_seeds(n, lo, hi, seed=1)
        ref = fragment_volumes(csg_scene_manifold, seeds)
        big = ref >= 1e-3 * ref.sum()
        t, vol, timings = _ours(seeds, rtol)
        te, vol_e, tris = _exact(seeds)
        rows.append(
            dict(
                fragments=n,
                rtol=rtol,
                ours_s=t,
                exact_pipeline_s=te,
                speedup=te / t,
                ours_worst_rel_error=float(np.max(np.abs(vol[big] / ref[big] - 1))),
                exact_worst_rel_error=float(np.max(np.abs(vol_e[big] / ref[big] - 1))),
                ours_volumes_s=timings.get("mass_properties_s"),
                ours_meshes_s=timings.get("meshing_s"),
                ours_hulls_s=timings.get("hulls_s"),
                exact_triangles=tris,
            )
        )
        print(rows[-1], flush=True)
    return rows


def culling(quick: bool) -> list[dict]:
    r = (0.01 * 8 * 3 / (4 * np.pi)) ** (1 / 3)  # 1% of the [-1, 1]^3 region
    shape = sf.sphere(r, center=(0.2, -0.1, 0.3))
    seeds = sf.uniform_seeds(2000 if quick else 10000, (-1, -1, -1), (1, 1, 1), seed=4)
    rows = []
    full = sf.fracture(shape, sf.voronoi(seeds), resolution=32, rtol=1e-3)
    touching = np.flatnonzero(~full.cells.empty)
    only = seeds[full.cell_ids[touching]]
    for label, pattern in (("all seeds", sf.voronoi(seeds)), ("touching seeds only", sf.voronoi(only))):
        _ = sf.fracture(shape, pattern, resolution=32, rtol=1e-3).cells  # compile / warm
        t0 = time.perf_counter()
        frac = sf.fracture(shape, pattern, resolution=32, rtol=1e-3)
        _ = frac.cells
        t = time.perf_counter() - t0
        rows.append(
            dict(
                pattern=label,
                seeds=pattern.n_cells,
                kept_by_broad_phase=len(frac.cell_ids),
                non_empty=int((~frac.cells.empty).sum()),
                time_s=t,
            )
        )
        print(rows[-1], flush=True)
    rows[0]["ratio_to_touching_only"] = rows[0]["time_s"] / rows[1]["time_s"]
    rows[1]["ratio_to_touching_only"] = 1.0
    write_csv(OUT / "fracture_culling.csv", rows)
    return rows


def frames(quick: bool) -> list[dict]:
    shape = sf.csg_scene()
    lo, hi = shape.bounds
    pattern = sf.voronoi(sf.uniform_seeds(64, lo, hi, seed=2))
    work, period = [], []
    with sf.FractureService() as service:
        # warm the worker (Taichi init and compiles), then time a fresh request
        service.submit(shape, sf.voronoi(sf.uniform_seeds(8, lo, hi, seed=3)), resolution=32, rtol=1e-2).result()
        service.poll()
        fut = service.submit(shape, pattern, resolution=64 if quick else 96, rtol=1e-3)
        t_next = time.perf_counter()
        last = t_next
        while True:
            t0 = time.perf_counter()
            events = service.poll()
            work.append(time.perf_counter() - t0)
            period.append(t0 - last)
            last = t0
            if events:
                break
            t_next += 1 / 60
            time.sleep(max(0.0, t_next - time.perf_counter()))
        frac, seconds = fut.result()
    work_ms = np.array(work) * 1e3
    period_ms = np.array(period[1:]) * 1e3
    edges = [0, 1, 2, 5, 10, 20, 50, 1e9]
    hist = np.histogram(work_ms, edges)[0]
    print(
        f"60 Hz loop while the service fractured into {len(frac.fragments)} pieces in {seconds:.1f} s: "
        f"{len(work_ms)} frames; work per frame max {work_ms.max():.2f} ms, p99 {np.percentile(work_ms, 99):.2f} ms; "
        f"frame period median {np.median(period_ms):.1f} ms, max {period_ms.max():.1f} ms"
    )
    print("frame work (ms) histogram:")
    for a, b, c in zip(edges[:-1], edges[1:], hist, strict=True):
        print(f"  [{a:g}, {b:g}) {c:6d} {'#' * int(60 * c / max(hist.max(), 1))}")
    rows = [
        dict(frame=i, work_ms=w, period_ms=p) for i, (w, p) in enumerate(zip(work_ms, [0.0, *period_ms], strict=True))
    ]
    write_csv(OUT / "fracture_frames.csv", rows)
    return rows


def _plot(e2e: list[dict], frame_rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, tkey, ekey, style in (
        ("ours", "ours_s", "ours_worst_rel_error", "o-"),
        ("manifold3d exact pipeline", "exact_pipeline_s", "exact_worst_rel_error", "s--"),
    ):
        for n in sorted({r["fragments"] for r in e2e}):
            pts = [(r[tkey], r[ekey]) for r in e2e if r["fragments"] == n]
            a.loglog([p[0] for p in pts], [p[1] for p in pts], style, label=f"{label}, {n} fragments")
    a.set_xlabel("time (s, 2 CPU cores)")
    a.set_ylabel("worst relative fragment volume error")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=6)
    a.set_title("CSG scene: volumes + meshes + hulls")
    b.plot([r["work_ms"] for r in frame_rows], ".", ms=2)
    b.axhline(20, color="r", lw=0.8, label="20 ms")
    b.set_xlabel("frame")
    b.set_ylabel("work per frame (ms)")
    b.set_title("60 Hz loop polling the fracture service")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "fracture.png", dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer, smaller cases")
    ap.add_argument(
        "--case",
        action="append",
        metavar="N:RTOL",
        help="only this end-to-end case (repeatable), e.g. 32:1e-4; writes fracture_end_to_end_cases.csv",
    )
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    if args.case:
        try:
            cases = [(int(c.split(":")[0]), float(c.split(":")[1])) for c in args.case]
        except (IndexError, ValueError):
            ap.error(f"--case takes N:RTOL, got {args.case}")
        write_csv(OUT / "fracture_end_to_end_cases.csv", end_to_end(False, cases))
        return
    fr = frames(args.quick)
    cull = culling(args.quick)
    e2e = end_to_end(args.quick)
    write_csv(OUT / "fracture_end_to_end.csv", e2e)
    del cull
    _plot(e2e, fr)


if __name__ == "__main__":
    main()
