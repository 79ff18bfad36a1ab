"""The MPI session: rank 0 drives, the other ranks serve its collective MUMPS steps.

Execution model: driver and workers
-----------------------------------
``mpirun -n P partcb reduce ... --solver mumps`` starts the whole CLI on every rank.
Rank 0 does all the Python work (reading the model, partitioning, subdomain eigen-solves,
the block solves for T, writing the ROM). Ranks > 0 enter `worker_loop` at start-up and only
take part in MUMPS's collective calls: the analysis, the factorization (each rank holds and
computes its share of the factor) and the solves. Without ``mpirun`` the same code runs in
one process, with no workers.

``mpi4py`` is imported only on this path: `launcher_size` reads the launcher's environment
variables, so a plain single-process run of partcb never initialises MPI.

Why it cannot hang
------------------
Every collective step is `step`: each rank prepares its part locally (catching any Python
error), all ranks agree by an ``allreduce`` whether to enter MUMPS, MUMPS errors are global
(``INFOG(1)`` is the same on every rank) and every rank's error text is gathered to rank 0,
which raises one `MumpsError` (a `PartcbError`: one line, exit status 2 in the CLI).
Commands travel rank 0 -> workers by point-to-point messages, and an idle worker polls with
``Iprobe`` plus a short sleep: Open MPI busy-waits inside blocking calls, and a worker parked
in ``bcast`` would burn a core while rank 0 does Python work. Factors freed by Python's
garbage collector are only queued (`release`) and destroyed at the next command, because a
collective started from a finalizer, in the middle of another collective, would deadlock.

The MUMPS factor itself is `partcb.mpi.mumps`; the worker loop, `partcb.mpi.workers`.
"""

from __future__ import annotations

import resource
from collections.abc import Callable
from typing import Any

from ..errors import PartcbError
from .launcher import launcher_size, world
from .memory import peak_rss_mb

__all__ = [
    "MumpsError",
    "step",
    "send",
    "free",
    "usage",
    "rank_usage",
    "release",
    "shutdown",
    "live",
    "pending",
    "next_fid",
    "closed",
    "atexit_registered",
    "FACTOR",
    "SOLVE",
    "FREE",
    "USAGE",
    "EXIT",
    "CMD_TAG",
]

FACTOR, SOLVE, FREE, USAGE, EXIT = "factor", "solve", "free", "usage", "exit"
CMD_TAG = 7301

# Rank 0: fid -> MumpsFactor's context; workers: fid -> context. Plus the queue of fids whose
# Factor was garbage-collected and whose collective destroy is still to be done.
live: dict[int, Any] = {}
pending: list[int] = []
next_fid = [0]
closed = [False]
atexit_registered = [False]  # shutdown is registered to run at exit


class MumpsError(PartcbError, RuntimeError):
    """A MUMPS or MPI failure on any rank, reported once on rank 0."""


def step(comm, prepare: Callable, call: Callable, report: Callable) -> tuple[list | None, str]:
    """One collective MUMPS step that cannot hang; see the module notes.

    Returns ``(per-rank reports, error text)`` on rank 0 and ``(None, error flag)`` on the
    workers; the error is ``""`` only if the step succeeded on every rank, so all ranks
    take the same next step (a Python error on one rank alone must stop all of them).
    """
    from mpi4py import MPI

    err = ""
    try:
        prepare()
        ok = 1
    except Exception as exc:  # noqa: BLE001  (any failure must reach rank 0, not hang)
        # a partcb error's template keeps its option fields for the error rank 0 raises
        err = f"rank {comm.rank}: {type(exc).__name__}: {getattr(exc, 'template', exc)}"
        ok = 0
    if comm.allreduce(ok, op=MPI.MIN):
        try:
            call()
        except Exception as exc:  # noqa: BLE001  (pymumps raises RuntimeError if INFOG(1) < 0)
            err = f"rank {comm.rank}: {exc}"
    try:
        rep = report()
    except Exception as exc:  # noqa: BLE001
        rep = {"report_error": str(exc)}
    rep["err"] = err
    reps = comm.gather(rep, root=0)
    failed = comm.allreduce(1 if err else 0, op=MPI.MAX)
    if comm.rank != 0:
        return None, "failed" if failed else ""
    return reps, "; ".join(r["err"] for r in reps if r["err"])


def send(comm, msg) -> None:
    """Rank 0 -> every worker; first destroys the factors the garbage collector released."""
    while pending:
        free(comm, pending.pop())
    for r in range(1, comm.size):
        comm.send(msg, dest=r, tag=CMD_TAG)


def free(comm, fid: int) -> None:
    """Rank 0: destroy factor ``fid`` on every rank (a collective step)."""
    ctx = live.pop(fid, None)
    if ctx is None:
        return
    for r in range(1, comm.size):
        comm.send((FREE, fid), dest=r, tag=CMD_TAG)
    step(comm, lambda: None, ctx.destroy, dict)


def usage() -> dict:
    """Peak memory of this rank (MB), CPU seconds and number of live factors."""
    cpu = sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
    return {"peak_rss_mb": peak_rss_mb(), "cpu_s": cpu, "live_factors": len(live)}


def rank_usage() -> list[dict]:
    """Rank 0: every rank's peak memory so far (``peak_rss_mb``), CPU seconds, live factors.

    Returns
    -------
    list of dict
        One per rank, rank 0 first.
    """
    comm = world()
    if comm.rank != 0:
        raise MumpsError("rank_usage is called on rank 0")
    if comm.size == 1 or closed[0]:
        return [usage()]
    send(comm, (USAGE, None))
    return comm.gather(usage(), root=0)


def release(fid: int) -> None:
    """Queue factor ``fid`` for destruction at the next safe point (finalizer-safe)."""
    if fid in live:
        pending.append(fid)


def shutdown() -> None:
    """Rank 0: destroy every live factor and release the workers (idempotent)."""
    if not live and not pending and launcher_size() == 1:
        return
    comm = world()
    if comm.rank != 0 or closed[0]:
        return
    pending.clear()
    for fid in list(live):
        free(comm, fid)
    closed[0] = True
    if comm.size > 1:
        for r in range(1, comm.size):
            comm.send((EXIT, None), dest=r, tag=CMD_TAG)
