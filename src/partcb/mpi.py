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
"""

from __future__ import annotations

import atexit
import importlib.util
import os
import resource
import socket
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from .errors import MissingExtraError, PartcbError, SingularMatrixError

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

# commands rank 0 sends to the workers
_FACTOR, _SOLVE, _FREE, _USAGE, _EXIT = "factor", "solve", "free", "usage", "exit"
_CMD_TAG = 7301

#: Seconds between polls of an idle worker (``PARTCB_MUMPS_POLL_S``): 5 ms costs nothing
#: measurable in CPU (a 2-rank job idle for 2 s used 0.5 s of CPU in all) and in latency.
POLL_S = float(os.environ.get("PARTCB_MUMPS_POLL_S", "0.005"))

#: The fill-reducing ordering (``PARTCB_MUMPS_ORDERING``). ``"metis"`` (default): METIS
#: nested dissection computed by pymetis on rank 0 and handed to MUMPS as its ordering
#: (``ICNTL(7)=1``, ``PERM_IN``), because Debian's MUMPS is built without METIS and Scotch.
#: On the 1e5 lattice (benchmarks/mpi_scaling.py) K_oo's factor is 695 MB with it, 1052 MB
#: with PORD, 651 MB in PARDISO; MUMPS's automatic choice (7) took AMF at 1e4, 2.5x PORD's
#: factor. A number
#: is passed as ``ICNTL(7)`` itself: 4 (PORD), or 5/3 for a MUMPS built with METIS/Scotch.
ORDERING = os.environ.get("PARTCB_MUMPS_ORDERING", "metis").strip().lower()

#: MUMPS error codes (``INFOG(1)``) turned into a sentence.
_ERRORS = {
    -5: "out of memory during analysis",
    -6: "the matrix is structurally singular (structural rank {info2})",
    -7: "out of memory during analysis (integer workspace)",
    -8: "integer workspace too small (MUMPS ICNTL(14))",
    -9: "real workspace too small (MUMPS ICNTL(14))",
    -10: "numerically singular ({info2} pivots eliminated): the model has a mechanism or "
    "too few constraints",
    -13: "out of memory (an allocation of {info2} entries failed): use more ranks or --out-of-core",
    -17: "MPI send buffer too small (MUMPS ICNTL(14))",
    -19: "the memory limit ICNTL(23) is too small",
    -20: "MPI receive buffer too small (MUMPS ICNTL(14))",
    -40: "not positive definite (a negative or zero pivot in the ScaLAPACK root)",
    -90: "out-of-core I/O error: check that MUMPS_OOC_TMPDIR exists, is writable and has room",
}
#: MUMPS's own orderings by their ``INFOG(7)`` number
_ORDERINGS = {0: "amd", 2: "amf", 3: "scotch", 4: "pord", 5: "metis", 6: "qamd"}
#: Codes that mean the matrix, not the machine, is at fault.
_SINGULAR = (-6, -10, -40)

# Rank 0: fid -> MumpsFactor's context; workers: fid -> context. Plus the queue of fids whose
# Factor was garbage-collected and whose collective destroy is still to be done.
_live: dict[int, Any] = {}
_pending: list[int] = []
_next_fid = [0]
_closed = [False]
_atexit = [False]  # rank 0 sent EXIT: no worker is listening any more


class MumpsError(PartcbError, RuntimeError):
    """A MUMPS or MPI failure on any rank, reported once on rank 0."""


# ------------------------------------------------------------------ the session
_LAUNCHER_VARS = (
    ("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"),  # Open MPI's mpirun
    ("PMIX_RANK", "PMIX_SIZE"),  # PMIx (srun --mpi=pmix)
    ("PMI_RANK", "PMI_SIZE"),  # MPICH / Intel MPI (Hydra), srun --mpi=pmi2
    # srun sets these for its job step; not SLURM_NTASKS, which an sbatch script has too
    ("SLURM_PROCID", "SLURM_STEP_NUM_TASKS"),
)


def _launcher_value(which: int) -> int | None:
    for names in _LAUNCHER_VARS:
        v = os.environ.get(names[which])
        if v is not None and v.strip().isdigit():
            return int(v)
    return None


def launcher_size() -> int:
    """Number of ranks the MPI launcher started (1 without one), read without importing MPI.

    Returns
    -------
    int
    """
    return _launcher_value(1) or 1


def launcher_rank() -> int:
    """The rank the launcher gave this process (0 without one), without importing MPI.

    Returns
    -------
    int
    """
    return _launcher_value(0) or 0


def world():
    """``MPI.COMM_WORLD`` (initialises MPI on first call).

    Raises
    ------
    MissingExtraError
        If ``mpi4py`` is not installed.
    """
    try:
        from mpi4py import MPI
    except ImportError as exc:
        raise MissingExtraError(
            "the MPI back end needs mpi4py and pymumps: apt-get install libmumps-dev "
            "openmpi-bin; pip install 'partcb[mpi]'"
        ) from exc
    return MPI.COMM_WORLD


def _mumps():
    try:
        import mumps
    except ImportError as exc:
        raise MissingExtraError(
            "solver 'mumps' needs pymumps (and Debian's libmumps-dev): apt-get install "
            "libmumps-dev openmpi-bin; pip install 'partcb[mpi]'"
        ) from exc
    return mumps


def _step(comm, prepare: Callable, call: Callable, report: Callable) -> tuple[list | None, str]:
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
        err = f"rank {comm.rank}: {type(exc).__name__}: {exc}"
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


def _mega(v: int) -> float:
    """MUMPS's convention: a negative count means millions."""
    return float(-v) * 1e6 if v < 0 else float(v)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _report(ctx) -> dict:
    """Per-rank share: factor entries and bytes, MUMPS's memory, peak RSS, flops."""
    i = ctx.get_info
    return {
        "factor_entries": _mega(i(27)),  # INFO(27): entries of the factor on this rank
        "factor_mb": 8e-6 * _mega(i(9)),  # INFO(9): reals stored for the factor
        "mumps_mb": i(22),  # INFO(22): MB effectively used by the factorization
        "solve_mb": i(26),  # INFO(26): MB used by the solve
        # the analysis's estimates of the factorization's memory here, in core and out
        "est_incore_mb": i(15),  # INFO(15)
        "est_ooc_mb": i(17),  # INFO(17)
        "ooc_disk_mb": float(ctx.get_rinfo(6)),  # RINFO(6): MB written out-of-core
        "flops": float(ctx.get_rinfo(3)),  # RINFO(3): elimination flops here
        "peak_rss_mb": _peak_rss_mb(),
        "cpu_s": sum(resource.getrusage(resource.RUSAGE_SELF)[:2]),
        "host": socket.gethostname(),
        "mem_available_mb": mem_available_mb(),
    }


def mem_available_mb() -> float | None:
    """Memory this node can still give, in MB (``MemAvailable``); None if unknown.

    ``PARTCB_MEM_AVAILABLE_MB`` overrides it (a batch job's limit that the node's figure
    does not show, or a test).
    """
    env = os.environ.get("PARTCB_MEM_AVAILABLE_MB")
    if env:
        return float(env)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def _check_memory(reps: list[dict], out_of_core: bool, mem_relax: int) -> None:
    """Refuse a factorization that MUMPS's analysis says will not fit in memory.

    Without this the OOM killer ends the job minutes later with no word of why. The
    estimates include the ``ICNTL(14)`` relaxation, which is mostly never touched: it is
    taken off, so only a factorization that needs more than the node has is refused.
    """
    key = "est_ooc_mb" if out_of_core else "est_incore_mb"
    nodes: dict[str, list] = {}
    for r in reps:
        est, avail = r.get(key), r.get("mem_available_mb")
        if est is None or avail is None or est <= 0:
            continue
        node = nodes.setdefault(r.get("host", "?"), [0.0, 0, avail])
        node[0] += est / (1.0 + mem_relax / 100.0)
        node[1] += 1
        node[2] = min(node[2], avail)
    for host, (need, count, avail) in nodes.items():
        if need > avail:
            what = "out of core" if out_of_core else "in core"
            hint = (
                "more nodes"
                if out_of_core
                else "--out-of-core (MUMPS then needs about "
                f"{max(r.get('est_ooc_mb') or 0 for r in reps):,.0f} MB per rank) or more nodes"
            )
            raise MemoryError(
                f"MUMPS's analysis says the factorization {what} needs about {need:,.0f} MB "
                f"on {host} ({count} rank(s)) and {avail:,.0f} MB are available: use {hint}"
            )


def _metis_order(U: sp.coo_matrix) -> np.ndarray:
    """One-based position of each variable in a METIS nested-dissection pivot order.

    That is MUMPS's ``PERM_IN`` (``PERM_IN(i)`` = position of variable i), METIS's
    ``iperm``; the graph is the matrix's pattern without its diagonal.
    """
    import pymetis

    n = U.shape[0]
    off = U.row != U.col
    r, c = U.row[off], U.col[off]
    G = sp.csr_matrix(
        (np.ones(2 * r.size, dtype=np.int8), (np.r_[r, c], np.r_[c, r])), shape=(n, n)
    )
    G.sum_duplicates()
    xadj, adjncy = G.indptr.astype(np.int32), G.indices.astype(np.int32)
    if hasattr(pymetis, "CSRAdjacency"):
        graph = {"adjacency": pymetis.CSRAdjacency(adj_starts=xadj, adjacent=adjncy)}
    else:  # pragma: no cover - pymetis < 2025.2
        graph = {"xadj": xadj, "adjncy": adjncy}
    _, iperm = pymetis.nested_dissection(**graph)
    return np.asarray(iperm, dtype=np.int32) + 1


def _new_context(comm, o: dict):
    ctx = _mumps().DMumpsContext(par=1, sym=o["sym"], comm=comm)  # JOB=-1, collective
    ctx.set_silent()  # ICNTL(1..4): MUMPS prints nothing; errors come back as INFOG
    ctx.set_icntl(7, 1 if o["ordering"] == "metis" else int(o["ordering"]))
    ctx.set_icntl(14, o["mem_relax"])  # % workspace over the analysis estimate
    # SYM=2 (indefinite, for Sturm counts): the ScaLAPACK root would make INFOG(12) a
    # lower bound, so factor the root sequentially and get the exact inertia
    ctx.set_icntl(13, 1 if o["sym"] == 2 else 0)
    ctx.set_icntl(20, 0)  # dense centralised right-hand sides on rank 0
    ctx.set_icntl(21, 0)  # centralised solution (overwrites the RHS block)
    if o["sym"] == 2:
        ctx.set_icntl(24, 1)  # null pivot detection -> INFOG(28)
        ctx.set_cntl(3, 1e-13)
    if o["ooc"]:
        ctx.set_icntl(22, 1)  # factor to disk
        ctx.id.ooc_tmpdir = o["ooc_tmpdir"].encode()  # pymumps wants bytes
        ctx.id.ooc_prefix = f"partcb_{os.getpid()}_{o['fid']}_".encode()
    return ctx


# ------------------------------------------------------------------ workers
def _fault(phase: str) -> None:
    """Test hook: ``PARTCB_MUMPS_FAULT=<rank>:<phase>`` makes that rank fail before a step."""
    from mpi4py import MPI

    if os.environ.get("PARTCB_MUMPS_FAULT") == f"{MPI.COMM_WORLD.rank}:{phase}":
        raise MemoryError(f"injected fault before {phase}")


def _worker_factor(comm, o: dict) -> None:
    box: dict = {}
    _step(comm, lambda: _fault("init"), lambda: box.update(ctx=_new_context(comm, o)), dict)
    ctx = box.get("ctx")
    if ctx is None:
        return
    _live[o["fid"]] = ctx
    for job in (1, 2):  # analysis, factorization: rank 0 issues FREE after a failure
        _, err = _step(comm, lambda j=job: _fault(f"job{j}"), lambda j=job: ctx.run(job=j),
                       lambda: _report(ctx))  # fmt: skip
        if err:
            return


def _worker_solve(comm, fid: int) -> None:
    ctx = _live[fid]
    _step(comm, lambda: _fault("solve"), lambda: ctx.run(job=3), lambda: _report(ctx))


def _worker_free(comm, fid: int) -> None:
    ctx = _live.pop(fid, None)
    _step(comm, lambda: None, lambda: ctx.destroy() if ctx is not None else None, dict)


def worker_loop(comm=None) -> None:
    """Ranks > 0: serve rank 0's MUMPS commands until it sends EXIT.

    Parameters
    ----------
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    """
    comm = comm or world()
    while True:
        while not comm.Iprobe(source=0, tag=_CMD_TAG):
            time.sleep(POLL_S)
        cmd, arg = comm.recv(source=0, tag=_CMD_TAG)
        if cmd == _EXIT:
            for fid in list(_live):
                _live.pop(fid).destroy()  # rank 0 destroyed its side in shutdown too
            return
        if cmd == _FACTOR:
            _worker_factor(comm, arg)
        elif cmd == _SOLVE:
            _worker_solve(comm, arg)
        elif cmd == _FREE:
            _worker_free(comm, arg)
        elif cmd == _USAGE:
            comm.gather(_usage(), root=0)


# ------------------------------------------------------------------ rank 0
def _send(comm, msg) -> None:
    """Rank 0 -> every worker; first destroys the factors the garbage collector released."""
    while _pending:
        _free(comm, _pending.pop())
    for r in range(1, comm.size):
        comm.send(msg, dest=r, tag=_CMD_TAG)


def _free(comm, fid: int) -> None:
    ctx = _live.pop(fid, None)
    if ctx is None:
        return
    for r in range(1, comm.size):
        comm.send((_FREE, fid), dest=r, tag=_CMD_TAG)
    _step(comm, lambda: None, ctx.destroy, dict)


def _usage() -> dict:
    cpu = sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
    return {"peak_rss_mb": _peak_rss_mb(), "cpu_s": cpu, "live_factors": len(_live)}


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
    if comm.size == 1 or _closed[0]:
        return [_usage()]
    _send(comm, (_USAGE, None))
    return comm.gather(_usage(), root=0)


def release(fid: int) -> None:
    """Queue factor ``fid`` for destruction at the next safe point (finalizer-safe)."""
    if fid in _live:
        _pending.append(fid)


def _describe(g1: int, g2: int) -> str:
    text = _ERRORS.get(g1, "see the MUMPS user guide, 'Error diagnostics'")
    return f"{text.format(info2=g2)} (MUMPS INFOG(1)={g1}, INFOG(2)={g2})"


class MumpsFactor:
    """MUMPS LDL' factorization of a sparse symmetric matrix, distributed over the MPI ranks.

    Create it on rank 0 (the workers serve it from `worker_loop`). Only the upper triangle
    of ``A`` goes to MUMPS, as one-based COO: MUMPS sums duplicate entries, so both
    triangles would double the off-diagonal terms.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        Symmetric.
    name : str
        Its name, for messages.
    definite : bool
        ``True``: ``SYM=1`` (positive definite, no pivoting); ``False``: ``SYM=2`` with
        pivoting and the exact inertia.
    out_of_core : bool
        Write the factor to disk (``ICNTL(22)=1``) in ``ooc_tmpdir``.
    ooc_tmpdir : str, optional
        Folder of the factor files; default ``MUMPS_OOC_TMPDIR`` or the system temp folder.
        On a cluster it must exist on every node (node-local scratch is best).
    mem_relax : int
        ``ICNTL(14)``, percent of extra workspace over MUMPS's estimate.

    Raises
    ------
    SingularMatrixError
        MUMPS found the matrix singular (``INFOG(1)`` -6, -10, -40).
    MumpsError
        Any other failure on any rank (one line).

    Attributes
    ----------
    n : int
    factor_nnz : int
        Entries of the factor over all ranks (``INFOG(29)``).
    n_neg, n_null : int
        Negative pivots (``INFOG(12)``; a lower bound with SYM=1 on several ranks) and
        null pivots (``INFOG(28)``, SYM=2 only).
    ooc_disk_mb : float
        MB of factor written to disk (``RINFOG(16)``), 0 in core.
    ranks : list of dict
        Per rank: ``factor_entries``, ``factor_mb``, ``mumps_mb``, ``solve_mb``,
        ``ooc_disk_mb``, ``flops``, ``peak_rss_mb``, ``cpu_s`` (after the last step).
    t_analysis, t_factor : float
        Seconds.
    """

    def __init__(
        self,
        A: sp.spmatrix,
        name: str = "A",
        *,
        definite: bool = True,
        out_of_core: bool = False,
        ooc_tmpdir: str | None = None,
        mem_relax: int = 30,
    ) -> None:
        comm = world()
        if comm.rank != 0:
            raise MumpsError("MumpsFactor is created on rank 0; the other ranks run worker_loop")
        if _closed[0]:
            raise MumpsError("the MPI workers were released (shutdown): no new MUMPS factor")
        self.comm, self.name = comm, name
        U = sp.triu(sp.csr_matrix(A), format="coo")
        self.n = n = A.shape[0]
        if n and U.nnz >= 2**31:  # pymumps sets the 32-bit NZ field, not NNZ
            raise MumpsError(f"{name} has {U.nnz} upper-triangle entries: pymumps takes < 2^31")
        irn = (U.row + 1).astype(np.int32)
        jcn = (U.col + 1).astype(np.int32)
        a = np.ascontiguousarray(U.data, dtype=np.float64)
        del U
        tmpdir = ooc_tmpdir or os.environ.get("MUMPS_OOC_TMPDIR") or tempfile.gettempdir()
        self.fid = fid = _next_fid[0]
        _next_fid[0] += 1
        ordering = ORDERING
        if ordering == "metis" and importlib.util.find_spec("pymetis") is None:
            ordering = "4"  # PORD, MUMPS's own; the factor stats name the ordering used
        o = dict(fid=fid, sym=1 if definite else 2, mem_relax=int(mem_relax), ordering=ordering,
                 ooc=bool(out_of_core), ooc_tmpdir=os.path.abspath(tmpdir))  # fmt: skip
        self.ctx = None
        self.t_ordering, perm = 0.0, None
        if ordering == "metis":
            # before the workers are called in: meanwhile they poll idle, instead of spinning
            # in the analysis step's collective (30 s at 1e6 DOF)
            t = time.perf_counter()
            try:
                perm = _metis_order(sp.coo_matrix((a, (irn - 1, jcn - 1)), shape=(n, n)))
            except Exception as exc:  # noqa: BLE001  (one line, not a traceback)
                raise MumpsError(f"the METIS ordering of {name} failed: {exc}") from exc
            self.t_ordering = time.perf_counter() - t
        _send(comm, (_FACTOR, o))
        box: dict = {}
        _, err = _step(comm, lambda: None, lambda: box.update(ctx=_new_context(comm, o)), dict)
        if err:
            raise MumpsError(f"MUMPS could not start on {comm.size} rank(s): {err}")
        self.ctx = ctx = box["ctx"]
        if not _live and not _atexit[0]:
            # destroy the factors (and release the workers) before mpi4py finalizes MPI
            atexit.register(shutdown)
            _atexit[0] = True
        _live[fid] = ctx

        def set_matrix() -> None:
            ctx.set_shape(n)
            ctx.set_centralized_assembled(irn, jcn, a)
            if perm is not None:
                ctx.id.perm_in = ctx.cast_array(perm)
                ctx._refs["perm_in"] = perm

        t0 = time.perf_counter()
        reps, err = _step(comm, set_matrix, lambda: ctx.run(job=1), lambda: _report(ctx))
        self.t_analysis = time.perf_counter() - t0
        if err:
            self._fail("analysis", err)
        t0 = time.perf_counter()
        reps, err = _step(comm, lambda r=reps: _check_memory(r, o["ooc"], o["mem_relax"]),
                          lambda: ctx.run(job=2), lambda: _report(ctx))  # fmt: skip
        self.t_factor = time.perf_counter() - t0
        if err:
            self._fail("factorization", err)
        # the COO copy of the matrix is not needed after the factorization
        ctx._refs.pop("a", None)
        ctx._refs.pop("irn", None)
        ctx._refs.pop("jcn", None)
        ctx._refs.pop("perm_in", None)
        g = ctx.get_infog
        self.factor_nnz = int(_mega(g(29)))
        self.n_neg = int(g(12))
        self.n_null = int(g(28)) if not definite else 0
        self.ooc_disk_mb = float(ctx.get_rinfog(16)) if out_of_core else 0.0
        #: the ordering used: "metis" (pymetis), else MUMPS's INFOG(7) as a name
        self.ordering = ordering if ordering == "metis" else _ORDERINGS.get(g(7), str(g(7)))
        self.ranks: list[dict] = reps or []

    def _fail(self, phase: str, err: str):
        g1, g2 = self.ctx.get_infog(1), self.ctx.get_infog(2)
        self.free()
        if g1 in _SINGULAR:
            raise SingularMatrixError(f"{self.name} is {_describe(g1, g2)}")
        where = f"MUMPS {phase} failed on {self.comm.size} rank(s): "
        raise MumpsError(where + (_describe(g1, g2) if g1 < 0 else err))

    def solve(self, B: np.ndarray) -> np.ndarray:
        """Solve ``A X = B`` for all columns of ``B`` in one MUMPS call (NRHS = k).

        Parameters
        ----------
        B : ndarray, shape (n,) or (n, k)

        Returns
        -------
        ndarray, float64, same shape as ``B``
        """
        if self.ctx is None:
            raise MumpsError(f"the MUMPS factor of {self.name} was freed")
        B = np.asarray(B, dtype=np.float64)
        if B.shape[0] != self.n:
            raise ValueError(f"right-hand side has {B.shape[0]} rows, {self.name} has {self.n}")
        # MUMPS overwrites the centralised RHS with the solution, column-major
        X = np.array(B.reshape(self.n, -1), dtype=np.float64, order="F", copy=True)
        ctx = self.ctx
        _send(self.comm, (_SOLVE, self.fid))

        def set_rhs() -> None:
            # pymumps' set_rhs takes one vector: set the struct for k columns directly
            ctx.id.nrhs = X.shape[1]
            ctx.id.lrhs = self.n
            ctx.id.rhs = ctx.cast_array(X)
            ctx._refs["rhs"] = X

        reps, err = _step(self.comm, set_rhs, lambda: ctx.run(job=3), lambda: _report(ctx))
        if err:
            g1, g2 = ctx.get_infog(1), ctx.get_infog(2)
            raise MumpsError(
                f"MUMPS solve with {self.name} failed: " + (_describe(g1, g2) if g1 < 0 else err)
            )
        self.ranks = reps or self.ranks
        return X.reshape(B.shape)

    def free(self) -> None:
        """Destroy the factor on every rank (idempotent)."""
        if self.ctx is None:
            return
        self.ctx = None
        _free(self.comm, self.fid)


def shutdown() -> None:
    """Rank 0: destroy every live factor and release the workers (idempotent)."""
    if not _live and not _pending and launcher_size() == 1:
        return
    comm = world()
    if comm.rank != 0 or _closed[0]:
        return
    _pending.clear()
    for fid in list(_live):
        _free(comm, fid)
    _closed[0] = True
    if comm.size > 1:
        for r in range(1, comm.size):
            comm.send((_EXIT, None), dest=r, tag=_CMD_TAG)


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
