"""Ray actors for :func:`fracture_batch` (``pip install sdf_fracture[cluster]``).

Each worker is a Ray actor holding one Taichi runtime, so its compiled
kernels stay warm across the jobs it runs; with ``arch="cuda"`` each actor
asks Ray for one GPU.  Jobs travel as dicts and come back as their files'
bytes, so the nodes need no shared file system: the caller writes every
result.  An actor that dies mid-job (its node lost, killed) is replaced and
its job handed back to the caller as lost, to run again elsewhere.

Nothing here is imported unless a batch names a cluster: the core does not
need Ray.
"""

from __future__ import annotations

from typing import Any


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError(
            "fracture_batch(cluster=...) needs Ray: pip install 'sdf_fracture[cluster]' (or run without cluster=)"
        ) from None
    return ray


def connect(address: str) -> None:
    """Join the Ray cluster at ``address`` (``"auto"``: the one this machine
    belongs to, or a new local one) unless this process already has;
    ValueError when it cannot be reached."""
    ray = _ray()
    if not isinstance(address, str) or not address:
        raise ValueError(f"cluster must be None, 'auto' or a Ray address, got {address!r}")
    if ray.is_initialized():
        return
    if address != "auto":
        _reachable(address)
    try:
        if address == "auto":
            try:
                ray.init(address="auto", log_to_driver=False)
            except ConnectionError:
                ray.init(log_to_driver=False)  # no cluster running here: start a local one
        else:
            ray.init(address=address, log_to_driver=False)
    except Exception as exc:  # noqa: BLE001 - Ray raises many kinds for a bad address
        raise ValueError(f"cannot reach the Ray cluster at {address!r}: {type(exc).__name__}: {exc}") from None


REACH_TIMEOUT = 3.0
"""Seconds to wait for a cluster address to accept a connection (Ray itself
would wait minutes on an address where nothing listens)."""


def _reachable(address: str) -> None:
    """ValueError unless something listens at ``address`` (``host:port`` or
    ``ray://host:port``)."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"cluster address {address!r}: expected 'auto', 'host:port' or 'ray://host:port'")
    try:
        with socket.create_connection((host, int(port)), timeout=REACH_TIMEOUT):
            pass
    except OSError as exc:
        raise ValueError(f"cannot reach the Ray cluster at {address!r}: {exc}") from None


class _Handle:
    """A running actor as :func:`fracture_batch`'s ``on_event`` sees it."""

    def __init__(self, actor: Any, number: int):
        self.actor, self.number = actor, number

    def kill(self) -> None:
        _ray().kill(self.actor, no_restart=True)


def _actor_class():
    ray = _ray()

    @ray.remote(max_restarts=0, max_task_retries=0)
    class BatchWorker:
        """Runs jobs in one warm Taichi runtime."""

        def __init__(self, arch: str):
            from .. import runtime

            runtime.init(arch)

        def run(self, job_dict: dict) -> tuple[str, Any]:
            from .jobs import execute

            return execute(job_dict)

    return BatchWorker


class RayPool:
    """``n`` Ray actors (the pool :func:`fracture_batch` drives)."""

    def __init__(self, n: int, arch: str = "cpu"):
        self._ray = _ray()
        self._cls = _actor_class()
        self._options = dict(num_gpus=1) if arch in ("cuda", "gpu") else dict(num_cpus=1)
        self._arch = arch
        self._count = 0
        self.slots: list[list] = [[self._new(), None, None] for _ in range(n)]  # handle, job, future

    def _new(self) -> _Handle:
        self._count += 1
        return _Handle(self._cls.options(**self._options).remote(self._arch), self._count)

    def idle(self) -> bool:
        return any(s[1] is None for s in self.slots)

    def busy(self) -> bool:
        return any(s[1] is not None for s in self.slots)

    def submit(self, job) -> _Handle:
        slot = next(s for s in self.slots if s[1] is None)
        slot[1] = job
        slot[2] = slot[0].actor.run.remote(job.to_dict())
        return slot[0]

    def wait(self) -> list[tuple[Any, _Handle, tuple[str, Any]]]:
        ray = self._ray
        running = [s for s in self.slots if s[1] is not None]
        if not running:
            return []
        ready, _ = ray.wait([s[2] for s in running], num_returns=1)
        out = []
        for s in running:
            fut = s[2]
            if fut not in ready:
                continue
            job, handle = s[1], s[0]
            s[1] = s[2] = None
            try:
                outcome = ray.get(fut)
            except ray.exceptions.RayActorError:  # it died mid-job: a fresh actor takes its place
                s[0] = self._new()
                outcome = ("lost", None)
            except ray.exceptions.RayTaskError as exc:  # not expected: execute() reports job errors
                outcome = ("error", f"{type(exc).__name__}: {exc}")
            out.append((job, handle, outcome))
        return out

    def close(self) -> None:
        for s in self.slots:
            try:
                self._ray.kill(s[0].actor, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone
                pass


__all__ = ["RayPool", "connect"]
