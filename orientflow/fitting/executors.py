"""Where independent jobs run: in this process, in local processes, or on a Dask cluster.

The global checks of a fit (profile points, bootstrap refits; :mod:`orientflow.fitting.uncertainty`)
are many independent jobs.  Each is a pure function of its inputs (a replicate's noise comes
from its own seed, never from a shared generator), and every executor returns the results in
the order of the inputs, so the numbers are the same bit for bit whatever runs them and on
how many workers.

* :class:`SerialExecutor` runs them one after the other in this process;
* :class:`ProcessExecutor` (the default) in ``num_workers`` local processes;
* :class:`DaskExecutor` on a Dask ``distributed`` cluster: a scheduler's address (a cluster
  started with ``dask scheduler`` / ``dask worker``, ``dask-jobqueue`` on SLURM, ...) or, with
  no address, a ``LocalCluster`` of ``num_workers`` single-threaded processes.  Needs the
  optional extra: ``pip install orientflow[dask]``.

The workers this module starts die with the process that started them, also when it is
killed with SIGKILL or SIGTERM: the processes watch their parent
(:func:`orientflow.lifetime.watch_parent`), and a local Dask cluster's worker processes
watch theirs already (Dask's own; ``tests/test_orphans.py`` checks both).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from orientflow.errors import OrientflowError
from orientflow.lifetime import init_worker, start_pool, worker_loss

EXECUTORS = ("serial", "processes", "dask")


class Executor:
    """Runs ``function(item)`` for every item; results in input order.  A context manager
    owning its workers (they are started on entry and stopped on exit)."""

    name = ""
    num_workers = 1

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        raise NotImplementedError

    def describe(self) -> str:
        """One line for logs and artifacts, e.g. ``"processes (2 workers)"``."""
        return f"{self.name} ({self.num_workers} worker{'s' if self.num_workers > 1 else ''})"


class SerialExecutor(Executor):
    """Everything in this process, one job after the other."""

    name = "serial"

    def map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        return [function(item) for item in items]


class ProcessExecutor(Executor):
    """``num_workers`` local processes (``concurrent.futures``); one job per task, so a slow
    job does not hold others back."""

    name = "processes"

    def __init__(self, num_workers: int = 2) -> None:
        if int(num_workers) < 1:
            raise ValueError(f"executor num_workers must be a positive integer, got "
                             f"{num_workers!r}")
        self.num_workers = int(num_workers)
        self.pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> ProcessExecutor:
        self.pool = start_pool(ProcessPoolExecutor(self.num_workers, initializer=init_worker,
                                                   initargs=(os.getpid(),)))
        return self

    def __exit__(self, *exc: object) -> None:
        if self.pool is None:
            return
        if exc and exc[0] is not None:
            # Ctrl-C or a failed job: end the running jobs now rather than wait for them
            # (ProcessPoolExecutor cannot cancel a running job; _processes holds its workers).
            for process in list((getattr(self.pool, "_processes", None) or {}).values()):
                process.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = None

    def map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        if self.pool is None:
            with self:
                return self._map(function, items)
        return self._map(function, items)

    def _map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        if self.pool is None:
            raise RuntimeError("the process pool was not started")
        with worker_loss(f"running {getattr(function, '__name__', 'a job')}"):
            return list(self.pool.map(function, items))


class ExecutorUnavailable(OrientflowError, RuntimeError):
    """The executor cannot start (a Dask scheduler address that does not answer)."""


class DaskExecutor(Executor):
    """A Dask ``distributed`` cluster.

    Args:
        address: the scheduler's address (``tcp://host:8786``); None starts a
            ``LocalCluster`` of ``num_workers`` processes with one thread each (and stops it
            on exit).
        num_workers: workers of the local cluster (ignored with an address).
    """

    name = "dask"

    def __init__(self, address: str | None = None, num_workers: int = 2) -> None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ImportError("the dask executor needs Dask distributed: pip install "
                              "'orientflow[dask]' (or pip install distributed)") from None
        if int(num_workers) < 1:
            raise ValueError(f"executor num_workers must be a positive integer, got "
                             f"{num_workers!r}")
        self.address, self.num_workers = address, int(num_workers)
        self.client: Any = None
        self.cluster: Any = None

    def __enter__(self) -> DaskExecutor:
        from distributed import Client, LocalCluster

        if self.address is None:
            self.cluster = LocalCluster(n_workers=self.num_workers, threads_per_worker=1,
                                        processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.address)
            except OSError as error:  # no scheduler there: the user's address, not a bug
                raise ExecutorUnavailable(f"no Dask scheduler answers at checks.address="
                                          f"{self.address!r} ({error})") from None
            self.num_workers = len(self.client.scheduler_info().get("workers", {})) or 1
        return self

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        if self.client is None:
            with self:
                return self.map(function, items)
        futures = self.client.map(function, list(items), pure=False)
        return self.client.gather(futures)

    def describe(self) -> str:
        where = self.address or "local cluster"
        return f"dask ({where}, {self.num_workers} workers)"


def make_executor(kind: str = "processes", num_workers: int = 1,
                  address: str | None = None) -> Executor:
    """The executor named ``kind`` (one of ``EXECUTORS``).

    ``"processes"`` with one worker runs in this process (no pool to start).
    """
    if kind not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")
    if kind == "serial" or (kind == "processes" and int(num_workers) == 1):
        return SerialExecutor()
    if kind == "processes":
        return ProcessExecutor(num_workers)
    return DaskExecutor(address, num_workers)
