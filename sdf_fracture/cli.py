"""Command line: ``sdf-fracture demo [--out DIR]``.

Until the fracture pipeline lands, the demo builds the embedded CSG scene and
writes what the library already produces: the GLSL shader, a coloured slice of
the field, a Voronoi pattern placed at an impact (as a JSON pattern file) with
the fragments' cross-section, and a JSON report (metadata, throughput of each
backend, and their agreement).  Outputs are written atomically: a failed run leaves nothing
half-written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._files import atomic_write


def slice_image(values: np.ndarray, scale: float) -> np.ndarray:
    """Colour a 2-D SDF slice: blue inside, orange outside, bands every
    ``scale / 10`` metres, white on the surface.  Returns uint8 RGB."""
    d = values / scale
    inside = d < 0
    base = np.where(inside[..., None], np.array([0.25, 0.45, 0.85]), np.array([0.95, 0.6, 0.3]))
    bands = 0.8 + 0.2 * np.cos(2 * np.pi * 10 * d)
    shade = 1.0 - np.exp(-6 * np.abs(d))
    rgb = base * (bands * (0.4 + 0.6 * shade))[..., None]
    rgb = np.where((np.abs(d) < 0.004)[..., None], 1.0, rgb)
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def fragment_image(values: np.ndarray, ids: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Cross-section of the fragments: each cell its own colour inside the
    object, cracks (within 4 mm of a cell wall) dark, grey outside."""
    hue = np.mod(ids * 0.618033988749895, 1.0)
    rgb = np.stack([0.55 + 0.4 * np.cos(2 * np.pi * (hue + k / 3)) for k in range(3)], axis=-1)
    rgb = np.where((walls < 0.004)[..., None], 0.1, rgb)
    rgb = np.where((values < 0)[..., None], rgb, 0.85)
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def demo(out: Path, resolution: int = 512) -> dict:
    """Build the CSG scene, evaluate it with every backend, write outputs."""
    import imageio.v3 as iio

    from . import csg_scene, init, kernel_stats, to_glsl
    from .scenes import CSG_SCENE_DOMAIN

    arch = init("cpu")
    shape = csg_scene()
    lo, hi = (np.array(v) for v in CSG_SCENE_DOMAIN)
    n = 128
    t0 = time.perf_counter()
    grid = shape.evaluate_grid(lo, hi, n)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = shape.evaluate_grid(lo, hi, n)
    taichi_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = shape.evaluate_grid(lo, hi, n, backend="numpy")
    numpy_s = time.perf_counter() - t0

    xs = np.linspace(-1.1, 1.1, resolution)
    pts = np.stack([*np.meshgrid(xs, xs, indexing="xy"), np.full((resolution, resolution), 0.3)], axis=-1)
    values = shape(pts.reshape(-1, 3)).reshape(resolution, resolution)[::-1]
    lo_b, hi_b = shape.bounds
    report = {
        "scene": "sphere(1) & box(1.5) - (cylinder_x(0.5) | cylinder_y(0.5) | cylinder_z(0.5))",
        "arch": arch,
        "nodes": shape.node_count(),
        "instructions": len(shape.program().ops),
        "exact": shape.exact,
        "lipschitz": shape.lipschitz,
        "bounds": [lo_b.tolist(), hi_b.tolist()],
        "grid": n,
        "taichi_first_call_s": compile_s,
        "taichi_s": taichi_s,
        "numpy_s": numpy_s,
        "taichi_evals_per_s": n**3 / taichi_s,
        "numpy_evals_per_s": n**3 / numpy_s,
        "max_abs_taichi_f32_vs_numpy_f64": float(np.abs(grid - ref).max()),
        "kernel_stats": kernel_stats(),
    }
    # a fracture pattern placed at an impact on the top face, and the
    # fragments' cross-section on the same slice
    from . import impact_seeds, save_pattern, voronoi

    pattern = voronoi(impact_seeds(32, 1.0, falloff=1.5, inner_radius=0.1, seed=0)).placed(
        at=(0.3, 0.2, 0.75), normal=(0, 0, -1), rotation="random", seed=0
    )
    ids, walls = pattern.evaluate(pts.reshape(-1, 3), backend="taichi")
    ids = ids.reshape(resolution, resolution)[::-1]
    walls = walls.reshape(resolution, resolution)[::-1]
    report["pattern_cells"] = pattern.n_cells
    report["fragments_on_slice"] = int(len(np.unique(ids[values < 0])))
    # mass properties of the object and of its fragments, with error bars
    from .sampling import fragment_mass_properties, mass_properties
    from .scenes import CSG_SCENE_VOLUME

    t0 = time.perf_counter()
    whole = mass_properties(shape, density=2500.0, rtol=1e-4)
    frags = fragment_mass_properties(shape, pattern, density=2500.0, rtol=1e-2)
    report["mass_properties"] = {
        "density_kg_m3": 2500.0,
        "volume_m3": whole.volume,
        "volume_stderr_m3": whole.volume_stderr,
        "volume_relative_error": whole.volume / CSG_SCENE_VOLUME - 1,
        "center_of_mass_m": whole.center_of_mass.tolist(),
        "inertia_kg_m2": whole.inertia.tolist(),
        "fragments": int(np.count_nonzero(~frags.empty)),
        "fragment_volumes_m3": frags.volume.tolist(),
        "fragment_volume_stderr_m3": frags.volume_stderr.tolist(),
        "fragments_total_relative_error": frags.total_volume / CSG_SCENE_VOLUME - 1,
        "seconds": time.perf_counter() - t0,
    }
    atomic_write(
        out / "fragments_z0.3.png", iio.imwrite("<bytes>", fragment_image(values, ids, walls), extension=".png")
    )
    save_pattern(pattern, out / "pattern.json")  # atomic too
    atomic_write(out / "csg_scene.glsl", to_glsl(shape).encode())
    atomic_write(out / "slice_z0.3.png", iio.imwrite("<bytes>", slice_image(values, 1.0), extension=".png"))
    atomic_write(out / "report.json", (json.dumps(report, indent=2) + "\n").encode())
    return report


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sdf-fracture", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_demo = sub.add_parser("demo", help="run the embedded demo and write its outputs")
    p_demo.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    args = parser.parse_args(argv)
    if args.command == "demo":
        report = demo(args.out)
        print(
            json.dumps(
                {
                    k: report[k]
                    for k in ("arch", "taichi_evals_per_s", "numpy_evals_per_s", "max_abs_taichi_f32_vs_numpy_f64")
                }
                | {
                    k: v
                    for k, v in report["mass_properties"].items()
                    if k in ("volume_m3", "volume_stderr_m3", "volume_relative_error", "fragments", "seconds")
                },
                indent=2,
            )
        )
        print(f"wrote {args.out}/csg_scene.glsl, slice_z0.3.png, fragments_z0.3.png, pattern.json, report.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
