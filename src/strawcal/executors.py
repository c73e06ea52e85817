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
            self.client = Client(scheduler, timeout="20s")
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


def make_executor(kind: str = "local", jobs: int | None = None, scheduler: str | None = None):
    if kind == "local":
        return LocalExecutor(jobs)
    if kind == "dask":
        return DaskExecutor(scheduler, jobs)
    raise ConfigError(f"--executor {kind!r} unknown; use 'local' or 'dask'")
