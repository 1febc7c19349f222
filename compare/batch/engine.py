"""Run batch items on Dask distributed: a local cluster by default, or an existing one.

By default a `distributed.LocalCluster` of ``jobs`` single-threaded worker processes on
127.0.0.1 (no dashboard); with ``scheduler="tls://host:8786"`` the same tasks go to a
cluster started with ``dask scheduler`` / ``dask worker`` under mutual TLS
(`compare.batch.security`, docs/cluster-tls.md). A Dask scheduler runs whatever a client
sends it, so a plain ``tcp://`` address off loopback is refused unless ``insecure``.
Each task runs with BLAS and OpenMP pools pinned to one thread (the nanny's
``pre-spawn-environ`` sets ``OMP_NUM_THREADS=1`` and friends before the worker starts,
and `threadpoolctl` pins the loaded libraries again around the task), so ``jobs``
processes use ``jobs`` cores.

A worker lost in the middle of a task (killed, crashed, out of memory) makes the scheduler
run the task again elsewhere, once (``distributed.scheduler.allowed-failures = 1`` on the
local cluster; an external scheduler uses its own setting, 3 by default); a second loss
marks that item, never the batch.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from .errors import BatchError
from .security import TlsFiles, check_address, client_security, probe_scheduler

DEFAULT_JOBS = os.cpu_count() or 1
"""Worker processes of the default local cluster: one per core."""

CONNECT_TIMEOUT = 10.0
"""Seconds to reach an external scheduler and see a worker there before giving up: a
wrong service, a wrong protocol or a TLS mismatch ends in one line within this."""

ALLOWED_FAILURES = 1
"""Times a task is re-run after the worker running it died (the local cluster's)."""

LOOPBACK_ANY_PORT = "127.0.0.1:0"
"""Where the local cluster's HTTP endpoints listen: nothing of it is reachable from outside."""

_QUIET_LOGGERS = ("distributed", "tornado", "asyncio")
"""Loggers silenced while a batch runs (failures are reported in the rows)."""


@dataclass(frozen=True)
class EngineConfig:
    """Where and how batch tasks run."""

    jobs: int = DEFAULT_JOBS
    """Worker processes of the local cluster (one thread each); ignored with `scheduler`."""
    scheduler: str | None = None
    """Address of an existing Dask scheduler (``tls://host:8786``, or ``tcp://`` on loopback
    or with `insecure`); None starts a local cluster on 127.0.0.1."""
    tls: TlsFiles | None = None
    """Mutual-TLS files for a ``tls://`` scheduler; None uses Dask's own security
    configuration (``distributed.comm.tls.*``)."""
    insecure: bool = False
    """Allow a plain ``tcp://`` scheduler that is not on loopback (anyone who reaches that
    port runs code as the grader on every worker)."""
    connect_timeout: float = CONNECT_TIMEOUT
    """Seconds to connect to `scheduler` and find a worker there."""
    allowed_failures: int = ALLOWED_FAILURES
    """Re-runs of a task whose worker died (local cluster only)."""

    def __post_init__(self) -> None:
        if self.jobs < 1:
            raise BatchError(f"--jobs must be at least 1, got {self.jobs}")
        if not self.connect_timeout > 0:
            raise BatchError(f"--connect-timeout must be > 0, got {self.connect_timeout}")
        if self.scheduler is None:
            if self.tls is not None or self.insecure:
                raise BatchError("--tls-* and --insecure apply to --scheduler only")
            return
        check_address(self.scheduler, tls=self.tls, insecure=self.insecure)

    def describe(self) -> str:
        """``a local cluster`` or ``the Dask scheduler tls://...``."""
        if self.scheduler is not None:
            return f"the Dask scheduler {self.scheduler}"
        return "a local cluster"


@dataclass(frozen=True)
class TaskOutcome:
    """What one task produced."""

    name: str
    """The item's name (the submission id, the dataset name)."""
    value: Any = None
    """The task function's return value; None when it failed."""
    error: str | None = None
    """One line when the task raised or its worker died twice; None on success."""


@dataclass(frozen=True)
class EngineStats:
    """Figures of one `run_tasks` call."""

    workers: int
    """Workers the tasks ran on."""
    startup_seconds: float
    """Time to start the local cluster (or connect) and ship the shared arguments."""
    run_seconds: float
    """Time from the first submission to the last result."""
    tasks: int
    """Tasks run."""


def run_tasks(
    function: Callable[..., Any],
    items: Mapping[str, Sequence[Any]],
    config: EngineConfig,
    *,
    shared: Sequence[Any] = (),
    on_done: Callable[[TaskOutcome], None] | None = None,
    on_start: Callable[[int], None] | None = None,
) -> EngineStats:
    """Run ``function(*shared, *items[name])`` for every item on Dask workers.

    Parameters
    ----------
    function : callable
        A module-level function (workers import it by name: they need this package
        installed). Its return value must pickle.
    items : mapping of str to sequence
        Item name -> its own arguments.
    config : EngineConfig
    shared : sequence
        Arguments common to every item (the datasets), shipped to each worker once.
    on_done : callable, optional
        Called in this process with each `TaskOutcome` as it completes (completion order).
    on_start : callable, optional
        Called with the number of workers once the cluster is up (or reached).

    Returns
    -------
    EngineStats

    Raises
    ------
    BatchError
        The scheduler cannot be reached, or has no worker, within ``connect_timeout``.
    """
    from distributed import as_completed

    start = time.perf_counter()
    with _quiet_logs(), _client(config) as client:
        workers = len(client.scheduler_info().get("workers", {}))
        if on_start is not None:
            on_start(workers)
        # The shared arguments as a task, not scattered data: a lost worker's copy is
        # recomputed from the graph instead of cancelling every task that needs it.
        common = client.submit(_identity, tuple(shared), pure=False) if shared else None
        ready = time.perf_counter()
        names: dict[Any, str] = {}
        submitted = []
        for name, args in items.items():
            future = client.submit(pinned_call, function, common, *args, pure=False)
            names[future.key] = name
            submitted.append(future)
        for future, value in as_completed(submitted, with_results=True, raise_errors=False):
            failed = future.status == "error"
            outcome = _outcome(names[future.key], value[1] if failed else value, failed)
            future.release()
            if on_done is not None:
                on_done(outcome)
        end = time.perf_counter()
    return EngineStats(workers, ready - start, end - ready, len(items))


def pinned_call(function: Callable[..., Any], shared: tuple[Any, ...] | None, *args: Any) -> Any:
    """``function(*shared, *args)`` with BLAS/OpenMP pools pinned to one thread (runs on a
    worker)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return function(*(shared or ()), *args)


def _identity(value: Any) -> Any:
    return value


def _outcome(name: str, value: Any, failed: bool) -> TaskOutcome:
    from distributed import KilledWorker

    if not failed:
        return TaskOutcome(name, value=value)
    if isinstance(value, KilledWorker):
        return TaskOutcome(
            name,
            error="worker died running it, and again on the retry (killed, crashed or "
            "out of memory)",
        )
    text = " ".join(str(value).split()) or "no message"
    return TaskOutcome(name, error=f"{type(value).__name__}: {text}")


@contextmanager
def _client(config: EngineConfig) -> Iterator[Any]:
    import dask
    from distributed import Client, LocalCluster

    if config.scheduler is not None:
        with _connected(config) as client:
            yield client
        return
    settings = {
        "distributed.scheduler.allowed-failures": config.allowed_failures,
        # One task per worker thread, the rest queued on the scheduler: a dying worker
        # takes down only the task it was running, not one queued behind it.
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with (
        dask.config.set(settings),
        LocalCluster(
            n_workers=config.jobs,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            # The HTTP endpoints (health, metrics) still listen: on loopback, any port.
            scheduler_kwargs={"dashboard_address": LOOPBACK_ANY_PORT},
            worker_dashboard_address=LOOPBACK_ANY_PORT,
            silence_logs=logging.CRITICAL,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


@contextmanager
def _connected(config: EngineConfig) -> Iterator[Any]:
    """A client of the external scheduler, or one `BatchError` line: unreachable, not a Dask
    scheduler (wrong service or protocol, a TLS mismatch), or no worker."""
    from distributed import Client

    address = config.scheduler
    assert address is not None
    security = client_security(address, config.tls)
    probe_scheduler(address, security, config.connect_timeout)
    try:
        client = Client(address, timeout=config.connect_timeout, security=security)
    except Exception as exc:  # a foreign peer makes Dask fail in any way: one line here
        raise BatchError(
            f"cannot reach a Dask scheduler at {address} within {config.connect_timeout:g} s "
            f"({_reason(exc)}): is it running, is this its address and protocol, and does "
            "it trust this client's certificate (--tls-ca-file, --tls-cert, --tls-key)?"
        ) from None
    with client:
        try:
            client.wait_for_workers(1, timeout=config.connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise BatchError(
                f"the Dask scheduler at {address} has no worker "
                f"({type(exc).__name__} after {config.connect_timeout:g} s); start one "
                f"with: dask worker {address} --nthreads 1"
            ) from None
        yield client


def _reason(exc: BaseException) -> str:
    """``Type: first line`` of a connection failure (Dask nests the cause in the text)."""
    text = " ".join(str(exc).split())[:160]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@contextmanager
def _quiet_logs() -> Iterator[None]:
    loggers = [logging.getLogger(name) for name in _QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)
