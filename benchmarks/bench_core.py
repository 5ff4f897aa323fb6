"""Core benchmark: SDF evaluation throughput and kernel compile times.

Run:  python benchmarks/bench_core.py [--quick]

1. Evaluations per second on the CSG scene of docs/DESIGN.md (256^3 grid and 2^24
   random points) for numpy float64, Taichi float32 / float64, side by side
   in one run, with ratios to numpy.
2. Compile time for random trees of about 5, 50 and 500 nodes: cold (fresh
   process, offline cache off), warm (fresh process, Taichi's offline cache
   filled), and a parameter-only change in the same process; plus the run
   time of each on a 128^3 grid.

Writes benchmarks/results/core_eval.csv, core_compile.csv, core_compile.png
and prints Markdown tables for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import best_of, loglog_plot, write_csv

RESULTS = Path(__file__).resolve().parent / "results"


def bench_eval(quick: bool) -> list[dict]:
    import sdf_fracture as sf
    from sdf_fracture.scenes import CSG_SCENE_DOMAIN

    sf.init("cpu")
    shape = sf.csg_scene()
    lo, hi = CSG_SCENE_DOMAIN
    n = 128 if quick else 256
    reps = 3 if quick else 5
    rows = []
    count = n**3

    ref = shape.evaluate_grid(lo, hi, n, backend="numpy")
    t_np = best_of(lambda: shape.evaluate_grid(lo, hi, n, backend="numpy"), 1 if not quick else 1)
    rows.append(
        {
            "backend": "numpy f64",
            "mode": f"grid {n}^3",
            "seconds": t_np,
            "evals_per_s": count / t_np,
            "max_abs_err": 0.0,
        }
    )
    for dtype in ("f32", "f64"):
        out = np.empty((n, n, n), np.float32 if dtype == "f32" else np.float64)
        shape.evaluate_grid(lo, hi, n, backend="taichi", dtype=dtype, out=out)
        err = float(np.abs(out - ref).max())
        t = best_of(
            lambda out=out, dtype=dtype: shape.evaluate_grid(lo, hi, n, backend="taichi", dtype=dtype, out=out), reps
        )
        rows.append(
            {
                "backend": f"taichi {dtype}",
                "mode": f"grid {n}^3, reused output",
                "seconds": t,
                "evals_per_s": count / t,
                "max_abs_err": err,
            }
        )
    t = best_of(lambda: shape.evaluate_grid(lo, hi, n, backend="taichi"), reps)
    rows.append(
        {
            "backend": "taichi f32",
            "mode": f"grid {n}^3, new output array",
            "seconds": t,
            "evals_per_s": count / t,
            "max_abs_err": rows[1]["max_abs_err"],
        }
    )

    m = 1 << (20 if quick else 24)
    pts = np.random.default_rng(0).uniform(lo[0], hi[0], (m, 3))
    pref = shape(pts)
    t_np = best_of(lambda: shape(pts), 1)
    rows.append(
        {
            "backend": "numpy f64",
            "mode": f"{m} random points",
            "seconds": t_np,
            "evals_per_s": m / t_np,
            "max_abs_err": 0.0,
        }
    )
    got = shape.evaluate(pts, backend="taichi")
    t = best_of(lambda: shape.evaluate(pts, backend="taichi"), reps)
    rows.append(
        {
            "backend": "taichi f32",
            "mode": f"{m} random points (incl. f64->f32 copy)",
            "seconds": t,
            "evals_per_s": m / t,
            "max_abs_err": float(np.abs(got - pref).max()),
        }
    )
    return rows


_CHILD = r"""
import json, sys, time
import numpy as np
import sdf_fracture as sf
from sdf_fracture.testing import random_tree
nodes, cache = int(sys.argv[1]), sys.argv[2] == "1"
sf.init("cpu", offline_cache=cache, offline_cache_file_path=sys.argv[3])
tree = random_tree(np.random.default_rng(nodes), nodes)
lo, hi = (-2, -2, -2), (2, 2, 2)
t0 = time.perf_counter(); tree.evaluate_grid(lo, hi, 8, backend="taichi"); first = time.perf_counter() - t0
out = np.empty((128, 128, 128), np.float32)
tree.evaluate_grid(lo, hi, 128, backend="taichi", out=out)
t0 = time.perf_counter(); tree.evaluate_grid(lo, hi, 128, backend="taichi", out=out); run = time.perf_counter() - t0
before = sf.kernel_stats()
moved = random_tree(np.random.default_rng(nodes), nodes, offset=0.01)  # same structure, new numbers
t0 = time.perf_counter(); moved.evaluate_grid(lo, hi, 8, backend="taichi"); change = time.perf_counter() - t0
after = sf.kernel_stats()
print(json.dumps({"nodes": tree.node_count(), "instructions": len(tree.program().ops), "first_call_s": first,
                  "run_128_s": run, "param_change_s": change, "recompiles_on_change": after["compiled"] - before["compiled"]}))
"""


def bench_compile(quick: bool) -> list[dict]:
    sizes = (5, 50) if quick else (5, 50, 500)
    rows = []
    with tempfile.TemporaryDirectory() as cache_dir:
        for nodes in sizes:
            res = {}
            for label, cache in (("cold", "0"), ("fill", "1"), ("warm", "1")):
                out = subprocess.run(
                    [sys.executable, "-c", _CHILD, str(nodes), cache, cache_dir],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                res[label] = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append(
                {
                    "target_nodes": nodes,
                    "nodes": res["cold"]["nodes"],
                    "instructions": res["cold"]["instructions"],
                    "cold_compile_s": res["cold"]["first_call_s"],
                    "warm_compile_s": res["warm"]["first_call_s"],
                    "param_change_s": res["warm"]["param_change_s"],
                    "recompiles_on_change": res["warm"]["recompiles_on_change"],
                    "run_128_s": res["warm"]["run_128_s"],
                }
            )
            print(f"  compiled {nodes}-node tree", file=sys.stderr)
    return rows


def plot_compile(rows: list[dict], path: Path) -> None:
    loglog_plot(
        path,
        [r["nodes"] for r in rows],
        [
            ([r["cold_compile_s"] for r in rows], "o-", "cold compile (no cache)"),
            ([r["warm_compile_s"] for r in rows], "s-", "warm (offline cache)"),
            ([max(r["param_change_s"], 1e-5) for r in rows], "^-", "parameter change"),
            ([r["run_128_s"] for r in rows], "d--", "run, 128^3 grid"),
        ],
        "nodes in the tree",
        "seconds",
        "Taichi backend: compile and run time",
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    args = ap.parse_args()
    eval_rows = bench_eval(args.quick)
    write_csv(RESULTS / "core_eval.csv", eval_rows)
    base = eval_rows[0]["evals_per_s"]
    print("\n| backend | workload | time (s) | evaluations/s | vs numpy | max abs error vs numpy f64 |")
    print("|---|---|---|---|---|---|")
    for r in eval_rows:
        ref = base if "grid" in r["mode"] else eval_rows[-2]["evals_per_s"]
        print(
            f"| {r['backend']} | {r['mode']} | {r['seconds']:.3f} | {r['evals_per_s'] / 1e6:.1f} M | {r['evals_per_s'] / ref:.1f}x | {r['max_abs_err']:.2g} |"
        )
    comp_rows = bench_compile(args.quick)
    write_csv(RESULTS / "core_compile.csv", comp_rows)
    plot_compile(comp_rows, RESULTS / "core_compile.png")
    print(
        "\n| nodes | instructions | cold compile (s) | warm compile, offline cache (s) | parameter change (s) | recompiles | run 128^3 (s) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in comp_rows:
        print(
            f"| {r['nodes']} | {r['instructions']} | {r['cold_compile_s']:.2f} | {r['warm_compile_s']:.2f} | "
            f"{r['param_change_s']:.4f} | {r['recompiles_on_change']} | {r['run_128_s']:.3f} |"
        )
    print(f"\nwrote {RESULTS}/core_eval.csv, core_compile.csv, core_compile.png")


if __name__ == "__main__":
    main()
