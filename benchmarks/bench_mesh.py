"""Breaking users' triangle meshes: the SDF's build time and accuracy, and
fracturing each asset, with libigl's and trimesh's signed distance at the
same points side by side.

1. ``distance``: the bunny at resolutions 32 to 256 and the ~1.3M-triangle
   displaced sphere at 64 and 128: time to build ``sf.from_mesh``, its
   table's size and Lipschitz bound, and its error near the surface (points
   within 1.5 cells of it: the error of the value in cells, against
   libigl's exact distance) beside the time per 100k points of our grid
   (numpy float64; Taichi f32 after its compile) and of the peers: libigl
   ``signed_distance`` (fast winding number) and trimesh's
   ``proximity.signed_distance`` (on 2,000 points, scaled).
2. ``assets``: each asset (the bunny, the duck, lego, the soccer ball,
   random_urdfs 000-019 of pybullet_data, the displaced sphere) through
   ``sf.fracture`` (Voronoi seeds inside it: 24 for the bunny, 12 for the
   rest; resolution 64; rtol 1e-3): triangles, build and fracture times,
   fragments, the fragments' volume (rays) against trimesh's mesh volume for
   watertight meshes, and whether every fragment mesh is watertight.

3. ``compile``: a user's first call, in new processes with empty Taichi
   caches: the first points kernel and the first ``sf.mesh`` at 48 of the
   bunny's mesh SDF, beside a CSG sphere-and-box, alternating, two rounds.

    python benchmarks/bench_mesh.py [--sections distance,assets,compile] [--quick]

writes benchmarks/results/mesh_distance.csv, mesh_assets.csv, mesh_compile.csv and mesh.png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def displaced_sphere(subdivisions: int = 8):
    """An icosphere of ``20 * 4**subdivisions`` triangles (1,310,720 at 8)
    with a smooth radial displacement (bumps of 5 % of the radius): a large,
    closed, curved mesh."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = m.vertices
    bump = 0.05 * np.sin(5 * v[:, 0]) * np.sin(4 * v[:, 1] + 1.0) * np.sin(3 * v[:, 2] + 2.0)
    m.vertices = v * (1.0 + bump)[:, None]
    return m


def assets(quick: bool) -> list[tuple[str, object]]:
    import pybullet_data
    import trimesh

    data = Path(pybullet_data.getDataPath())
    out = [(name, data / f) for name, f in (("bunny", "bunny.obj"), ("duck", "duck.obj"))]
    if not quick:
        out += [("lego", data / "lego" / "lego.obj"), ("soccerball", data / "soccerball.obj")]
        out += [(f"random_urdfs/{i:03d}", data / "random_urdfs" / f"{i:03d}" / f"{i:03d}.obj") for i in range(20)]
        out.append(("displaced_sphere_1.3M", displaced_sphere(8)))
    else:
        out.append(("displaced_sphere_80k", displaced_sphere(6)))
    return [(name, trimesh.load(src, force="mesh") if isinstance(src, Path) else src) for name, src in out]


def section_distance(quick: bool) -> list[dict]:
    import igl
    import pybullet_data
    import trimesh

    import sdf_fracture as sf
    from sdf_fracture.sdf import mesh as M

    sf.init("cpu")
    bunny = trimesh.load(os.path.join(pybullet_data.getDataPath(), "bunny.obj"), force="mesh")
    big = displaced_sphere(6 if quick else 8)
    cases = [("bunny", bunny, r) for r in ((32, 64) if quick else (32, 64, 128, 256))]
    cases += [(f"sphere_{len(big.faces) // 1000}k", big, r) for r in ((64,) if quick else (64, 128))]
    rows = []
    for name, mesh, res in cases:
        v = np.asarray(mesh.vertices, np.float64)
        f = np.asarray(mesh.faces, np.int64)
        t0 = time.perf_counter()
        shape = M.from_mesh(mesh, res)
        build = time.perf_counter() - t0
        g = shape.grid
        rng = np.random.default_rng(0)
        pts = mesh.sample(100_000, seed=1) + rng.normal(0.0, 0.75 * g.h, (100_000, 3))
        t0 = time.perf_counter()
        exact = igl.signed_distance(pts, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)[0]
        t_igl = time.perf_counter() - t0
        t0 = time.perf_counter()
        ours = shape(pts)
        t_np = time.perf_counter() - t0
        shape.evaluate(pts[:10], backend="taichi")  # compile (once per process: every mesh shares the kernel)
        t0 = time.perf_counter()
        ours_ti = shape.evaluate(pts, backend="taichi")
        t_ti = time.perf_counter() - t0
        sub = pts[:2000]
        t0 = time.perf_counter()
        tm = -trimesh.proximity.signed_distance(mesh, sub)  # trimesh: positive inside
        t_tm = (time.perf_counter() - t0) * 50.0
        near = np.abs(exact) < 1.5 * g.h
        err = np.abs(ours[near] - exact[near]) / g.h
        row = dict(
            mesh=name,
            triangles=len(f),
            resolution=res,
            cell_m=round(g.h, 6),
            build_s=round(build, 3),
            kept_bricks=len(g.samples),
            table_mb=round(g.nbytes / 1e6, 2),
            lipschitz=round(shape.lipschitz, 3),
            err_max_cells=round(float(err.max()), 4),
            err_p99_cells=round(float(np.quantile(err, 0.99)), 4),
            err_mean_cells=round(float(err.mean()), 4),
            taichi_vs_numpy=float(np.abs(ours_ti - ours).max()),
            ours_numpy_s_per_100k=round(t_np, 4),
            ours_taichi_s_per_100k=round(t_ti, 4),
            igl_s_per_100k=round(t_igl, 4),
            trimesh_s_per_100k=round(t_tm, 2),
            trimesh_vs_igl=float(np.abs(tm - exact[:2000]).max()),
        )
        rows.append(row)
        print(
            f"{name:14s} {len(f):9d} tris res {res:4d}: build {build:6.2f} s, {row['table_mb']:7.2f} MB, "
            f"L {shape.lipschitz:.3f}, error max {row['err_max_cells']:.3f} p99 {row['err_p99_cells']:.3f} cells; "
            f"per 100k points: ours {t_np:.3f} s numpy / {t_ti:.4f} s taichi, igl {t_igl:.3f} s "
            f"({t_igl / max(t_ti, 1e-9):.0f}x taichi), trimesh {t_tm:.1f} s"
        )
    write_csv(OUT / "mesh_distance.csv", rows)
    return rows


def section_assets(quick: bool) -> list[dict]:
    import sdf_fracture as sf

    sf.init("cpu")
    rows = []
    for name, mesh in assets(quick):
        t0 = time.perf_counter()
        shape = sf.from_mesh(mesh, 64)
        build = time.perf_counter() - t0
        n = 24 if name == "bunny" else 12
        t0 = time.perf_counter()
        status, volume, frags, closed = "ok", float("nan"), 0, False
        try:
            frac = sf.fracture(shape, sf.voronoi(sf.seeds_in(shape, n, seed=1)), resolution=64, rtol=1e-3)
            frs = frac.fragments
            volume = float(sum(f.volume for f in frs))
            frags = len(frs)
            closed = all(f.mesh.is_watertight for f in frs)
        except Exception as exc:  # a benchmark reports failures rather than stopping
            status = f"{type(exc).__name__}: {exc}"
        seconds = time.perf_counter() - t0
        ref = float(mesh.volume) if mesh.is_watertight else float("nan")
        rows.append(
            dict(
                mesh=name,
                triangles=len(mesh.faces),
                watertight=bool(mesh.is_watertight),
                build_s=round(build, 3),
                fracture_s=round(seconds, 2),
                fragments=frags,
                volume_m3=volume,
                mesh_volume_m3=ref,
                volume_rel_err=(volume / ref - 1) if np.isfinite(ref) else float("nan"),
                fragments_watertight=closed,
                status=status,
            )
        )
        r = rows[-1]
        print(
            f"{name:24s} {r['triangles']:9d} tris  build {build:6.2f} s  fracture {seconds:6.1f} s  "
            f"{frags:3d} fragments  volume error {r['volume_rel_err']:+.2e}  all closed {closed}  {status}"
        )
    write_csv(OUT / "mesh_assets.csv", rows)
    return rows


_COMPILE = r"""
import os, sys, time
import numpy as np
import sdf_fracture as sf
sf.init("cpu")
if sys.argv[1] == "mesh":
    import pybullet_data
    shape = sf.from_mesh(os.path.join(pybullet_data.getDataPath(), "bunny.obj"), 48)
else:
    shape = sf.sphere(0.8) | sf.box(0.9)
pts = np.random.default_rng(0).uniform(-1, 1, (1000, 3))
t = time.perf_counter(); shape.evaluate(pts, backend="taichi"); t1 = time.perf_counter() - t
t = time.perf_counter(); sf.mesh(shape, 48); t2 = time.perf_counter() - t
print(f"{t1:.3f} {t2:.3f}")
"""


def section_compile(rounds: int = 2) -> list[dict]:
    """First calls in new processes with empty Taichi caches: the points
    kernel and ``sf.mesh`` at 48 of the bunny's mesh SDF beside a CSG
    sphere-and-box, alternating (what the mesh instruction adds to a
    user's first call)."""
    import subprocess
    import tempfile

    rows = []
    for r in range(rounds):
        for kind in ("mesh", "csg"):
            with tempfile.TemporaryDirectory() as cache:
                env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=cache)
                out = subprocess.run(
                    [sys.executable, "-c", _COMPILE, kind], env=env, capture_output=True, text=True, check=True
                )
            t1, t2 = (float(v) for v in out.stdout.split()[-2:])
            rows.append(dict(round=r, shape=kind, first_points_s=t1, first_mesh_48_s=t2))
            print(f"round {r} {kind:5s}: first points kernel {t1:.2f} s, first sf.mesh at 48 {t2:.2f} s (empty cache)")
    write_csv(OUT / "mesh_compile.csv", rows)
    return rows


def plot(dist: list[dict], ass: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for name in sorted({r["mesh"] for r in dist}):
        sel = [r for r in dist if r["mesh"] == name]
        a.loglog([r["build_s"] for r in sel], [r["err_max_cells"] * r["cell_m"] for r in sel], "o-", label=name)
        for r in sel:
            a.annotate(str(r["resolution"]), (r["build_s"], r["err_max_cells"] * r["cell_m"]), fontsize=7)
    a.set_xlabel("build time (s)")
    a.set_ylabel("worst distance error near the surface (m)")
    a.set_title("sf.from_mesh: error vs build time (labels: resolution)")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=7)
    ok = [r for r in ass if np.isfinite(r["volume_rel_err"])]
    b.semilogx([r["triangles"] for r in ok], [100 * r["volume_rel_err"] for r in ok], "o")
    for r in ok:
        b.annotate(r["mesh"].replace("random_urdfs/", ""), (r["triangles"], 100 * r["volume_rel_err"]), fontsize=6)
    b.axhline(0, color="k", lw=0.5)
    b.set_xlabel("triangles")
    b.set_ylabel("fragments' volume - mesh volume (%)")
    b.set_title("fracture at resolution 64: volume conserved")
    b.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(OUT / "mesh.png", dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="distance,assets,compile")
    ap.add_argument("--quick", action="store_true", help="the bunny, the duck and an 80k-triangle sphere only")
    args = ap.parse_args()
    sections = set(args.sections.split(","))
    dist = section_distance(args.quick) if "distance" in sections else []
    ass = section_assets(args.quick) if "assets" in sections else []
    if dist and ass:
        plot(dist, ass)
    if "compile" in sections:
        section_compile()


if __name__ == "__main__":
    main()
