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

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .jobs import OUTPUTS, Job, run_job

DEFAULT_RETRIES = 1
"""Extra tries of a failed job before it is reported."""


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
    what a dying worker does).  Returns a :class:`BatchReport`.

    Local workers are spawned processes, which import the calling script
    again: a script that calls this needs the ``if __name__ == "__main__":``
    guard (without it the workers die as they start, and after
    ``local.MAX_FAILED_STARTS`` of them this raises RuntimeError saying so)."""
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
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        return _run(jobs, out_dir, pool_factory, backend, workers, retries, progress, on_event)
    except BaseException:
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()  # a batch that wrote nothing leaves nothing
        raise


def _run(jobs, out_dir, pool_factory, backend, workers, retries, progress, on_event) -> BatchReport:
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


__all__ = ["OUTPUTS", "BatchReport", "Job", "fracture_batch", "load_manifest", "run_job"]
