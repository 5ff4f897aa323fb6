"""``sf.render``: sphere-traced images of shapes, fractures and simulation
frames, straight from their SDFs (no meshing).

Per pixel: a primary march through the scene's bounding volume hierarchy
(see :mod:`.scene`), a tetrahedral normal on the piece that was hit, five
ambient-occlusion taps, a soft-shadow march towards the sun, and a checker
ground plane.  Cut faces (where a cell wall, not the object's surface, is
the active term of the piece's distance) get the matte interior material;
the outer surface gets the piece's tint with a specular highlight.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..sdf.node import ArgumentTypeError, check_scalar
from . import kernels as K
from . import look
from .camera import Camera
from .scene import Scene, scene_of

_SIZE_LIMIT = 8192


def _check_size(size: Any) -> tuple[int, int]:
    """``(width, height)``: two integers in 1.._SIZE_LIMIT pixels, or ValueError."""
    try:
        w, h = size
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height): two positive integers, got {size!r}") from None
    ok = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 0 < v <= _SIZE_LIMIT for v in (w, h))
    if not ok:
        raise ValueError(f"size must be (width, height): two integers in 1..{_SIZE_LIMIT} pixels, got {size!r}")
    return int(w), int(h)


class Renderer:
    """A reusable renderer for one image size: keeps its buffers, and
    (through the kernel cache) one compiled kernel per scene structure, so
    new poses, cameras or parameters never recompile.

    ``dtype``: ``"f32"`` (default) or ``"f64"`` kernels.
    """

    def __init__(self, size: tuple[int, int] = (640, 480), *, dtype: str = "f32"):
        if dtype not in ("f32", "f64"):
            raise ValueError(f"dtype must be 'f32' or 'f64', got {dtype!r}")
        self.size = _check_size(size)
        self.dtype = dtype
        w, h = self.size
        self._np = np.float32 if dtype == "f32" else np.float64
        self._img = np.zeros((h, w, 3), self._np)
        self._aux = np.zeros((h, w, 4), self._np)
        self._cand = np.zeros((w * h, K.MAX_CANDIDATES), np.int32)
        self._cout = np.zeros((w * h, K.MAX_CANDIDATES), self._np)

    def config(self, scene: Scene, camera: Camera, *, shadows: bool, ao: bool, ground: bool, spp: int) -> np.ndarray:
        """The kernel's configuration vector (see ``kernels/layout.py`` for the layout)."""
        c = frame_constants(scene, camera, shadows=shadows, ao=ao, ground=ground)
        w, h = self.size
        cfg = np.zeros(K.CFG_SIZE)
        for key, at in (
            ("eye", K.C_EYE),
            ("fwd", K.C_FWD),
            ("right", K.C_RIGHT),
            ("up", K.C_UP),
            ("lo", K.C_LO),
            ("hi", K.C_HI),
            ("sun", K.C_SUN),
        ):
            cfg[at : at + 3] = c[key]
        for key, at in (
            ("tan", K.C_TAN),
            ("size", K.C_SIZE),
            ("gz", K.C_GZ),
            ("ground", K.C_GROUND),
            ("shadows", K.C_SHADOWS),
            ("ao", K.C_AO),
            ("inv_lf", K.C_INV_LF),
            ("inv_lp", K.C_INV_LP),
            ("nodes", K.C_NODES),
        ):
            cfg[at] = float(c[key])
        cfg[K.C_ASPECT], cfg[K.C_W], cfg[K.C_H], cfg[K.C_SPP] = w / h, w, h, spp
        return cfg

    def _tables(self, scene: Scene, pattern_entry: Any) -> tuple[np.ndarray, ...]:
        """The scene's pieces, half-spaces, BVH and pattern parameters in the kernel's dtype."""
        t = self._np
        pieces = np.ascontiguousarray(scene.pieces if scene.n_pieces else np.zeros((1, 24)), t)
        planes = np.ascontiguousarray(scene.planes if len(scene.planes) else np.zeros((1, 4)), t)
        nodes = np.ascontiguousarray(scene.bvh if len(scene.bvh) else np.zeros((1, 8)), t)
        prm_p = pattern_entry.params(scene.pattern.program()) if pattern_entry is not None else np.zeros(1, t)
        return pieces, planes, nodes, prm_p

    def render(
        self,
        scene: Scene,
        camera: Camera | None = None,
        *,
        shadows: bool = True,
        ao: bool = True,
        ground: bool = True,
        spp: int = 1,
        linear: bool = False,
    ) -> np.ndarray:
        """Render ``scene`` -> (h, w, 3) uint8 sRGB-ish (gamma 2.2) image,
        row 0 at the top; ``linear=True`` returns the float image before
        8-bit rounding (still gamma encoded).  ``spp``: samples per pixel
        (a fixed R2 sequence: deterministic)."""
        if not isinstance(scene, Scene):
            raise ArgumentTypeError(
                f"expected a Scene (see sf.render for shapes and fractures), got {type(scene).__name__}"
            )
        if not isinstance(spp, int) or not 1 <= spp <= 64:
            raise ValueError(f"spp must be an integer in 1..64, got {spp!r}")
        camera = camera or default_camera(scene)
        if not isinstance(camera, Camera):
            raise ArgumentTypeError(f"camera must be an sf.Camera, got {type(camera).__name__}")
        obj, pat, kern = K.kernel(scene.shape, scene.pattern, self.dtype)
        pieces, planes, nodes, prm_p = self._tables(scene, pat)
        cfg = self.config(scene, camera, shadows=shadows, ao=ao, ground=ground, spp=spp).astype(self._np)
        kern(
            self._img,
            self._aux,
            self._cand,
            self._cout,
            pieces,
            planes,
            nodes,
            obj.params(scene.shape.program()),
            prm_p,
            cfg,
        )
        if linear:
            return self._img.copy()
        return np.round(self._img * 255.0).astype(np.uint8)

    def distance(self, scene: Scene, points: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The kernels' scene distance at world ``points`` (n, 3), through the
        BVH: ``(distance, piece, interior, evaluations)`` (compare
        :meth:`Scene.distance`, the numpy reference)."""
        obj, pat, kern = K.kernel(scene.shape, scene.pattern, self.dtype)
        t = self._np
        pts = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 3), t)
        out = np.zeros((len(pts), 4), t)
        if len(pts):
            pieces, planes, nodes, prm_p = self._tables(scene, pat)
            cfg = self.config(scene, default_camera(scene), shadows=False, ao=False, ground=False, spp=1).astype(t)
            kern.scene_distance(
                pts,
                out,
                self._cand[:1],
                self._cout[:1],
                pieces,
                planes,
                nodes,
                obj.params(scene.shape.program()),
                prm_p,
                cfg,
            )
        o = out.astype(np.float64)
        return o[:, 0], o[:, 1].astype(np.int64), o[:, 2] > 0.5, o[:, 3].astype(np.int64)

    @property
    def buffers(self) -> dict[str, np.ndarray]:
        """Per-pixel outputs of the last render (first sample): ``depth``
        (ray distance in m to the hit piece or the ground, inf for sky),
        ``piece`` (index into the scene's pieces; -2 ground, -1 sky),
        ``interior`` (True on cut faces) and ``evaluations`` (pieces whose
        distance the pixel evaluated, over all its rays: the cost measure of
        the per-ray culling)."""
        a = self._aux.astype(np.float64)
        depth = np.where(a[..., 0] >= K.BIG / 2, np.inf, a[..., 0])
        return dict(
            depth=depth,
            piece=a[..., 1].astype(np.int64),
            interior=a[..., 2] > 0.5,
            evaluations=a[..., 3].astype(np.int64),
        )


def frame_constants(scene: Scene, camera: Camera, *, shadows: bool, ao: bool, ground: bool) -> dict[str, Any]:
    """The numbers of one frame that the Taichi kernel (through its
    configuration vector) and the GLSL shader (as constants) both read."""
    f, r, u = camera.basis()
    pad = 1e-4 * scene.size
    return dict(
        eye=np.asarray(camera.eye),
        fwd=f,
        right=r,
        up=u,
        tan=math.tan(math.radians(camera.fov) / 2),
        size=scene.size,
        gz=scene.ground if scene.ground is not None else 0.0,
        ground=bool(ground and scene.ground is not None),
        shadows=bool(shadows),
        ao=bool(ao),
        lo=scene.lo - pad,
        hi=scene.hi + pad,
        sun=np.array(look.SUN) / np.linalg.norm(look.SUN),
        inv_lf=1.0 / scene.shape.lipschitz,
        inv_lp=1.0 / scene.pattern.lipschitz if scene.pattern is not None else 1.0,
        nodes=len(scene.bvh),
    )


def default_camera(scene: Scene, **kwargs: Any) -> Camera:
    """:meth:`Camera.framing` of the scene's box."""
    if scene.n_pieces == 0:
        return Camera((3.0, -3.0, 2.0))
    return Camera.framing(scene.lo, scene.hi, **kwargs)


_RENDERERS: dict[tuple, Renderer] = {}


def render(
    scene: Any,
    camera: Camera | None = None,
    size: tuple[int, int] = (640, 480),
    *,
    simulation: Any = None,
    frame: int | None = None,
    explode: float = 0.0,
    fragments: bool | None = None,
    bounds: Any = None,
    shadows: bool = True,
    ao: bool = True,
    ground: bool = True,
    spp: int = 1,
    dtype: str = "f32",
) -> np.ndarray:
    """Sphere-traced image (h, w, 3) uint8 of ``scene``: an SDF shape, a
    :class:`~sdf_fracture.Fracture` or a :class:`Scene`
    (``imageio.v3.imwrite("x.png", img)`` saves it).

    ``simulation`` and ``frame``: draw the fracture's fragments at that
    frame's poses (``Simulation.transforms``).  ``explode`` (>= 0): spread a
    fracture's pieces apart at rest.  ``fragments``: draw islands (meshes the
    fracture if needed) rather than cells; by default only when they are
    already computed, so render-only use never meshes.  ``bounds``: for an
    unbounded shape.  ``camera``: default :meth:`Camera.framing` of the
    scene (of all the simulation's frames for a simulation frame; pass one
    Camera to every frame of an animation).  ``size``: (width, height)
    pixels.  ``shadows``, ``ao``, ``ground``: soft shadows, ambient
    occlusion, the checker ground plane at the object's lowest point.
    ``spp``: samples per pixel, 1..64 (a fixed pattern: deterministic).
    ``dtype``: "f32" or "f64" kernels.
    """
    sc, camera = scene_and_camera(
        scene, camera, simulation=simulation, frame=frame, explode=explode, fragments=fragments, bounds=bounds
    )
    key = (_check_size(size), dtype)
    r = _RENDERERS.get(key)
    if r is None:
        r = _RENDERERS[key] = Renderer(size, dtype=dtype)
    return r.render(sc, camera, shadows=shadows, ao=ao, ground=ground, spp=spp)


def scene_and_camera(
    scene: Any,
    camera: Camera | None = None,
    *,
    simulation: Any = None,
    frame: int | None = None,
    explode: float = 0.0,
    fragments: bool | None = None,
    bounds: Any = None,
) -> tuple[Scene, Camera]:
    """The :class:`Scene` and camera that :func:`render` draws (options as
    there).  For a simulation frame the default camera frames every frame
    of the simulation, so a loop over frames holds still."""
    kwargs: dict[str, Any] = {}
    if simulation is not None or frame is not None:
        if simulation is None or frame is None:
            raise ValueError("pass both simulation and frame to render a simulation frame")
        n = simulation.n_frames
        if not isinstance(frame, (int, np.integer)) or not 0 <= frame < n:
            raise ValueError(f"frame must be an integer in [0, {n}), got {frame!r}")
        if explode:
            raise ValueError("explode spreads a fracture at rest; a simulation frame has its own poses")
        if fragments is False:
            raise ValueError("a simulation moves fragments: fragments=False cannot show its frames")
        n_frag = len(scene.fragments) if hasattr(scene, "fragments") else None
        bodies = simulation.positions.shape[1]
        if n_frag is not None and n_frag != bodies:
            raise ValueError(
                f"this simulation has {bodies} bodies but the fracture has {n_frag} fragments: "
                "pass the fracture it was simulated from"
            )
        kwargs["transforms"] = simulation.transforms(int(frame))
    if explode:
        kwargs["explode"] = check_scalar("explode", explode, nonneg=True)
    if fragments is not None:
        kwargs["fragments"] = fragments
    if bounds is not None:
        kwargs["bounds"] = bounds
    sc = scene_of(scene, **kwargs)
    if camera is None and simulation is not None and sc.n_pieces:
        # the rest pose and where most pieces go (5-95% of their centres over the frames: one
        # piece flying far does not shrink the rest to dots)
        # (the pieces' boxes are in their rest frames, so the rest pose's box is theirs)
        mid = (sc.pieces[:, 12:15] + sc.pieces[:, 15:18]) / 2
        frames = np.linspace(0, simulation.n_frames - 1, min(simulation.n_frames, 16)).round().astype(int)
        centres = np.concatenate(
            [
                np.einsum("nij,nj->ni", tr[:, :3, :3], mid) + tr[:, :3, 3]
                for tr in (simulation.transforms(int(f)) for f in frames)
            ]
        )
        lo = np.minimum(sc.pieces[:, 12:15].min(axis=0), np.percentile(centres, 5, axis=0))
        hi = np.maximum(sc.pieces[:, 15:18].max(axis=0), np.percentile(centres, 95, axis=0))
        if sc.ground is not None:
            lo[2] = max(lo[2], sc.ground)
        camera = Camera.framing(lo, hi)
    return sc, camera
