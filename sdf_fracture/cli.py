"""Command line: ``sdf-fracture demo|fracture|simulate|batch|gallery``.

``demo [--out DIR]`` breaks the embedded CSG scene at an impact, simulates the
fragments in pybullet and writes an animated GLB, the poses, the GLSL shader,
slices of the field and of the pattern, and a JSON report.  ``fracture SCENE
--pattern P --out DIR`` writes the fragment meshes (GLB) and a JSON summary;
``simulate`` also animates them.  ``batch MANIFEST --out DIR [--ray auto|ADDRESS]
[--workers N]`` fractures every job of a manifest (``sf.fracture_batch``).
Outputs are written atomically: a failed run leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._files import atomic_write, load_script, staged_folder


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
    grid = shape.evaluate_grid(lo, hi, n, backend="taichi")
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = shape.evaluate_grid(lo, hi, n, backend="taichi")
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
    # the main job: fracture at an impact on the top face, simulate, export
    from .fracture import Impact, export_animation, fracture, simulate

    t0 = time.perf_counter()
    impact = Impact((0.55, 0.2, 0.75), (0.0, 0.0, -1.0), energy=150.0, rotation="random")
    frac = fracture(
        shape,
        voronoi(impact_seeds(32, 1.0, falloff=1.5, inner_radius=0.1, seed=0)),
        impact,
        resolution=64,
        density=2500.0,
        rtol=1e-3,
        seed=0,
    )
    sim = simulate(frac, 2.0, 30.0, seed=0)
    export_animation(frac, sim, out / "fracture.glb")
    sim.save(out / "poses.npz")
    # sphere-traced views of the break, straight from the fragments' SDFs
    from .rendering import Renderer
    from .rendering.scene import fracture_scene
    from .rendering.tracer import scene_and_camera

    t_render = time.perf_counter()
    rest = fracture_scene(frac, fragments=True)
    _, cam = scene_and_camera(frac, simulation=sim, frame=0)  # one camera that sees every frame
    renderer = Renderer((320, 240))
    frames = [
        renderer.render(rest.posed(sim.transforms(int(f))), cam) for f in np.linspace(0, sim.n_frames - 1, 16).round()
    ]
    atomic_write(out / "render.png", iio.imwrite("<bytes>", frames[-1], extension=".png"))
    atomic_write(out / "break.gif", iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=100, loop=0))
    render_s = time.perf_counter() - t_render
    summary = frac.summary()
    report["fracture"] = {
        "impact": {"point_m": list(impact.point), "direction": list(impact.direction), "energy_j": impact.energy},
        "cells": summary["cells"],
        "fragments": summary["fragments"],
        "bonds": summary["bonds"],
        "total_volume_m3": summary["total_volume_m3"],
        "total_volume_relative_error": summary["total_volume_m3"] / CSG_SCENE_VOLUME - 1,
        "frames": sim.n_frames,
        "simulation": sim.stats,
        "timings_s": summary["timings_s"] | {"render_16_frames_s": render_s},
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


def load_scene(spec: str, resolution: int = 64, up: str = "z"):
    """The CSG scene for ``"csg"``, a mesh file (``sf.from_mesh`` at
    ``resolution``, its ``up`` axis), else ``shape`` (or ``shape()``) of a
    script."""
    from . import SDF, csg_scene
    from .sdf.mesh import MESH_SUFFIXES, from_mesh

    if Path(spec).suffix.lower() in MESH_SUFFIXES:
        return from_mesh(spec, resolution, up=up)
    shape = csg_scene() if spec == "csg" else load_script(Path(spec), "shape")
    if not isinstance(shape, SDF):
        raise ValueError(f"{spec}: shape is not an SDF")
    return shape


def load_pattern_spec(spec: str):
    """A saved pattern (.json) or ``pattern()`` of a script."""
    from . import Pattern, load_pattern

    path = Path(spec)
    pattern = load_pattern(path) if path.suffix == ".json" else load_script(path, "pattern")
    if not isinstance(pattern, Pattern):
        raise ValueError(f"{spec}: pattern is not a Pattern")
    return pattern


def parse_interior(text: str | None):
    """``--interior``: ``R,G,B[,A]`` (0-255), an image file, or a material name."""
    if text is None:
        return None
    if "," in text:
        parts = text.split(",")
        try:
            if len(parts) not in (3, 4):
                raise ValueError
            return tuple(int(v) for v in parts)
        except ValueError:
            raise ValueError(f"--interior {text!r}: a colour is R,G,B[,A] integers 0-255") from None
    return text


def run_fracture(args: argparse.Namespace) -> dict:
    """The ``fracture`` and ``simulate`` commands; nothing is written before
    the work has succeeded, and the outputs land together or not at all
    (:func:`_files.staged_folder`)."""
    from .fracture import Impact, export_animation, fracture, simulate

    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {args.out} exists and is not a folder")
    if args.command == "simulate":
        for name in ("seconds", "fps"):
            v = getattr(args, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"--{name} must be a positive number, got {v}")
    from .sdf.mesh import MAX_RESOLUTION

    shape = load_scene(args.scene, min(args.resolution, MAX_RESOLUTION), args.up)
    pattern = load_pattern_spec(args.pattern)
    impact = Impact(tuple(args.impact), tuple(args.direction), args.energy) if args.impact else None
    frac = fracture(
        shape,
        pattern,
        impact,
        args.partial_radius,
        args.resolution,
        density=args.density,
        rtol=args.rtol,
        seed=args.seed,
        refine=args.refine,
        interior=parse_interior(args.interior),
    )
    if args.command == "simulate":
        t0 = time.perf_counter()
        sim = simulate(frac, args.seconds, args.fps, seed=args.seed)
        summary = frac.summary()
        summary["timings_s"]["simulation_s"] = time.perf_counter() - t0
        summary["frames"] = sim.n_frames
        summary["simulation"] = sim.stats
    else:
        summary = frac.summary()
    # every output lands together or none does (Ctrl-C, a full disk: the folder stays as it was)
    with staged_folder(args.out) as stage:
        if args.command == "simulate":
            export_animation(frac, sim, stage / "animation.glb")
            sim.save(stage / "poses.npz")
        else:
            frac.export(stage / "fragments.glb")
        atomic_write(stage / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sdf-fracture", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_demo = sub.add_parser("demo", help="run the embedded demo and write its outputs")
    p_demo.add_argument(
        "--out", type=Path, default=None, help="output folder (default: out); with --offscreen, the PNG to write"
    )
    p_demo.add_argument(
        "--realtime",
        action="store_true",
        help="open a window: click the object to shoot it (Taichi GGUI, needs Vulkan)",
    )
    p_demo.add_argument(
        "--offscreen",
        action="store_true",
        help="the real-time demo without a window: one scripted click, the last frame to --out",
    )
    p_demo.add_argument(
        "--object",
        help="with --realtime or --offscreen: break this instead of the CSG scene: a mesh file "
        "(.obj, .glb, .stl, .ply, ...) or a .py file defining shape()",
    )
    p_demo.add_argument(
        "--up", choices=("z", "y", "x"), default="z", help="the --object mesh's up axis (y for glTF; default z)"
    )
    p_demo.add_argument(
        "--structure",
        choices=("wall", "pillar", "tower", "vase"),
        help="with --realtime or --offscreen: a destruction demo: shoot this pre-fractured, anchored "
        "structure; pieces fall and break again on landing",
    )
    p_demo.add_argument(
        "--energy", type=float, default=None, help="impact energy in J (default 150; 400 with --structure)"
    )
    p_demo.add_argument("--frames", type=int, default=60, help="frames after the fragments appear (--offscreen)")
    p_demo.add_argument("--size", type=int, nargs=2, default=(480, 360), metavar=("W", "H"))
    p_demo.add_argument("--arch", default="cpu", help="Taichi backend: cpu, cuda, vulkan, gpu (default cpu)")
    p_demo.add_argument("--stats", type=Path, help="with --realtime: write per-frame times (JSON) here")
    p_batch = sub.add_parser("batch", help="fracture every job of a manifest, locally or on a Ray cluster")
    p_batch.add_argument("manifest", type=Path, help='a JSON manifest: {"jobs": [{"id", "object", "pattern", ...}]}')
    p_batch.add_argument("--out", type=Path, required=True, help="results folder: one folder per job")
    p_batch.add_argument("--ray", default=None, metavar="auto|ADDRESS", help="run on Ray actors (auto, host:port)")
    p_batch.add_argument("--workers", type=int, default=2, help="worker processes or actors (default 2)")
    p_batch.add_argument("--retries", type=int, default=1, help="extra tries of a failing job (default 1)")
    p_batch.add_argument("--arch", default="cpu", help="Taichi backend of the workers (cuda actors ask Ray for a GPU)")
    p_gal = sub.add_parser("gallery", help="render the gallery (patterns, break animation, live shader) into a folder")
    p_gal.add_argument("--out", type=Path, default=Path("gallery"), help="output folder (default: gallery)")
    p_gal.add_argument("--size", type=int, nargs=2, default=(480, 360), metavar=("W", "H"))
    p_gal.add_argument("--frames", type=int, default=60, help="frames of the break animation (default 60)")
    p_gal.add_argument("--spp", type=int, default=2, help="samples per pixel of the stills (default 2)")
    p_gal.add_argument(
        "--source",
        type=Path,
        default=Path("."),
        help="folder holding patterns/ and benchmarks/results/ (default: the working directory, the checkout)",
    )
    for name, text in (
        ("fracture", "break a scene with a pattern; write fragment meshes and a JSON summary"),
        ("simulate", "break a scene and animate the fragments; write an animated GLB and poses"),
    ):
        p = sub.add_parser(name, help=text)
        p.add_argument(
            "scene",
            help="'csg' (sf.csg_scene()), a mesh file (.obj, .glb, .stl, .ply, ...) or a .py file defining shape()",
        )
        p.add_argument(
            "--up", choices=("z", "y", "x"), default="z", help="a mesh file's up axis (y for glTF; default z)"
        )
        p.add_argument(
            "--interior",
            help="cut faces' material: R,G,B[,A] (0-255), an image file (a texture) or a material name",
        )
        p.add_argument("--pattern", required=True, help="a pattern .json (sf.save_pattern) or a .py defining pattern()")
        p.add_argument("--out", type=Path, required=True, help="output folder")
        p.add_argument("--impact", type=float, nargs=3, metavar=("X", "Y", "Z"), help="impact point (m)")
        p.add_argument("--direction", type=float, nargs=3, default=(0.0, 0.0, -1.0), metavar=("DX", "DY", "DZ"))
        p.add_argument("--energy", type=float, default=50.0, help="impact energy (J, default 50)")
        p.add_argument("--partial-radius", type=float, help="only fragments this close to the impact detach (m)")
        p.add_argument("--resolution", type=int, default=96, help="meshing cells along the longest side")
        p.add_argument("--density", type=float, default=1000.0, help="kg/m^3 (default 1000)")
        p.add_argument("--rtol", type=float, default=1e-3, help="relative accuracy of the volumes (default 1e-3)")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument(
            "--refine",
            action="store_true",
            help="mesh the corners where several cells crowd into one meshing cell exactly "
            "(for export; several times the meshing time)",
        )
        if name == "simulate":
            p.add_argument("--seconds", type=float, default=2.0)
            p.add_argument("--fps", type=float, default=30.0)
    args = parser.parse_args(argv)
    if args.command in ("fracture", "simulate"):
        try:
            summary = run_fracture(args)
        except (ValueError, OSError) as exc:
            print(f"sdf-fracture {args.command}: error: {exc}", file=sys.stderr)
            return 2
        print(json.dumps({k: v for k, v in summary.items() if not k.endswith("_list")}, indent=2))
        return 0
    if args.command == "batch":
        from .scale.batch import fracture_batch, load_manifest

        try:
            jobs = load_manifest(args.manifest)
            report = fracture_batch(
                jobs, args.out, args.ray, workers=args.workers, retries=args.retries, arch=args.arch
            )
        except (ValueError, OSError) as exc:
            print(f"sdf-fracture batch: error: {exc}", file=sys.stderr)
            return 2
        print(report.table())
        atomic_write(args.out / "batch.json", (json.dumps(report.to_dict(), indent=2) + "\n").encode())
        return 1 if report.failed else 0
    if args.command == "gallery":
        from .apps.gallery import build_gallery

        try:
            path = build_gallery(args.out, size=tuple(args.size), frames=args.frames, spp=args.spp, source=args.source)
        except (ValueError, OSError) as exc:
            print(f"sdf-fracture gallery: error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {path}")
        return 0
    if args.command == "demo" and (args.realtime or args.offscreen):
        from .apps.realtime import run_realtime

        if args.offscreen and args.out is None:
            print("sdf-fracture demo: error: --offscreen needs --out FILE.png", file=sys.stderr)
            return 2
        if args.structure and args.object:
            print("sdf-fracture demo: error: --structure and --object are exclusive", file=sys.stderr)
            return 2
        try:
            shape = load_scene(args.object, up=args.up) if args.object else None
            energy = args.energy if args.energy is not None else (400.0 if args.structure else 150.0)
            summary = run_realtime(
                shape,
                structure=args.structure,
                energy=energy,
                size=tuple(args.size),
                arch=args.arch,
                offscreen=args.offscreen,
                frames=args.frames,
                out=args.out if args.offscreen else None,
                stats=args.stats,
            )
        except (ValueError, RuntimeError, OSError) as exc:
            print(f"sdf-fracture demo: error: {exc}", file=sys.stderr)
            return 2
        print(json.dumps(summary, indent=2, default=float))
        return 0
    if args.command == "demo" and (args.object or args.structure):
        flag = "--object" if args.object else "--structure"
        print(f"sdf-fracture demo: error: {flag} needs --realtime or --offscreen", file=sys.stderr)
        return 2
    if args.command == "demo":
        args.out = args.out or Path("out")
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
        fr = report["fracture"]
        print(
            f"fractured into {fr['fragments']} fragments ({fr['cells']['broad_phase']} cells culled), "
            f"simulated {fr['frames']} frames in {fr['seconds']:.1f} s"
        )
        print(
            f"wrote {args.out}/fracture.glb, poses.npz, render.png, break.gif, csg_scene.glsl, slice_z0.3.png, "
            "fragments_z0.3.png, pattern.json, report.json"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
