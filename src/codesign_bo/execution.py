"""Evaluation executors: the one seam for parallel evaluation of plant designs.

Everything that evaluates designs in parallel takes a :class:`concurrent.futures.Executor`;
:func:`make_executor` builds the three this project supports:

``"serial"``
    :class:`SerialExecutor`, in this process: each call runs at ``submit`` time and a
    completed future is returned.  Deterministic, debuggable, no pickling.
``"process"`` (the default)
    a :class:`~concurrent.futures.ProcessPoolExecutor` with one worker per available core and
    the ``"spawn"`` start method.  ``fork`` after threads exist (torch's and BLAS's thread
    pools, CasADi) can deadlock a child, so fork is never used.  Measured on this 2-core
    machine (``scripts/measure_start_methods.py``; a first task that imports torch and
    casadi, two workers): the first batch takes 3.0 to 3.7 s with spawn and 3.1 s with
    forkserver (imports paid once per worker), later tasks about 0.2 ms each with either, so
    forkserver is not worth it unless modules are preloaded into the server, which is global
    state we do not want to impose.  Each worker limits BLAS/OpenMP to
    ``threads_per_worker`` threads (default 1) so that ``workers`` processes do not
    oversubscribe the cores.
``"dask"``
    ``distributed.Client(address).get_executor(pure=False)`` when an ``address`` is given,
    else the same on a new ``LocalCluster(n_workers=workers, threads_per_worker=1,
    processes=True)``.  ``pure=False`` matters: a stochastic evaluation submitted twice with
    the same arguments must run twice, not be deduplicated.

Every executor is a context manager; leaving the ``with`` block shuts down what
:func:`make_executor` created (pool, client, local cluster), never a cluster it was only
given the address of.

>>> with make_executor("serial") as ex:
...     list(ex.map(pow, [2, 3], [3, 2]))
[8, 9]
>>> make_executor("threads")
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: executor: unknown kind 'threads'; choose 'process', 'serial' or 'dask'
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any, Literal

from .errors import InvalidInputError

__all__ = [
    "DaskExecutor",
    "ExecutorKind",
    "SerialExecutor",
    "available_cores",
    "make_executor",
    "warm_up",
]

ExecutorKind = Literal["process", "serial", "dask"]

_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


def warm_up(*targets: str) -> int:
    """Worker task: import modules and call functions named ``"module"`` or ``"module:function"``.

    Submitted once per worker right after a pool starts, it lets the workers import torch and
    build a plant's compiled model while the main process is still importing its own modules.
    Returns the worker's process id.

    >>> warm_up("json", "gc:collect") == os.getpid()
    True
    """
    import importlib

    for target in targets:
        module, _, func = target.partition(":")
        mod = importlib.import_module(module)
        if func:
            getattr(mod, func)()
    return os.getpid()


def available_cores() -> int:
    """Cores this process may run on (CPU affinity where the OS reports it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class SerialExecutor(Executor):
    """Runs each call in this process, at ``submit`` time; returns a completed future.

    An exception raised by the call is stored in its future (``future.exception()``) and
    re-raised by ``future.result()``, as with the other executors.  ``KeyboardInterrupt`` and
    ``SystemExit`` propagate at once.

    >>> ex = SerialExecutor()
    >>> fut = ex.submit(divmod, 7, 2)
    >>> fut.done(), fut.result()
    (True, (3, 1))
    >>> type(ex.submit(divmod, 1, 0).exception()).__name__
    'ZeroDivisionError'
    """

    def __init__(self) -> None:
        self._shutdown = False

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        if self._shutdown:
            raise RuntimeError("cannot schedule new futures after shutdown")
        future: Future = Future()
        future.set_running_or_notify_cancel()
        try:
            result = fn(*args, **kwargs)
        except Exception as exc:
            future.set_exception(exc)
        else:
            future.set_result(result)
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._shutdown = True


class DaskExecutor(Executor):
    """A dask ``ClientExecutor`` that also closes the client (and cluster) it owns on shutdown."""

    def __init__(self, client: Any, cluster: Any = None) -> None:
        self.client = client
        self.cluster = cluster
        self._inner = client.get_executor(pure=False)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        return self._inner.submit(fn, *args, **kwargs)

    def map(
        self,
        fn: Callable[..., Any],
        *iterables: Any,
        timeout: float | None = None,
        chunksize: int = 1,
    ) -> Iterator[Any]:
        return self._inner.map(fn, *iterables, timeout=timeout)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._inner is None:
            return
        inner, self._inner = self._inner, None
        try:
            inner.shutdown(wait=wait)
        finally:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def _init_worker(n: int | None, fast_exit: bool) -> None:
    """Worker initializer: cap BLAS/OpenMP threads (before torch or numpy is imported there);
    with ``fast_exit``, end the worker by :func:`_quick_exit`."""
    if n is not None:
        for var in _THREAD_VARS:
            os.environ.setdefault(var, str(n))
    if fast_exit:
        import atexit

        atexit.register(_quick_exit)


def _quick_exit() -> None:
    """A pool worker's last exit handler: shut logging down, then leave without teardown.

    When the pool shuts down, a worker's results are already sent (the result queue writes
    synchronously), its standard streams flushed by multiprocessing, and the exit handlers
    registered after this one have run; what is left is the interpreter tearing down torch,
    CasADi and every module, about 0.5 s that the main process would wait for
    (``benchmarks/reproduce.py``).  Logging is shut down first.  What is skipped is the
    flushing of files a task left open and unflushed, so it is only for workers that run code
    known not to do that (``make_executor(fast_exit=True)``, as ``codesign-bo reproduce`` does).
    """
    import sys

    if "logging" in sys.modules:  # flushes and closes buffered handlers
        sys.modules["logging"].shutdown()
    os._exit(0)


def _check_count(field: str, value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidInputError(field, f"must be an integer >= 1 or None, got {value!r}")
    return value


def make_executor(
    kind: ExecutorKind = "process",
    workers: int | None = None,
    address: str | None = None,
    *,
    threads_per_worker: int | None = 1,
    start_method: Literal["spawn", "forkserver"] = "spawn",
    fast_exit: bool = False,
) -> Executor:
    """Build the executor of ``kind`` (see the module docstring); use it as a context manager.

    ``workers`` defaults to one per available core (process pool and local Dask cluster; for
    ``"serial"`` it must be None or 1).  ``address`` is only for ``"dask"``.
    ``threads_per_worker`` caps BLAS/OpenMP threads in process-pool workers (None: no cap).
    ``fast_exit`` lets process-pool workers skip the interpreter's teardown when the pool shuts
    down (see :func:`_quick_exit`: only for tasks that leave no file open and unflushed).
    """
    if kind not in ("process", "serial", "dask"):
        raise InvalidInputError(
            "executor", f"unknown kind {kind!r}; choose 'process', 'serial' or 'dask'"
        )
    workers = _check_count("workers", workers)
    threads_per_worker = _check_count("threads_per_worker", threads_per_worker)
    if address is not None and kind != "dask":
        raise InvalidInputError(
            "address", f"only the 'dask' executor takes an address, not {kind!r}"
        )

    if kind == "serial":
        if workers not in (None, 1):
            raise InvalidInputError("workers", f"the serial executor has one worker, got {workers}")
        return SerialExecutor()

    if kind == "process":
        if start_method not in ("spawn", "forkserver"):
            raise InvalidInputError(
                "start_method",
                f"must be 'spawn' or 'forkserver' (never fork), got {start_method!r}",
            )
        return ProcessPoolExecutor(
            max_workers=workers or available_cores(),
            mp_context=multiprocessing.get_context(start_method),
            initializer=_init_worker,
            initargs=(threads_per_worker, bool(fast_exit)),
        )

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InvalidInputError(
            "executor",
            "the 'dask' executor needs dask.distributed: pip install 'codesign-bo[dask]'",
        ) from None
    if address is not None:
        if not isinstance(address, str) or not address:
            raise InvalidInputError("address", f"must be a scheduler address, got {address!r}")
        return DaskExecutor(Client(address))
    cluster = LocalCluster(
        n_workers=workers or available_cores(),
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port, never a clash with another cluster
    )
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return DaskExecutor(client, cluster)
