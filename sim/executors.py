"""What runs a generation's jobs: this process, worker processes on this machine, or Ray tasks.

A job is a picklable callable that writes its own file under ``job.out`` and returns a small
record (a manifest entry); every backend returns the records as the jobs finish and stops the
workers at once when the run fails or is interrupted.
"""

from __future__ import annotations

import logging
import multiprocessing
import queue
import signal
import socket
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Protocol

__all__ = ["Job", "RayCluster", "ClusterError", "check_ray", "run_jobs"]


class Job(Protocol):
    """One unit of work: picklable; writes under ``out`` (absolute) and returns its record."""

    out: Path

    def __call__(self) -> dict: ...


class ClusterError(RuntimeError):
    """Generation on Ray cannot run: Ray is not installed, the cluster cannot be reached, or a
    node cannot do the work (it does not see the output directory)."""


@dataclass(frozen=True)
class RayCluster:
    """Run the jobs as Ray tasks (one CPU each; the optional extra ``nlos-radar[ray]``).

    ``address``: a running cluster's (``"HOST:6379"``, ``"auto"``, ``"ray://HOST:10001"``), or
    None for the Ray this process is connected to, else a local instance with ``workers`` CPUs
    started for the run. Each task writes its file into the output directory itself, so every
    node must see that directory at the same absolute path (shared storage) and run the same
    code as this process.
    """

    address: str | None = None


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ClusterError(f"generation on Ray needs the optional extra ({exc}): pip install 'nlos-radar[ray]'") from None
    return ray


def check_ray(cluster: RayCluster) -> None:
    """Fail in seconds (:class:`ClusterError`) where Ray is missing or ``HOST:PORT`` takes no
    connection (``ray.init`` retries for minutes), before anything is written."""
    _import_ray()
    if cluster.address is None:
        return
    host, sep, port = cluster.address.removeprefix("ray://").rpartition(":")
    if not (sep and port.isdigit()):
        return  # "auto" and the like: Ray finds the address itself
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as exc:
        raise ClusterError(f"cannot reach the Ray cluster at {cluster.address}: {exc.strerror or exc}; is `ray start "
                           "--head` running there?") from None


def _call(job: Job) -> dict:
    return job()


def _call_on_node(job: Job) -> dict:
    """A job as a Ray task, on a node that must see the output directory."""
    if not job.out.is_dir():
        raise ClusterError(f"{job.out}: no such directory on {socket.gethostname()}: every Ray node must see the output "
                           "directory at the same path (shared storage)")
    return job()


def _quiet_worker() -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it, and stops the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Processes:
    """``workers`` processes on this machine, started by a fork server: a plain fork of a process
    that has already traced rays can leave a worker hanging in Embree's thread pool."""

    def __init__(self, workers: int):
        self.slots = workers
        self._pool = multiprocessing.get_context("forkserver").Pool(workers, initializer=_quiet_worker)
        # records, or the exceptions of failed jobs, as the pool's result thread hands them over
        self._done: queue.SimpleQueue = queue.SimpleQueue()

    def submit(self, job: Job) -> None:
        self._pool.apply_async(_call, (job,), callback=self._done.put, error_callback=self._done.put)

    def next_done(self) -> dict:
        result = self._done.get()
        if isinstance(result, BaseException):
            raise result
        return result

    def close(self, failed: bool) -> None:
        if failed:
            self._pool.terminate()
        else:
            self._pool.close()
        self._pool.join()


class _RayTasks:
    """Ray tasks on a cluster, on the Ray this process is connected to, or on a local instance."""

    def __init__(self, cluster: RayCluster, workers: int):
        self._ray = ray = _import_ray()
        self._owned = cluster.address is not None or not ray.is_initialized()
        if self._owned:
            try:
                if cluster.address is None:
                    # "local": a new instance even where `ray start` runs one on this machine
                    ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING)
                else:
                    ray.init(address=cluster.address, logging_level=logging.WARNING)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ClusterError(f"cannot start or reach Ray at {cluster.address or 'a local instance'}: {exc}") from None
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1)(_call_on_node)
        self._running: list = []

    def submit(self, job: Job) -> None:
        self._running.append(self._task.remote(job))

    def next_done(self) -> dict:
        (ready,), self._running = self._ray.wait(self._running, num_returns=1)
        try:
            return self._ray.get(ready)
        except self._ray.exceptions.RayTaskError as exc:
            raise exc.cause from None  # the job's own error, as a local run raises it
        except self._ray.exceptions.RayError as exc:
            raise ClusterError(f"Ray: {exc}") from None

    def close(self, failed: bool) -> None:
        if failed and self._running:
            for ref in self._running:
                self._ray.cancel(ref, force=True)
            # no task writes into the directory once its lock is released
            self._ray.wait(self._running, num_returns=len(self._running), timeout=60)
        if self._owned:
            self._ray.shutdown()


def _windowed(jobs: Iterator[Job], backend: _Processes | _RayTasks) -> Iterator[dict]:
    """Run jobs on a backend, at most two per slot in flight (a lazy plan of any size never
    queues up in memory); records as the jobs finish."""
    running = 0
    for job in jobs:
        backend.submit(job)
        running += 1
        if running == 2 * backend.slots:
            running -= 1
            yield backend.next_done()
    for _ in range(running):
        yield backend.next_done()


@contextmanager
def run_jobs(workers: int, ray: RayCluster | None) -> Iterator[Callable[[Iterator[Job]], Iterator[dict]]]:
    """What runs the jobs: this process (one worker), ``workers`` processes or Ray tasks; they are
    stopped at once when the run fails or is interrupted."""
    if ray is None and workers == 1:
        yield lambda jobs: map(_call, jobs)
        return
    backend = _RayTasks(ray, workers) if ray is not None else _Processes(workers)
    try:
        yield lambda jobs: _windowed(jobs, backend)
    except BaseException:
        backend.close(failed=True)
        raise
    backend.close(failed=False)
