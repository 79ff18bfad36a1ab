"""MPI session and the MUMPS distributed sparse factorization (``--solver mumps``).

How rank 0 drives the other ranks and why a collective step cannot hang: `session`.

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
