"""Render time against image error, and the real-time demo's frame times.

1. Sphere-traced frames of the CSG scene cut into 1, 16, 64 and 256 pieces
   (uniform Voronoi seeds, pieces pushed apart by 15%) at 640x480 with soft
   shadows and ambient occlusion, on this machine's CPU cores (Taichi), side
   by side with the same scene as the generated GLSL shader drawn by Mesa's
   llvmpipe through moderngl (the peer: the same algorithm in a mature
   shader JIT).  Also the pieces each pixel evaluated (the cost of the
   per-ray culling) and the two images' PSNR.
2. Time against error: the 64-piece frame at 1, 2 and 4 samples per pixel
   against a 16-sample reference (PSNR).
3. The real-time demo offscreen (``sdf-fracture demo --realtime
   --offscreen``): frame times while the fracture runs in the worker and
   after, as a histogram.

Writes benchmarks/results/render.csv, render_spp.csv, render_frames.csv and
render.png.  ``--quick``: 320x240, fewer repeats.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import sdf_fracture as sf
from sdf_fracture.rendering.scene import scene_of
from sdf_fracture.rendering.tracer import default_camera

sys.path.insert(0, str(Path(__file__).parent))
from common import best_of, write_csv  # noqa: E402

RESULTS = Path(__file__).parent / "results"
GL_PEER_MAX_PIECES = 64


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def scene(n: int):
    shape = sf.csg_scene()
    if n == 1:
        return scene_of(shape)
    seeds = sf.uniform_seeds(n, (-0.75, -0.75, -0.75), (0.75, 0.75, 0.75), seed=3)
    return scene_of(sf.fracture(shape, sf.voronoi(seeds), resolution=32), explode=0.15)


def frames(size: tuple[int, int], repeats: int) -> tuple[list[dict], list[dict]]:
    from sdf_fracture.backends import gl
    from sdf_fracture.rendering.shader import complete, shadertoy

    gl_ok, gl_reason = gl.gl_available()
    rows, spp_rows = [], []
    r = sf.Renderer(size)
    for n in (1, 16, 64, 256):
        sc = scene(n)
        cam = default_camera(sc)
        t0 = time.perf_counter()
        ours = r.render(sc, cam)  # compiles the structure once
        first = time.perf_counter() - t0
        t = best_of(lambda sc=sc, cam=cam: r.render(sc, cam), repeats)
        evals = float(r.buffers["evaluations"].mean())
        row = dict(
            pieces=sc.n_pieces,
            width=size[0],
            height=size[1],
            taichi_s=t,
            taichi_fps=1 / t,
            first_frame_s=first,
            evaluations_per_pixel=evals,
            glsl_llvmpipe_s=float("nan"),
            ratio_llvmpipe_over_taichi=float("nan"),
            psnr_glsl_vs_taichi_db=float("nan"),
        )
        if gl_ok and sc.n_pieces > GL_PEER_MAX_PIECES:
            print(
                f"no GLSL peer at {sc.n_pieces} pieces: llvmpipe compiled the 256-piece constant tables for over "
                "5 minutes without finishing (this machine, once); Shadertoy-style const arrays suit fewer pieces"
            )
        elif gl_ok:
            src = complete(shadertoy(sc, cam))
            theirs = gl.render_fragment_shader(src, size)  # compile
            tg = best_of(lambda src=src: gl.render_fragment_shader(src, size), repeats)
            img = np.round(np.clip(theirs[..., :3], 0, 1) * 255).astype(np.uint8)
            row.update(glsl_llvmpipe_s=tg, ratio_llvmpipe_over_taichi=tg / t, psnr_glsl_vs_taichi_db=_psnr(ours, img))
        else:
            print(f"no GLSL peer: {gl_reason}")
        rows.append(row)
        print(
            f"{sc.n_pieces:4d} pieces: {t * 1e3:7.1f} ms ({1 / t:5.2f} frames/s), {evals:5.1f} piece evaluations "
            f"per pixel; llvmpipe {row['glsl_llvmpipe_s'] * 1e3:7.1f} ms "
            f"(x{row['ratio_llvmpipe_over_taichi']:.2f}), PSNR {row['psnr_glsl_vs_taichi_db']:.1f} dB"
        )
        if n == 64:
            ref = r.render(sc, cam, spp=16)
            for spp in (1, 2, 4):
                ts = best_of(lambda sc=sc, cam=cam, spp=spp: r.render(sc, cam, spp=spp), repeats)
                img = r.render(sc, cam, spp=spp)
                spp_rows.append(dict(pieces=sc.n_pieces, spp=spp, seconds=ts, psnr_vs_spp16_db=_psnr(img, ref)))
                print(f"  spp {spp}: {ts * 1e3:7.1f} ms, PSNR {spp_rows[-1]['psnr_vs_spp16_db']:.1f} dB against 16 spp")
    return rows, spp_rows


def demo_frames(size: tuple[int, int], n_frames: int) -> tuple[list[dict], dict | None]:
    """The offscreen demo in a subprocess (GGUI may abort its process)."""
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "stats.json"
        code = (
            "from sdf_fracture.apps.realtime import run_realtime\n"
            f"run_realtime(offscreen=True, size={tuple(size)!r}, frames={n_frames}, out={str(Path(tmp) / 'f.png')!r}, "
            f"stats={str(stats)!r})\n"
        )
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
        if proc.returncode != 0 or not stats.is_file():
            print(f"demo frames not measured (exit {proc.returncode}): {proc.stderr.strip()[-400:]}")
            return [], None
        data = json.loads(stats.read_text())
    records = data["frames"]
    rows = [
        dict(
            frame=i,
            total_ms=r["total_ms"],
            render_ms=r["render_ms"],
            physics_ms=r["physics_ms"],
            poll_ms=r["poll_ms"],
            pending=bool(r["pending"]),
            fragments=r["fragments"],
        )
        for i, r in enumerate(records)
    ]
    return rows, data["summary"]


def histogram(rows: list[dict], key: str, which) -> str:
    values = np.array([r[key] for r in rows if which(r)])
    if not len(values):
        return "  (none)"
    edges = [0, 10, 20, 33, 50, 100, 200, 400, 1e9]
    counts, _ = np.histogram(values, bins=edges)
    out = []
    for lo, hi, c in zip(edges[:-1], edges[1:], counts, strict=True):
        label = f"{lo:g}-{hi:g} ms" if hi < 1e9 else f">{lo:g} ms"
        out.append(f"  {label:>12}: {c:4d} {'#' * min(60, int(c))}")
    return "\n".join(out)


def plot(rows: list[dict], spp_rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9.5, 3.6))
    n = [r["pieces"] for r in rows]
    a.loglog(n, [r["taichi_s"] * 1e3 for r in rows], "o-", label="sf.render (Taichi, CPU)")
    if not np.isnan(rows[0]["glsl_llvmpipe_s"]):
        a.loglog(n, [r["glsl_llvmpipe_s"] * 1e3 for r in rows], "s--", label="same GLSL on Mesa llvmpipe")
    a.axhline(200, color="grey", lw=0.8, ls=":", label="5 frames/s")
    a.set_xlabel("pieces")
    a.set_ylabel(f"ms per {rows[0]['width']}x{rows[0]['height']} frame")
    a.set_title("render time (shadows + AO)")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=7)
    if spp_rows:
        b.plot([r["seconds"] * 1e3 for r in spp_rows], [r["psnr_vs_spp16_db"] for r in spp_rows], "o-")
        for r in spp_rows:
            b.annotate(f"{r['spp']} spp", (r["seconds"] * 1e3, r["psnr_vs_spp16_db"]), fontsize=7)
        b.set_xlabel("ms per frame")
        b.set_ylabel("PSNR against 16 spp (dB)")
        b.set_title(f"time against error, {spp_rows[0]['pieces']} pieces")
        b.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(RESULTS / "render.png", dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    sf.init("cpu")
    size = (320, 240) if args.quick else (640, 480)
    rows, spp_rows = frames(size, 2 if args.quick else 5)
    write_csv(RESULTS / "render.csv", rows)
    write_csv(RESULTS / "render_spp.csv", spp_rows)
    demo_rows, summary = demo_frames((480, 360), 20 if args.quick else 60)
    if demo_rows:
        write_csv(RESULTS / "render_frames.csv", demo_rows)
        print("demo frame times while the worker fractures (480x360):")
        print(histogram(demo_rows, "total_ms", lambda r: r["pending"]))
        print("demo frame times with fragments in the physics world:")
        print(histogram(demo_rows, "total_ms", lambda r: r["fragments"] > 0))
        print(json.dumps(summary, indent=2))
    plot(rows, spp_rows)
    print(f"wrote {RESULTS}/render.csv, render_spp.csv, render_frames.csv, render.png")


if __name__ == "__main__":
    main()
