"""Meshing the CSG scene: sparse marching cubes, dual contouring and surface
nets (ours) against dense peers, side by side in one run.

Peers: sdf-fork (batched numpy + marching cubes, ``pip install sdf-fork``; skipped
with a note when absent) and scikit-image marching cubes on a dense grid
evaluated by this library's Taichi kernel.  All on the CSG scene's domain (docs/DESIGN.md)
[-0.825, 0.825]^3 at equal resolution (cells along the side).  Columns:
time (best of 5 warm runs, 2 at 512), relative volume error against 0.98878955720,
max |SDF(vertex)|, field evaluations per output triangle, peak memory
(tracemalloc: numpy and Python allocations, in a separate untimed run),
watertightness.  Then the 32 fragments of the CSG scene, and Voronoi
fragments of a box against the exact polytopes over several seed
configurations (manifold3d; trimesh's distance queries need rtree).

    python benchmarks/bench_meshing.py [--quick] [--polytopes] [--ratio N]

writes benchmarks/results/meshing.csv, meshing_fragments.csv,
meshing_polytopes.csv, meshing.png and meshing_polytopes.png (``--polytopes``: only the polytope
sweep; ``--ratio N``: only N rounds of ours against sdf-fork at 256, to
meshing_ratio.csv).
"""

from __future__ import annotations

import argparse
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import trimesh

import sdf_fracture as sf
from sdf_fracture.meshing.sparse import _SCRATCH

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import best_of, write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
LO, HI = np.array(sf.scenes.CSG_SCENE_DOMAIN[0]), np.array(sf.scenes.CSG_SCENE_DOMAIN[1])


def _ours(n, method):
    return sf.mesh(sf.csg_scene(), n, method, bounds=(LO, HI))


def _skimage(n):
    from skimage import measure

    grid = sf.csg_scene().evaluate_grid(LO, HI, (n + 1,) * 3, backend="taichi")
    h = (HI - LO) / n
    v, f, _, _ = measure.marching_cubes(np.asarray(grid, np.float32), 0.0, spacing=tuple(h))
    m = trimesh.Trimesh(v + LO, f, process=False)
    m.metadata["evaluations"] = (n + 1) ** 3
    return m


def _sdf_fork(n):
    import sdf

    f = (sdf.sphere(1) & sdf.box(1.5)) - (
        sdf.cylinder(0.5) | sdf.cylinder(0.5).orient(sdf.X) | sdf.cylinder(0.5).orient(sdf.Y)
    )
    pts = np.asarray(f.generate(samples=n**3, bounds=(tuple(LO), tuple(HI)), verbose=False))
    m = trimesh.Trimesh(pts, np.arange(len(pts)).reshape(-1, 3))  # process=True merges the triangle soup
    m.metadata["evaluations"] = n**3
    return m


def _block_bytes(quick: bool) -> None:
    """Peak memory (tracemalloc) over kept sub-blocks for an object's mesh
    (marching cubes, dual contouring) and for fragments (32 cells), CSG
    scene: the figure ``sparse.BLOCK_BYTES`` rounds up."""
    from sdf_fracture.meshing import sparse

    pattern = sf.voronoi(sf.uniform_seeds(32, (-0.7,) * 3, (0.7,) * 3, seed=1))
    shape = sf.csg_scene()
    jobs = dict(
        mc=lambda n: sf.mesh(shape, n, "mc"),
        dc=lambda n: sf.mesh(shape, n, "dc"),
        fragments=lambda n: sf.mesh_fragments(shape, pattern, n),
    )
    rows = []
    real = sparse.Lattice.cull
    print("| what | resolution | kept sub-blocks | peak (MiB) | bytes per sub-block | BLOCK_BYTES |")
    print("|---|---|---|---|---|---|")
    for name, job in jobs.items():
        for n in [128, 256] if quick else [128, 256, 512]:
            kept: list[int] = []

            def counted(self, kept=kept):
                got = real(self)
                kept.append(len(got))
                return got

            sparse.Lattice.cull = counted
            try:
                job(n)  # compiles, fills the scratch pool
                _SCRATCH.__init__()
                tracemalloc.start()
                job(n)
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
            finally:
                sparse.Lattice.cull = real
            bound = sparse.BLOCK_BYTES["fragments" if name == "fragments" else "object"]
            rows.append(
                dict(
                    what=name,
                    resolution=n,
                    kept=kept[-1],
                    peak_mib=round(peak / 2**20, 1),
                    bytes_per_block=round(peak / kept[-1]),
                    block_bytes=bound,
                )
            )  # noqa: E501
            print(
                f"| {name} | {n} | {kept[-1]} | {peak / 2**20:.0f} | {peak / kept[-1]:.0f} | {bound:.0f} |", flush=True
            )
    write_csv(OUT / "meshing_block_bytes.csv", rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="resolutions 64 and 128 only")
    ap.add_argument("--polytopes", action="store_true", help="only the box polytope sweep")
    ap.add_argument("--fragments", action="store_true", help="only the CSG scene's fragments")
    ap.add_argument(
        "--ratio",
        type=int,
        metavar="N",
        default=0,
        help="only N rounds of marching cubes against sdf-fork at 256, side by side",
    )
    ap.add_argument(
        "--block-bytes",
        action="store_true",
        help="only the peak memory per kept sub-block (what the memory guard plans with)",
    )
    args = ap.parse_args()
    if args.block_bytes:
        OUT.mkdir(exist_ok=True)
        _block_bytes(args.quick)
        return
    if args.polytopes or args.fragments:
        OUT.mkdir(exist_ok=True)
        if args.fragments:
            _fragments(args.quick)
        if args.polytopes:
            _polytopes(args.quick)
        return
    if args.ratio:
        OUT.mkdir(exist_ok=True)
        _ratio(args.ratio)
        return
    try:
        import sdf  # noqa: F401

        have_fork = True
    except ImportError:
        have_fork = False
        print("sdf-fork is not installed (pip install sdf-fork): its rows are skipped")
    for method in ("mc", "dc", "nets"):
        _ours(32, method)  # compile once
    _skimage(32)
    scene = sf.csg_scene()
    runs = [
        ("marching cubes (ours)", lambda n: _ours(n, "mc")),
        ("dual contouring (ours)", lambda n: _ours(n, "dc")),
        ("surface nets (ours)", lambda n: _ours(n, "nets")),
        ("scikit-image MC, dense Taichi grid", _skimage),
    ]
    if have_fork:
        runs.append(("sdf-fork", _sdf_fork))
    rows = []
    for n in [64, 128] if args.quick else [64, 128, 256, 512]:
        for name, fn in runs:
            if name == "sdf-fork" and n > 256:
                continue  # 2^27 samples in numpy: minutes, and the trend is clear
            out = {}
            t = best_of(lambda fn=fn, n=n, out=out: out.update(m=fn(n)), 5 if n <= 256 else 2)
            m = out["m"]
            # the peak includes our reused scratch arrays: drop them first
            _SCRATCH.arrays.clear()
            tracemalloc.start()
            fn(n)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            rows.append(
                dict(
                    method=name,
                    resolution=n,
                    time_s=t,
                    triangles=len(m.faces),
                    volume_error=m.volume / sf.scenes.CSG_SCENE_VOLUME - 1,
                    max_abs_sdf=float(np.abs(scene(m.vertices)).max()),
                    evaluations_per_triangle=m.metadata["evaluations"] / len(m.faces),
                    peak_mib=peak / 2**20,
                    watertight=bool(m.is_watertight),
                )
            )
            print(rows[-1], flush=True)
    OUT.mkdir(exist_ok=True)
    write_csv(OUT / "meshing.csv", rows)
    _plot(rows)
    _fragments(args.quick)
    _polytopes(args.quick)


# (seeds, seed) configurations of Voronoi cells over the box; the first is the
# one the tests and earlier tables use
POLYTOPE_CASES = [(8, 3), (8, 0), (8, 1), (8, 2), (8, 4), (16, 2), (16, 5), (32, 7)]


def _polytopes(quick: bool) -> None:
    """Dual-contoured Voronoi fragments of a box against the exact polytopes
    (manifold3d), over several seed configurations, with the adaptive
    refinement of crowded cells (the default) and without it (the lattice
    mesh alone), side by side: relative volume error, Hausdorff distance in
    cells (mesh vertices to the exact surface, 5000 exact surface samples to
    the mesh), time (one warm run) and triangles."""
    import time

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import manifold3d as m3
    from references import voronoi_cell_manifold

    size = np.array([1.0, 0.7, 0.5])
    box = m3.Manifold.cube(tuple(size), True)
    bounds = (-size / 2 - 0.05, size / 2 + 0.05)
    rows = []
    cases = POLYTOPE_CASES[:3] if quick else POLYTOPE_CASES
    sf.mesh_fragments(sf.box(size), sf.voronoi(sf.uniform_seeds(8, -size / 2, size / 2, seed=0)), 32)  # compile
    for k, seed in cases:
        seeds = sf.uniform_seeds(k, -size / 2, size / 2, seed=seed)
        exact = {}
        for n in (32, 64) if quick else (32, 64, 128):
            row = dict(seeds=k, seed=seed, resolution=n)
            for refine, tag in ((True, ""), (False, "lattice_")):
                t0 = time.perf_counter()
                frs = sf.mesh_fragments(sf.box(size), sf.voronoi(seeds), n, bounds=bounds, refine=refine)
                row[tag + "time_s"] = time.perf_counter() - t0
                h = frs[0].metadata["cell_size"]
                worst, dv, over, nverts = 0.0, 0.0, 0, 0
                for fr in frs:
                    if fr.cell not in exact:
                        em = (voronoi_cell_manifold(seeds, fr.cell, 2.0) ^ box).to_mesh()
                        exact[fr.cell] = trimesh.Trimesh(em.vert_properties[:, :3], em.tri_verts)
                    ex = exact[fr.cell]
                    d1 = np.abs(trimesh.proximity.signed_distance(ex, fr.mesh.vertices)) / h
                    d2 = np.abs(trimesh.proximity.signed_distance(fr.mesh, ex.sample(5000, seed=0))) / h
                    worst = max(worst, d1.max(), d2.max())
                    dv = max(dv, abs(fr.mesh.volume / ex.volume - 1))
                    over += int((d1 > 0.05).sum())
                    nverts += len(d1)
                row.update(
                    {
                        tag + "hausdorff_cells": worst,
                        tag + "vertices_over_005h": over / nverts,
                        tag + "worst_abs_volume_error": dv,
                        tag + "triangles": sum(len(f.mesh.faces) for f in frs),
                    }
                )
                if refine:
                    row.update(fragments=len(frs), refined_regions=frs[0].metadata["refined_regions"])
            rows.append(row)
            print(
                f"box polytopes, {k} seeds (seed {seed}) at {n}: worst Hausdorff {row['hausdorff_cells']:.3f} h "
                f"({row['lattice_hausdorff_cells']:.3f} without refinement), worst |volume error| "
                f"{row['worst_abs_volume_error']:.2e} ({row['lattice_worst_abs_volume_error']:.2e}), "
                f"{row['time_s']:.2f} s ({row['lattice_time_s']:.2f} s), {row['refined_regions']} regions refined",
                flush=True,
            )
    write_csv(OUT / "meshing_polytopes.csv", rows)
    _plot_polytopes(rows)


def _plot_polytopes(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for tag, label, mark in (("", "refined", "o"), ("lattice_", "lattice only", "x")):
        for ax, key in zip(axes, ("hausdorff_cells", "worst_abs_volume_error"), strict=True):
            for k in sorted({r["seeds"] for r in rows}):
                pts = [(r["resolution"], r[tag + key]) for r in rows if r["seeds"] == k]
                ax.semilogy(
                    [p[0] * (1 + 0.03 * (k // 8 - 1)) for p in pts],
                    [p[1] for p in pts],
                    mark,
                    label=f"{label}, {k} seeds",
                    alpha=0.8,
                )
    axes[0].axhline(0.05, color="k", lw=0.8, ls="--")
    axes[1].axhline(1e-5, color="k", lw=0.8, ls="--")
    axes[0].set_ylabel("worst Hausdorff distance (cells)")
    axes[1].set_ylabel("worst |relative volume error|")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xlabel("resolution (cells along the box's long side + margin)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.suptitle("Voronoi fragments of a box against the exact polytopes (dashed: targets)", fontsize=9)
    fig.tight_layout()
    fig.savefig(OUT / "meshing_polytopes.png", dpi=120)
    plt.close(fig)


def _ratio(rounds: int, n: int = 256) -> None:
    """How the speed ratio against sdf-fork varies on a noisy machine: each
    round times ours (marching cubes) and sdf-fork back to back, best of 3
    each."""
    _ours(32, "mc")
    rows = []
    for k in range(rounds):
        ours = best_of(lambda: _ours(n, "mc"), 3)
        fork = best_of(lambda: _sdf_fork(n), 3)
        rows.append(dict(round=k, resolution=n, ours_s=ours, sdf_fork_s=fork, ratio=fork / ours))
        print(f"round {k}: ours {ours:.3f} s, sdf-fork {fork:.3f} s, {fork / ours:.1f}x", flush=True)
    r = [row["ratio"] for row in rows]
    print(f"ratio over {rounds} rounds: min {min(r):.1f}x, median {float(np.median(r)):.1f}x, max {max(r):.1f}x")
    write_csv(OUT / "meshing_ratio.csv", rows)


def _fragments(quick: bool) -> None:
    """All 32 fragments of the CSG scene, shared seams: time and volume, with
    the refinement of crowded cells (``mesh_fragments``' default) and without
    it (``fracture``'s default), side by side."""
    shape = sf.csg_scene()
    lo, hi = shape.bounds
    pattern = sf.voronoi(sf.uniform_seeds(32, lo, hi, seed=1))
    sf.mesh_fragments(shape, pattern, 32)
    rows = []
    for n in [64, 128] if quick else [64, 128, 256]:
        for refine in (True, False):
            out = {}
            t = best_of(lambda n=n, out=out, r=refine: out.update(f=sf.mesh_fragments(shape, pattern, n, refine=r)), 2)
            frs = out["f"]
            total = sum(f.mesh.volume for f in frs)
            rows.append(
                dict(
                    resolution=n,
                    refine=refine,
                    time_s=t,
                    fragments=len(frs),
                    triangles=sum(len(f.mesh.faces) for f in frs),
                    refined_regions=frs[0].metadata["refined_regions"],
                    total_volume_error=total / sf.scenes.CSG_SCENE_VOLUME - 1,
                    all_watertight=all(f.mesh.is_watertight for f in frs),
                    islands=sum(f.n_islands for f in frs),
                )
            )
            print(rows[-1], flush=True)
    write_csv(OUT / "meshing_fragments.csv", rows)


def _plot(rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = [(r["time_s"], abs(r["volume_error"]), r["resolution"]) for r in rows if r["method"] == method]
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=method)
        for t, e, n in pts:
            ax.annotate(str(n), (t, e), fontsize=6)
    ax.set_xlabel("time (s, 2 CPU cores)")
    ax.set_ylabel("|relative volume error|")
    ax.set_title("CSG scene meshing (labels: resolution)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "meshing.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
