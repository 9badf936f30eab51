"""Where a sweep's episodes run: joblib's process pool on this machine, or Ray (a local Ray
started and stopped for the sweep, or an existing cluster at an address).

Both run the same task, :func:`run_batch`: a batch of whole episodes (a few seconds of work:
Ray's tasks under ~10 ms give no speed-up), each episode through
:func:`qpfinger.experiments.compare.run_job` (the one implementation of "run an episode and
compute its metrics"), in a worker whose environment :func:`worker_environment` sets: one
thread per BLAS/OpenMP pool (the workers are the parallelism) and, where the package folder is
not writable (a cluster's read-only install), a numba cache in the machine's temporary folder,
so a fresh worker loads the compiled kernels instead of compiling them for 20 s.

A backend submits batches and hands back each one's rows as it finishes, or
:class:`WorkerLost` when the process that ran it died (the runner then retries its episodes
once, one per task, and records them as errors if they die again).
"""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlsplit

from qpfinger.exceptions import ConfigError, QPFingerError
from qpfinger.experiments.wording import shorten

BACKENDS = ("joblib", "ray")

EpisodeFn = Callable[[Any], dict[str, Any]]
"""Runs one :class:`~qpfinger.experiments.compare.EpisodeJob` and returns its metrics row."""


class ClusterUnreachableError(QPFingerError):
    """The Ray address given cannot be reached."""


class WorkerLost(Exception):
    """The worker process running a batch died (crash, out of memory, killed)."""


def _package_writable() -> bool:
    return os.access(Path(__file__).resolve().parents[1], os.W_OK)


def worker_environment(remote: bool = False) -> dict[str, str]:
    """Environment variables of a sweep worker.

    One thread per numerical pool (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``,
    ``MKL_NUM_THREADS`` = 1): a worker per core is the parallelism. ``NUMBA_CACHE_DIR``: the
    user's, if set; else, on a cluster (``remote``) or where this machine's package folder is
    read-only, ``<temporary folder>/qpfinger-numba-cache`` (numba cannot cache next to a
    read-only install, and a worker without a cache compiles the kernels again, ~20 s); else
    none (numba caches next to the package, where earlier runs have compiled already).
    """
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if os.environ.get("NUMBA_CACHE_DIR"):
        env["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    elif remote or not _package_writable():
        env["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / "qpfinger-numba-cache")
    return env


RowFn = Callable[[dict[str, Any]], None]
"""Called in the worker with each finished episode's row (the sweep writes it to disk)."""


def run_batch(
    jobs: Sequence[Any], episode_fn: EpisodeFn | None = None, on_row: RowFn | None = None
) -> list[dict[str, Any]]:
    """Run a batch of episodes in this process; one row per job, in order.

    Each row is ``episode_fn(job)`` (default :func:`~qpfinger.experiments.compare.run_job`
    without outputs: an episode that raises is a row with ``error``), plus ``wall_s`` (its run
    time [s]) and ``worker`` (host:pid); ``on_row(row)`` runs as each episode finishes, so
    that a batch cut short (Ctrl-C, a lost worker) keeps the episodes it finished.
    """
    if episode_fn is None:
        from qpfinger.experiments.compare import run_job

        def episode_fn(job: Any) -> dict[str, Any]:
            return run_job(job, None, figures=False)

    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for job in jobs:
        t0 = time.perf_counter()
        row = dict(episode_fn(job))
        row["wall_s"] = time.perf_counter() - t0
        row["worker"] = worker
        if on_row is not None:
            on_row(row)
        rows.append(row)
    return rows


class Backend(Protocol):
    """What the sweep runner needs from a backend."""

    workers: int
    shares_files: bool
    """True when the workers write to this machine's folders (per-episode rows on disk)."""

    def start(self) -> None:
        """Start (or connect to) the workers."""

    def stop(self) -> None:
        """Stop what :meth:`start` started."""

    def abort(self, handles: Sequence[Any]) -> None:
        """Stop the running batches now (Ctrl-C): kill their workers, do not wait."""

    def submit(self, jobs: Sequence[Any], on_row: RowFn | None = None) -> Any:
        """Start one batch; return a handle."""

    def wait(self, handles: Sequence[Any]) -> list[tuple[Any, list[dict[str, Any]] | WorkerLost]]:
        """Block until at least one batch is done; its handle and rows (or WorkerLost)."""


class JoblibBackend:
    """joblib's (loky) reusable process pool on this machine, ``workers`` processes.

    A worker that dies breaks the pool: every batch running in it comes back as
    :class:`WorkerLost` (and is retried), and the next submission starts a fresh pool.
    """

    shares_files = True

    def __init__(self, workers: int, episode_fn: EpisodeFn | None = None) -> None:
        self.workers = workers
        self.episode_fn = episode_fn
        self._executor: Any = None

    def _pool(self) -> Any:
        from joblib.externals.loky import get_reusable_executor

        self._executor = get_reusable_executor(
            max_workers=self.workers, env=worker_environment(), timeout=60
        )
        return self._executor

    def start(self) -> None:
        self._pool()

    def stop(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def abort(self, handles: Sequence[Any]) -> None:
        for fut in handles:
            fut.cancel()
        if self._executor is not None:
            self._executor.shutdown(wait=False, kill_workers=True)
            self._executor = None

    def submit(self, jobs: Sequence[Any], on_row: RowFn | None = None) -> Any:
        return self._pool().submit(run_batch, list(jobs), self.episode_fn, on_row)

    def wait(self, handles: Sequence[Any]) -> list[tuple[Any, list[dict[str, Any]] | WorkerLost]]:
        from concurrent.futures import FIRST_COMPLETED
        from concurrent.futures import wait as wait_futures

        from joblib.externals.loky.process_executor import (
            BrokenProcessPool,
            TerminatedWorkerError,
        )

        done, _ = wait_futures(list(handles), return_when=FIRST_COMPLETED)
        out: list[tuple[Any, list[dict[str, Any]] | WorkerLost]] = []
        for fut in done:
            try:
                out.append((fut, fut.result()))
            except (TerminatedWorkerError, BrokenProcessPool) as exc:
                out.append((fut, WorkerLost(shorten(f"{type(exc).__name__}: {exc}", 200))))
        return out


def check_address(address: str, timeout: float = 5.0) -> None:
    """Fail fast when a Ray address cannot be reached (``ray.init`` would wait minutes).

    ``host:port`` (a cluster's GCS) and ``ray://host:port`` (Ray Client) are checked with a
    TCP connection; ``auto`` and ``local`` are left to Ray.

    Raises:
        ClusterUnreachableError: no TCP connection within ``timeout`` seconds.
        ConfigError: the address is not ``host:port``, ``ray://host:port``, ``auto``.
    """
    if address in ("auto", "local"):
        return
    parts = urlsplit(address if "://" in address else f"gcs://{address}")
    if parts.scheme not in ("gcs", "ray") or not parts.hostname or parts.port is None:
        raise ConfigError(
            f"--address {address!r}: give host:port (a Ray cluster's head), "
            "ray://host:port (Ray Client) or auto"
        )
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=timeout):
            pass
    except OSError as exc:
        raise ClusterUnreachableError(
            f"Ray cluster at {address} is unreachable ({exc.strerror or exc}); "
            "start it with `ray start --head` or check the address"
        ) from None


class RayBackend:
    """Ray tasks: a local Ray with ``workers`` CPUs started and stopped by the sweep, or an
    existing cluster (``address``), whose CPUs are the workers.

    Tasks are not retried by Ray (``max_retries = 0``): the runner retries a lost batch's
    episodes itself, once each, so that one episode that kills its worker costs only itself.
    """

    def __init__(
        self, workers: int | None, address: str | None = None, episode_fn: EpisodeFn | None = None
    ) -> None:
        self.address = address
        self.episode_fn = episode_fn
        self.shares_files = address is None  # a cluster's workers write to their own disks
        self.workers = workers or 1
        self._requested = workers
        self._started = False
        self._remote: Any = None

    def start(self) -> None:
        import ray

        if self.address is not None:
            check_address(self.address)
        env = worker_environment(remote=self.address is not None)
        runtime_env = {"env_vars": env}
        if self.address is not None:
            try:
                ray.init(
                    address=self.address,
                    runtime_env=runtime_env,
                    log_to_driver=False,
                    logging_level=logging.ERROR,
                )
            except (ConnectionError, RuntimeError, TimeoutError) as exc:
                raise ClusterUnreachableError(
                    f"Ray cluster at {self.address}: {str(exc).splitlines()[0]}"
                ) from None
            cpus = int(ray.cluster_resources().get("CPU", 1))
            self.workers = min(self._requested or cpus, cpus)
        else:
            ray.init(
                num_cpus=self.workers,
                include_dashboard=False,
                runtime_env=runtime_env,
                log_to_driver=False,
                logging_level=logging.ERROR,
                object_store_memory=200 * 1024 * 1024,
            )
        self._started = True
        self._remote = ray.remote(num_cpus=1, max_retries=0)(run_batch)

    def stop(self) -> None:
        import ray

        if self._started:
            ray.shutdown()
            self._started = False

    def abort(self, handles: Sequence[Any]) -> None:
        import ray

        for ref in handles:
            ray.cancel(ref, force=True)  # kills the worker process running it
        self.stop()

    def submit(self, jobs: Sequence[Any], on_row: RowFn | None = None) -> Any:
        return self._remote.remote(list(jobs), self.episode_fn, on_row)

    def wait(self, handles: Sequence[Any]) -> list[tuple[Any, list[dict[str, Any]] | WorkerLost]]:
        import ray
        from ray.exceptions import (
            LocalRayletDiedError,
            NodeDiedError,
            ObjectLostError,
            OwnerDiedError,
            WorkerCrashedError,
        )

        ready, _ = ray.wait(list(handles), num_returns=1)
        out: list[tuple[Any, list[dict[str, Any]] | WorkerLost]] = []
        for ref in ready:
            try:
                out.append((ref, ray.get(ref)))
            except (
                WorkerCrashedError,
                NodeDiedError,
                LocalRayletDiedError,
                ObjectLostError,
                OwnerDiedError,
            ) as exc:
                out.append((ref, WorkerLost(shorten(f"{type(exc).__name__}: {exc}", 200))))
        return out


def make_backend(
    name: str,
    workers: int | None,
    address: str | None = None,
    episode_fn: EpisodeFn | None = None,
) -> JoblibBackend | RayBackend:
    """The backend called ``name`` (one of :data:`BACKENDS`).

    Args:
        name: ``joblib`` or ``ray``.
        workers: worker processes (default: this machine's cores; on a cluster: its CPUs).
        address: a Ray cluster's address (``ray`` only).
        episode_fn: what runs one episode (default :func:`run_job`; a test may inject a
            crash).

    Raises:
        UnknownNameError: unknown backend.
        ConfigError: ``address`` with joblib; workers < 1.
        MissingDependencyError: ``ray`` is not installed.
    """
    from qpfinger.exceptions import UnknownNameError

    if name not in BACKENDS:
        raise UnknownNameError("backend", name, BACKENDS)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if name == "joblib":
        if address is not None:
            raise ConfigError("--address needs --backend ray")
        return JoblibBackend(workers or (os.cpu_count() or 1), episode_fn)
    try:
        import ray  # noqa: F401
    except ImportError:
        from qpfinger.experiments.tsid_peer import MissingDependencyError

        raise MissingDependencyError("ray", "--backend ray", "ray") from None
    local = workers or (os.cpu_count() or 1) if address is None else workers
    return RayBackend(local, address, episode_fn)
