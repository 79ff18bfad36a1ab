"""The MUMPS LDL' factorization distributed over the MPI ranks (`MumpsFactor`).

Rank 0 creates the factor; the workers (`partcb.mpi.workers`) run the same collective
steps through `worker_factor`, `worker_solve` and `worker_free`.
"""

from __future__ import annotations

import atexit
import importlib.util
import logging
import os
import resource
import socket
import tempfile
import time

import numpy as np
import scipy.sparse as sp

from ..errors import MissingExtraError, SingularMatrixError
from . import session
from .launcher import world
from .memory import OUT_OF_CORE, check_memory, mem_available_mb, peak_rss_mb
from .ordering import metis_order
from .session import MumpsError, step

__all__ = [
    "MumpsFactor",
    "ORDERING",
    "new_context",
    "worker_factor",
    "worker_solve",
    "worker_free",
]

_log = logging.getLogger(__name__)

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
    -13: "out of memory (an allocation of {info2} entries failed): use more ranks or "
    + OUT_OF_CORE,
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


def _mumps():
    try:
        import mumps
    except ImportError as exc:
        raise MissingExtraError(
            "solver 'mumps' needs pymumps (and Debian's libmumps-dev): apt-get install "
            "libmumps-dev openmpi-bin; pip install 'partcb[mpi]'"
        ) from exc
    return mumps


def _mega(v: int) -> float:
    """MUMPS's convention: a negative count means millions."""
    return float(-v) * 1e6 if v < 0 else float(v)


def report(ctx) -> dict:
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
        "peak_rss_mb": peak_rss_mb(),
        "cpu_s": sum(resource.getrusage(resource.RUSAGE_SELF)[:2]),
        "host": socket.gethostname(),
        "mem_available_mb": mem_available_mb(),
    }


def new_context(comm, o: dict):
    """A MUMPS instance on ``comm`` with partcb's controls (a collective call, JOB=-1)."""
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


def worker_factor(comm, o: dict) -> None:
    """A worker's side of `MumpsFactor`: create, analyse, factorize (options ``o``)."""
    box: dict = {}
    step(comm, lambda: _fault("init"), lambda: box.update(ctx=new_context(comm, o)), dict)
    ctx = box.get("ctx")
    if ctx is None:
        return
    session.live[o["fid"]] = ctx
    for job in (1, 2):  # analysis, factorization: rank 0 issues FREE after a failure
        _, err = step(comm, lambda j=job: _fault(f"job{j}"), lambda j=job: ctx.run(job=j),
                      lambda: report(ctx))  # fmt: skip
        if err:
            return


def worker_solve(comm, fid: int) -> None:
    """A worker's side of `MumpsFactor.solve` for factor ``fid``."""
    ctx = session.live[fid]
    step(comm, lambda: _fault("solve"), lambda: ctx.run(job=3), lambda: report(ctx))


def worker_free(comm, fid: int) -> None:
    """A worker's side of freeing factor ``fid``."""
    ctx = session.live.pop(fid, None)
    step(comm, lambda: None, lambda: ctx.destroy() if ctx is not None else None, dict)


def _describe(g1: int, g2: int) -> str:
    text = _ERRORS.get(g1, "see the MUMPS user guide, 'Error diagnostics'")
    # replace, not format: the text may hold option fields (`OUT_OF_CORE`) for the error
    return f"{text.replace('{info2}', str(g2))} (MUMPS INFOG(1)={g1}, INFOG(2)={g2})"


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
        if session.closed[0]:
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
        self.fid = fid = session.next_fid[0]
        session.next_fid[0] += 1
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
                perm = metis_order(sp.coo_matrix((a, (irn - 1, jcn - 1)), shape=(n, n)))
            except Exception as exc:  # noqa: BLE001  (one line, not a traceback)
                raise MumpsError(f"the METIS ordering of {name} failed: {exc}") from exc
            self.t_ordering = time.perf_counter() - t
        session.send(comm, (session.FACTOR, o))
        box: dict = {}
        _, err = step(comm, lambda: None, lambda: box.update(ctx=new_context(comm, o)), dict)
        if err:
            raise MumpsError(f"MUMPS could not start on {comm.size} rank(s): {err}")
        self.ctx = ctx = box["ctx"]
        if not session.live and not session.atexit_registered[0]:
            # destroy the factors (and release the workers) before mpi4py finalizes MPI
            atexit.register(session.shutdown)
            session.atexit_registered[0] = True
        session.live[fid] = ctx

        def set_matrix() -> None:
            ctx.set_shape(n)
            ctx.set_centralized_assembled(irn, jcn, a)
            if perm is not None:
                ctx.id.perm_in = ctx.cast_array(perm)
                ctx._refs["perm_in"] = perm

        t0 = time.perf_counter()
        reps, err = step(comm, set_matrix, lambda: ctx.run(job=1), lambda: report(ctx))
        self.t_analysis = time.perf_counter() - t0
        if err:
            self._fail("analysis", err)
        t0 = time.perf_counter()
        reps, err = step(comm, lambda r=reps: check_memory(r, o["ooc"], o["mem_relax"]),
                          lambda: ctx.run(job=2), lambda: report(ctx))  # fmt: skip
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
        _log.info(
            "MUMPS factorized %s (n = %d) on %d rank(s)%s: %s ordering %.1f s, analysis "
            "%.1f s, factorization %.1f s",
            name,
            n,
            comm.size,
            " out of core" if out_of_core else "",
            self.ordering,
            self.t_ordering,
            self.t_analysis,
            self.t_factor,
        )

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
        session.send(self.comm, (session.SOLVE, self.fid))

        def set_rhs() -> None:
            # pymumps' set_rhs takes one vector: set the struct for k columns directly
            ctx.id.nrhs = X.shape[1]
            ctx.id.lrhs = self.n
            ctx.id.rhs = ctx.cast_array(X)
            ctx._refs["rhs"] = X

        reps, err = step(self.comm, set_rhs, lambda: ctx.run(job=3), lambda: report(ctx))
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
        session.free(self.comm, self.fid)
