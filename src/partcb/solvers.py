"""Linear-algebra back ends: sparse factorizations and eigen-solves.

One factorization backend is chosen once and used everywhere (global ``K_oo`` and the
subdomain blocks):

- ``"pardiso"``: Intel MKL PARDISO through ``pypardiso``, in symmetric positive definite
  mode (``mtype=2``, upper triangle in CSR), one solver instance (handle) per `Factor`;
- ``"cholmod"``: SuiteSparse CHOLMOD through ``scikit-sparse`` (supernodal Cholesky);
- ``"splu"``: scipy's SuperLU, the fallback that always works (slow on large 3-D models);
- ``"mumps"``: MUMPS over MPI (`partcb.mpi`), the factor distributed over the ranks of
  ``mpirun -n P``; registered when ``mpi4py`` and ``pymumps`` are installed, never chosen
  by ``"auto"`` (it needs the launcher), and used for ``K_oo`` and other global matrices
  only: the many small subdomain factorizations stay on a local back end.

``"auto"`` takes the first available of the local three in that order. Every back end
solves a block of right-hand sides in one call and raises `SingularMatrixError` on a
singular or indefinite matrix, which the free-free detection of
`partcb.methods.partitioned` relies on.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import functools
import importlib.util
import os
import warnings
import weakref
from collections.abc import Callable
from typing import Literal

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import IndefiniteError, MissingExtraError, ModelError, PartcbError, SingularMatrixError

__all__ = [
    "SingularMatrixError",
    "Factor",
    "factorize",
    "available_solvers",
    "lowest_modes",
    "dense_modes",
    "n_massive",
    "pencil_scale",
    "check_semidefinite",
    "fix_signs",
    "inertia",
    "mass_shift",
    "is_rigid",
    "SOLVER_NAMES",
    "DISTRIBUTED_NAMES",
    "RIGID_RTOL",
    "local_solver",
    "out_of_core",
]

Solver = Literal["auto", "splu", "pardiso", "cholmod", "mumps"]

#: The factorization back ends, fastest first (``"auto"`` takes the first installed).
BACKEND_NAMES: tuple[str, ...] = ("pardiso", "cholmod", "splu")

#: Back ends whose factor is spread over MPI ranks: chosen by name only, never by "auto".
DISTRIBUTED_NAMES: tuple[str, ...] = ("mumps",)

#: What ``solver=`` / ``--solver`` accept.
SOLVER_NAMES: tuple[str, ...] = ("auto", *BACKEND_NAMES, *DISTRIBUTED_NAMES)

#: Out-of-core budget in MB for the factorizations made inside `out_of_core` (None: in core).
_OOC_MB: contextvars.ContextVar[float | None] = contextvars.ContextVar("ooc_mb", default=None)


@contextlib.contextmanager
def out_of_core(mb: float | None):
    """Factorize out of core (factor on disk) inside this context.

    PARDISO (``iparm[59] = 2``) keeps at most ``mb`` MB in memory
    (``MKL_PARDISO_OOC_MAX_CORE_SIZE``) and writes the rest to files in the working
    folder; MUMPS (``ICNTL(22) = 1``) writes the whole factor to ``MUMPS_OOC_TMPDIR`` (or
    the temp folder) and needs no budget. CHOLMOD and SuperLU have no out-of-core mode
    and ignore it. ``Factor.stats["ooc_disk_mb"]`` tells how much went to disk.

    Parameters
    ----------
    mb : float or None
        In-core budget in MB; None turns it off (e.g. for the subdomain problems inside).
    """
    if mb is not None and not mb > 0:
        raise ModelError(f"out-of-core budget must be a positive number of MB, got {mb}")
    token = _OOC_MB.set(mb)
    try:
        yield
    finally:
        _OOC_MB.reset(token)


def local_solver(solver: str) -> str:
    """The back end for a local (one-process) factorization when ``solver`` is asked for.

    The subdomain eigen-solves factor many small matrices and make one solve per Lanczos
    step: a distributed factor gains nothing there, and they may run on Dask workers that
    are no MPI ranks. A distributed back end therefore hands them to ``"auto"``.
    """
    return "auto" if solver in DISTRIBUTED_NAMES else solver


#: An eigenvalue is rigid-body (zero) when ``|omega^2| <= RIGID_RTOL * max |omega^2|``:
#: the round-off level of a symmetric eigen-solve, not a physical cut-off, so a soft
#: genuine mode beside a very stiff local one stays elastic (rigid-body modes of
#: partcb's ROMs come out at ~1e-16 of the largest).
RIGID_RTOL = 1e-12

#: Below this size an eigen-problem is solved densely (LAPACK is faster and exact there).
DENSE_EIG_MAX = 600

#: Eigen-problems up to this size run on one BLAS/MKL thread. Their one-vector solves
#: and ARPACK's small vector operations gain nothing from threads, and the spinning
#: thread pools of OpenBLAS (ARPACK) and MKL (PARDISO) fighting over two cores made the
#: subdomain stage 4-6x slower (measured on 1e4-1e5 DOF lattices).
SINGLE_THREAD_MAX = 50_000

#: A pivot below this fraction of the largest one means "singular to working precision".
PIVOT_RTOL = 1e-13


def _check_pivots(d: np.ndarray, name: str) -> None:
    """Raise `SingularMatrixError` unless all pivots ``d`` are clearly positive."""
    if d.size == 0:
        return
    if not np.all(np.isfinite(d)):
        raise SingularMatrixError(f"{name} is singular: its factor has non-finite pivots")
    lo, hi = float(d.min()), float(np.abs(d).max())
    if lo <= PIVOT_RTOL * hi:
        raise SingularMatrixError(
            f"{name} is singular or indefinite to working precision "
            f"(smallest pivot {lo:.3g}, largest {hi:.3g})"
        )


# Each builder factorizes ``A`` and returns ``(solve, factor_nnz, release)``: ``solve(B)``
# takes a float64 vector or block (n rows), ``factor_nnz`` is an int or a callable that
# computes it on demand, ``release`` (or None) frees foreign memory when the Factor dies.
_Built = tuple[Callable[[np.ndarray], np.ndarray], "int | Callable[[], int]", "Callable | None"]


def _build_splu(
    A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None
) -> _Built:
    with warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        try:
            lu = spla.splu(
                sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True}
            )
        except (RuntimeError, spla.MatrixRankWarning) as exc:
            raise SingularMatrixError(f"{name} is singular: {exc}") from None
    u = lu.U.diagonal()
    diagonal = np.array_equal(lu.perm_r, lu.perm_c)
    if definite and not diagonal:
        # An off-diagonal pivot hides the signs that tell definiteness (an indefinite K
        # would pass on |U_ii|). Refactor once with diagonal pivoting forced, for the
        # sign test only: the solves keep the threshold-pivoted factor, so the results
        # of a positive definite A do not change.
        _check_pivots(_diagonal_lu_pivots(A, name), name)
    if stats is not None and diagonal:
        # diagonal pivots only: P A P' = L U = L D L' with D = diag(U), so the signs of U_ii
        # are the inertia (Sylvester); after an off-diagonal pivot they are not
        stats.update(n_pos=int(np.sum(u > 0)), n_neg=int(np.sum(u < 0)), n_perturbed=0)
    # With diagonal pivoting only (perm_r == perm_c) U_ii are the LDL' pivots, whose
    # signs tell definiteness; after an off-diagonal pivot only |U_ii| means something.
    if definite:
        _check_pivots(u if diagonal else np.abs(u), name)
    elif not np.all(np.isfinite(u)) or np.abs(u).min() <= PIVOT_RTOL * np.abs(u).max():
        raise SingularMatrixError(f"{name} is singular to working precision")

    def solve(B: np.ndarray) -> np.ndarray:
        return lu.solve(np.asfortranarray(B))

    return solve, lambda: int(lu.L.nnz + lu.U.nnz), None


def _diagonal_lu_pivots(A: sp.spmatrix, name: str) -> np.ndarray:
    """The LDL' pivots of ``A`` by SuperLU with diagonal pivoting forced (the sign test)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        try:
            lu = spla.splu(
                sp.csc_matrix(A),
                permc_spec="MMD_AT_PLUS_A",
                options={"SymmetricMode": True, "DiagPivotThresh": 0.0},
            )
        except (RuntimeError, spla.MatrixRankWarning):
            # a zero diagonal pivot: singular or indefinite, never positive definite
            return np.zeros(1)
    if not np.array_equal(lu.perm_r, lu.perm_c):  # a zero diagonal forced a swap
        return np.zeros(1)
    return lu.U.diagonal()


@functools.cache
def _load_mkl_rt() -> None:
    """Load MKL's runtime once and tell pypardiso where it is (``PYPARDISO_MKL_RT``).

    Without the variable every ``PyPardisoSolver()`` searches the whole environment
    tree for the library (0.2-0.5 s each, more than a subdomain's factorization); worker
    processes inherit it.
    """
    # Intel OpenMP threads spin for 200 ms after each parallel region by default; on a
    # few cores they then steal the CPU from the next BLAS call (measured: T'KT after a
    # PARDISO solve 15x slower, the solve itself 2x). Must be set before MKL starts.
    os.environ.setdefault("KMP_BLOCKTIME", "0")
    path = os.environ.get("PYPARDISO_MKL_RT")
    if path:
        lib = ctypes.CDLL(path)
    else:
        from pypardiso import PyPardisoSolver

        lib = PyPardisoSolver().libmkl
        path = getattr(lib, "_name", None)
        if path:
            os.environ["PYPARDISO_MKL_RT"] = path
    # Determinism: with MKL_DYNAMIC on (its default) MKL may run fewer threads than
    # set when the machine is busy, which changes PARDISO's summation order.
    set_dynamic = getattr(lib, "MKL_Set_Dynamic", None)
    if set_dynamic is not None:
        set_dynamic(ctypes.c_int(0))


def _pardiso_entry(ps):
    """MKL's ``pardiso`` C entry point with all arguments as plain pointers.

    ``CDLL[name]`` gives a fresh function object, so these argtypes do not touch the
    ones pypardiso set on its own.
    """
    fn = ps.libmkl["pardiso"]
    fn.argtypes = [ctypes.c_void_p] * 16
    fn.restype = None
    return fn


def _build_pardiso(
    A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None
) -> _Built:
    from pypardiso import PyPardisoSolver

    _load_mkl_rt()
    n = A.shape[0]
    mtype = 2 if definite else -2  # real SPD (Cholesky) or real symmetric indefinite (LDL')
    if definite and not np.all(A.diagonal() > 0):  # SPD: a positive, stored diagonal
        raise SingularMatrixError(f"{name} is not positive definite: a diagonal entry is <= 0")
    # mtype 2/-2 read the upper triangle
    U = sp.triu(A, format="csr").astype(np.float64)
    U.sort_indices()
    data = np.ascontiguousarray(U.data)
    ia = (U.indptr + 1).astype(np.int32)  # one-based, kept for every solve call
    ja = (U.indices + 1).astype(np.int32)
    del U
    # One PyPardisoSolver (one PARDISO handle ``pt``) per Factor: pypardiso's module-level
    # spsolve shares one, so two live factorizations through it would clobber each other.
    ps = PyPardisoSolver(mtype=mtype)
    ip = ps.iparm
    ip[0] = 1  # use the values below, not PARDISO's defaults for everything
    ip[1] = 2  # nested-dissection ordering (METIS)
    if not definite:
        ip[9] = 8  # pivot perturbation 1e-8, Bunch-Kaufman pivoting
        ip[10] = 1  # scaling and weighted matching: MKL's advice for indefinite matrices
        ip[12] = 1
    ip[17] = -1  # report the factor's nonzeros in iparm[17]
    ip[55] = 1  # allow pardiso_getdiag (pivots, for the singularity test)
    ooc_mb = _OOC_MB.get()
    if ooc_mb is not None:
        # out of core: MKL reads its in-core budget from the environment at each phase 1.
        # (MKL_PARDISO_OOC_PATH gave error -10 here: the files go to the working folder.)
        os.environ["MKL_PARDISO_OOC_MAX_CORE_SIZE"] = str(max(1, int(ooc_mb)))
        ip[59] = 2
    entry = _pardiso_entry(ps)
    perm = np.zeros(n, dtype=np.int32)

    def call(phase: int, B: np.ndarray, X: np.ndarray) -> int:
        err = ctypes.c_int32(0)
        i32 = lambda v: ctypes.byref(ctypes.c_int32(v))  # noqa: E731
        ptr = lambda arr: arr.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        nrhs = 1 if B.ndim == 1 else B.shape[1]
        entry(
            ptr(ps.pt), i32(1), i32(1), i32(mtype), i32(phase), i32(n), ptr(data), ptr(ia),
            ptr(ja), ptr(perm), i32(nrhs), ptr(ip), i32(0), ptr(B), ptr(X), ctypes.byref(err),
        )  # fmt: skip
        return err.value

    release = lambda: ps.free_memory(everything=True)  # noqa: E731
    dummy = np.zeros(n)
    err = call(12, dummy, dummy.copy())  # analysis + numerical factorization
    if err:
        release()
        if err == -4:  # zero or negative pivot: not positive definite
            raise SingularMatrixError(f"{name} is not positive definite (PARDISO error -4)")
        if err == -2:
            raise MemoryError(f"PARDISO ran out of memory factorizing {name}")
        raise PartcbError(f"PARDISO failed on {name} with error {err}")
    nnz = int(ip[17])
    if stats is not None and ooc_mb is not None:
        # MKL writes its factor to fixed names (mkl_pardiso_*.bin) in the working folder,
        # so what went to disk is measured there; 8 bytes per factor entry if not found
        files = [f for f in os.listdir(".") if f.startswith("mkl_pardiso_")]
        disk = sum(os.path.getsize(f) for f in files) / 1e6 if files else 8e-6 * nnz
        stats.update(out_of_core=True, ooc_disk_mb=disk, ooc_core_mb=float(ooc_mb))
    if stats is not None and not definite:
        # iparm(22)/(23): numbers of positive and negative pivots of the LDL' factor;
        # iparm(14): pivots perturbed to 1e-8 (the count is for a perturbed matrix then)
        stats.update(n_pos=int(ip[21]), n_neg=int(ip[22]), n_perturbed=int(ip[13]))
    df, da, gerr = np.zeros(n), np.zeros(n), ctypes.c_int32(0)
    ps.libmkl.pardiso_getdiag(
        ps.pt.ctypes.data_as(ctypes.c_void_p),
        df.ctypes.data_as(ctypes.c_void_p),
        da.ctypes.data_as(ctypes.c_void_p),
        ctypes.byref(ctypes.c_int32(1)),
        ctypes.byref(gerr),
    )
    if definite and gerr.value == 0:  # df: the LDL' pivots of the Cholesky factor
        try:
            _check_pivots(df, name)
        except SingularMatrixError:
            release()
            raise

    def solve(B: np.ndarray) -> np.ndarray:
        # phase 33 on the stored factor, the whole block in one call; column-major in
        # and out, so a Fortran-ordered block is neither copied nor transposed.
        B = np.asfortranarray(B)
        X = np.empty_like(B, order="F")
        err = call(33, B, X)
        if err:
            raise PartcbError(f"PARDISO solve with {name} failed with error {err}")
        return X

    return solve, nnz, release


def _build_cholmod(
    A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None
) -> _Built:
    from sksparse.cholmod import CholmodError, CholmodNotPositiveDefiniteError, cholesky

    if not definite:  # Cholesky only: an indefinite matrix goes to LU
        return _build_splu(A, name, definite=False, stats=stats)

    A = sp.csc_matrix(A, dtype=np.float64)
    try:
        f = cholesky(A, mode="supernodal")  # uses the lower triangle
    except CholmodNotPositiveDefiniteError:
        raise SingularMatrixError(f"{name} is not positive definite (CHOLMOD)") from None
    except CholmodError as exc:
        raise PartcbError(f"CHOLMOD failed on {name}: {exc}") from None
    _check_pivots(f.D(), name)

    def solve(B: np.ndarray) -> np.ndarray:
        return f.solve_A(B)

    # L() copies the supernodal factor into a simplicial one: compute it only when asked
    return solve, lambda: int(f.L().nnz), None


def _check_solution(A: sp.spmatrix, solve, name: str) -> None:
    """Raise `SingularMatrixError` if a solve with the factor of ``A`` is unreliable.

    For a back end that gives no pivots (MUMPS with ``SYM=1``): a singular matrix whose
    tiny pivots round to positive passes the inertia test, but then ``x = A^-1 b`` for a
    generic ``b`` is huge, and ``||A|| ||x|| / ||b||``, a lower bound of the condition
    number, exceeds ``1 / PIVOT_RTOL``. A large residual catches a broken factor.
    """
    n = A.shape[0]
    b = np.random.default_rng(20261216).standard_normal(n)
    x = solve(b)
    a_inf = float(abs(sp.csr_matrix(A)).sum(axis=1).max())
    bn, xn = float(np.abs(b).max()), float(np.abs(x).max())
    if not np.all(np.isfinite(x)):
        raise SingularMatrixError(f"{name} is singular: the solve gives non-finite values")
    res = float(np.abs(A @ x - b).max()) / (a_inf * xn + bn)
    cond_lb = a_inf * xn / bn
    if res > 1e-8 or cond_lb * PIVOT_RTOL > 1:
        raise SingularMatrixError(
            f"{name} is singular or indefinite to working precision (condition number "
            f">= {cond_lb:.1e}, backward residual {res:.1e} of a test solve)"
        )


def _build_mumps(
    A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None
) -> _Built:
    from . import mpi

    if definite and not np.all(A.diagonal() > 0):  # SPD: a positive, stored diagonal
        raise SingularMatrixError(f"{name} is not positive definite: a diagonal entry is <= 0")
    ooc_mb = _OOC_MB.get()
    f = mpi.MumpsFactor(A, name, definite=definite, out_of_core=ooc_mb is not None)
    try:
        if definite and f.n_neg > 0:  # SYM=1 takes no pivots: a negative one is the test
            raise SingularMatrixError(
                f"{name} is not positive definite: MUMPS found {f.n_neg} negative pivot(s)"
            )
        if not definite and f.n_null > 0:
            raise SingularMatrixError(f"{name} is singular: MUMPS found {f.n_null} null pivots")
        if definite:
            _check_solution(A, f.solve, name)
    except SingularMatrixError:
        f.free()
        raise
    if stats is not None:
        if not definite:  # SYM=2 with ICNTL(13)=1: INFOG(12) is the exact negative count
            stats.update(n_pos=f.n - f.n_neg, n_neg=f.n_neg, n_perturbed=0)
        stats.update(
            ranks=len(f.ranks),
            factor_mb_per_rank=[r["factor_mb"] for r in f.ranks],
            est_incore_mb_per_rank=[r.get("est_incore_mb") for r in f.ranks],
            est_ooc_mb_per_rank=[r.get("est_ooc_mb") for r in f.ranks],
            peak_rss_mb_per_rank=[r["peak_rss_mb"] for r in f.ranks],
            t_ordering=f.t_ordering,
            t_analysis=f.t_analysis,
            t_factor=f.t_factor,
            ordering=f.ordering,
        )
        if ooc_mb is not None:
            stats.update(out_of_core=True, ooc_disk_mb=f.ooc_disk_mb)
    return f.solve, f.factor_nnz, functools.partial(mpi.release, f.fid)


class Factor:
    """A factorization of a sparse symmetric positive definite matrix with block solves.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        The matrix; must be symmetric positive definite.
    name : str
        Its name, for error messages.
    backend : {"splu", "pardiso", "cholmod"}
        Which library factorizes it (use `factorize` to choose automatically).
    definite : bool
        ``False`` for a symmetric indefinite matrix (``K - w^2 M``): PARDISO then runs
        its LDL' with Bunch-Kaufman pivoting, CHOLMOD hands over to LU.

    Raises
    ------
    SingularMatrixError
        If ``A`` is singular or indefinite (to working precision).

    Attributes
    ----------
    n : int
        Order of ``A``.
    backend : str
        Name of the back end used.
    """

    def __init__(
        self, A: sp.spmatrix, name: str = "A", backend: str = "splu", definite: bool = True
    ) -> None:
        if A.shape[0] != A.shape[1]:
            raise ModelError(f"{name} must be square, got shape {A.shape}")
        self.n = A.shape[0]
        self.name = name
        self.backend = backend
        #: what the back end reports of its factor (the inertia, for an indefinite one)
        self.stats: dict = {}
        if self.n == 0:  # every DOF retained (T = I): nothing to factor
            self._solve, self._nnz = (lambda B: np.zeros_like(B, dtype=float)), 0
            return
        self._solve, self._nnz, release = _BACKENDS[backend](A, name, definite, self.stats)
        if release is not None:
            weakref.finalize(self, release)

    @property
    def factor_nnz(self) -> int:
        """Number of stored entries of the factor(s) (8 bytes each, plus indices).

        For CHOLMOD this copies the factor once to count it; for PARDISO it is what MKL
        reports (``iparm[17]``).
        """
        if callable(self._nnz):
            self._nnz = self._nnz()
        return self._nnz

    @property
    def known_nnz(self) -> int | None:
        """`factor_nnz` where the back end has it already (PARDISO), else None (no copy)."""
        return None if callable(self._nnz) else self._nnz

    def solve(self, B: np.ndarray) -> np.ndarray:
        """Solve ``A X = B`` for a vector or a block of right-hand sides, in one call.

        Parameters
        ----------
        B : ndarray, shape (n,) or (n, k)

        Returns
        -------
        ndarray, same shape as ``B``
        """
        B = np.asarray(B, dtype=float)
        if B.shape[0] != self.n:
            raise ValueError(f"right-hand side has {B.shape[0]} rows, {self.name} has {self.n}")
        if B.size == 0:
            return np.zeros(B.shape)
        return self._solve(B)

    def linear_operator(self) -> spla.LinearOperator:
        """``A^-1`` as a LinearOperator (for ARPACK's ``OPinv``); block products in one call."""
        return spla.LinearOperator(
            (self.n, self.n), matvec=self.solve, matmat=self.solve, dtype=float
        )


def _installed(module: str) -> bool:
    # find_spec does not import: keeps `import partcb` fast (MKL loads on first use)
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


#: Back ends installed in this environment, name -> builder.
_Builder = Callable[[sp.spmatrix, str, bool, "dict | None"], _Built]
_BACKENDS: dict[str, _Builder] = {"splu": _build_splu}
if _installed("pypardiso"):
    _BACKENDS["pardiso"] = _build_pardiso
if _installed("sksparse"):
    _BACKENDS["cholmod"] = _build_cholmod
if _installed("mpi4py") and _installed("mumps"):  # found, not imported: MPI starts on use
    _BACKENDS["mumps"] = _build_mumps


def available_solvers() -> list[str]:
    """Names of the factorization back ends usable here, fastest first."""
    return [s for s in BACKEND_NAMES if s in _BACKENDS]


def factorize(
    A: sp.spmatrix, solver: Solver = "auto", name: str = "A", *, definite: bool = True
) -> Factor:
    """Factorize a sparse symmetric positive definite (or, asked, indefinite) matrix.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
    solver : {"auto", "splu", "pardiso", "cholmod"}
        Back end; ``"auto"`` takes the fastest available (pardiso, cholmod, splu). A
        back end that is not installed falls back to splu with a `RuntimeWarning`.
    name : str
        Name of the matrix in error messages.
    definite : bool
        ``False`` for a symmetric indefinite (non-singular) matrix.

    Returns
    -------
    Factor
        Object with ``solve(B)`` for one or many right-hand sides.

    Raises
    ------
    SingularMatrixError
        If ``A`` is singular or indefinite.
    """
    if solver == "auto":
        solver = available_solvers()[0]  # type: ignore[assignment]
    if solver not in BACKEND_NAMES + DISTRIBUTED_NAMES:
        raise ModelError(f"unknown solver {solver!r}; choose from {', '.join(SOLVER_NAMES)}")
    if solver in DISTRIBUTED_NAMES and solver not in _BACKENDS:
        # no silent fallback: under mpirun every rank would then do the whole job alone
        raise MissingExtraError(
            "solver 'mumps' needs mpi4py and pymumps: apt-get install libmumps-dev "
            "openmpi-bin; pip install 'partcb[mpi]'"
        )
    if solver not in _BACKENDS:
        extra = {"pardiso": "pip install pypardiso", "cholmod": "pip install 'scikit-sparse<0.5'"}
        warnings.warn(
            f"solver {solver!r} is not installed ({extra[solver]}); falling back to splu",
            RuntimeWarning,
            stacklevel=2,
        )
        solver = "splu"
    return Factor(A, name=name, backend=solver, definite=definite)


def _few_threads(n: int, solver: str):
    """A context running an eigen-problem of order ``n`` on one thread if it is small."""
    if n > SINGLE_THREAD_MAX:
        return contextlib.nullcontext()
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is optional
        return contextlib.nullcontext()
    if solver in ("auto", "pardiso") and "pardiso" in _BACKENDS:
        _load_mkl_rt()  # threadpoolctl can only limit libraries already loaded
    return threadpool_limits(limits=1)


def fix_signs(Phi: np.ndarray) -> np.ndarray:
    """Make each column's largest-magnitude entry positive (determinism of eigenvectors).

    Entries tied for the largest magnitude to 1e-6 (the mirrored DOF of a symmetric
    mode) are resolved by the lowest index, so round-off cannot flip the sign between
    two back ends or two runs.
    """
    if Phi.size == 0:
        return Phi
    a = np.abs(Phi)
    idx = np.argmax(a >= (1.0 - 1e-6) * a.max(axis=0), axis=0)
    s = np.sign(Phi[idx, np.arange(Phi.shape[1])])
    s[s == 0] = 1.0
    return Phi * s


def n_massive(M: sp.spmatrix) -> int:
    """Number of DOF with mass: the rows of ``M`` that have a nonzero entry.

    A massless DOF (a rotation without rotary inertia, a multiplier) has an empty row
    and contributes no finite eigenvalue, so a pencil ``(K, M)`` has at most this many.
    """
    M = sp.csr_matrix(M)
    M.eliminate_zeros()
    return int(np.count_nonzero(np.diff(M.indptr)))


def pencil_scale(K, M) -> float:
    """A cheap size of the spectrum of ``(K, M)``: ``max K_jj / M_jj`` over the massive DOF."""
    dK, dM = np.asarray(K.diagonal(), dtype=float), np.asarray(M.diagonal(), dtype=float)
    massive = dM > 0
    if not massive.any():
        return float(np.abs(dK).max(initial=0.0))
    return float(np.max(np.abs(dK[massive]) / dM[massive]))


def check_semidefinite(
    omega2: np.ndarray, scale: float, what: str = "K", rtol: float = RIGID_RTOL
) -> None:
    """Refuse eigenvalues of ``(K, M)`` below minus round-off: K is then indefinite.

    ``what`` names the matrix whose pencil gave ``omega2`` (K itself, a principal block
    of it, or a projection ``T'KT``): a negative eigenvalue of any of them is a negative
    Rayleigh quotient of K, which a stiffness matrix cannot have.

    ``rtol * scale`` is the round-off level (``scale``: the size of the spectrum).

    Raises
    ------
    SingularMatrixError
    """
    w = np.asarray(omega2, dtype=float)
    if w.size == 0:
        return
    scale = max(float(scale), float(np.abs(w).max()))
    if w.min() < -rtol * scale:
        raise IndefiniteError(
            f"K is not positive semi-definite: {what} has eigenvalue {w.min():.3g} "
            f"(round-off level {rtol * scale:.1g}); a stiffness matrix has no negative "
            "eigenvalue: check the element stiffnesses, their signs and the constraints"
        )


def _condensed_eigh(K: np.ndarray, M: np.ndarray, k: int | None):
    """Finite eigenpairs of ``(K, M)`` with singular ``M``, by static condensation.

    In the eigenbasis ``U = [U1, U0]`` of ``M`` (``U0``: its null space, the massless
    directions; for a lumped M, the massless DOF) the massless coordinates have no
    inertia, so ``y0 = -K00^-1 K01 y1`` and ``(K11 - K10 K00^-1 K01) y1 = w^2 D1 y1``.
    Infinite eigenvalues (one per massless direction) are dropped.
    """
    m, U = np.linalg.eigh(0.5 * (M + M.T))
    top = float(np.abs(m).max(initial=0.0))
    if top == 0.0:
        raise ModelError("M has no mass at all: every eigenvalue of the pencil is infinite")
    if m.min() < -1e3 * np.finfo(float).eps * M.shape[0] * top:
        raise SingularMatrixError(
            f"M is not positive semi-definite: it has eigenvalue {m.min():.3g}; a mass "
            "matrix has no negative eigenvalue"
        )
    heavy = m > 1e2 * np.finfo(float).eps * M.shape[0] * top
    U1, U0 = U[:, heavy], U[:, ~heavy]
    n1 = U1.shape[1]
    if k is not None and k > n1:
        raise ModelError(
            f"asked for {k} modes, but only {n1} of the {M.shape[0]} DOF carry mass "
            "(massless DOF have no finite frequency)"
        )
    Kt = U.T @ K @ U  # a dense n x n array: only tiny problems take this path
    K11, K10, K00 = Kt[np.ix_(heavy, heavy)], Kt[np.ix_(heavy, ~heavy)], Kt[np.ix_(~heavy, ~heavy)]
    try:
        c = sla.cho_factor(K00)
    except np.linalg.LinAlgError:
        raise SingularMatrixError(
            "the massless DOF are not held by stiffness (K restricted to them is singular or "
            "indefinite): a DOF without mass and stiffness has no defined motion"
        ) from None
    G = sla.cho_solve(c, K10.T)  # y0 = -G y1
    Kc = K11 - K10 @ G
    sub = None if k is None else [0, k - 1]
    w, Y1 = sla.eigh(0.5 * (Kc + Kc.T), np.diag(m[heavy]), subset_by_index=sub)
    V = U1 @ Y1 - U0 @ (G @ Y1)
    return w, V


def dense_modes(K: np.ndarray, M: np.ndarray, k: int | None = None, name: str = "K"):
    """All (or the lowest ``k``) eigenpairs of a dense symmetric pencil ``(K, M)``.

    A singular (positive semi-definite) ``M`` is handled by static condensation of its
    massless directions: only the finite eigenpairs are returned, so without ``k`` there
    are ``rank(M)`` of them.

    Returns
    -------
    omega2 : ndarray, shape (k,)
        Eigenvalues ``omega^2``, ascending.
    Phi : ndarray, shape (n, k)
        Mass-normalised eigenvectors, sign-fixed.

    Raises
    ------
    SingularMatrixError
        If K is indefinite (an eigenvalue below minus round-off).
    """
    n = K.shape[0]
    if k == 0:
        return np.zeros(0), np.zeros((n, 0))
    try:
        # the subset driver even for all n: the same LAPACK route as ever, the same bits
        w, V = sla.eigh(K, M, subset_by_index=[0, (n if k is None else k) - 1])
    except np.linalg.LinAlgError:  # M is not positive definite: massless DOF
        w, V = _condensed_eigh(K, M, k)
    check_semidefinite(w, pencil_scale(K, M), name)
    return w, fix_signs(V)


def lowest_modes(
    K: sp.spmatrix,
    M: sp.spmatrix,
    k: int,
    *,
    factor: Factor | None = None,
    solver: Solver = "auto",
    shift: float = 0.0,
    name: str = "K",
):
    """Lowest ``k`` eigenpairs of ``K phi = omega^2 M phi`` (Eq. 5 and Eq. 15 style).

    Parameters
    ----------
    K, M : sparse matrix
        Symmetric pencil; ``K - shift*M`` must be positive definite.
    k : int
        Number of modes.
    factor : Factor, optional
        A factorization of ``K - shift*M`` to reuse.
    solver : str
        Back end used if ``factor`` is not given.
    shift : float
        Spectral shift (use a negative one for singular ``K``).
    name : str
        Name of ``K`` in error messages.

    Returns
    -------
    omega2 : ndarray, shape (k,)
        Ascending eigenvalues.
    Phi : ndarray, shape (n, k)
        Mass-normalised, sign-fixed eigenvectors.
    """
    n = K.shape[0]
    if k > n:
        raise ModelError(f"asked for {k} modes of {name}, which has only {n} DOF")
    n_m = n_massive(M)
    if k > n_m:
        raise ModelError(
            f"asked for {k} modes of {name}, but only {n_m} of its {n} DOF carry mass "
            "(massless DOF have no finite frequency)"
        )
    if k == 0:
        return np.zeros(0), np.zeros((n, 0))
    with _few_threads(n, solver if factor is None else factor.backend):
        if n <= DENSE_EIG_MAX or k >= n - 1:
            return dense_modes(K.toarray(), M.toarray(), k, name=name)
        if factor is None:
            factor = factorize(K - shift * M if shift else K, solver=solver, name=name)
        # ARPACK in shift-invert mode asks for one solve per iteration (matvec on one
        # vector): that is inherent to Lanczos; about 2k + 20 solves are needed, so the
        # factorization, not the solves, dominates for subdomain-sized problems.
        v0 = np.ones(n) / np.sqrt(n)  # deterministic start vector
        w, V = spla.eigsh(
            K, k=k, M=M, sigma=shift, which="LM", OPinv=factor.linear_operator(), v0=v0, tol=1e-12
        )
    order = np.argsort(w)
    w, V = w[order], V[:, order]
    check_semidefinite(w, pencil_scale(K, M), name)
    V = V / np.sqrt(np.einsum("ij,ij->j", V, M @ V))
    return w, fix_signs(V)


def inertia(A: sp.spmatrix, solver: Solver = "auto", name: str = "A") -> tuple[int, int, int, str]:
    """Inertia of a sparse symmetric matrix from an LDL' factorization (Sylvester's law).

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        Symmetric, possibly indefinite (``K - sigma M``).
    solver : {"auto", "splu", "pardiso", "cholmod"}
        PARDISO's symmetric indefinite factor reports its inertia; SuperLU's LU gives it
        only when it pivoted on the diagonal alone (checked); CHOLMOD has no indefinite
        factor here and hands over to SuperLU. Small matrices are counted densely.

    Returns
    -------
    n_pos, n_neg, n_zero : int
        Numbers of positive, negative and (numerically) zero eigenvalues.
    backend : str
        What counted.

    Raises
    ------
    SingularMatrixError
        If ``A`` is singular to working precision (the shift sits on an eigenvalue).
    PartcbError
        If no available back end can report the inertia of this matrix.
    """
    n = A.shape[0]
    if n <= DENSE_EIG_MAX:
        ev = sla.eigvalsh(sp.csr_matrix(A).toarray())
        tol = 1e-13 * max(float(np.abs(ev).max()), 1e-300)
        n_zero, n_neg = int(np.sum(np.abs(ev) <= tol)), int(np.sum(ev < -tol))
        return n - n_zero - n_neg, n_neg, n_zero, "dense"
    if solver == "auto":
        solver = "pardiso" if "pardiso" in _BACKENDS else "splu"
    tried = []
    for backend in dict.fromkeys([solver if solver in _BACKENDS else "splu", "splu"]):
        f = Factor(A, name=name, backend=backend, definite=False)
        if "n_neg" in f.stats and f.stats["n_pos"] + f.stats["n_neg"] == n:
            return f.stats["n_pos"], f.stats["n_neg"], 0, backend
        tried.append(backend)
    raise PartcbError(
        f"no inertia for {name}: {', '.join(tried)} did not report one (SuperLU pivoted "
        "off the diagonal); install PARDISO (pip install pypardiso) for Sturm counts"
    )


def mass_shift(K: sp.spmatrix, M: sp.spmatrix) -> float:
    """A small ``alpha`` making ``K + alpha M`` positive definite for singular PSD ``K``.

    ``1e-6`` times the median diagonal ratio ``K_jj / M_jj``: far below the elastic
    spectrum, far above round-off.
    """
    d = K.diagonal() / np.maximum(M.diagonal(), np.finfo(float).tiny)
    return 1e-6 * float(np.median(d[np.isfinite(d) & (d > 0)]))


def is_rigid(omega2: np.ndarray, scale: float | None = None) -> np.ndarray:
    """Which eigenvalues are rigid-body ones: ``|omega^2| <= RIGID_RTOL * scale``.

    Parameters
    ----------
    omega2 : ndarray
        Eigenvalues ``omega^2``.
    scale : float, optional
        The size of the spectrum they belong to (default ``max |omega2|``).

    Returns
    -------
    ndarray of bool
    """
    w = np.abs(np.asarray(omega2, dtype=float))
    if scale is None:
        scale = float(w.max(initial=0.0))
    return w <= RIGID_RTOL * scale
