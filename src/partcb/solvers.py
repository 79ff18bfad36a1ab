"""Linear-algebra back ends: sparse factorizations and eigen-solves.

One factorization backend is chosen once and used everywhere (global ``K_oo`` and the
subdomain blocks):

- ``"pardiso"``: Intel MKL PARDISO through ``pypardiso``, in symmetric positive definite
  mode (``mtype=2``, upper triangle in CSR), one solver instance (handle) per `Factor`;
- ``"cholmod"``: SuiteSparse CHOLMOD through ``scikit-sparse`` (supernodal Cholesky);
- ``"splu"``: scipy's SuperLU, the fallback that always works (slow on large 3-D models).

``"auto"`` takes the first available in that order. Every back end solves a block of
right-hand sides in one call and raises `SingularMatrixError` on a singular or
indefinite matrix, which the free-free detection of `partcb.reduction` relies on.
"""

from __future__ import annotations

import ctypes
import importlib.util
import warnings
import weakref
from collections.abc import Callable
from typing import Literal

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .model import ModelError, PartcbError

__all__ = [
    "SingularMatrixError",
    "Factor",
    "factorize",
    "available_solvers",
    "lowest_modes",
    "dense_modes",
    "fix_signs",
]

Solver = Literal["auto", "splu", "pardiso", "cholmod"]

#: Below this size an eigen-problem is solved densely (LAPACK is faster and exact there).
DENSE_EIG_MAX = 600

#: A pivot below this fraction of the largest one means "singular to working precision".
PIVOT_RTOL = 1e-13


class SingularMatrixError(PartcbError, ArithmeticError):
    """A matrix that must be positive definite is singular or indefinite."""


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


def _build_splu(A: sp.spmatrix, name: str) -> _Built:
    with warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        try:
            lu = spla.splu(
                sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True}
            )
        except (RuntimeError, spla.MatrixRankWarning) as exc:
            raise SingularMatrixError(f"{name} is singular: {exc}") from None
    # SuperLU may pivot off the diagonal, so only |U_ii| means something here.
    _check_pivots(np.abs(lu.U.diagonal()), name)

    def solve(B: np.ndarray) -> np.ndarray:
        return lu.solve(np.asfortranarray(B))

    return solve, lambda: int(lu.L.nnz + lu.U.nnz), None


def _build_pardiso(A: sp.spmatrix, name: str) -> _Built:
    from pypardiso.pardiso_wrapper import PyPardisoError, PyPardisoSolver

    n = A.shape[0]
    diag = A.diagonal()
    if not np.all(diag > 0):  # SPD needs a positive diagonal; PARDISO needs it stored
        raise SingularMatrixError(f"{name} is not positive definite: a diagonal entry is <= 0")
    U = sp.triu(A, format="csr").astype(np.float64)
    U.sort_indices()
    # A solver object per Factor: pypardiso's module-level spsolve shares one handle, so
    # two live factorizations through it would overwrite each other.
    ps = PyPardisoSolver(mtype=2)
    ip = ps.iparm
    ip[0] = 1  # use the values below, not PARDISO's defaults for everything
    ip[1] = 2  # nested-dissection ordering (METIS)
    ip[9] = 13  # pivot perturbation 1e-13 (not used by mtype 2, set for completeness)
    ip[17] = -1  # report the factor's nonzeros in iparm[17]
    ip[55] = 1  # allow pardiso_getdiag (pivots, for the singularity test)
    try:
        ps.factorize(U)  # phase 12: analysis + numerical factorization
    except PyPardisoError as exc:
        ps.free_memory(everything=True)
        if exc.value == -4:  # zero or negative pivot: not positive definite
            raise SingularMatrixError(f"{name} is not positive definite (PARDISO -4)") from None
        if exc.value == -2:
            raise MemoryError(f"PARDISO ran out of memory factorizing {name}") from None
        raise PartcbError(f"PARDISO failed on {name} with error {exc.value}") from None
    ps.remove_stored_factorization()  # pypardiso keeps a copy of A to detect re-use
    nnz = int(ps.iparm[17])
    df, da, err = np.zeros(n), np.zeros(n), ctypes.c_int32(0)
    ps.libmkl.pardiso_getdiag(
        ps.pt.ctypes.data_as(ctypes.c_void_p),
        df.ctypes.data_as(ctypes.c_void_p),
        da.ctypes.data_as(ctypes.c_void_p),
        ctypes.byref(ctypes.c_int32(1)),
        ctypes.byref(err),
    )
    if err.value == 0:  # the LDL' pivots of the Cholesky factor
        try:
            _check_pivots(df, name)
        except SingularMatrixError:
            ps.free_memory(everything=True)
            raise

    def solve(B: np.ndarray) -> np.ndarray:
        # phase 33 (solve + refinement) on the stored factor; the whole block in one call
        ps.set_phase(33)
        X = ps._call_pardiso(U, np.asfortranarray(B))
        return X

    return solve, nnz, lambda: ps.free_memory(everything=True)


def _build_cholmod(A: sp.spmatrix, name: str) -> _Built:
    from sksparse.cholmod import CholmodError, CholmodNotPositiveDefiniteError, cholesky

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

    def __init__(self, A: sp.spmatrix, name: str = "A", backend: str = "splu") -> None:
        if A.shape[0] != A.shape[1]:
            raise ModelError(f"{name} must be square, got shape {A.shape}")
        self.n = A.shape[0]
        self.name = name
        self.backend = backend
        self._solve, self._nnz, release = _BACKENDS[backend](A, name)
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
_BACKENDS: dict[str, Callable[[sp.spmatrix, str], _Built]] = {"splu": _build_splu}
if _installed("pypardiso"):
    _BACKENDS["pardiso"] = _build_pardiso
if _installed("sksparse"):
    _BACKENDS["cholmod"] = _build_cholmod


def available_solvers() -> list[str]:
    """Names of the factorization back ends usable here, fastest first."""
    return [s for s in ("pardiso", "cholmod", "splu") if s in _BACKENDS]


def factorize(A: sp.spmatrix, solver: Solver = "auto", name: str = "A") -> Factor:
    """Factorize a sparse symmetric positive definite matrix.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
    solver : {"auto", "splu", "pardiso", "cholmod"}
        Back end; ``"auto"`` takes the fastest available (pardiso, cholmod, splu). A
        back end that is not installed falls back to splu with a `RuntimeWarning`.
    name : str
        Name of the matrix in error messages.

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
    if solver not in ("splu", "pardiso", "cholmod"):
        raise ModelError(f"unknown solver {solver!r}; choose from auto, splu, pardiso, cholmod")
    if solver not in _BACKENDS:
        extra = {"pardiso": "pip install pypardiso", "cholmod": "pip install 'scikit-sparse<0.5'"}
        warnings.warn(
            f"solver {solver!r} is not installed ({extra[solver]}); falling back to splu",
            RuntimeWarning,
            stacklevel=2,
        )
        solver = "splu"
    return Factor(A, name=name, backend=solver)


def fix_signs(Phi: np.ndarray) -> np.ndarray:
    """Make each column's largest-magnitude entry positive (determinism of eigenvectors)."""
    if Phi.size == 0:
        return Phi
    idx = np.argmax(np.abs(Phi), axis=0)
    s = np.sign(Phi[idx, np.arange(Phi.shape[1])])
    s[s == 0] = 1.0
    return Phi * s


def dense_modes(K: np.ndarray, M: np.ndarray, k: int | None = None):
    """All (or the lowest ``k``) eigenpairs of a dense symmetric pencil ``(K, M)``.

    Returns
    -------
    omega2 : ndarray, shape (k,)
        Eigenvalues ``omega^2``, ascending.
    Phi : ndarray, shape (n, k)
        Mass-normalised eigenvectors, sign-fixed.
    """
    n = K.shape[0]
    k = n if k is None else k
    if k == 0:
        return np.zeros(0), np.zeros((n, 0))
    try:
        w, V = sla.eigh(K, M, subset_by_index=[0, k - 1])
    except np.linalg.LinAlgError as exc:
        raise SingularMatrixError(f"mass matrix is not positive definite: {exc}") from None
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
    if k == 0:
        return np.zeros(0), np.zeros((n, 0))
    if n <= DENSE_EIG_MAX or k >= n - 1:
        return dense_modes(K.toarray(), M.toarray(), k)
    if factor is None:
        factor = factorize(K - shift * M if shift else K, solver=solver, name=name)
    v0 = np.ones(n) / np.sqrt(n)  # deterministic start vector
    w, V = spla.eigsh(
        K, k=k, M=M, sigma=shift, which="LM", OPinv=factor.linear_operator(), v0=v0, tol=1e-12
    )
    order = np.argsort(w)
    w, V = w[order], V[:, order]
    V = V / np.sqrt(np.einsum("ij,ij->j", V, M @ V))
    return w, fix_signs(V)
