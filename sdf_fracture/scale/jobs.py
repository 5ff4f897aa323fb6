"""One job of a batch: what it asks for (:class:`Job`) and how a worker runs it
(:func:`run_job`, :func:`execute`); ``batch.py`` has the module notes."""

from __future__ import annotations

import json
import os
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

OUTPUTS = ("summary", "meshes", "simulation", "render")
"""What a job can ask for (``summary`` is always written)."""

_ID_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")


@dataclass(frozen=True)
class Job:
    """One fracture to compute (module notes).  Paths are resolved against
    the manifest's folder when read from a manifest.

    ``id``: the output folder's name (letters, digits, ``-_.``); ``object``;
    ``pattern``; ``params``: keyword arguments of a pattern script;
    ``impact``: None or ``dict(point=, direction=, energy=)``;
    ``resolution``, ``rtol``, ``density``, ``seed``: as for ``sf.fracture``;
    ``outputs``; ``seconds``: simulated time; ``render_size`` (w, h); ``up``:
    a mesh object's up axis."""

    id: str
    object: str
    pattern: str
    params: dict = field(default_factory=dict)
    impact: dict | None = None
    resolution: int = 48
    rtol: float = 3e-3
    density: float = 1000.0
    seed: int = 0
    outputs: tuple[str, ...] = ("summary", "meshes")
    seconds: float = 1.0
    render_size: tuple[int, int] = (320, 240)
    up: str = "z"

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id or set(self.id) - _ID_CHARS or self.id.startswith("."):
            raise ValueError(f"job id {self.id!r}: use letters, digits, '-', '_' and '.' (not leading)")
        for name in ("object", "pattern"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"job {self.id!r}: {name} must be a path (or 'csg'), got {getattr(self, name)!r}")
        bad = set(self.outputs) - set(OUTPUTS)
        if bad:
            raise ValueError(f"job {self.id!r}: unknown outputs {sorted(bad)}; outputs: {', '.join(OUTPUTS)}")
        object.__setattr__(self, "outputs", tuple(sorted(set(self.outputs) | {"summary"}, key=OUTPUTS.index)))
        if not isinstance(self.params, dict):
            raise ValueError(f"job {self.id!r}: params must be a dict")
        if self.impact is not None:
            if not isinstance(self.impact, dict) or "point" not in self.impact:
                raise ValueError(f"job {self.id!r}: impact must be dict(point=, direction=, energy=)")
            if set(self.impact) - {"point", "direction", "energy"}:
                raise ValueError(f"job {self.id!r}: impact keys are point, direction, energy")
        if (
            not isinstance(self.resolution, int)
            or isinstance(self.resolution, bool)
            or not 8 <= self.resolution <= 4096
        ):
            raise ValueError(f"job {self.id!r}: resolution must be an integer in [8, 4096]")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"job {self.id!r}: seed must be a non-negative integer")
        for name in ("rtol", "density", "seconds"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or v != v:
                raise ValueError(f"job {self.id!r}: {name} must be a positive number, got {v!r}")
        size = tuple(self.render_size)
        if len(size) != 2 or not all(isinstance(v, int) and 8 <= v <= 4096 for v in size):
            raise ValueError(f"job {self.id!r}: render_size must be two integers in [8, 4096]")
        object.__setattr__(self, "render_size", size)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["outputs"], d["render_size"] = list(self.outputs), list(self.render_size)
        return d


def _load_object(job: Job):
    from ..patterns.io import from_json
    from ..sdf import SDF
    from ..sdf.mesh import MAX_RESOLUTION, MESH_SUFFIXES, from_mesh

    spec = job.object
    if spec == "csg":
        from ..scenes import csg_scene

        return csg_scene()
    path = Path(spec)
    if path.suffix.lower() in MESH_SUFFIXES:
        return from_mesh(path, min(job.resolution, MAX_RESOLUTION), up=job.up)
    if not path.is_file():
        raise ValueError(f"object {spec!r} does not exist")
    if path.suffix == ".json":
        node = from_json(json.loads(path.read_text()))
    elif path.suffix == ".py":
        from .._files import load_script

        node = load_script(path, "shape")
    else:
        raise ValueError(f"object {spec!r}: expected a .py script, an SDF .json, 'csg' or a mesh file")
    if not isinstance(node, SDF):
        raise ValueError(f"object {spec!r} is not an SDF")
    return node


def run_job(job: Job) -> dict[str, bytes]:
    """Compute ``job`` and return its files (name -> bytes); nothing is written."""
    import numpy as np

    from ..fracture import Impact, export_animation, fracture, simulate
    from ..patterns.io import load_pattern

    shape = _load_object(job)
    pattern = load_pattern(job.pattern, **job.params)
    impact = None
    if job.impact is not None:
        imp = job.impact
        impact = Impact(tuple(imp["point"]), tuple(imp.get("direction", (0, 0, -1))), float(imp.get("energy", 10.0)))
    frac = fracture(shape, pattern, impact, None, job.resolution, density=job.density, rtol=job.rtol, seed=job.seed)
    summary = frac.summary()
    summary.pop("timings_s", None)
    summary["job"] = job.to_dict()
    files: dict[str, bytes] = {}
    if "meshes" in job.outputs or "simulation" in job.outputs:
        with tempfile.TemporaryDirectory() as tmp:
            if "meshes" in job.outputs:
                frac.export(Path(tmp) / "fragments.glb")
            if "simulation" in job.outputs:
                sim = simulate(frac, job.seconds, 60.0, seed=job.seed)
                export_animation(frac, sim, Path(tmp) / "animation.glb")
                sim.save(Path(tmp) / "poses.npz")
                summary["simulation"] = {k: v for k, v in sim.stats.items()}
            for p in sorted(Path(tmp).iterdir()):
                files[p.name] = p.read_bytes()
    if "render" in job.outputs:
        import imageio.v3 as iio

        from ..rendering.tracer import render

        img = render(frac, size=job.render_size, explode=0.15)
        files["render.png"] = iio.imwrite("<bytes>", np.asarray(img), extension=".png")
    files["summary.json"] = (json.dumps(summary, indent=2, sort_keys=True, default=float) + "\n").encode()
    return files


def execute(job_dict: dict) -> tuple[str, Any]:
    """Run one job in a worker: ("ok", (files, info)) or ("error", message).
    A dict with ``task="group"`` is one group of a split fracture
    (``groups.py``): ("ok", (pickled result, info))."""
    t0 = time.perf_counter()
    try:
        if job_dict.get("task") == "group":
            from .groups import run_group

            files: Any = run_group(job_dict["payload"])
        else:
            job = Job(
                **(job_dict | dict(outputs=tuple(job_dict["outputs"]), render_size=tuple(job_dict["render_size"])))
            )
            files = run_job(job)
    except Exception as exc:  # noqa: BLE001 - any failure of a job is reported, not raised
        last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
        where = f" ({Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        return "error", f"{type(exc).__name__}: {exc}{where}"
    return "ok", (files, dict(seconds=time.perf_counter() - t0, pid=os.getpid(), host=os.uname().nodename))


__all__ = ["OUTPUTS", "Job", "execute", "run_job"]
