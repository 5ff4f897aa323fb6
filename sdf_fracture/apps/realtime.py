"""The real-time demo: click an SDF object and watch it break.

A Taichi GGUI window shows frames of the sphere tracer (:class:`Renderer`)
with a small panel of timings.  A left click casts a ray from the camera
through the cursor; where it hits the object, a fracture with the impact at
that point (direction: the ray's) goes to a :class:`FractureService`, which
computes it in a worker process while the loop keeps drawing (it only ever
calls ``poll()``, which never blocks).  When the fragments arrive they go
into a live :class:`PhysicsWorld` (its rigid bodies' shapes were built in
the worker, and its pybullet client opened in an idle frame:
``physics.preconnect``) and show at rest in that frame; every later frame
steps it once (``1 / fps`` seconds of simulated time, so the fall runs in
slow motion when frames take longer than that) and draws the fragments at
its poses.  While a fracture is pending the loop waits on its future rather
than sleeping out the frame, so the frame that shows it starts as soon as
it is done.  ``r`` puts the
object back together, ESC or closing the window ends the demo.

Offscreen (``offscreen=True``) the window is never shown and clicks are
scripted; every frame is read back from the window
(``get_image_buffer_as_numpy``), which is what presents an offscreen frame:
on Mesa's lavapipe ``Window.show()`` with ``show_window=False`` crashes the
process (segmentation fault, measured with Taichi 1.7.4), and the GUI panel
appears from the second frame on (Dear ImGui lays windows out one frame
late).  The last frame read back, GUI included, becomes the ``out`` PNG.

Interactive mode needs a display: without one GGUI prints "cannot
initialize GLFW" and exits the process, so on Linux the demo checks DISPLAY
/ WAYLAND_DISPLAY first and raises instead.  GGUI needs Vulkan even when
Taichi runs on the CPU (docs/DESIGN.md); it takes images as (width, height,
channels) with y up, the transpose of the renderer's top-down (height,
width, 3) images.

On two CPU cores the loop and the worker compete: frames drawn as fast as
possible made a 9 s fracture take 27 s; ``max_fps`` leaves the worker room.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import Future, wait
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write
from ..patterns.base import Pattern
from ..rendering.camera import Camera
from ..rendering.scene import Scene, fracture_scene, shape_scene
from ..rendering.tracer import Renderer, _check_size, default_camera
from ..sdf.node import SDF, ArgumentTypeError, check_scalar

__all__ = ["cursor_ray", "pick", "pixel_of_box_center", "run_realtime"]

FRACTURE_RESOLUTION = 48
"""Meshing cells along the object's longest side, should the demo's fracture be meshed
(its real-time fracture has no meshes: ``sf.fracture(meshes=False)``)."""

FRACTURE_RTOL = 3e-3
"""Relative accuracy of the fragments' volumes in the demo."""

_PANEL_PX = (236, 84)  # width, height of the GUI panel (pixels, at the top left; three lines of text)


def _check_clicks(clicks: Any, size: tuple[int, int]) -> list[tuple[int, float, float]]:
    w, h = size
    try:
        items = list(clicks)
    except TypeError:
        raise ValueError(f"clicks must be a sequence of (frame, x_px, y_px), got {clicks!r}") from None
    out = []
    for c in items:
        try:
            frame, x, y = c
        except (TypeError, ValueError):
            raise ValueError(f"a click must be (frame, x_px, y_px), got {c!r}") from None
        if not isinstance(frame, (int, np.integer)) or isinstance(frame, bool) or frame < 0:
            raise ValueError(f"a click's frame must be an integer >= 0, got {frame!r} in {c!r}")
        try:
            xf, yf = float(x), float(y)
        except (TypeError, ValueError):
            raise ValueError(f"a click's pixel must be two numbers, got {c!r}") from None
        if not (0 <= xf < w and 0 <= yf < h):
            raise ValueError(
                f"click {c!r} lies outside the {w}x{h} image (x in [0, {w}), y in [0, {h}) from the top left)"
            )
        out.append((int(frame), xf, yf))
    return sorted(out)


def _check_out(out: Any) -> Path | None:
    if out is None:
        return None
    if not isinstance(out, (str, os.PathLike)):
        raise ValueError(f"out must be a path to a .png file, got {out!r}")
    path = Path(out)
    if path.suffix.lower() != ".png":
        raise ValueError(f"out must be a .png file, got {str(out)!r}")
    return path


def _ensure_runtime(arch: str) -> None:
    """Initialise Taichi on ``arch`` unless it already runs there (a second
    init would drop every compiled kernel of the caller)."""
    from .. import runtime

    current = runtime.current_arch()
    name = str(arch).lower()
    if current is not None:
        on_cpu = current in ("x64", "arm64")
        if (name == "cpu" and on_cpu) or name == current or (name in ("gpu", "auto") and not on_cpu):
            return
    runtime.init(name)


def cursor_ray(camera: Camera, size: tuple[int, int], u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray ``(origin, unit direction)`` (world, metres) from ``camera``
    through the window point ``(u, v)`` in [0, 1]^2, u from the left and v
    from the bottom (GGUI's cursor convention); pixel ``(x, y)`` from the top
    left has its centre at ``u = (x + 0.5) / w, v = 1 - (y + 0.5) / h``, as in
    :meth:`Camera.rays`."""
    w, h = size
    return np.array(camera.eye, dtype=np.float64), camera.directions(size, u * w, (1 - v) * h)


def pick(shape: SDF, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """First point (world, metres) where the ray ``origin + t direction``
    (unit direction) meets the surface of ``shape`` (sphere traced by
    :func:`sdf_fracture.sampling.trace.first_hit` as far as the shape's
    bounds reach), or None.  A ray that starts inside returns its origin."""
    from ..sampling.trace import first_hit

    lo, hi = (np.asarray(b, dtype=np.float64) for b in shape.bounds)
    o, d = np.asarray(origin, np.float64), np.asarray(direction, np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    t_max = float(np.linalg.norm(corners - o, axis=1).max())
    hits = first_hit(shape, o, d, t_max)
    return o + hits.t[0] * d if hits.hit[0] else None


def pixel_of_box_center(camera: Camera, size: tuple[int, int], lo: Any, hi: Any) -> tuple[float, float]:
    """Pixel ``(x, y)`` (from the top left) at the centre of the image-space
    box of the 3-D box ``lo..hi`` (metres) as seen by ``camera``."""
    w, h = size
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ends = np.stack([lo, hi])
    corners = np.array([[ends[i, 0], ends[j, 1], ends[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    f, r, up = camera.basis()
    rel = corners - np.array(camera.eye)
    depth = rel @ f
    if np.any(depth <= 0):
        raise ValueError("the box is not entirely in front of the camera")
    th = math.tan(math.radians(camera.fov) / 2)
    sx = (rel @ r) / depth / (th * w / h)  # -1..1 across the image
    sy = (rel @ up) / depth / th
    x = (np.array([sx.min(), sx.max()]) + 1) / 2 * w
    y = (1 - np.array([sy.min(), sy.max()])) / 2 * h
    return float(np.clip(x.mean(), 0, w - 1)), float(np.clip(y.mean(), 0, h - 1))


def _percentiles(values: Sequence[float]) -> dict[str, float] | None:
    if not len(values):
        return None
    a = np.asarray(values, dtype=np.float64)
    return dict(
        count=int(a.size),
        mean=float(a.mean()),
        p50=float(np.percentile(a, 50)),
        p95=float(np.percentile(a, 95)),
        max=float(a.max()),
    )


class _Demo:
    """State of one demo run: the scene shown, the pending request, the physics world."""

    def __init__(
        self,
        shape: SDF,
        pattern: Pattern,
        size: tuple[int, int],
        energy: float,
        fps: float,
        resolution: int,
        rtol: float,
        seed: int,
        service: Any,
    ):
        self.shape, self.pattern, self.size = shape, pattern, size
        self.energy, self.fps, self.resolution, self.rtol, self.seed = energy, fps, resolution, rtol, seed
        self.service = service
        self.whole = shape_scene(shape)
        self.camera = default_camera(self.whole)
        self.scene: Scene = self.whole
        self.pieces: Scene | None = None  # the fragments at rest
        self.world: Any = None
        self.pending: Future | None = None
        self.submitted_at = 0.0
        self.fragments = 0
        self.fracture_seconds: float | None = None
        self.latency_seconds: float | None = None  # click to the fragments switched in
        self.frame_latency_seconds: float | None = None  # click to their first frame on screen
        self.status = "click the object to shoot it"

    def click(self, u: float, v: float) -> str:
        """Shoot at window point (u, v) (see :func:`cursor_ray`): 'submitted',
        'missed' or 'ignored' (busy, or already broken)."""
        if self.pending is not None or self.world is not None:
            return "ignored"
        from ..fracture.impact import Impact

        origin, direction = cursor_ray(self.camera, self.size, u, v)
        point = pick(self.shape, origin, direction)
        if point is None:
            self.status = "missed: click the object to shoot it"
            return "missed"
        impact = Impact(tuple(point), tuple(direction), self.energy)
        # the real-time path: no meshes, hulls from the rays (sf.fracture(meshes=False))
        self.pending = self.service.submit(
            self.shape, self.pattern, impact, resolution=self.resolution, rtol=self.rtol, seed=self.seed, meshes=False
        )
        self.submitted_at = time.perf_counter()
        self.status = "fracturing..."
        return "submitted"

    def poll(self) -> bool:
        """Deliver finished fractures (never blocks); True when the fragments
        were switched in this call."""
        events = self.service.poll()
        fut = self.pending
        for ev in events:
            # a request made before a reset is stale: its future is no longer ours
            if fut is not None and fut.done() and ev.fracture is fut.result()[0]:
                self._switch(ev)
                return True
        return False

    def _switch(self, ev: Any) -> None:
        from ..fracture.physics import PhysicsWorld

        self.pending = None
        self.latency_seconds = time.perf_counter() - self.submitted_at
        self.fracture_seconds = float(ev.seconds)
        self.world = PhysicsWorld(ev.fracture, self.fps, seed=self.seed)
        self.pieces = fracture_scene(ev.fracture, fragments=True)
        self.scene = self.pieces
        self.fragments = len(ev.fragments)
        self.status = f"{self.fragments} fragments (r: reset)"

    def fail(self, exc: BaseException) -> None:
        """A request failed (in the worker, or setting up its fragments): show it, and
        stop waiting when it was ours."""
        if self.pending is not None and self.pending.done():  # else a stale request failed: keep waiting
            self.pending = None
        self.status = f"fracture failed: {type(exc).__name__}"

    def step(self) -> None:
        if self.world is not None:
            self.world.step()
            self.scene = self.pieces.posed(self.world.transforms())

    def reset(self) -> None:
        from ..fracture.physics import preconnect

        self.close_world()
        preconnect()  # the next click's physics client
        self.pending = None
        self.scene, self.pieces, self.fragments = self.whole, None, 0
        self.status = "click the object to shoot it"

    def close_world(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None


class _DestructionDemo:
    """State of a destruction demo run: a pre-fractured structure standing in
    a :class:`~sdf_fracture.destruction.DestructionWorld`; a click shoots it
    at once (no worker: its chunks are computed before the window opens),
    pieces fall and break again when they land; impacts flash and damaging
    contacts raise dust (the world's events)."""

    FLASH_FRAMES = 8
    DUST_FRAMES = 14

    def __init__(self, name: str, size: tuple[int, int], energy: float, fps: float, seed: int):
        from ..destruction.structures import structure

        t0 = time.perf_counter()
        self.structure = structure(name, seed=seed)
        _ = self.structure.fracture.fragments, self.structure.fracture.bonds, self.structure.fracture.body_shapes()
        self.prefracture_seconds = time.perf_counter() - t0
        self.size, self.energy, self.fps, self.seed = size, energy, fps, seed
        self.rest = fracture_scene(self.structure.fracture, fragments=True)
        self.camera = default_camera(shape_scene(self.structure.fracture.shape))
        self.pending: Future | None = None
        self.submitted_at = 0.0
        self.fracture_seconds: float | None = None
        self.latency_seconds: float | None = None
        self.frame_latency_seconds: float | None = None
        self.world: Any = None
        self.effects: list[list] = []  # [kind, point, frames left]
        self._hit = False
        self.reset()

    def _new_world(self) -> None:
        from ..destruction.world import DestructionWorld

        s = self.structure
        self.world = DestructionWorld(s.fracture, s.material, anchors=s.anchors, fps=self.fps, seed=self.seed)
        self.world.on("impact", lambda e: self.effects.append(["flash", e.point, self.FLASH_FRAMES]))
        self.world.on("contact", lambda e: self.effects.append(["dust", e.point, self.DUST_FRAMES]))

    @property
    def fragments(self) -> int:
        return self.world.stats["moving"] if self.world is not None else 0

    def target(self) -> np.ndarray:
        """Where a scripted shot aims: the centre of the chunk nearest the
        middle of the structure's lower third (a tower's middle is empty)."""
        lo, hi = (np.asarray(b, float) for b in self.structure.fracture.shape.bounds)
        aim = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] + (hi[2] - lo[2]) / 3])
        coms = np.array([f.center_of_mass for f in self.structure.fracture.fragments])
        return coms[int(np.argmin(np.linalg.norm(coms - aim, axis=1)))]

    def click(self, u: float, v: float) -> str:
        """Shoot at window point (u, v): 'hit' or 'missed'."""
        origin, direction = cursor_ray(self.camera, self.size, u, v)
        t0 = time.perf_counter()
        got = self.world.pick(origin, direction)
        if got is None:
            self.status = "missed: click the structure to shoot it"
            return "missed"
        self.submitted_at = t0
        out = self.world.hit(got[0], direction, self.energy)
        self.fracture_seconds = time.perf_counter() - t0
        self.latency_seconds = self.fracture_seconds
        self._hit = True
        self.status = f"{out['bonds_broken']} bonds broke, {out['bodies_freed']} pieces (r: reset)"
        return "submitted"

    def poll(self) -> bool:
        """True in the frame after a hit (the loop times the latency to it)."""
        hit, self._hit = self._hit, False
        return hit

    def fail(self, exc: BaseException) -> None:
        self.status = f"hit failed: {type(exc).__name__}"

    def step(self) -> None:
        self.world.step()
        self.scene = self.rest.posed(self.world.transforms())

    def decorate(self, image: np.ndarray) -> np.ndarray:
        """``image`` with the live effects drawn over it: a flash where a hit
        landed, grey dust where a piece broke on a contact."""
        if not self.effects:
            return image
        h, w = image.shape[:2]
        out = image.astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w]
        keep = []
        for eff in self.effects:
            kind, point, left = eff
            try:
                x, y = pixel_of_box_center(self.camera, (w, h), point, point)
            except ValueError:
                continue
            if kind == "flash":
                k = left / self.FLASH_FRAMES
                radius, colour, strength = 0.06 * w * (1.5 - 0.5 * k), np.array([255, 230, 160]), 0.9 * k
            else:
                k = left / self.DUST_FRAMES
                radius, colour, strength = 0.05 * w * (2.0 - k), np.array([170, 160, 150]), 0.6 * k
            a = strength * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * radius**2))[..., None]
            out = out * (1 - a) + colour * a
            eff[2] -= 1
            if eff[2] > 0:
                keep.append(eff)
        self.effects = keep
        return np.clip(out, 0, 255).astype(np.uint8)

    def reset(self) -> None:
        self.close_world()
        self._new_world()
        self.effects = []
        self.scene = self.rest.posed(self.world.transforms())
        self.status = "click the structure to shoot it"

    def close_world(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None


def _draw_panel(
    window: Any, size: tuple[int, int], times: dict[str, Any], demo: _Demo, pending_s: float | None
) -> None:
    """The GUI panel: the previous frame's times (ms), the fragment count and the status."""
    gui = window.get_gui()
    w = min(1.0, _PANEL_PX[0] / size[0])
    h = min(1.0, _PANEL_PX[1] / size[1])
    with gui.sub_window("sdf_fracture", 0.0, 0.0, w, h) as panel:
        scale = times.get("scale", 1)
        panel.text(
            f"frame {times['total_ms']:5.0f} ms  render {times['render_ms']:5.0f} ms"
            + (f" 1/{scale}" if scale > 1 else "")
        )
        panel.text(f"physics {times['physics_ms']:4.1f} ms  fragments {demo.fragments}")
        status = demo.status if pending_s is None else f"{demo.status} {pending_s:4.1f} s"
        panel.text(status)


def _open_window(size: tuple[int, int], offscreen: bool) -> Any:
    import sys

    import taichi as ti

    if (
        not offscreen
        and sys.platform.startswith("linux")
        and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    ):
        # GGUI would print "cannot initialize GLFW" and exit the process
        raise RuntimeError(
            "no display (DISPLAY / WAYLAND_DISPLAY unset): run the demo offscreen "
            "(offscreen=True; sdf-fracture demo --offscreen --out FILE.png)"
        )
    try:
        return ti.ui.Window("sdf_fracture", size, show_window=not offscreen, vsync=False)
    except Exception as exc:  # Taichi raises plain RuntimeErrors from its C++ core
        raise RuntimeError(f"GGUI could not open a window (it needs Vulkan, e.g. Mesa's lavapipe): {exc}") from exc


def _handle_input(window: Any, demo: _Demo) -> bool:
    """Interactive input (left click: shoot, r: reset); False on ESC or a closed window."""
    import taichi as ti

    for e in window.get_events(ti.ui.PRESS):
        if e.key == ti.ui.ESCAPE:
            return False
        if e.key == ti.ui.LMB:
            u, v = window.get_cursor_pos()
            demo.click(float(u), float(v))
        elif e.key in ("r", "R"):
            demo.reset()
    return bool(window.running)


def run_realtime(
    shape: SDF | None = None,
    pattern: Pattern | None = None,
    *,
    size: tuple[int, int] = (480, 360),
    arch: str = "cpu",
    offscreen: bool = False,
    frames: int = 120,
    out: str | os.PathLike | None = None,
    stats: str | os.PathLike | None = None,
    clicks: Sequence[tuple[int, float, float]] | None = None,
    energy: float = 150.0,
    seconds_timeout: float = 120.0,
    fps: float = 60.0,
    resolution: int = FRACTURE_RESOLUTION,
    rtol: float = FRACTURE_RTOL,
    seed: int = 0,
    max_render_ms: float | None = 150.0,
    max_fps: float | None = 30.0,
    structure: str | None = None,
) -> dict[str, Any]:
    """Run the demo (see the module notes); returns the summary of its frame times.

    ``shape``: the object (default :func:`sf.csg_scene`); ``pattern``: how it
    breaks (default 24 Voronoi seeds clustered at the impact); the impact
    puts the pattern's epicenter at the clicked point.  ``size``: (width,
    height) pixels.  ``arch``: Taichi backend of the renderer (Taichi is
    initialised only if it does not already run there) and of the fracture
    worker.  ``energy``: impact energy (J).  ``fps``: physics frames per
    second (one step per drawn frame).  ``resolution``, ``rtol``, ``seed``: as
    for :func:`sf.fracture`.  ``max_render_ms`` (None: off): when a frame's
    render takes longer, later frames render at 1/2, 1/3 or 1/4 of the
    resolution and are scaled up (nearest pixel), and go back up when there
    is room; ``max_fps`` (None: off) caps the frame rate, leaving the CPU to
    the fracture worker.

    ``offscreen``: no visible window and no user input; the ``clicks``
    ``(frame, x_px, y_px)`` (pixels from the top left; default one click at
    frame 1 on the centre of the object's projected box) are replayed, the
    loop runs while a fracture is pending (RuntimeError after
    ``seconds_timeout`` s) and then for ``frames`` frames once the fragments
    appear (or after the last click, if none do), and the last frame read
    back from the window, GUI panel included, is written to ``out`` (.png).
    Interactive mode runs until ESC or the window closes; scripted clicks
    apply there too, and ``out`` gets the last rendered image (without the
    panel).  A scripted click that misses the object raises ValueError.

    ``structure``: a destruction demo instead (one of
    ``destruction.structures.STRUCTURES``: "wall", "pillar", "tower",
    "vase"): the structure is fractured before the window opens
    (``prefracture_seconds`` in the summary) and stands, anchored, in a
    :class:`~sdf_fracture.destruction.DestructionWorld`; each click shoots it
    with ``energy`` at once, pieces fall and break again on landing, hits
    flash and damaging contacts raise dust.  ``fracture_seconds`` is then the
    hit's own time (damage, splits), ``fracture_latency_seconds`` the same
    from the click, and ``first_frame_latency_seconds`` click to the end of
    the frame that shows it.  Clicks are taken at any time (shoot again).

    ``stats``: path of a JSON file with per-frame times (ms: render, physics,
    poll, display, total), whether a fracture was pending in that frame, and
    the summary.  Frame times are the work of a frame (the ``max_fps`` wait
    is recorded apart, as ``wait_ms``).  The summary: ``frames``,
    ``fragments``, ``frame_ms`` (count, mean, p50, p95, max over all frames),
    the same for ``pending_frame_ms`` (frames drawn while the worker
    fractured), ``idle_frame_ms`` (the whole object, nothing pending; the
    first frame loads kernels), ``physics_frame_ms`` and ``physics_ms``
    (frames with moving fragments) and ``render_ms`` (frames that rendered:
    a frame whose scene is the last one's, the whole object while a
    fracture is pending, shows that image again and leaves the CPU to the
    worker), ``rendered_frames``; ``switch_frame_ms``
    (the frame the fragments arrive in: unpickling, physics set-up and the
    first render of the fragments), ``pending_frames``, ``fracture_seconds``
    (worker time, s), ``fracture_latency_seconds`` (click to the fragments
    switched in, s) and ``first_frame_latency_seconds`` (click to the end of
    the first frame that shows them, s).  The worker compiles its kernels on a warm-up fracture as
    soon as the window opens; scripted clicks wait for it.

    The worker is a spawned process: a script that calls this needs the
    ``if __name__ == "__main__":`` guard.
    """
    from .. import scenes
    from ..fracture.physics import preconnect
    from ..fracture.service import FractureService
    from ..patterns import impact_seeds, voronoi

    wh = _check_size(size)
    if not isinstance(frames, (int, np.integer)) or isinstance(frames, bool) or frames < 1:
        raise ValueError(f"frames must be an integer >= 1, got {frames!r}")
    out_path = _check_out(out)
    if stats is not None and not isinstance(stats, (str, os.PathLike)):
        raise ValueError(f"stats must be a path (a JSON file), got {stats!r}")
    energy = check_scalar("energy", energy, positive=True)
    seconds_timeout = check_scalar("seconds_timeout", seconds_timeout, positive=True)
    fps = check_scalar("fps", fps, positive=True)
    if max_render_ms is not None:
        max_render_ms = check_scalar("max_render_ms", max_render_ms, positive=True)
    if max_fps is not None:
        max_fps = check_scalar("max_fps", max_fps, positive=True)
    if structure is not None:
        from ..destruction.structures import STRUCTURES

        if structure not in STRUCTURES:
            raise ValueError(f"unknown structure {structure!r}; structures: {', '.join(STRUCTURES)}")
        if shape is not None or pattern is not None:
            raise ValueError("structure= brings its own object and pattern: leave shape and pattern out")
    shape = scenes.csg_scene() if shape is None else shape
    if not isinstance(shape, SDF) or not shape.bounded:
        raise ValueError(f"shape must be a bounded SDF, got {shape!r}")
    if pattern is None:
        pattern = voronoi(impact_seeds(24, 1.0, falloff=1.5, inner_radius=0.1, seed=seed))
    if not isinstance(pattern, Pattern):
        raise ArgumentTypeError(f"pattern must be an sf pattern (sf.voronoi(...), ...), got {type(pattern).__name__}")
    script = None if clicks is None else _check_clicks(clicks, wh)

    _ensure_runtime(arch)
    w, h = wh
    renderers: dict[int, Renderer] = {}
    scale = 1
    records: list[dict[str, Any]] = []
    service = window = demo = None
    last_image = last_buffer = last_scene = None
    last_scale = 0
    try:
        if structure is not None:  # fractured first: the window opens on a structure ready to break
            demo = _DestructionDemo(structure, wh, energy, fps, seed)
            shape = demo.structure.fracture.shape
        window = _open_window(wh, offscreen)  # first: a failure here should leave no worker behind
        canvas = window.get_canvas()
        if structure is None:
            service = FractureService(arch=arch)
            warm = service.warm_up(
                shape, pattern, seed=seed, meshes=False
            )  # the worker compiles while the window draws
            preconnect()  # the physics client of the first click's world, opened while nothing waits on it
            demo = _Demo(shape, pattern, wh, energy, fps, resolution, rtol, seed, service)
        else:
            warm = Future()
            warm.set_result(None)
        started = time.perf_counter()
        if script is None:
            aim = shape.bounds if structure is None else (demo.target(), demo.target())
            script = [(1, *pixel_of_box_center(demo.camera, wh, *aim))] if offscreen else []
        shown = dict(total_ms=0.0, render_ms=0.0, physics_ms=0.0)
        frame, tail, next_click = 0, 0, 0
        while True:
            t_start = time.perf_counter()
            if not offscreen and not _handle_input(window, demo):
                break
            if offscreen and not warm.done() and time.perf_counter() - started > seconds_timeout:
                raise RuntimeError(f"the worker's warm-up did not finish within seconds_timeout={seconds_timeout:g} s")
            # scripted clicks wait for the warm-up, as a person would for the window
            while next_click < len(script) and script[next_click][0] <= frame and warm.done():
                _, x, y = script[next_click]
                next_click += 1
                got = demo.click((x + 0.5) / w, 1 - (y + 0.5) / h)
                if got == "missed" and offscreen:
                    raise ValueError(f"scripted click at pixel ({x:g}, {y:g}) (frame {frame}) missed the object")
            pending = demo.pending is not None
            t0 = time.perf_counter()
            try:
                switched = demo.poll()
            except Exception as exc:
                if offscreen:
                    raise RuntimeError(f"the fracture failed: {exc}") from exc
                demo.fail(exc)
                switched = False
            t1 = time.perf_counter()
            if not switched:  # the frame the fragments arrive in shows them at rest (t = 0)
                demo.step()
            t2 = time.perf_counter()
            # nothing moved (the whole object while a fracture is pending, say):
            # the last frame again, and the CPU left to the fracture worker
            # the frame the fragments arrive in renders at half resolution at
            # most (it also sets up their physics): they show a frame sooner
            now = max(scale, 2) if switched else scale
            fresh = not (demo.scene is last_scene and now == last_scale and last_image is not None)
            if fresh:
                if now not in renderers:
                    renderers[now] = Renderer((-(-w // now), -(-h // now)))
                image = renderers[now].render(demo.scene, demo.camera)
                if now > 1:
                    image = np.repeat(np.repeat(image, now, axis=0), now, axis=1)[:h, :w]
            else:
                image = last_image
            last_scene, last_scale = demo.scene, now
            shown_image = demo.decorate(image) if isinstance(demo, _DestructionDemo) else image
            t3 = time.perf_counter()
            canvas.set_image(np.ascontiguousarray(shown_image[::-1].transpose(1, 0, 2)))
            pending_s = time.perf_counter() - demo.submitted_at if demo.pending is not None else None
            _draw_panel(window, wh, shown, demo, pending_s)
            if offscreen:
                last_buffer = window.get_image_buffer_as_numpy()  # presents (and consumes) the frame
            else:
                window.show()
            t4 = time.perf_counter()
            if switched:
                demo.frame_latency_seconds = t4 - demo.submitted_at
            last_image = image
            rec = dict(
                frame=frame,
                total_ms=1e3 * (t4 - t_start),
                render_ms=1e3 * (t3 - t2),
                physics_ms=1e3 * (t2 - t1),
                poll_ms=1e3 * (t1 - t0),
                display_ms=1e3 * (t4 - t3),
                pending=pending,
                switched=switched,
                fragments=demo.fragments,
                scale=now,
                rendered=fresh,
            )
            records.append(rec)
            shown = rec
            if max_render_ms is not None and frame > 0 and fresh and not switched:  # frame 0 loads the kernels
                scale = _next_scale(scale, rec["render_ms"], max_render_ms)
            if max_fps is not None:
                rest = 1.0 / max_fps - (time.perf_counter() - t_start)
                if rest > 0:
                    if demo.pending is not None:
                        # wait on the fracture itself: the frame after it finishes starts at once
                        wait([demo.pending], timeout=rest)
                    else:
                        time.sleep(rest)
                rec["wait_ms"] = 1e3 * max(rest, 0.0)
            frame += 1
            if offscreen:
                if demo.pending is not None:
                    if time.perf_counter() - demo.submitted_at > seconds_timeout:
                        raise RuntimeError(
                            f"the fracture did not finish within seconds_timeout="
                            f"{seconds_timeout:g} s (offscreen demo, {frame} frames drawn): "
                            "raise it or lower resolution"
                        )
                    continue
                if switched:
                    tail = 0
                if next_click >= len(script):
                    tail += 1
                    if tail >= frames:
                        break
        summary = _summary(records, demo, wh, str(arch))
        if isinstance(demo, _DestructionDemo):
            summary |= dict(
                structure=structure,
                prefracture_seconds=demo.prefracture_seconds,
                chunks=demo.world.n_chunks,
                bonds_broken=int((~demo.world.intact).sum()),
                events={
                    k: sum(e.kind == k for e in demo.world.events) for k in ("impact", "contact", "break", "split")
                },
            )
        if out_path is not None:
            import imageio.v3 as iio

            if last_buffer is not None:
                rgb = np.flipud(np.asarray(last_buffer).transpose(1, 0, 2))[..., :3]
                last = np.round(np.clip(rgb, 0.0, 1.0) * 255).astype(np.uint8)
            else:
                last = last_image if last_image is not None else np.zeros((h, w, 3), np.uint8)
            atomic_write(out_path, iio.imwrite("<bytes>", last, extension=".png"))
        if stats is not None:
            atomic_write(stats, json.dumps(dict(summary=summary, frames=records), indent=1).encode())
        return summary
    finally:
        if demo is not None:
            demo.close_world()
        if service is not None:
            service.close()
        if window is not None:
            window.destroy()


def _next_scale(scale: int, render_ms: float, budget_ms: float) -> int:
    """Render scale (1..4: window pixels per rendered pixel along each axis)
    for the next frame, taking the cost as ~ 1 / scale^2: over budget, at
    once the scale that would fit 90% of it; under, one step finer when that
    would take under 70% of it."""
    if render_ms > budget_ms:
        return min(4, max(scale + 1, math.ceil(scale * math.sqrt(render_ms / (0.9 * budget_ms)))))
    if scale > 1 and render_ms * (scale / (scale - 1)) ** 2 < 0.7 * budget_ms:
        return scale - 1
    return scale


def _summary(records: list[dict[str, Any]], demo: Any, size: tuple[int, int], arch: str) -> dict[str, Any]:
    def ms(key: str, which) -> dict[str, float] | None:
        return _percentiles([r[key] for r in records if which(r)])

    return dict(
        frames=len(records),
        fragments=demo.fragments,
        size=list(size),
        arch=arch,
        frame_ms=ms("total_ms", lambda r: True),
        pending_frame_ms=ms("total_ms", lambda r: r["pending"] and not r["switched"]),
        switch_frame_ms=next((r["total_ms"] for r in records if r["switched"]), None),
        idle_frame_ms=ms("total_ms", lambda r: not r["pending"] and r["fragments"] == 0),
        physics_frame_ms=ms("total_ms", lambda r: r["fragments"] > 0 and not r["switched"]),
        render_ms=ms("render_ms", lambda r: r["rendered"]),
        rendered_frames=sum(1 for r in records if r["rendered"]),
        physics_ms=ms("physics_ms", lambda r: r["fragments"] > 0 and not r["switched"]),
        pending_frames=sum(1 for r in records if r["pending"] and not r["switched"]),
        fracture_seconds=demo.fracture_seconds,
        fracture_latency_seconds=demo.latency_seconds,
        first_frame_latency_seconds=demo.frame_latency_seconds,
    )
