"""Where a campaign's independent pieces of work run: this process, local processes, or Dask.

A campaign (:mod:`gcs.verify.campaign`, :mod:`gcs.verify.sweep`) cuts its work into items
and hands them with one shared object (scenario, gains) to an :class:`Executor`, which
yields ``(item, result)`` as the pieces finish, in any order. The campaign files each
result under its item and sums up in a fixed order, so what comes out never depends on
where or in which order the pieces ran.

=====================  =====================================================================
executor               where
=====================  =====================================================================
:class:`InProcess`     this process, one item after another
:class:`LocalPool`     forked local processes (the default: no set-up, starts at once)
:class:`DaskCluster`   a Dask cluster: a running ``dask scheduler`` (``tcp://HOST:8786``) or
                       a local one started for the run (``local``); needs ``.[cluster]``
=====================  =====================================================================

The shared object goes to each worker once (the pool's initializer; Dask scatters it to
every worker), not with every item.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Generic, Protocol, TypeVar

from gcs.errors import UsageError

S = TypeVar("S")
I = TypeVar("I")  # noqa: E741 - the item type
R = TypeVar("R")

#: ``work(shared, item) -> result``; a module-level function (it is pickled by name).
Work = Callable[[Any, Any], Any]

CLUSTER_HELP = (
    "run the work on Dask: tcp://HOST:8786 (a running dask scheduler) or local (a local "
    "cluster of --workers processes); needs pip install 'gimbal-ftc[cluster]'"
)


class Executor(Protocol):
    """Runs ``work(shared, item)`` for every item; yields ``(item, result)`` as each ends."""

    workers: int

    def run(self, work: Work, shared: Any, items: Sequence[Any]) -> Iterator[tuple[Any, Any]]: ...

    def describe(self) -> str: ...

    def close(self) -> None: ...


class InProcess:
    """Everything in this process, in order (tests, and runs too small to share out)."""

    workers = 1

    def run(self, work: Work, shared: Any, items: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        for item in items:
            yield item, work(shared, item)

    def describe(self) -> str:
        return "this process"

    def close(self) -> None:
        """Nothing to stop."""


_SHARED: dict[str, Any] = {}


def _init_worker(shared: Any) -> None:
    _SHARED["shared"] = shared


def _pool_call(job: tuple[Work, int, Any]) -> tuple[int, Any]:
    work, index, item = job
    return index, work(_SHARED["shared"], item)


class LocalPool:
    """Forked local processes; a new pool per :meth:`run` (the shared object is inherited)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or min(2, os.cpu_count() or 1)

    def run(self, work: Work, shared: Any, items: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        if self.workers <= 1 or len(items) <= 1:
            yield from InProcess().run(work, shared, items)
            return
        ctx = multiprocessing.get_context("fork")
        jobs = [(work, i, item) for i, item in enumerate(items)]
        pool = ctx.Pool(min(self.workers, len(items)), _init_worker, (shared,))
        try:
            for index, result in pool.imap_unordered(_pool_call, jobs):
                yield items[index], result
            pool.close()
        finally:
            pool.terminate()  # at the end, or when the caller stops early (Ctrl-C)
            pool.join()

    def describe(self) -> str:
        return f"{self.workers} local processes"

    def close(self) -> None:
        """Pools end with each run."""


class DaskCluster:
    """A Dask cluster: ``address`` of a running scheduler, or ``"local"`` (a local cluster
    of ``workers`` processes, one thread each, started here and stopped by :meth:`close`)."""

    def __init__(self, address: str, workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UsageError(
                "--cluster: Dask is not installed (pip install 'gimbal-ftc[cluster]')"
            ) from None
        self.address = address
        self._cluster: Any = None
        try:
            if address == "local":
                self._cluster = LocalCluster(
                    n_workers=workers or min(2, os.cpu_count() or 1),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                )
                self._client = Client(self._cluster)
            else:
                self._client = Client(address, timeout="3s")
        except OSError as exc:
            self.close()
            raise UsageError(f"--cluster: cannot reach the scheduler at {address}: {exc}") from None
        self.workers = max(1, len(self._client.scheduler_info().get("workers", {})))

    def run(self, work: Work, shared: Any, items: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        from distributed import as_completed

        if not items:
            return
        handle = self._client.scatter(shared, broadcast=True)
        futures = [self._client.submit(work, handle, item, pure=False) for item in items]
        where = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield items[where[future.key]], future.result()
        finally:
            self._client.cancel(futures)  # a stopped run leaves nothing running

    def describe(self) -> str:
        where = "a local Dask cluster" if self._cluster is not None else f"Dask at {self.address}"
        return f"{where} ({self.workers} workers)"

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(cluster: str | None, workers: int | None) -> Executor:
    """The executor a command's ``--cluster``/``--workers`` ask for (local processes by
    default)."""
    if cluster is None:
        return LocalPool(workers)
    if cluster != "local" and not cluster.startswith(("tcp://", "tls://", "ucx://")):
        raise UsageError(f"--cluster: expected tcp://HOST:PORT or local, got {cluster!r}")
    return DaskCluster(cluster, workers)


class Collected(Generic[I, R]):
    """Results filed by item as they come, and whether the run was stopped before the end."""

    def __init__(self, items: Sequence[I]) -> None:
        self.items = list(items)
        self.results: dict[int, R] = {}
        self.stopped = False

    @property
    def done(self) -> int:
        return len(self.results)
