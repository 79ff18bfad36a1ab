"""Executors for the independent per-subdomain work: serial, local processes, or Dask.

`partcb.methods.subdomains.fixed_interface_modes` ships one small, picklable task per subdomain
(its sparse ``k_i^o`` and ``m_i^o`` blocks, the mode count, the solver name) through an
executor's ``map`` and gets the eigenpairs back in subdomain order. `make_executor`
gives the executor a user asked for:

- ``jobs=1`` and no Dask: ``None`` (run in this process, with all BLAS threads);
- ``jobs > 1``: a `concurrent.futures.ProcessPoolExecutor` of ``jobs`` spawned worker
  processes, each limited to ``cores // jobs`` BLAS/MKL threads so that the workers do
  not oversubscribe the cores;
- ``dask="tcp://host:port"`` or a ``distributed.Client``: the client's
  `concurrent.futures` facade (``client.get_executor()``); the cluster decides where
  tasks run (Dask's nanny starts workers with one BLAS thread each by default).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager

from .errors import ExecutorError, ModelError

__all__ = ["ExecutorError", "make_executor", "limit_threads"]

#: Environment variables read by BLAS/OpenMP/MKL libraries when they load.
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def limit_threads(n_threads: int) -> None:
    """Limit this process's BLAS, LAPACK, MKL (PARDISO) and OpenMP threads to ``n_threads``.

    Used as the initializer of worker processes. Libraries loaded already are limited
    through threadpoolctl (if installed); libraries loaded later (MKL is loaded on the
    first PARDISO factorization) read the environment variables set here.

    Parameters
    ----------
    n_threads : int
        Threads per library (at least 1).
    """
    n = str(max(1, int(n_threads)))
    for var in _THREAD_VARS:
        os.environ[var] = n
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is optional
        return
    threadpool_limits(limits=int(n))


def _dask_client(dask: str | object):
    """``(client, owned)`` for a scheduler address or an existing ``distributed.Client``."""
    if not isinstance(dask, str):
        if not hasattr(dask, "get_executor"):
            raise ModelError(
                f"dask must be a scheduler address or a distributed.Client, "
                f"got {type(dask).__name__}"
            )
        return dask, False
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - distributed is an optional extra
        raise ExecutorError(
            "a Dask scheduler address needs dask.distributed (pip install 'partcb[dask]')"
        ) from None
    try:
        return Client(dask, timeout="20s"), True
    except (OSError, TimeoutError, ValueError) as exc:
        raise ExecutorError(f"cannot connect to the Dask scheduler at {dask!r}: {exc}") from None


@contextmanager
def make_executor(jobs: int = 1, dask: str | object | None = None) -> Iterator[Executor | None]:
    """The executor for per-subdomain work, as a context manager.

    Parameters
    ----------
    jobs : int
        Local worker processes; 1 runs serially in this process. Ignored when ``dask``
        is given.
    dask : str or distributed.Client, optional
        A Dask scheduler address (``"tcp://host:8786"``) to connect to (and disconnect
        from at exit), or a connected ``distributed.Client`` (left open at exit).

    Yields
    ------
    concurrent.futures.Executor or None
        ``None`` for serial runs; else an executor whose ``map`` returns results in
        input order. Pass it to ``reduce(..., executor=)``.

    Raises
    ------
    ModelError
        If ``jobs < 1`` or ``dask`` is neither an address nor a client.
    ExecutorError
        If the Dask scheduler cannot be reached.

    Examples
    --------
    >>> from partcb.parallel import make_executor
    >>> with make_executor(jobs=1) as ex:
    ...     print(ex)
    None
    """
    if dask is not None:
        client, owned = _dask_client(dask)
        try:
            # pure=False: the subdomain tasks are cheap to tell apart, hashing their sparse
            # arguments for deduplication would only cost time.
            yield client.get_executor(pure=False)
        finally:
            if owned:
                client.close()
        return
    if not isinstance(jobs, int) or jobs < 1:
        raise ModelError(f"jobs must be a positive integer, got {jobs!r}")
    if jobs == 1:
        yield None
        return
    threads = max(1, (os.cpu_count() or 1) // jobs)
    # spawn, not fork: forking a process whose MKL/OpenMP threads are running can hang
    # the child; spawned workers start clean and then get their thread limit.
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(jobs, mp_context=ctx, initializer=limit_threads, initargs=(threads,))
    # Start the workers now (a pool spawns them on demand): their ~0.5 s start-up then
    # overlaps the global factorization that precedes the subdomain stage.
    for _ in range(jobs):
        pool.submit(int)
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
