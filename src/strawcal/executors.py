"""Executors behind one small interface: ``map(fn, items) -> iterator of (index, result)``.

``local`` runs up to ``jobs`` tasks at once in threads (each task waits on its own LIGGGHTS
subprocess, so threads suffice and nothing is pickled). ``dask`` submits to a Dask
distributed scheduler (a LocalCluster on this machine when no address is given); workers
need LIGGGHTS on PATH and the campaign folder on a shared filesystem, because every task
writes its run directory itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import Any

from .errors import ConfigError


class LocalExecutor:
    """Threads on this machine, ``jobs`` at a time (default: the number of cores)."""

    name = "local"

    def __init__(self, jobs: int | None = None):
        import os
        self.jobs = max(1, jobs or os.cpu_count() or 1)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        with ThreadPoolExecutor(max_workers=self.jobs) as pool:
            futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
            try:
                for fut in as_completed(futures):
                    yield futures[fut], fut.result()
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise

    def close(self) -> None:
        pass


def connect_scheduler(address: str):
    """A Dask client of the scheduler at ``address``, or an error naming it (checked before a
    campaign starts, so that a mistyped address leaves nothing behind)."""
    from distributed import Client
    try:
        return Client(address, timeout="20s")
    except (ValueError, OSError, TimeoutError) as exc:
        raise ConfigError(f"--scheduler {address}: no Dask scheduler to connect to ({exc}); give a "
                          "running scheduler's address, e.g. tcp://host:8786, or leave --scheduler "
                          "out for a local cluster") from None


class DaskExecutor:
    """Dask distributed: ``scheduler`` address, or a LocalCluster of ``jobs`` workers."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, jobs: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - dependency is declared
            raise ConfigError("--executor dask needs the 'distributed' package") from None
        import os
        self._cluster = None
        if scheduler:
            self.client = connect_scheduler(scheduler)
        else:
            self._cluster = LocalCluster(n_workers=max(1, jobs or os.cpu_count() or 1),
                                         threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self.client = Client(self._cluster)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed as dask_completed
        futures = [self.client.submit(fn, item, pure=False) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in dask_completed(futures):
            yield index[fut.key], fut.result()

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def slurm_cluster(settings, host: str | None = None):
    """A dask-jobqueue SLURMCluster from validated ``[slurm]`` settings (no job submitted)."""
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise ConfigError("--executor slurm needs dask-jobqueue (pip install dask-jobqueue)") from None
    kwargs = {"cores": settings.cores_per_job, "processes": settings.cores_per_job,
              "memory": f"{settings.memory_gb:g}GB", "walltime": settings.walltime,
              "job_name": "strawcal-worker"}
    if settings.queue:
        kwargs["queue"] = settings.queue
    if settings.account:
        kwargs["account"] = settings.account
    if settings.interface:
        kwargs["interface"] = settings.interface
    if host:
        kwargs["scheduler_options"] = {"host": host}
    return SLURMCluster(**kwargs)


def slurm_job_script(settings) -> str:
    """The job script strawcal would submit (rendered against a scheduler on loopback)."""
    cluster = slurm_cluster(settings, host="127.0.0.1")
    try:
        return cluster.job_script()
    finally:
        cluster.close()


class SlurmExecutor(DaskExecutor):
    """Dask workers as Slurm jobs (``[slurm]`` config section); the campaign folder must be on
    a filesystem the compute nodes share."""

    name = "slurm"

    def __init__(self, settings):
        from distributed import Client
        self._cluster = slurm_cluster(settings)
        self._cluster.scale(jobs=settings.jobs)
        self.client = Client(self._cluster)


def make_executor(kind: str = "local", jobs: int | None = None, scheduler: str | None = None,
                  slurm=None):
    if kind == "local":
        return LocalExecutor(jobs)
    if kind == "dask":
        return DaskExecutor(scheduler, jobs)
    if kind == "slurm":
        if slurm is None:
            raise ConfigError("--executor slurm needs the [slurm] settings of the config")
        return SlurmExecutor(slurm)
    raise ConfigError(f"--executor {kind!r} unknown; use 'local', 'dask' or 'slurm'")
