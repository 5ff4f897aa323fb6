"""Batches: pre-fracture a library of assets, on local worker processes or a Ray cluster.

A batch is a list of jobs (:class:`Job`, or the entries of a JSON manifest,
:func:`load_manifest`).  A job names an object (a ``.py`` script defining
``shape()``, an SDF saved as JSON, ``"csg"``, or a mesh file), a pattern (a
``.py`` script defining ``pattern(**params)`` with ``params``, or a saved
JSON pattern), an optional impact, a seed and the outputs wanted:

- ``"summary"`` (always): ``summary.json``, counts and every fragment's mass
  properties (no timings: same inputs, same bytes);
- ``"meshes"``: ``fragments.glb``;
- ``"simulation"``: ``poses.npz`` and ``animation.glb`` (``seconds`` of
  pybullet);
- ``"render"``: ``render.png`` (sphere traced, ``render_size``).

A manifest entry may list several ``seeds`` and ``impacts``: it stands for
one job per combination (ids ``<id>-i<k>-s<seed>``).

:func:`fracture_batch` runs the jobs on ``workers`` worker processes, each
keeping its Taichi runtime and compiled kernels warm across jobs, or on Ray
actors (``cluster="auto"`` or an address; ``cluster.py``).  Workers return
a job's files as bytes and the caller writes them: a job's folder
``out_dir/<id>`` is built beside it and renamed into place, so it appears
whole or not at all, and a rerun skips the jobs whose folder exists.  A job
that fails is tried again up to ``retries`` times and then reported with
its error; a worker that dies mid-job loses nothing (its job runs again on
a fresh worker, and does not count as a try).  ``run.json`` in each folder
says where and how long it ran (the only file whose bytes differ between
runs).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

OUTPUTS = ("summary", "meshes", "simulation", "render")
"""What a job can ask for (``summary`` is always written)."""

DEFAULT_RETRIES = 1
"""Extra tries of a failed job before it is reported."""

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
        if not isinstance(self.resolution, int) or isinstance(self.resolution, bool) or not 8 <= self.resolution <= 4096:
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


def _job_from_entry(entry: Any, base: Path, k: int) -> list[Job]:
    if not isinstance(entry, dict):
        raise ValueError(f"manifest job {k}: must be an object, got {type(entry).__name__}")
    known = {f for f in Job.__dataclass_fields__} | {"seeds", "impacts"}
    unknown = set(entry) - known
    if unknown:
        raise ValueError(f"manifest job {k}: unknown keys {sorted(unknown)}")
    e = dict(entry)
    for key in ("id", "object", "pattern"):
        if key not in e:
            raise ValueError(f"manifest job {k}: missing {key!r}")
    for key in ("object", "pattern"):
        if isinstance(e[key], str) and e[key] != "csg" and not Path(e[key]).is_absolute():
            e[key] = str(base / e[key])
    if "outputs" in e:
        if not isinstance(e["outputs"], list):
            raise ValueError(f"manifest job {k}: outputs must be a list")
        e["outputs"] = tuple(e["outputs"])
    if "render_size" in e:
        e["render_size"] = tuple(e["render_size"])
    seeds = e.pop("seeds", None)
    impacts = e.pop("impacts", None)
    if seeds is None and impacts is None:
        return [Job(**e)]
    if seeds is not None and (not isinstance(seeds, list) or not seeds):
        raise ValueError(f"manifest job {k}: seeds must be a non-empty list")
    if impacts is not None and (not isinstance(impacts, list) or not impacts):
        raise ValueError(f"manifest job {k}: impacts must be a non-empty list")
    out = []
    for i, imp in enumerate(impacts if impacts is not None else [e.get("impact")]):
        for s in seeds if seeds is not None else [e.get("seed", 0)]:
            out.append(Job(**(e | dict(id=f"{e['id']}-i{i}-s{s}", impact=imp, seed=s))))
    return out


def load_manifest(path: str | os.PathLike) -> list[Job]:
    """The jobs of a JSON manifest: ``{"jobs": [{...}, ...]}`` (keys as for
    :class:`Job`, plus ``seeds`` and ``impacts`` lists that expand into one
    job per combination); relative paths are read from the manifest's folder.
    ValueError names what is wrong (nothing runs)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"manifest {str(path)!r} does not exist")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"manifest {path.name}: malformed JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("jobs"), list) or not data["jobs"]:
        raise ValueError(f'manifest {path.name}: expected {{"jobs": [...]}} with at least one job')
    jobs = [j for k, e in enumerate(data["jobs"]) for j in _job_from_entry(e, path.parent, k)]
    return _check_unique(jobs)


def _check_unique(jobs: Sequence[Job]) -> list[Job]:
    seen: set[str] = set()
    for j in jobs:
        if not isinstance(j, Job):
            raise ValueError(f"a batch takes Job objects, got {type(j).__name__}")
        if j.id in seen:
            raise ValueError(f"job id {j.id!r} appears twice")
        seen.add(j.id)
    return list(jobs)


# -- one job (runs in a worker) ---------------------------------------------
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
        from ..cli import _load_script

        node = _load_script(path, "shape")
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


def _npz_bytes(**arrays: Any) -> bytes:
    import numpy as np

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


# -- the results folder -------------------------------------------------------
def finished(out_dir: Path, job: Job) -> bool:
    """Whether ``job``'s folder is in ``out_dir`` (it appears only whole)."""
    return (Path(out_dir) / job.id / "summary.json").is_file()


def write_job(out_dir: Path, job: Job, files: dict[str, bytes], run: dict) -> bool:
    """Write ``files`` (and ``run.json``) as ``out_dir/<job.id>``, whole or
    not at all: built in a hidden folder beside it and renamed into place.
    False (and nothing changed) when the folder is there already."""
    out_dir = Path(out_dir)
    target = out_dir / job.id
    if target.exists():
        return False
    stage = Path(tempfile.mkdtemp(dir=out_dir, prefix=f".{job.id}.staging-"))
    try:
        for name, data in sorted(files.items()):
            (stage / name).write_bytes(data)
        (stage / "run.json").write_bytes((json.dumps(run, indent=2, sort_keys=True) + "\n").encode())
        try:
            os.rename(stage, target)  # atomic; fails if another run put it there first
        except OSError:
            if target.exists():
                return False
            raise
        return True
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


@dataclass
class BatchReport:
    """What a batch did: per job its ``status`` ("done", "skipped" or
    "failed"), fragments, seconds, tries and error; ``seconds`` in all."""

    jobs: list[dict]
    seconds: float
    workers: int
    backend: str

    @property
    def failed(self) -> list[dict]:
        return [j for j in self.jobs if j["status"] == "failed"]

    def table(self) -> str:
        """A plain-text summary table."""
        rows = [("job", "status", "fragments", "seconds", "tries", "error")]
        for j in self.jobs:
            rows.append(
                (
                    j["id"],
                    j["status"],
                    "" if j.get("fragments") is None else str(j["fragments"]),
                    "" if j.get("seconds") is None else f"{j['seconds']:.2f}",
                    str(j.get("tries", 0)),
                    (j.get("error") or "")[:60],
                )
            )
        done = sum(j["status"] == "done" for j in self.jobs)
        skipped = sum(j["status"] == "skipped" for j in self.jobs)
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
        lines.append(
            f"{len(self.jobs)} jobs: {done} done, {skipped} skipped, {len(self.failed)} failed; "
            f"{self.seconds:.1f} s on {self.workers} {self.backend} worker(s)"
        )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return dict(jobs=self.jobs, seconds=self.seconds, workers=self.workers, backend=self.backend)


def fracture_batch(
    jobs: Sequence[Job] | str | os.PathLike,
    out_dir: str | os.PathLike,
    cluster: str | None = None,
    *,
    workers: int = 2,
    retries: int = DEFAULT_RETRIES,
    arch: str = "cpu",
    progress: bool = True,
    on_event: Callable[[str, str, Any], None] | None = None,
) -> BatchReport:
    """Run ``jobs`` (or a manifest's path) into ``out_dir`` (module notes).

    ``cluster``: None for ``workers`` local worker processes; ``"auto"`` or a
    Ray address (``"ray://host:10001"``, ``"host:6379"``) for ``workers`` Ray
    actors (``pip install sdf_fracture[cluster]``), each asking Ray for a GPU
    when ``arch="cuda"``.  ``retries``: extra tries of a failing job.
    ``progress``: a progress bar (tqdm) on stderr.  ``on_event(kind, job_id,
    worker)``: called with "started", "done", "failed" and "lost" (its worker
    died) as they happen; ``worker.kill()`` ends that worker (for tests of
    what a dying worker does).  Returns a :class:`BatchReport`."""
    if isinstance(jobs, (str, os.PathLike)):
        jobs = load_manifest(jobs)
    jobs = _check_unique(jobs)
    if not jobs:
        raise ValueError("fracture_batch: no jobs")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"fracture_batch: workers must be an integer >= 1, got {workers!r}")
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise ValueError(f"fracture_batch: retries must be an integer >= 0, got {retries!r}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"fracture_batch: {out_dir} exists and is not a folder")
    if cluster is None:
        from .local import LocalPool

        pool_factory = lambda: LocalPool(workers, arch)  # noqa: E731
        backend = "local"
    else:
        from .cluster import RayPool, connect

        connect(cluster)  # an unreachable address fails here, before anything is written
        pool_factory = lambda: RayPool(workers, arch)  # noqa: E731
        backend = "ray"
    out_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, dict] = {j.id: dict(id=j.id, status="pending", tries=0) for j in jobs}
    todo = []
    for j in jobs:
        if finished(out_dir, j):
            report[j.id].update(status="skipped", fragments=_fragments_of(out_dir / j.id))
        else:
            todo.append(j)
    t0 = time.perf_counter()
    bar = _bar(len(jobs), progress, len(jobs) - len(todo))
    try:
        if todo:
            pool = pool_factory()
            try:
                _drive(pool, todo, out_dir, retries, report, bar, on_event)
            finally:
                pool.close()
    finally:
        if bar is not None:
            bar.close()
    return BatchReport([report[j.id] for j in jobs], time.perf_counter() - t0, workers, backend)


def _fragments_of(folder: Path) -> int | None:
    try:
        return int(json.loads((folder / "summary.json").read_text())["fragments"])
    except (OSError, ValueError, KeyError):
        return None


def _bar(total: int, on: bool, done: int):
    if not on:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="job", desc="fracture_batch")


def _drive(pool, todo: list[Job], out_dir: Path, retries: int, report: dict, bar, on_event) -> None:
    """Feed ``todo`` to ``pool`` until every job is done or has failed
    ``retries + 1`` times; a job whose worker died goes back in the queue."""
    queue = list(todo)
    while queue or pool.busy():
        while queue and pool.idle():
            job = queue.pop(0)
            worker = pool.submit(job)
            if on_event:
                on_event("started", job.id, worker)
        for job, worker, outcome in pool.wait():
            rec = report[job.id]
            kind, value = outcome
            if kind == "lost":  # the worker died: run it again, not counted as a try
                rec["lost"] = rec.get("lost", 0) + 1
                queue.insert(0, job)
                if on_event:
                    on_event("lost", job.id, worker)
                continue
            rec["tries"] += 1
            if kind == "ok":
                files, info = value
                run = dict(info, tries=rec["tries"], lost_workers=rec.get("lost", 0))
                written = write_job(out_dir, job, files, run)
                rec.update(status="done" if written else "skipped", seconds=info["seconds"])
                rec["fragments"] = _fragments_of(out_dir / job.id)
                if on_event:
                    on_event("done", job.id, worker)
                if bar is not None:
                    bar.update(1)
            elif rec["tries"] <= retries:
                queue.append(job)
            else:
                rec.update(status="failed", error=value)
                if on_event:
                    on_event("failed", job.id, worker)
                if bar is not None:
                    bar.update(1)


def execute(job_dict: dict) -> tuple[str, Any]:
    """Run one job in a worker: ("ok", (files, info)) or ("error", message)."""
    t0 = time.perf_counter()
    try:
        job = Job(**(job_dict | dict(outputs=tuple(job_dict["outputs"]), render_size=tuple(job_dict["render_size"]))))
        files = run_job(job)
    except Exception as exc:  # noqa: BLE001 - any failure of a job is reported, not raised
        last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
        where = f" ({Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        return "error", f"{type(exc).__name__}: {exc}{where}"
    return "ok", (files, dict(seconds=time.perf_counter() - t0, pid=os.getpid(), host=os.uname().nodename))


__all__ = ["OUTPUTS", "BatchReport", "Job", "fracture_batch", "load_manifest", "run_job"]
