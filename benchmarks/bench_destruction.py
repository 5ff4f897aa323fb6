"""Destruction: step time against live bodies and bonds, pybullet's own beside it.

1. ``step``: brick walls of 4x4 to 10x16 concrete bricks (resolution 48),
   anchored to the ground and hit in the middle with 500 J, stepped for 2 s
   at 60 fps (4 substeps).  Per frame: our whole step, the part pybullet's
   ``stepSimulation`` takes, the contact read-out, the stress solver and
   the breaking (splits, debris); live bodies and intact bonds.  Beside it,
   the same fragments all loose in a plain :class:`PhysicsWorld` (one body
   each, no destruction): pybullet's step for that many bodies.
2. ``stress``: one solve of each wall's whole support graph under gravity,
   cold (no warm start) and warm (the same loads again, as in a step with
   nothing changed, the system assembled), against scipy's sparse LU
   (``spsolve``) on the same assembled system: time and the largest stress
   difference over the largest stress.  The cold solve includes the
   assembly; ``cg_assembled`` (no warm start), the warm one and the LU do
   not.

    python benchmarks/bench_destruction.py [--sections step,stress] [--quick]

writes benchmarks/results/destruction_step.csv, destruction_stress.csv and
destruction.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"

WALLS = [(4, 4), (6, 8), (8, 12), (10, 16)]
QUICK = [(4, 4), (6, 8)]


def wall(rows: int, cols: int, resolution: int):
    """A concrete wall of rows x cols 0.3 m x 0.16 m bricks, 0.2 m deep, on z = 0."""
    import sdf_fracture as sf

    w, h = 0.3 * cols, 0.16 * rows
    shape = sf.translate(sf.box((w, 0.2, h)), (0, 0, h / 2))
    pattern = sf.bricks(rows, cols, size=(0.3, 0.16)).placed(at=(0, 0, h / 2), normal=(0, 0, 1))
    return sf.fracture(shape, pattern, None, resolution=resolution, rtol=3e-3)


def _p95(x: list[float]) -> float:
    return float(np.percentile(x, 95)) if x else float("nan")


def step_section(walls, resolution: int, seconds: float) -> list[dict]:
    import sdf_fracture as sf
    from sdf_fracture.destruction import DestructionWorld

    rows = []
    for r, c in walls:
        frac = wall(r, c, resolution)
        n = len(frac.fragments)
        with DestructionWorld(frac, "concrete", anchors="ground") as world:
            world.hit((0.0, -0.1, 0.08 * r), (0, 1, 0), 500.0)
            frames = int(seconds * world.fps)
            total, bullet, contacts, stress, breaking, bodies, bonds = [], [], [], [], [], [], []
            for _ in range(frames):
                before = dict(world.timings)
                t0 = time.perf_counter()
                world.step()
                total.append(time.perf_counter() - t0)
                d = {k: world.timings[k] - before[k] for k in before}
                bullet.append(d["physics_s"] - d["contacts_s"])
                contacts.append(d["contacts_s"])
                stress.append(d["stress_s"])
                breaking.append(d["breaking_s"])
                bodies.append(world.stats["moving"])
                bonds.append(world.stats["bonds_intact"])
            n_bonds = world.graph.n_bonds
        # the peer: the same fragments, each its own body, no destruction
        with sf.PhysicsWorld(frac, 60.0) as plain:
            plain_ms = []
            for _ in range(frames):
                t0 = time.perf_counter()
                plain.step()
                plain_ms.append(time.perf_counter() - t0)
        ms = lambda xs: 1e3 * float(np.mean(xs))  # noqa: E731
        row = dict(
            wall=f"{r}x{c}",
            chunks=n,
            bonds=n_bonds,
            moving_bodies_end=bodies[-1],
            moving_bodies_max=max(bodies),
            bonds_intact_end=bonds[-1],
            step_ms=round(ms(total), 3),
            step_p95_ms=round(1e3 * _p95(total), 3),
            pybullet_ms=round(ms(bullet), 3),
            contacts_ms=round(ms(contacts), 3),
            stress_ms=round(ms(stress), 3),
            breaking_ms=round(ms(breaking), 3),
            step_over_pybullet=round(float(np.mean(total) / np.mean(bullet)), 2),
            plain_physics_world_ms=round(ms(plain_ms), 3),
            plain_bodies=n,
        )
        rows.append(row)
        print(row, flush=True)
    return rows


def stress_section(walls, resolution: int) -> list[dict]:
    from sdf_fracture.destruction import StressSolver, SupportGraph

    rows = []
    for r, c in walls:
        frac = wall(r, c, resolution)
        frs = frac.fragments
        z = np.array([f.mesh.vertices[:, 2].min() for f in frs])
        g = SupportGraph.from_fracture(frac, z <= z.min() + 1e-3)
        f = np.zeros((g.n_nodes, 3))
        f[:, 2] = -9.81 * g.mass
        t = np.zeros_like(f)
        nodes = np.arange(g.n_nodes)
        intact = np.ones(g.n_bonds, bool)
        solver = StressSolver(g)
        t0 = time.perf_counter()
        cold = solver.solve(nodes, f, t, intact)
        cold_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = solver.solve(nodes, f, t, intact)
        warm_s = time.perf_counter() - t0
        solver._warm.clear()  # no warm start, the system assembled: the CG alone
        t0 = time.perf_counter()
        solver.solve(nodes, f, t, intact)
        cg_s = time.perf_counter() - t0
        # the same system by scipy's sparse LU (its assembly cached by the solves above)
        t0 = time.perf_counter()
        ref = solver.solve(nodes, f, t, intact, direct=True)
        direct_s = time.perf_counter() - t0
        scale = max(ref.tension.max(), ref.compression.max(), ref.shear.max())
        err = max(
            np.abs(cold.tension - ref.tension).max(),
            np.abs(cold.compression - ref.compression).max(),
            np.abs(cold.shear - ref.shear).max(),
        )
        row = dict(
            wall=f"{r}x{c}",
            chunks=g.n_nodes,
            bonds=g.n_bonds,
            dofs=6 * int((~g.anchored).sum()),
            cg_cold_ms=round(1e3 * cold_s, 3),
            cg_cold_iterations=cold.iterations,
            cg_warm_ms=round(1e3 * warm_s, 3),
            cg_warm_iterations=warm.iterations,
            spsolve_ms=round(1e3 * direct_s, 3),
            cg_assembled_ms=round(1e3 * cg_s, 3),
            cg_assembled_over_spsolve=round(cg_s / direct_s, 2),
            max_stress_error_rel=float(f"{err / scale:.2e}"),
        )
        rows.append(row)
        print(row, flush=True)
    return rows


def plot(step_rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    x = [r["chunks"] for r in step_rows]
    for key, style, label in (
        ("step_ms", "o-", "our step (all of it)"),
        ("pybullet_ms", "s--", "of which pybullet's stepSimulation"),
        ("stress_ms", "^:", "of which the stress solver"),
        ("plain_physics_world_ms", "x-.", "plain PhysicsWorld, every chunk loose"),
    ):
        ax.loglog(x, [max(r[key], 1e-3) for r in step_rows], style, label=label)
    ax.set_xlabel("chunks (bricks) in the wall")
    ax.set_ylabel("ms per 1/60 s frame (mean)")
    ax.set_title("Destruction step time (500 J hit, 2 s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="step,stress")
    ap.add_argument("--quick", action="store_true", help="two small walls, 1 s")
    ap.add_argument("--resolution", type=int, default=48)
    args = ap.parse_args()
    walls = QUICK if args.quick else WALLS
    sections = set(args.sections.split(","))
    import sdf_fracture as sf

    sf.init("cpu")
    if "step" in sections:
        rows = step_section(walls, args.resolution, 1.0 if args.quick else 2.0)
        write_csv(OUT / "destruction_step.csv", rows)
        plot(rows, OUT / "destruction.png")
    if "stress" in sections:
        write_csv(OUT / "destruction_stress.csv", stress_section(walls, args.resolution))


if __name__ == "__main__":
    main()
