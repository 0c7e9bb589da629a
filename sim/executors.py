"""Where evaluations run: local threads, a running Dask cluster, or a local Dask cluster.

The GA only ever sees a concurrent.futures-style executor (submit → future).
"""

from __future__ import annotations

import contextlib

from harvester_common.errors import UserError

from .engine import LocalExecutor


class DaskExecutor:
    """Dask's client.get_executor(), with the number of worker threads for chunking."""

    def __init__(self, client):
        self.client = client
        self._executor = client.get_executor(pure=False)
        self.workers = max(1, sum(client.nthreads().values()))

    def submit(self, fn, *args, **kwargs):
        return self._executor.submit(fn, *args, **kwargs)


@contextlib.contextmanager
def open_executor(workers: int | None = None, dask_scheduler: str | None = None,
                  dask_local: int | None = None):
    if dask_scheduler and dask_local:
        raise UserError("use either --dask-scheduler or --dask-local, not both")
    if dask_scheduler or dask_local:
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency of the package
            raise UserError("Dask distributed is not installed") from None
        if dask_local:
            if dask_local < 1:
                raise UserError("--dask-local needs at least 1 worker")
            cluster = LocalCluster(n_workers=dask_local, threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1")
            client = Client(cluster)
            try:
                yield DaskExecutor(client)
            finally:
                client.close()
                cluster.close()
        else:
            try:
                client = Client(dask_scheduler, timeout=10)
            except (OSError, TimeoutError, ValueError) as exc:
                raise UserError(f"cannot reach the Dask scheduler at {dask_scheduler}: {exc}") from None
            try:
                yield DaskExecutor(client)
            finally:
                client.close()
        return
    if workers is not None and workers < 1:
        raise UserError("--workers must be at least 1")
    with LocalExecutor(workers) as ex:
        yield ex
