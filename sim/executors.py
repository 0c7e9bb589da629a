"""Where evaluations run: local threads, a running Dask cluster, or a local Dask cluster.

The GA only ever sees a concurrent.futures-style executor (submit → future).
"""

from __future__ import annotations

import contextlib
import math
import os

from harvester_common.errors import UserError

from .engine import LocalExecutor


# How long to keep trying a --dask-scheduler address before giving up: Dask retries a refused
# connection until then. The environment may shorten it (a test of an unreachable address) or
# lengthen it (a scheduler on a slow network).
DASK_TIMEOUT_ENV = "HARVESTER_DASK_TIMEOUT"
DASK_TIMEOUT_S = 10.0
DASK_TIMEOUT_RANGE_S = (0.1, 600.0)


def dask_timeout() -> float:
    """The connect timeout in seconds: $HARVESTER_DASK_TIMEOUT, or 10."""
    text = os.environ.get(DASK_TIMEOUT_ENV, "").strip()
    if not text:
        return DASK_TIMEOUT_S
    lo, hi = DASK_TIMEOUT_RANGE_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and lo <= value <= hi):
        raise UserError(f"{DASK_TIMEOUT_ENV}={text[:40]!r} is not a number of seconds from {lo:g} to {hi:g}")
    return value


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
        timeout = dask_timeout() if dask_scheduler else None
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
                client = Client(dask_scheduler, timeout=timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise UserError(f"cannot reach the Dask scheduler at {dask_scheduler} within {timeout:g} s: "
                                f"{exc}") from None
            try:
                yield DaskExecutor(client)
            finally:
                client.close()
        return
    if workers is not None and workers < 1:
        raise UserError("--workers must be at least 1")
    with LocalExecutor(workers) as ex:
        yield ex
