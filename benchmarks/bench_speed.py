"""How fast a fracture is at every stage a user meets, each figure printed
beside its target, and fragment volume error against time with the exact
mesh pipeline (manifold3d) measured in the same run.

1. ``import``: ``python -c "import sdf_fracture"`` in a new process (median of 3).
2. ``cold`` / ``warm-cache``: README's "Break something" (CSG scene, 32 impact
   seeds, resolution 64, rtol 1e-3; cells, fragments, hulls, a 2 s
   simulation) in a new process with an empty Taichi cache, then in another
   new process with the cache it left.  ``in-process``: the same fracture
   with another seed, again in that process (cells, fragments, hulls).
3. ``service``: ``sf.FractureService``, 64 impact cells: meshed requests
   (resolution 48, rtol 3e-3; the first compiles in the worker), then, after
   ``warm_up``, real-time requests (``meshes=False``) at impacts whose
   pattern placements nothing before computed (as every new impact in a
   game: the cells' polytopes are not cached); and the offscreen
   real-time demo's click-to-fragments latency (needs GGUI, i.e. Vulkan).
4. ``accuracy``: fragment volumes against time on five cases: the CSG scene
   with 32 and 128 uniform Voronoi cells and with 64 impact cells (slivers
   near the impact, seeds outside the object), a hollow sphere with a 3 cm
   wall and a 12 mm glass pane, 32 cells each.  The worst relative fragment
   volume error (fragments above 1e-3 of the total, against the
   Richardson-extrapolated exact reference of tests/references.py; the pane's
   is exact) against wall time.  Ours: ``sf.fragment_mass_properties`` at
   several rtol, on the exact-chord path (the default for these scenes) and
   the sphere tracer (``method="trace"``), kernels compiled beforehand.  Peer:
   the scene tessellated by manifold3d with n segments (plain, and
   area-matched: each polygon scaled to the circle's area, each sphere to its
   volume), intersected with every convex cell, volumes.

    python benchmarks/bench_speed.py [--quick | --full] [--sections import,cold,service,accuracy,islands]
                                     [--optimize fast-compile|full]

6. ``frontend`` (not in the default run): Taichi's Python-to-IR step of the
   README fracture's kernels in a new process with a warm cache, on Taichi's
   own frontend and on the one ``sf.init`` sets up (``runtime.py``), two runs
   each, alternating.

5. ``islands``: pieces per cell on the CSG scene (32 and 128 uniform cells,
   64 impact cells) at the default resolution and in the real-time path,
   against manifold3d's connected pieces, with the lattice's own mesh
   islands beside them.

writes benchmarks/results/speed_stages.csv (speed_stages_full.csv with
``--optimize full``; speed_stages_partial.csv when only some of import, cold and
service run), speed_accuracy.csv, speed_accuracy.png and speed_islands.csv.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from common import write_csv  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]

# README's "Break something": the object, its impact seeds and the hit
_SCENE = r"""
shape = sf.csg_scene()
seeds = sf.impact_seeds(32, 1.0, falloff=1.5, inner_radius=0.1, seed=0)
hit = sf.Impact(point=(0.55, 0.2, 0.75), direction=(0, 0, -1), energy=150.0)
"""

# that example with a clock around each stage; then the same fracture with
# another seed in the same process
_README = (
    r"""
import json, os, time
t0 = time.perf_counter()
import sdf_fracture as sf
t_import = time.perf_counter() - t0
sf.init("cpu", optimize=os.environ.get("SDF_FRACTURE_BENCH_OPTIMIZE", "fast-compile"))
"""
    + _SCENE
    + r"""

def run(seed):
    out = {}
    t = time.perf_counter()
    frac = sf.fracture(shape, sf.voronoi(seeds), hit, resolution=64, density=2500.0, rtol=1e-3, seed=seed)
    _ = frac.cells
    out["cells"] = time.perf_counter() - t
    t = time.perf_counter()
    _ = frac.fragments
    out["fragments"] = time.perf_counter() - t
    t = time.perf_counter()
    _ = frac.collision_parts
    out["hulls"] = time.perf_counter() - t
    return frac, out

t_setup = time.perf_counter() - t0  # import, sf.init and the scene (the modules it loads)
frac, first = run(0)
t = time.perf_counter()
sim = sf.simulate(frac, seconds=2.0, fps=30)
first["simulate"] = time.perf_counter() - t
first["import"] = t_import
first["setup"] = t_setup
first["total"] = time.perf_counter() - t0
_, again = run(1)
print("RESULT " + json.dumps(dict(first=first, again=again, fragments=len(frac.fragments))))
"""
)

# the README fracture (cells, fragments) with Taichi's Python-to-IR step timed
# (``Kernel.materialize``), on Taichi's own frontend or on sf.init's
_FRONTEND = (
    r"""
import json, os, time
from taichi.lang import kernel_impl
import sdf_fracture as sf
if os.environ["SDF_FRACTURE_BENCH_FRONTEND"] == "taichi":
    sf.runtime._fast_frontend = lambda enable: None
ir = [0.0]
materialize = kernel_impl.Kernel.materialize
def timed(self, *args, **kwargs):
    t = time.perf_counter()
    try:
        return materialize(self, *args, **kwargs)
    finally:
        ir[0] += time.perf_counter() - t
kernel_impl.Kernel.materialize = timed
sf.init("cpu")
"""
    + _SCENE
    + r"""
frac = sf.fracture(shape, sf.voronoi(seeds), hit, resolution=64, density=2500.0, rtol=1e-3, seed=0)
t = time.perf_counter()
_ = frac.cells
cells = time.perf_counter() - t
ir_cells = ir[0]
t = time.perf_counter()
_ = frac.fragments
print("RESULT " + json.dumps(dict(cells=cells, fragments=time.perf_counter() - t, ir_cells=ir_cells,
                                  ir_fragments=ir[0] - ir_cells)))
"""
)

_SERVICE = r"""
import json, time
import sdf_fracture as sf

if __name__ == "__main__":
    shape = sf.csg_scene()
    seeds = sf.impact_seeds(64, 1.0, falloff=2.0, seed=0)
    points = ((0.55, 0.2, 0.75), (-0.3, 0.5, 0.7), (0.1, -0.6, 0.7), (0.6, -0.3, 0.6))
    out = dict(meshed=[], realtime=[])
    with sf.FractureService() as service:
        for k, p in enumerate(points[:3]):  # meshed: the first request compiles in the worker
            t = time.perf_counter()
            fut = service.submit(shape, sf.voronoi(seeds), sf.Impact(p, (0, 0, -1)), resolution=48, rtol=3e-3, seed=k)
            frac, seconds = fut.result()
            out["meshed"].append(dict(wall_s=time.perf_counter() - t, worker_s=seconds, fragments=len(frac.fragments)))
        service.warm_up(shape, sf.voronoi(seeds), meshes=False).result()
        for k, p in enumerate(points):  # new placements (seeds the meshed requests did not use): nothing cached
            fut = service.submit(shape, sf.voronoi(seeds), sf.Impact(p, (0, 0, -1)), rtol=1e-2, seed=10 + k, meshes=False)
            frac, seconds = fut.result()
            t = frac.timings  # cumulative: cells, then islands, then the hulls (and their bodies)
            out["realtime"].append(dict(worker_s=seconds, fragments=len(frac.fragments),
                                        mass_s=t["mass_properties_s"], islands_s=t["islands_s"],
                                        hulls_s=t["hulls_s"] - t["islands_s"] - t["mass_properties_s"]))
    print("RESULT " + json.dumps(out))
"""

_DEMO = r"""
import json, sys, tempfile
from sdf_fracture.apps.realtime import run_realtime

if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        s = run_realtime(size=(480, 360), offscreen=True, frames=5, out=tmp + "/last.png")
    print("RESULT " + json.dumps(dict(latency_s=s["first_frame_latency_seconds"],
                                      switch_s=s["fracture_latency_seconds"], worker_s=s["fracture_seconds"],
                                      fragments=s["fragments"], frame_ms_p50=s["frame_ms"]["p50"],
                                      render_ms_p50=s["render_ms"]["p50"], switch_frame_ms=s["switch_frame_ms"])))
"""


def _child(code: str, cache: str, timeout: float = 1800, optimize: str = "fast-compile", **env_extra: str) -> dict:
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=cache, SDF_FRACTURE_BENCH_OPTIMIZE=optimize, **env_extra)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if r.returncode != 0 or line is None:
        raise RuntimeError(f"benchmark child failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return json.loads(line[7:])


def _row(rows: list[dict], stage: str, seconds: float, target: float | None, note: str = "") -> None:
    ok = "" if target is None else ("met" if seconds <= target else "NOT met")
    rows.append(
        dict(
            stage=stage, seconds=round(seconds, 4), target_s=target if target is not None else "", status=ok, note=note
        )
    )
    tgt = f"<= {target:g} s" if target is not None else ""
    print(f"  {stage:46s} {seconds:9.3f} s  {tgt:10s} {ok:8s} {note}", flush=True)


def stages(sections: set[str], optimize: str) -> list[dict]:
    rows: list[dict] = []
    if "import" in sections:
        times = []
        for _ in range(3):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import sdf_fracture"], check=True, cwd=ROOT, capture_output=True)
            times.append(time.perf_counter() - t)
        _row(rows, "import sdf_fracture (new process)", float(np.median(times)), 1.0)
    if "cold" in sections:
        with tempfile.TemporaryDirectory() as cache:
            cold = _child(_README, cache, optimize=optimize)
            warm = _child(_README, cache, optimize=optimize)
        for label, res, target in (("empty Taichi cache", cold, 20.0), ("warm Taichi cache", warm, 4.0)):
            f = res["first"]
            parts = ", ".join(f"{k} {f[k]:.2f}" for k in ("setup", "cells", "fragments", "hulls", "simulate"))
            _row(rows, f"README example, new process, {label}", f["total"], target, parts)
        a = warm["again"]
        _row(
            rows,
            "same fracture again in-process (cells+frags+hulls)",
            a["cells"] + a["fragments"] + a["hulls"],
            0.5,
            f"cells {a['cells']:.3f}, fragments {a['fragments']:.3f}, hulls {a['hulls']:.3f}",
        )
    if "frontend" in sections:
        # each frontend warms its own cache first (the error snippets may enter
        # Taichi's cache keys), then the two run alternately, twice each
        with tempfile.TemporaryDirectory() as c_taichi, tempfile.TemporaryDirectory() as c_ours:
            caches = dict(taichi=c_taichi, ours=c_ours)
            for mode, cache in caches.items():
                _child(_FRONTEND, cache, SDF_FRACTURE_BENCH_FRONTEND=mode)
            got: dict[str, list[dict]] = dict(taichi=[], ours=[])
            for _ in range(2):
                for mode, cache in caches.items():
                    got[mode].append(_child(_FRONTEND, cache, SDF_FRACTURE_BENCH_FRONTEND=mode))
        for mode, label in (("taichi", "Taichi's own"), ("ours", "sf.init's")):
            ir, fr, ic = ([f"{r[k]:.2f}" for r in got[mode]] for k in ("ir_fragments", "fragments", "ir_cells"))
            _row(
                rows,
                f"frontend {label}: meshing IR step (warm cache)",
                min(r["ir_fragments"] for r in got[mode]),
                None,
                f"runs {', '.join(ir)} s; fragments {', '.join(fr)} s; cells' IR {', '.join(ic)} s",
            )
        ratio = min(r["ir_fragments"] for r in got["taichi"]) / min(r["ir_fragments"] for r in got["ours"])
        print(f"  Taichi's frontend over sf.init's (meshing IR step, best of two): {ratio:.2f}x")
    if "service" in sections:
        with tempfile.TemporaryDirectory() as cache:
            res = _child(_SERVICE, cache)
            m, rt = res["meshed"], res["realtime"]
            _row(
                rows,
                "FractureService meshed, first request (compiles)",
                m[0]["wall_s"],
                None,
                f"{m[0]['fragments']} fragments, resolution 48, rtol 3e-3",
            )
            for k, r in enumerate(m[1:], 2):
                _row(
                    rows,
                    f"FractureService meshed, request {k}",
                    r["worker_s"],
                    None,
                    f"{r['fragments']} fragments, meshes and hulls",
                )
            for k, r in enumerate(rt, 1):
                _row(
                    rows,
                    f"FractureService real time (meshes=False), request {k}",
                    r["worker_s"],
                    0.1,
                    f"{r['fragments']} fragments, 64 impact cells, one worker thread; mass {r['mass_s']:.3f}, "
                    f"islands {r['islands_s']:.3f}, hulls {r['hulls_s']:.3f}",
                )
            try:
                demo = _child(_DEMO, cache, timeout=600)
            except RuntimeError as exc:  # no Vulkan for GGUI: say so, measure the rest
                print(f"  real-time demo not measured: {str(exc).splitlines()[-1]}")
            else:
                _row(
                    rows,
                    "demo: click to first fragment frame",
                    demo["latency_s"],
                    0.25,
                    f"switched in at {demo['switch_s']:.3f} s, worker {demo['worker_s']:.3f} s, "
                    f"{demo['fragments']} fragments, render p50 {demo['render_ms_p50']:.0f} ms, "
                    f"switch frame {demo['switch_frame_ms']:.0f} ms",
                )
    return rows


# -- accuracy against time ----------------------------------------------------
def _m3_sphere(r: float, segments: int, area_matched: bool):
    import manifold3d as m3

    s = m3.Manifold.sphere(r, segments)
    if area_matched:
        s = s.scale(((4 / 3 * math.pi * r**3 / s.volume()) ** (1 / 3),) * 3)
    return s


def _scene_manifold(segments: int, area_matched: bool):
    import manifold3d as m3

    theta = 2 * math.pi / segments
    k = math.sqrt(theta / math.sin(theta)) if area_matched else 1.0
    s = _m3_sphere(1.0, segments, area_matched) ^ m3.Manifold.cube((1.5, 1.5, 1.5), True)
    c = m3.Manifold.cylinder(4.0, 0.5 * k, 0.5 * k, segments, True)
    return s - (c + c.rotate((90, 0, 0)) + c.rotate((0, 90, 0)))


def _hollow_manifold(segments: int, area_matched: bool):
    return _m3_sphere(0.6, segments, area_matched) - _m3_sphere(0.57, segments, area_matched)


def _pane_manifold(segments: int, area_matched: bool):
    import manifold3d as m3

    return m3.Manifold.cube((1.2, 0.9, 0.012), True)


def _cases(quick: bool) -> list[tuple[str, object, np.ndarray, object, bool]]:
    """(name, shape, seeds, manifold builder, curved) per accuracy case."""
    import sdf_fracture as sf

    csg = sf.csg_scene()
    lo, hi = csg.bounds
    cases = [("CSG scene, 32 cells", csg, sf.uniform_seeds(32, lo, hi, seed=1), _scene_manifold, True)]
    if not quick:
        impact = sf.impact_seeds(64, 1.0, falloff=2.0, seed=0) + np.array([0.55, 0.2, 0.75])
        hollow = sf.sphere(0.6) - sf.sphere(0.57)
        pane = sf.box((1.2, 0.9, 0.012))
        cases += [
            ("CSG scene, 128 cells", csg, sf.uniform_seeds(128, lo, hi, seed=1), _scene_manifold, True),
            ("CSG scene, 64 impact cells (slivers)", csg, impact, _scene_manifold, True),
            (
                "hollow sphere (3 cm wall), 32 cells",
                hollow,
                sf.uniform_seeds(32, *hollow.bounds, seed=2),
                _hollow_manifold,
                True,
            ),
            ("glass pane (12 mm), 32 cells", pane, sf.uniform_seeds(32, *pane.bounds, seed=3), _pane_manifold, False),
        ]
    return cases


def _worst(vol: np.ndarray, ref: np.ndarray) -> float:
    big = ref >= 1e-3 * ref.sum()
    return float(np.max(np.abs(vol[big] / ref[big] - 1)))


def accuracy(quick: bool, full: bool) -> list[dict]:
    from references import fragment_volumes, voronoi_cell_manifold

    import sdf_fracture as sf
    from sdf_fracture.sampling.mass import clear_reference_cache

    rows = []
    chords = (1e-2, 1e-3, 1e-4) if quick else (1e-2, 3e-3, 2e-3, 1e-3, 5e-4, 3e-4, 1e-4, 3e-5, 1e-5, 4e-6)
    traced = (1e-2,) if quick else (1e-2, 3e-3, 1e-3) + ((3e-4,) if full else ())
    segs = (64, 128, 256) if quick else (64, 128, 256, 512, 1024, 2048)
    for case, shape, seeds, solid_of, curved in _cases(quick):
        ref = fragment_volumes(lambda n, f=solid_of: f(n, False), seeds, (1024, 2048) if curved else (64, 128))
        pattern = sf.voronoi(seeds)
        for method, rtols in (("exact chords", chords), ("sphere tracing", traced)):
            sf.fragment_mass_properties(
                shape, pattern, rtol=1e-1, method="trace" if method == "sphere tracing" else "auto"
            )
            for rtol in rtols:
                clear_reference_cache()  # each estimate as an object's first (its reference volume too)
                t = time.perf_counter()
                m = sf.fragment_mass_properties(
                    shape, pattern, rtol=rtol, method="trace" if method == "sphere tracing" else "auto"
                )
                dt = time.perf_counter() - t
                rows.append(
                    dict(
                        case=case,
                        method=f"ours ({method})",
                        setting=f"rtol {rtol:g}",
                        seconds=dt,
                        worst_rel_error=_worst(m.volume, ref),
                    )
                )
                print(
                    f"  {case:40s} {rows[-1]['method']:26s} {rows[-1]['setting']:12s} {dt:8.3f} s  "
                    f"worst {rows[-1]['worst_rel_error']:.2e}",
                    flush=True,
                )
        cells = [voronoi_cell_manifold(seeds, i) for i in range(len(seeds))]
        for matched in (False, True) if curved else (False,):
            for n in segs if curved else (0,):
                t = time.perf_counter()
                solid = solid_of(n, matched)
                vol = np.array([(solid ^ c).volume() for c in cells])
                dt = time.perf_counter() - t
                label = "manifold3d, area-matched" if matched else "manifold3d, plain"
                rows.append(
                    dict(
                        case=case,
                        method=label,
                        setting=f"{n} segments" if curved else "exact polytopes",
                        seconds=dt,
                        worst_rel_error=_worst(vol, ref),
                    )
                )
                print(
                    f"  {case:40s} {label:26s} {rows[-1]['setting']:12s} {dt:8.3f} s  "
                    f"worst {rows[-1]['worst_rel_error']:.2e}",
                    flush=True,
                )
    _ratios(rows)
    return rows


def islands() -> list[dict]:
    """Pieces per cell against manifold3d's connected pieces (CSG scene
    tessellated with 512 segments), at the default resolution and in the
    real-time path; the meshes' own islands (what the lattice alone says)
    beside them."""
    from collections import Counter

    from references import csg_scene_manifold, voronoi_cell_manifold

    import sdf_fracture as sf
    from sdf_fracture.fracture.pipeline import MIN_ISLAND
    from sdf_fracture.patterns.voronoi import voronoi_seeds

    shape = sf.csg_scene()
    lo, hi = shape.bounds
    solid = csg_scene_manifold(512)
    thr = MIN_ISLAND * solid.volume()
    hit = sf.Impact((0.55, 0.2, 0.75), (0, 0, -1))
    cases = [
        (f"uniform {n}, seeds {s}", sf.voronoi(sf.uniform_seeds(n, lo, hi, seed=s)), None)
        for n in (32, 128)
        for s in (1, 2, 3)
    ]
    cases += [(f"impact 64, seeds {s}", sf.voronoi(sf.impact_seeds(64, 1.0, falloff=2.0, seed=s)), hit) for s in (0, 1)]
    _ = sf.fracture(shape, cases[0][1], resolution=16, rtol=1e-2).fragments  # compile
    rows = []
    print("\nislands: pieces per cell against manifold3d's connected pieces (CSG scene)")
    print(
        f"{'case':<22} {'exact':>6} {'>=min':>6} {'lattice':>8} {'off':>4} {'ours':>6} {'cells off':>9} {'rt':>5} "
        f"{'rt off':>6} {'islands s':>9} {'rt islands s':>12}"
    )
    for name, pattern, impact in cases:
        frac = sf.fracture(shape, pattern, impact, rtol=1e-2)
        fast = sf.fracture(shape, pattern, impact, rtol=1e-2, meshes=False)
        seeds = voronoi_seeds(frac.pattern)[0]
        vols = [
            [p.volume() for p in (solid ^ voronoi_cell_manifold(seeds, i)).decompose() if p.volume() > 0]
            for i in range(len(seeds))
        ]
        exact = np.array([len(v) for v in vols])
        above = np.array([sum(x >= thr for x in v) for v in vols])
        # a piece within 2x of MIN_ISLAND may go either way; a cell whose
        # pieces are all below it is one fragment if the rays saw it
        least = np.array([sum(x >= 2 * thr for x in v) for v in vols])
        most = np.array([max(sum(x >= thr / 2 for x in v), int(len(v) > 0)) for v in vols])
        lattice = np.zeros(len(seeds), int)
        for fm in frac._meshes:
            lattice[fm.cell] = fm.n_islands
        off = []
        for f in (frac, fast):
            cnt = Counter(fr.cell for fr in f.fragments)
            got = np.array([cnt.get(int(c), 0) for c in f.cell_ids])
            bad = np.flatnonzero((got < least) | (got > most))  # by kept cell (the pattern's own index)
            off.append(len(bad))
            for i in bad:
                print(
                    f"    {'meshed' if f.meshes else 'real-time'} cell {int(f.cell_ids[i])}: {got[i]} pieces, "
                    f"exact {sorted(vols[i], reverse=True)} m^3"
                )
        lattice_off = int(np.sum((lattice < least) | (lattice > most)))
        n_ours = len(frac.fragments)
        n_fast = len(fast.fragments)
        print(
            f"{name:<22} {exact.sum():>6} {above.sum():>6} {lattice.sum():>8} {lattice_off:>4} {n_ours:>6} {off[0]:>9} {n_fast:>5} "
            f"{off[1]:>6} {frac.timings['islands_s']:>9.3f} {fast.timings['islands_s']:>12.3f}"
        )
        rows.append(
            dict(
                case=name,
                exact_pieces=int(exact.sum()),
                pieces_above_min=int(above.sum()),
                lattice_islands=int(lattice.sum()),
                lattice_cells_off=lattice_off,
                ours=n_ours,
                cells_off=off[0],
                realtime=n_fast,
                realtime_cells_off=off[1],
                islands_s=round(frac.timings["islands_s"], 4),
                realtime_islands_s=round(fast.timings["islands_s"], 4),
                merged_crumbs=frac.island_report["merged"],
                meshed_apart=frac.island_report["meshed_apart"],
            )
        )
    print(
        f"(resolution {frac.resolution}; '>=min': pieces of at least MIN_ISLAND = {MIN_ISLAND:g} of the object; "
        "'cells off': cells whose count is outside [pieces >= 2 min, pieces >= min / 2, or 1 for a cell "
        "of crumbs])"
    )
    return rows


def _ratios(rows: list[dict]) -> None:
    """At each error level, the time each method needs (log-log
    interpolation of its curve) and the peer's time over ours (exact chords)."""
    print("\n  time to reach a worst error (interpolated on each curve); ratio = other / ours (exact chords)")
    for case in dict.fromkeys(r["case"] for r in rows):
        curves = {}
        for r in rows:
            if r["case"] == case:
                curves.setdefault(r["method"], []).append((r["worst_rel_error"], r["seconds"]))
        for level in (1e-3, 1e-4, 1e-5):
            need = {m: _time_for(pts, level) for m, pts in curves.items()}
            ours = need.pop("ours (exact chords)", None)
            text = "; ".join(f"{m}: {_fmt(t)}" + (f" ({t / ours:.2g}x)" if t and ours else "") for m, t in need.items())
            print(f"  {case}, error {level:g}: ours {_fmt(ours)}; {text}")


def _time_for(points: list[tuple[float, float]], level: float) -> float | None:
    pts = sorted(points, key=lambda p: p[1])
    best = None
    for (e0, t0), (e1, t1) in zip(pts, pts[1:], strict=False):
        if e0 > level >= e1 > 0:
            w = math.log(e0 / level) / math.log(e0 / e1)
            best = math.exp(math.log(t0) + w * (math.log(t1) - math.log(t0)))
            break
    if best is None and pts and min(e for e, _ in pts) <= level:
        best = next(t for e, t in pts if e <= level)
    return best


def _fmt(t: float | None) -> str:
    return "not reached" if t is None else f"{t:.3g} s"


def _plot(rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r["case"] for r in rows))
    cols = min(len(cases), 3)
    nrows = -(-len(cases) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.9 * nrows), squeeze=False)
    for ax in axes.flat[len(cases) :]:
        ax.set_visible(False)
    for ax, case in zip(axes.flat, cases, strict=False):
        for method, style in (
            ("ours (exact chords)", "o-"),
            ("ours (sphere tracing)", "x:"),
            ("manifold3d, plain", "s--"),
            ("manifold3d, area-matched", "^--"),
        ):
            pts = [
                (r["seconds"], max(r["worst_rel_error"], 1e-16))
                for r in rows
                if r["case"] == case and r["method"] == method
            ]
            if pts:
                ax.loglog(*zip(*pts, strict=True), style, label=method)
        ax.set_xlabel("time (s, 2 CPU cores)")
        ax.set_ylabel("worst relative fragment volume error")
        ax.set_title(case, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "speed_accuracy.png", dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer accuracy points (32 cells, rtol down to 1e-4)")
    ap.add_argument("--full", action="store_true", help="also the sphere tracer at rtol 3e-4 (minutes per case)")
    ap.add_argument(
        "--optimize",
        default="fast-compile",
        choices=("fast-compile", "full"),
        help="sf.init(optimize=...) for the README example (full: Taichi's IR passes on)",
    )
    ap.add_argument(
        "--sections",
        default="import,cold,service,accuracy,islands",
        help="comma-separated: import, cold, service, accuracy, islands, frontend",
    )
    args = ap.parse_args()
    sections = set(args.sections.split(","))
    unknown = sections - {"import", "cold", "service", "accuracy", "islands", "frontend"}
    if unknown:
        ap.error(f"unknown sections: {sorted(unknown)}")
    print("stage                                              seconds   target     status")
    rows = stages(sections, args.optimize)
    if rows:
        # a run of some of the stage sections does not overwrite the whole table
        name = "speed_stages" if {"import", "cold", "service"} <= sections else "speed_stages_partial"
        write_csv(OUT / (name + (".csv" if args.optimize == "fast-compile" else "_full.csv")), rows)
    if "accuracy" in sections:
        acc = accuracy(args.quick, args.full)
        write_csv(OUT / "speed_accuracy.csv", acc)
        _plot(acc)
    if "islands" in sections:
        write_csv(OUT / "speed_islands.csv", islands())


if __name__ == "__main__":
    main()
