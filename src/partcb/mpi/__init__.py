"""MPI session and the MUMPS distributed sparse factorization (``--solver mumps``).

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
Every collective step is `_step`: each rank prepares its part locally (catching any Python
error), all ranks agree by an ``allreduce`` whether to enter MUMPS, MUMPS errors are global
(``INFOG(1)`` is the same on every rank) and every rank's error text is gathered to rank 0,
which raises one `MumpsError` (a `PartcbError`: one line, exit status 2 in the CLI).
Commands travel rank 0 -> workers by point-to-point messages, and an idle worker polls with
``Iprobe`` plus a short sleep: Open MPI busy-waits inside blocking calls, and a worker parked
in ``bcast`` would burn a core while rank 0 does Python work. Factors freed by Python's
garbage collector are only queued (`release`) and destroyed at the next command, because a
collective started from a finalizer, in the middle of another collective, would deadlock.

The rooms: `launcher` (which launcher started us, ``COMM_WORLD``), `session` (the
command channel, the collective step, factor bookkeeping, shutdown), `workers` (the
worker loop, `run_distributed`), `mumps` (the factor), `memory` (the fit check) and
`ordering` (METIS).
"""

from .launcher import launcher_rank, launcher_size, world
from .memory import mem_available_mb
from .mumps import ORDERING, MumpsFactor
from .session import MumpsError, rank_usage, release, shutdown
from .workers import POLL_S, run_distributed, worker_loop

__all__ = [
    "MumpsError",
    "MumpsFactor",
    "launcher_size",
    "launcher_rank",
    "world",
    "worker_loop",
    "shutdown",
    "run_distributed",
    "release",
    "rank_usage",
    "POLL_S",
    "ORDERING",
    "mem_available_mb",
]
