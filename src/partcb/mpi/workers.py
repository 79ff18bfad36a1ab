"""The worker ranks' loop and `run_distributed`, which starts it on every rank but 0."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from .launcher import world
from .mumps import worker_factor, worker_free, worker_solve
from .session import CMD_TAG, EXIT, FACTOR, FREE, SOLVE, USAGE, live, shutdown, usage

__all__ = ["POLL_S", "worker_loop", "run_distributed"]

#: Seconds between polls of an idle worker (``PARTCB_MUMPS_POLL_S``): 5 ms costs nothing
#: measurable in CPU (a 2-rank job idle for 2 s used 0.5 s of CPU in all) and in latency.
POLL_S = float(os.environ.get("PARTCB_MUMPS_POLL_S", "0.005"))


def worker_loop(comm=None) -> None:
    """Ranks > 0: serve rank 0's MUMPS commands until it sends EXIT.

    Parameters
    ----------
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    """
    comm = comm or world()
    while True:
        while not comm.Iprobe(source=0, tag=CMD_TAG):
            time.sleep(POLL_S)
        cmd, arg = comm.recv(source=0, tag=CMD_TAG)
        if cmd == EXIT:
            for fid in list(live):
                live.pop(fid).destroy()  # rank 0 destroyed its side in shutdown too
            return
        if cmd == FACTOR:
            worker_factor(comm, arg)
        elif cmd == SOLVE:
            worker_solve(comm, arg)
        elif cmd == FREE:
            worker_free(comm, arg)
        elif cmd == USAGE:
            comm.gather(usage(), root=0)


def run_distributed(main: Callable[..., Any], *args, **kwargs) -> Any:
    """Run ``main`` on rank 0 and `worker_loop` on the other ranks.

    An exception in ``main`` first frees the factors and releases the workers (so the job
    ends instead of hanging), then propagates on rank 0 only.

    Returns
    -------
    ``main``'s result on rank 0, None on the workers.
    """
    comm = world()
    if comm.rank != 0:
        worker_loop(comm)
        return None
    try:
        return main(*args, **kwargs)
    finally:
        shutdown()
