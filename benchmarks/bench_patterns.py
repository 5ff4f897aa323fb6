"""Pattern benchmark: points per second for cell_of + boundary_distance.

Run:  python benchmarks/bench_patterns.py [--quick]

Voronoi patterns of 10 to 100,000 uniform seeds in [-1, 1]^3, queried at
2^20 uniform points in the same box, side by side in one run:

* Taichi float32 (Delaunay walk; ids and exact walls together), the kernel
  alone on float32 points and end to end from float64 input,
* numpy float64 reference (scipy cKDTree with k-doubling for the walls),
* scipy cKDTree nearest seed only (cell_of alone, no walls): the peer,
* brute force over all seeds in numpy (the textbook formula), up to 1,000 seeds.

Also the table kinds (bricks, glass, cutout scripts).  Error columns: max
|wall - float64 reference| and the share of ids that differ where the wall is
farther than 1e-6.  Writes benchmarks/results/patterns.csv and patterns.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from common import best_of, loglog_plot, write_csv

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def kernel_time(pattern, pts32: np.ndarray) -> float:
    """The Taichi kernel alone, on float32 points already in place."""
    from sdf_fracture.backends.taichi_backend import compiled

    entry = compiled(pattern)
    prm = entry.params(pattern.program())
    out = np.empty((len(pts32), 2), np.float32)
    return best_of(lambda: entry.points_kernel(pts32, out, prm), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    from scipy.spatial import cKDTree

    import sdf_fracture as sf

    sf.init("cpu")
    m = 1 << (18 if args.quick else 20)
    pts = np.random.default_rng(0).uniform(-1, 1, (m, 3))
    pts32 = pts.astype(np.float32)
    ref_pts = pts[: 1 << 15]
    rows = []
    counts = (10, 100, 1000, 10000) if args.quick else (10, 100, 1000, 10000, 100000)
    for n in counts:
        pattern = sf.voronoi(sf.uniform_seeds(n, (-1, -1, -1), (1, 1, 1), seed=n))
        t0 = time.perf_counter()
        pattern.program()  # lowering: Delaunay neighbours and the walk table
        t_table = time.perf_counter() - t0
        ref_ids, ref_bd = pattern.evaluate(ref_pts)
        pattern.evaluate(pts[:16], backend="taichi")  # compile (once for every n)
        t_ti = best_of(lambda p=pattern: p.evaluate(pts, backend="taichi"), 3)
        t_kernel = kernel_time(pattern, pts32)
        ids, bd = pattern.evaluate(ref_pts, backend="taichi")
        away = ref_bd > 1e-6
        t_np = best_of(lambda p=pattern: p.evaluate(ref_pts), 1) * (m / len(ref_pts))
        tree = cKDTree(pattern.seeds)
        t_kd = best_of(lambda t=tree: t.query(pts, k=1, workers=-1), 3)
        t_bf = float("nan")
        if n <= 1000:
            s = pattern.seeds
            sub = pts[: 1 << 12]

            def brute(s=s, sub=sub):
                d2 = ((sub[:, None, :] - s[None]) ** 2).sum(-1)
                i1 = d2.argmin(1)
                e = np.linalg.norm(s[None] - s[i1][:, None], axis=2)
                with np.errstate(divide="ignore", invalid="ignore"):
                    w = (d2 - d2[np.arange(len(sub)), i1][:, None]) / (2 * e)
                w[e == 0] = np.inf
                return w.min(1)

            t_bf = best_of(brute, 1) * (m / len(sub))
        rows.append(
            {
                "pattern": f"voronoi {n}",
                "taichi_f32_kernel_points_per_s": m / t_kernel,
                "taichi_f32_points_per_s": m / t_ti,
                "numpy_f64_points_per_s": m / t_np,
                "kdtree_nearest_only_points_per_s": m / t_kd,
                "brute_numpy_points_per_s": m / t_bf if t_bf == t_bf else float("nan"),
                "max_wall_error": float(np.abs(bd - ref_bd).max()),
                "id_mismatch_share": float(np.mean(ids[away] != ref_ids[away])),
                "table_build_s": t_table,
            }
        )
        print(f"  voronoi {n}: {m / t_ti / 1e6:.2f} M points/s", file=sys.stderr)
    for name in ("brick_wall", "glass_pane", "shatter_cutout"):
        pattern = sf.load_pattern(ROOT / "patterns" / f"{name}.py")
        ref_ids, ref_bd = pattern.evaluate(ref_pts)
        pattern.evaluate(pts[:16], backend="taichi")
        t_ti = best_of(lambda p=pattern: p.evaluate(pts, backend="taichi"), 3)
        t_kernel = kernel_time(pattern, pts32)
        ids, bd = pattern.evaluate(ref_pts, backend="taichi")
        away = ref_bd > 1e-6
        t_np = best_of(lambda p=pattern: p.evaluate(ref_pts), 1) * (m / len(ref_pts))
        rows.append(
            {
                "pattern": f"{name} ({pattern.n_cells} cells)",
                "taichi_f32_kernel_points_per_s": m / t_kernel,
                "taichi_f32_points_per_s": m / t_ti,
                "numpy_f64_points_per_s": m / t_np,
                "kdtree_nearest_only_points_per_s": float("nan"),
                "brute_numpy_points_per_s": float("nan"),
                "max_wall_error": float(np.abs(bd - ref_bd).max()),
                "id_mismatch_share": float(np.mean(ids[away] != ref_ids[away])),
                "table_build_s": float("nan"),
            }
        )
    write_csv(RESULTS / "patterns.csv", rows)

    def fmt(v):
        if v != v:
            return "-"
        return f"{v / 1e6:.2f} M" if v >= 1e5 else f"{v / 1e3:.1f} k"

    print(f"\n{m} query points; ratios are Taichi over each peer, measured in this run.\n")
    print(
        "| pattern | Taichi f32 kernel | Taichi f32 end to end | numpy f64 (KD-tree) | cKDTree nearest only "
        "| brute numpy | Taichi end to end / cKDTree | max wall error | ids differing | table build (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ratio = r["taichi_f32_points_per_s"] / r["kdtree_nearest_only_points_per_s"]
        build = "-" if r["table_build_s"] != r["table_build_s"] else f"{r['table_build_s']:.3f}"
        print(
            f"| {r['pattern']} | {fmt(r['taichi_f32_kernel_points_per_s'])} | {fmt(r['taichi_f32_points_per_s'])} | "
            f"{fmt(r['numpy_f64_points_per_s'])} | "
            f"{fmt(r['kdtree_nearest_only_points_per_s'])} | {fmt(r['brute_numpy_points_per_s'])} | "
            f"{'-' if ratio != ratio else f'{ratio:.2f}x'} | {r['max_wall_error']:.2g} | {r['id_mismatch_share']:.1e} | "
            f"{build} |"
        )
    vr = [r for r in rows if r["pattern"].startswith("voronoi")]
    loglog_plot(
        RESULTS / "patterns.png",
        [int(r["pattern"].split()[1]) for r in vr],
        [
            ([r[key] for r in vr], "o-", label)
            for key, label in (
                ("taichi_f32_kernel_points_per_s", "Taichi f32 kernel: ids + exact walls"),
                ("taichi_f32_points_per_s", "Taichi f32 end to end (f64 in, conversions)"),
                ("numpy_f64_points_per_s", "numpy f64 reference: ids + walls"),
                ("kdtree_nearest_only_points_per_s", "scipy cKDTree: nearest id only"),
                ("brute_numpy_points_per_s", "brute force numpy: ids + walls"),
            )
        ],
        "seeds",
        "points per second",
        "Voronoi cell_of + boundary_distance, 2 CPU cores",
    )
    print(f"\nwrote {RESULTS}/patterns.csv and patterns.png")


if __name__ == "__main__":
    main()
