"""Local worker processes for :func:`fracture_batch`: one spawned process per
worker, each keeping its Taichi runtime (and so its compiled kernels) warm
across the jobs it runs; a worker that dies is replaced and its job handed
back to the caller as lost."""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing.connection import wait as wait_any
from typing import Any


def _serve(conn, arch: str) -> None:
    """A worker's loop: run each job dict received, send back its outcome."""
    from .. import runtime
    from .jobs import execute

    runtime.init(arch)
    conn.send("ready")
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        conn.send(execute(msg))


class _Worker:
    """One worker process and its pipe; ``kill()`` ends it at once."""

    def __init__(self, ctx, arch: str, number: int):
        self.number = number
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, arch), daemon=True, name=f"sdf-fracture-batch-{number}")
        self.process.start()
        child.close()
        self.job: Any = None
        self.ready = False  # it sent "ready": it started and initialised Taichi

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def kill(self) -> None:
        self.process.kill()

    def close(self) -> None:
        try:
            if self.process.is_alive():
                self.conn.send(None)
                self.process.join(5)
        except (OSError, BrokenPipeError):
            pass
        if self.process.is_alive():
            self.process.kill()
        self.process.join(5)
        self.conn.close()


MAX_FAILED_STARTS = 3
"""Workers in a row that may die before they start before the batch gives up."""


class LocalPool:
    """``n`` worker processes (spawned: no state copied from the caller)."""

    def __init__(self, n: int, arch: str = "cpu"):
        self._ctx = mp.get_context("spawn")
        self._arch = arch
        self._count = 0
        self._failed_starts = 0
        self.workers = [self._new() for _ in range(n)]

    def _new(self) -> _Worker:
        self._count += 1
        return _Worker(self._ctx, self._arch, self._count)

    def idle(self) -> bool:
        return any(w.job is None for w in self.workers)

    def busy(self) -> bool:
        return any(w.job is not None for w in self.workers)

    def submit(self, job) -> _Worker:
        w = next(w for w in self.workers if w.job is None)
        w.job = job
        try:
            w.conn.send(job.to_dict())
        except (OSError, BrokenPipeError):
            pass  # it died idle: wait() reports the job lost
        return w

    def wait(self) -> list[tuple[Any, _Worker, tuple[str, Any]]]:
        """Block until a running job ends or its worker dies."""
        running = [w for w in self.workers if w.job is not None]
        if not running:
            return []
        handles = {}
        for w in running:
            handles[w.conn] = w
            handles[w.process.sentinel] = w
        out = []
        for h in wait_any(list(handles)):
            w = handles[h]
            if w.job is None:
                continue
            outcome = None
            while w.conn.poll():
                try:
                    msg = w.conn.recv()
                except (EOFError, OSError):
                    break
                if msg == "ready":
                    w.ready = True
                    continue
                outcome = msg
                break
            if outcome is None and w.process.is_alive():
                continue  # only its start-up message: the job is still running
            job = w.job
            if outcome is None:  # it died mid-job: a fresh worker takes its place
                w.job = None
                w.close()
                if not w.ready:
                    self._failed_starts += 1
                    if self._failed_starts >= MAX_FAILED_STARTS:
                        raise RuntimeError(
                            f"fracture_batch: {self._failed_starts} worker processes died before they started. "
                            'A script that calls fracture_batch needs the `if __name__ == "__main__":` guard '
                            "(workers are spawned: they import the script again)"
                        )
                else:
                    self._failed_starts = 0
                self.workers[self.workers.index(w)] = self._new()
                out.append((job, w, ("lost", None)))
            else:
                w.job = None
                out.append((job, w, outcome))
        return out

    def close(self) -> None:
        for w in self.workers:
            w.close()


__all__ = ["LocalPool"]
