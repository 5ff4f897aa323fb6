"""The gallery: every pattern script on a standard object, a break
animation, the benchmark plots and a live WebGL2 view, on one static page.

``build_gallery(out)`` writes ``out/patterns/*.png`` (each script of
``patterns/`` applied where it stands to the object it was written for,
pieces pushed apart to show the cells), ``out/break.mp4`` and
``out/break.gif`` (the CSG scene hit, simulated in pybullet and sphere
traced frame by frame), ``out/collapse.gif`` (a masonry tower shot in a
destruction world: the lintel's weight brings the other post down and pieces
break on landing),
``out/meshes/duck.png`` (a textured user mesh
broken, its fragments rasterised with their texture), ``out/bench/*.png`` (copies of
``benchmarks/results``), ``out/scene.glsl`` (the Shadertoy export of one
scene) and ``out/index.html`` showing them all, with that shader running
live.  Every file is written atomically.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write
from ..rendering.camera import Camera
from ..sdf import box, capped_cylinder, noise, sphere
from ..sdf.node import SDF


def source_dir(source: str | Path | None = None) -> Path:
    """The folder the gallery reads its inputs from: ``patterns/`` (the
    pattern scripts) and ``benchmarks/results/`` (the plots), as in a
    checkout.  Default: the working directory (``make gallery`` runs in the
    checkout); a folder without ``patterns/`` is refused by name."""
    root = Path.cwd() if source is None else Path(source)
    if not (root / "patterns").is_dir():
        raise FileNotFoundError(
            f"gallery: no patterns/ folder in {root.resolve()}: run it in the checkout, or pass source (--source)"
        )
    return root


def standard_objects() -> dict[str, SDF]:
    """The objects the pattern scripts are shown on (metres, z up)."""
    from ..scenes import csg_scene

    return {
        "csg": csg_scene(),
        "pane": box((1.8, 1.8, 0.04)),
        "wall": box((2.4, 0.3, 1.6)),
        "log": capped_cylinder(0.32, 2.0, axis="x"),
        "rock": sphere(0.85).displace(noise(0.6, octaves=3, seed=3), 0.09),
    }


@dataclass(frozen=True)
class Showcase:
    """A pattern script on its object: ``explode`` spreads the pieces;
    ``azimuth``/``elevation`` (degrees) frame the camera."""

    script: str
    shape: str
    explode: float = 0.25
    azimuth: float = -55.0
    elevation: float = 28.0


SHOWCASES = (
    Showcase("rock.py", "rock"),
    Showcase("glass_pane.py", "pane", 0.35, -60.0, 55.0),
    Showcase("brick_wall.py", "wall", 0.12, -70.0, 15.0),
    Showcase("wood_slices.py", "log", 0.3, -35.0, 30.0),
    Showcase("shatter_cutout.py", "pane", 0.3, -60.0, 55.0),
    Showcase("noisy_impact.py", "csg"),
    Showcase("clustered_rubble.py", "csg", 0.3),
)


def showcase_fracture(case: Showcase, patterns_dir: Path | None = None, resolution: int = 48) -> Any:
    """The Fracture of ``case`` (lazy: rendering it never meshes)."""
    from ..fracture.pipeline import fracture
    from ..patterns.io import load_pattern

    path = (Path(patterns_dir) if patterns_dir is not None else source_dir() / "patterns") / case.script
    return fracture(standard_objects()[case.shape], load_pattern(path), resolution=resolution)


def showcase_camera(case: Showcase, scene: Any) -> Camera:
    return Camera.framing(scene.lo, scene.hi, azimuth=case.azimuth, elevation=case.elevation)


MESH_SHOWCASE = ("duck.obj", 16, 48)
"""The user-mesh entry: a pybullet_data mesh (textured, open), its Voronoi
cells (seeds inside it) and the resolution of its SDF and meshes."""


def mesh_showcase(
    size: tuple[int, int], cells: int = MESH_SHOWCASE[1], resolution: int = MESH_SHOWCASE[2]
) -> tuple[np.ndarray, str]:
    """The textured duck of ``pybullet_data`` broken by ``sf.fracture``:
    its fragments rasterised with the duck's own texture on their outer
    faces and the interior colour on the cut faces, pushed apart
    (``apps/meshview.py``).  Returns the image and its caption."""
    import pybullet_data

    from ..fracture.pipeline import fracture
    from ..patterns.seeds import seeds_in
    from ..patterns.voronoi import voronoi
    from ..sdf.mesh import from_mesh
    from .meshview import fracture_parts, render_parts

    path = Path(pybullet_data.getDataPath()) / MESH_SHOWCASE[0]
    shape = from_mesh(path, resolution, up="y")  # the OBJ is y-up; the scene z-up
    frac = fracture(shape, voronoi(seeds_in(shape, cells, seed=4)), resolution=resolution, interior=(205, 120, 60))
    lo, hi = shape.bounds
    centre, span = (lo + hi) / 2.0, float(np.max(hi - lo))
    eye = centre + span * np.array([-2.0, -1.9, 0.9])
    img = render_parts(fracture_parts(frac, explode=0.06), size, eye=eye, target=centre, fov=30.0)
    caption = (
        f"pybullet_data's {MESH_SHOWCASE[0]} (textured, not watertight) through sf.from_mesh and sf.fracture: "
        f"{len(frac.fragments)} fragments keep the duck's texture, cut faces get interior=(205, 120, 60)"
    )
    return img, caption


def _png(img: np.ndarray) -> bytes:
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", img, extension=".png")


def break_animation(
    size: tuple[int, int],
    frames: int,
    *,
    spp: int = 1,
    seconds: float = 2.0,
    progress: Callable[[str], None] | None = None,
) -> list[np.ndarray]:
    """Frames of the CSG scene hit from above: fractured, simulated in
    pybullet for ``seconds`` and sphere traced at ``frames`` evenly spaced
    instants (fixed camera)."""
    from ..fracture.impact import Impact
    from ..fracture.physics import simulate
    from ..fracture.pipeline import fracture
    from ..patterns.seeds import impact_seeds
    from ..patterns.voronoi import voronoi
    from ..rendering.scene import fracture_scene
    from ..rendering.tracer import scene_and_camera
    from ..scenes import csg_scene

    shape = csg_scene()
    seeds = impact_seeds(32, 1.0, falloff=1.5, inner_radius=0.1, seed=0)
    frac = fracture(shape, voronoi(seeds), Impact((0.55, 0.2, 0.75), (0, 0, -1), 150.0), resolution=48, rtol=3e-3)
    sim = simulate(frac, seconds=seconds, fps=30)
    _, cam = scene_and_camera(frac, simulation=sim, frame=0)  # one camera that sees every frame
    return _frames(fracture_scene(frac, fragments=True), sim, cam, size, frames, spp, progress, "break")


def _frames(rest, sim, camera, size, frames, spp, progress, what: str) -> list[np.ndarray]:
    """``frames`` sphere-traced images of the ``rest`` scene at evenly spaced
    poses of ``sim``, seen by ``camera``."""
    from ..rendering.tracer import Renderer

    r = Renderer(size)
    out = []
    for k, f in enumerate(np.linspace(0, sim.n_frames - 1, frames).round().astype(int)):
        out.append(r.render(rest.posed(sim.transforms(int(f))), camera, spp=spp))
        if progress:
            progress(f"{what} frame {k + 1}/{frames}")
    return out


def collapse_animation(
    size: tuple[int, int],
    frames: int,
    *,
    spp: int = 1,
    seconds: float = 3.0,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Frames of a collapsing structure: the masonry tower
    (``destruction.structures``) shot at the foot of a post with 400 J in a
    :class:`DestructionWorld`; the lintel's weight, no longer carried by the
    shot post, bends the other past its mortar's strength (stress) and pieces break again where they land.  Sphere traced at
    ``frames`` evenly spaced instants of ``seconds`` (fixed camera); also
    returns the world's event counts."""
    from ..destruction.structures import structure
    from ..destruction.world import DestructionWorld
    from ..rendering.scene import fracture_scene, shape_scene
    from ..rendering.tracer import default_camera

    s = structure("tower")
    with DestructionWorld(s.fracture, s.material, anchors=s.anchors, fps=30.0) as world:
        world.hit((-0.4, -0.125, 0.3), (0.0, 1.0, 0.0), 400.0)
        sim = world.record(seconds)
        counts = {k: sum(e.kind == k for e in world.events) for k in ("break", "split", "contact")}
        counts["stress_breaks"] = sum(e.cause == "stress" for e in world.events)
    cam = default_camera(shape_scene(s.fracture.shape))
    rest = fracture_scene(s.fracture, fragments=True)
    return _frames(rest, sim, cam, size, frames, spp, progress, "collapse"), counts


def build_gallery(
    out: str | Path = "gallery",
    *,
    size: tuple[int, int] = (480, 360),
    frames: int = 60,
    spp: int = 2,
    source: str | Path | None = None,
    patterns_dir: str | Path | None = None,
    showcases: tuple[Showcase, ...] = SHOWCASES,
    meshes: bool = True,
    progress: Callable[[str], None] | None = print,
) -> Path:
    """Render the gallery into ``out`` (see the module notes) and return the
    path of its ``index.html``.  ``frames``: animation length (>= 2);
    ``spp``: samples per pixel of the stills; ``source``: where
    ``patterns/`` and ``benchmarks/results/`` are (:func:`source_dir`);
    ``patterns_dir``: the pattern scripts, if not ``source/patterns``;
    ``meshes``: add the user-mesh entry (:func:`mesh_showcase`; needs
    headless OpenGL, skipped with a message without it)."""
    import imageio.v3 as iio

    from ..rendering.scene import scene_of
    from ..rendering.shader import shadertoy
    from ..rendering.tracer import Renderer
    from .page import write_index

    if not isinstance(frames, int) or frames < 2:
        raise ValueError(f"frames must be an integer >= 2, got {frames!r}")
    out = Path(out)
    root = source_dir(source)
    pdir = Path(patterns_dir) if patterns_dir is not None else root / "patterns"
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    renderer = Renderer(size)
    sections: list[dict[str, Any]] = []
    items = []
    for case in showcases:
        frac = showcase_fracture(case, pdir)
        scene = scene_of(frac, explode=case.explode)
        img = renderer.render(scene, showcase_camera(case, scene), spp=spp)
        name = f"patterns/{Path(case.script).stem}.png"
        atomic_write(out / name, _png(img))
        items.append(dict(src=name, caption=f"{case.script} on {case.shape}: {scene.n_pieces} pieces"))
        say(f"gallery: {name} ({time.perf_counter() - t0:.1f} s)")
    sections.append(dict(title="Pattern scripts (patterns/) on standard objects", items=items))

    if meshes:
        from ..backends.gl import gl_available

        ok, why = gl_available()
        if ok:
            img, caption = mesh_showcase(size)
            atomic_write(out / "meshes" / "duck.png", _png(img))
            sections.append(dict(title="Your own meshes", items=[dict(src="meshes/duck.png", caption=caption)]))
            say(f"gallery: meshes/duck.png ({time.perf_counter() - t0:.1f} s)")
        else:
            say(f"gallery: no user-mesh entry (no headless OpenGL: {why})")

    anim = break_animation(size, frames, progress=say)
    gif = io.BytesIO()
    iio.imwrite(gif, np.stack(anim), extension=".gif", duration=1000 / 15, loop=0)
    atomic_write(out / "break.gif", gif.getvalue())
    anim_items = [dict(src="break.gif", caption="The CSG scene hit from above: pybullet, sphere traced per frame")]
    try:
        mp4 = iio.imwrite("<bytes>", np.stack(anim), extension=".mp4", fps=15, codec="libx264", macro_block_size=8)
        atomic_write(out / "break.mp4", mp4)
        anim_items.append(dict(src="break.mp4", caption="The same break as MP4 (H.264)"))
    except Exception as exc:  # noqa: BLE001 - no ffmpeg: the GIF stands alone
        say(f"gallery: no MP4 ({type(exc).__name__}: {exc}); install imageio-ffmpeg")
    collapse, counts = collapse_animation(size, frames, progress=say)
    gif = io.BytesIO()
    iio.imwrite(gif, np.stack(collapse), extension=".gif", duration=1000 / 15, loop=0)
    atomic_write(out / "collapse.gif", gif.getvalue())
    anim_items.append(
        dict(
            src="collapse.gif",
            caption=f"A masonry tower shot at a post's foot (DestructionWorld): {counts['stress_breaks']} bonds "
            f"break under stress, {counts['break']} in all, {counts['contact']} damaging landings",
        )
    )
    sections.append(dict(title="Break animation", items=anim_items))
    say(f"gallery: animation ({time.perf_counter() - t0:.1f} s)")

    bench = sorted((root / "benchmarks" / "results").glob("*.png"))
    if bench:
        for p in bench:
            atomic_write(out / "bench" / p.name, p.read_bytes())
        sections.append(
            dict(
                title="Benchmarks (benchmarks/, run time against error)",
                items=[dict(src=f"bench/{p.name}", caption=p.stem) for p in bench],
            )
        )

    live = showcases[-1] if showcases else SHOWCASES[-1]
    frac = showcase_fracture(live, pdir)
    scene = scene_of(frac, explode=live.explode)
    src = shadertoy(scene, showcase_camera(live, scene))
    atomic_write(out / "scene.glsl", src.encode())
    path = write_index(
        out,
        sections,
        shader=src,
        shader_caption=f"{live.script} on {live.shape}, generated GLSL (scene.glsl), running in "
        "your browser: the same shading as the stills",
    )
    say(f"gallery: {path} ({time.perf_counter() - t0:.1f} s)")
    return path
