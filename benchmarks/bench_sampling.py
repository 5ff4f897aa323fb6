"""Mass properties: sphere-traced ray grids against plain Monte Carlo and voxel
counting, side by side in one run, as error against time.

Cases: the sphere (r = 0.5), the CSG scene (docs/DESIGN.md), and its 32
Voronoi fragments (seeds uniform in its bounds, seed 1; reference volumes from
manifold3d, Richardson-extrapolated tessellations, see tests/references.py).
Error is the relative volume error against the reference (for fragments: the
largest over fragments above 1e-3 of the total).

Peers: Monte Carlo with the numpy float64 evaluator (as docs/DESIGN.md records
it) and with this library's Taichi float32 evaluator (same kernels as ours,
so the ratio isolates the estimator), and voxel counting on an n^3 grid of
cell centres (Taichi grid evaluation).  The headline: the time at which this
estimator reaches Monte Carlo's error with 1e7 points (its standard error,
the expected size of its error) against that Monte Carlo's time.

    python benchmarks/bench_sampling.py [--quick]

writes benchmarks/results/sampling.csv and sampling.png.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import sdf_fracture as sf
from sdf_fracture.backends.taichi_backend import evaluate_taichi

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from common import write_csv  # noqa: E402
from references import csg_scene_manifold, fragment_volumes  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _error(vols: np.ndarray, ref: np.ndarray) -> float:
    big = ref > 1e-3 * ref.sum()
    return float(np.max(np.abs(vols[big] / ref[big] - 1)))


def _monte_carlo(shape, pattern, n, lo, hi, backend, seed=0):
    rng = np.random.default_rng(seed)
    box = float(np.prod(hi - lo))
    n_cells = pattern.n_cells if pattern is not None else 1
    counts = np.zeros(n_cells)
    chunk = 1 << 21
    for start in range(0, n, chunk):
        pts = rng.uniform(lo, hi, (min(chunk, n - start), 3))
        if backend == "numpy":
            inside = shape(pts) < 0
            ids = pattern.cell_of(pts[inside]) if pattern is not None else np.zeros(inside.sum(), int)
        else:
            inside = evaluate_taichi(shape, pts.astype(np.float32)) < 0
            ids = pattern.cell_of(pts[inside], "taichi") if pattern is not None else np.zeros(inside.sum(), int)
        counts += np.bincount(ids, minlength=n_cells)
    return counts / n * box


def _voxels(shape, pattern, n, lo, hi):
    h = (hi - lo) / n
    axes = [lo[k] + (np.arange(n) + 0.5) * h[k] for k in range(3)]
    n_cells = pattern.n_cells if pattern is not None else 1
    counts = np.zeros(n_cells)
    for i in range(0, n, 16):  # slabs of 16 x n x n
        g = np.stack(np.meshgrid(axes[0][i : i + 16], axes[1], axes[2], indexing="ij"), -1).reshape(-1, 3)
        inside = evaluate_taichi(shape, g.astype(np.float32)) < 0
        ids = pattern.cell_of(g[inside], "taichi") if pattern is not None else np.zeros(inside.sum(), int)
        counts += np.bincount(ids, minlength=n_cells)
    return counts * float(np.prod(h))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer points (a smoke run)")
    args = ap.parse_args()
    seeds = sf.uniform_seeds(32, (-0.75,) * 3, (0.75,) * 3, seed=1)
    pattern = sf.voronoi(seeds)
    frag_ref = fragment_volumes(csg_scene_manifold, seeds)
    cases = [
        ("sphere", sf.sphere(0.5), None, np.array([4 / 3 * np.pi * 0.125])),
        ("csg_scene", sf.csg_scene(), None, np.array([sf.scenes.CSG_SCENE_VOLUME])),
        ("csg_32_fragments", sf.csg_scene(), pattern, frag_ref),
    ]
    quick = args.quick
    ray_counts = [4**k for k in range(4, 8 if quick else 11)]  # rays per run, 8 runs
    mc_ns = [10**5, 10**6] if quick else [10**5, 10**6, 10**7]
    vox_ns = [32, 64] if quick else [32, 64, 128, 256]
    rows = []
    for name, shape, pat, ref in cases:
        lo, hi = shape.bounds
        # warm every kernel so timings are of work, not compilation
        (
            sf.fragment_mass_properties(shape, pat, rtol=1e-2, method="trace")
            if pat
            else sf.mass_properties(shape, rtol=1e-2, method="trace")
        )
        _monte_carlo(shape, pat, 1000, lo, hi, "taichi")
        _voxels(shape, pat, 16, lo, hi)
        for rays in ray_counts:
            if pat is not None and rays > 4**9:
                continue  # 2^20 rays x 8 runs through 32 fragments: minutes here
            opts = dict(rtol=1e-12, min_rays=rays, max_rays=rays, method="trace")  # a fixed grid: no refinement
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "rtol not met" is the point here
                res, t = _timed(
                    lambda s=shape, p=pat, o=opts: (
                        sf.fragment_mass_properties(s, p, **o) if p else sf.mass_properties(s, **o)
                    )
                )
            vols = res.volume if pat else np.array([res.volume])
            stderr = res.volume_stderr if pat else np.array([res.volume_stderr])
            big = ref > 1e-3 * ref.sum()
            rows.append(
                dict(
                    case=name,
                    method="sphere-traced rays",
                    setting=f"rays={rays}x8",
                    time_s=t,
                    error=_error(vols, ref),
                    evaluations=res.evaluations,
                    expected_error=float(np.max(stderr[big] / vols[big])),
                )
            )
            print(rows[-1], flush=True)
        for n in mc_ns:
            for backend in ("taichi", "numpy"):
                if backend == "numpy" and pat is not None and n > 10**6 and quick:
                    continue
                vols, t = _timed(lambda s=shape, p=pat, n=n, b=backend, lo=lo, hi=hi: _monte_carlo(s, p, n, lo, hi, b))
                p = ref / float(np.prod(hi - lo))
                big = ref > 1e-3 * ref.sum()
                expected = float(np.max(np.sqrt((1 - p[big]) / (p[big] * n))))
                rows.append(
                    dict(
                        case=name,
                        method=f"Monte Carlo ({backend})",
                        setting=f"n={n:.0e}",
                        time_s=t,
                        error=_error(vols, ref),
                        evaluations=n,
                        expected_error=expected,
                    )
                )
                print(rows[-1], flush=True)
        for n in vox_ns:
            vols, t = _timed(lambda s=shape, p=pat, n=n, lo=lo, hi=hi: _voxels(s, p, n, lo, hi))
            rows.append(
                dict(
                    case=name,
                    method="voxel counting (taichi)",
                    setting=f"n={n}^3",
                    time_s=t,
                    error=_error(vols, ref),
                    evaluations=n**3,
                )
            )
            print(rows[-1], flush=True)
    # refined to a tolerance, as users call it (not in --quick: minutes)
    if not quick:
        for name, shape, pat, ref, rtol in (
            ("csg_scene", sf.csg_scene(), None, cases[1][3], 1e-5),
            ("csg_32_fragments", sf.csg_scene(), pattern, frag_ref, 1e-4),
        ):
            res, t = _timed(
                lambda s=shape, p=pat, r=rtol: (
                    sf.fragment_mass_properties(s, p, rtol=r, method="trace")
                    if p
                    else sf.mass_properties(s, rtol=r, method="trace")
                )
            )
            vols = res.volume if pat else np.array([res.volume])
            total = float(vols.sum() / sf.scenes.CSG_SCENE_VOLUME - 1)
            rows.append(
                dict(
                    case=name,
                    method="sphere-traced rays, refined",
                    setting=f"rtol={rtol:g}",
                    time_s=t,
                    error=_error(vols, ref),
                    evaluations=res.evaluations,
                    rays_per_run=res.rays,
                    total_volume_error=total,
                )
            )
            print(rows[-1], flush=True)
    for r in rows:
        for key in ("expected_error", "rays_per_run", "total_volume_error"):
            r.setdefault(key, "")
    OUT.mkdir(exist_ok=True)
    write_csv(OUT / "sampling.csv", rows)
    _summary(rows)
    _plot(rows)


def _match_time(rows, case, target):
    """Time our estimator needs for ``target`` error, log-log interpolated
    on its measured (time, standard error) points (the expected error, as
    for Monte Carlo, so one lucky run does not decide the ratio)."""
    pts = sorted(
        (r["expected_error"], r["time_s"]) for r in rows if r["case"] == case and r["method"] == "sphere-traced rays"
    )
    err = np.log([p[0] for p in pts])
    t = np.log([p[1] for p in pts])
    if target >= np.exp(err.max()):
        return float(np.exp(t[np.argmax(err)]))  # already below target at our cheapest setting
    if target <= np.exp(err.min()):
        return float("nan")
    order = np.argsort(err)
    return float(np.exp(np.interp(np.log(target), err[order], t[order])))


def _summary(rows) -> None:
    print(
        "\ncase | MC 1e7 error (expected) | MC taichi time | MC numpy time | ours at that error | ratio vs taichi MC | vs numpy MC"
    )
    for case in dict.fromkeys(r["case"] for r in rows):
        mc = {r["method"]: r for r in rows if r["case"] == case and r["setting"] == "n=1e+07"}
        if not mc:
            continue
        target = mc["Monte Carlo (taichi)"]["expected_error"]
        ours = _match_time(rows, case, target)
        tt, tn = mc["Monte Carlo (taichi)"]["time_s"], mc["Monte Carlo (numpy)"]["time_s"]
        print(f"{case} | {target:.2e} | {tt:.2f} s | {tn:.2f} s | {ours:.3f} s | {tt / ours:.0f}x | {tn / ours:.0f}x")


def _plot(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r["case"] for r in rows))
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 3.6))
    styles = {
        "sphere-traced rays": "o-",
        "sphere-traced rays, refined": "k*",
        "Monte Carlo (taichi)": "s--",
        "Monte Carlo (numpy)": "s:",
        "voxel counting (taichi)": "^-.",
    }
    for ax, case in zip(axes, cases, strict=True):
        for method, style in styles.items():
            pts = sorted((r["time_s"], r["error"]) for r in rows if r["case"] == case and r["method"] == method)
            if pts:
                ax.loglog(*zip(*pts, strict=True), style, label=method)
        ax.set_title(case)
        ax.set_xlabel("time (s, 2 CPU cores)")
        ax.set_ylabel("relative volume error")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "sampling.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
