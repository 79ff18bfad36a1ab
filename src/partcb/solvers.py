"""Linear-algebra back ends: sparse factorizations and eigen-solves.

One factorization backend is chosen once and used everywhere (global ``K_oo`` and the
subdomain blocks). ``splu`` always works; faster back ends slot in through
`factorize`'s ``solver`` argument.
"""

from __future__ import annotations

import warnings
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


class SingularMatrixError(PartcbError, ArithmeticError):
    """A matrix that must be positive definite is singular or indefinite."""


class Factor:
    """A factorization of a sparse symmetric matrix with block solves.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        The matrix; must be symmetric positive definite.
    name : str
        Its name, for error messages.
    """

    backend = "splu"

    def __init__(self, A: sp.spmatrix, name: str = "A") -> None:
        self.n = A.shape[0]
        self.name = name
        with warnings.catch_warnings():
            warnings.simplefilter("error", spla.MatrixRankWarning)
            try:
                self._lu = spla.splu(
                    sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True}
                )
            except (RuntimeError, spla.MatrixRankWarning) as exc:
                raise SingularMatrixError(f"{name} is singular: {exc}") from None
        u = np.abs(self._lu.U.diagonal())
        if u.size and (u.min() <= 1e-13 * u.max() or not np.all(np.isfinite(u))):
            raise SingularMatrixError(
                f"{name} is singular to working precision (pivot ratio {u.min() / u.max():.1e})"
            )

    @property
    def factor_nnz(self) -> int:
        """Number of stored entries of the factor(s)."""
        return int(self._lu.L.nnz + self._lu.U.nnz)

    def solve(self, B: np.ndarray) -> np.ndarray:
        """Solve ``A X = B`` for a vector or a block of right-hand sides."""
        B = np.asarray(B, dtype=float)
        if B.shape[0] != self.n:
            raise ValueError(f"right-hand side has {B.shape[0]} rows, {self.name} has {self.n}")
        if B.size == 0:
            return np.zeros(B.shape)
        return self._lu.solve(np.asfortranarray(B))

    def linear_operator(self) -> spla.LinearOperator:
        """``A^-1`` as a LinearOperator (for ARPACK's ``OPinv``)."""
        return spla.LinearOperator((self.n, self.n), matvec=self.solve, matmat=self.solve)


_BACKENDS: dict[str, type[Factor]] = {"splu": Factor}


def available_solvers() -> list[str]:
    """Names of the factorization back ends usable here, fastest first."""
    return [s for s in ("pardiso", "cholmod", "splu") if s in _BACKENDS]


def factorize(A: sp.spmatrix, solver: Solver = "auto", name: str = "A") -> Factor:
    """Factorize a sparse symmetric positive definite matrix.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
    solver : {"auto", "splu", "pardiso", "cholmod"}
        Back end; ``"auto"`` takes the fastest available.
    name : str
        Name of the matrix in error messages.

    Returns
    -------
    Factor
        Object with ``solve(B)`` for one or many right-hand sides.

    Raises
    ------
    SingularMatrixError
        If ``A`` is singular.
    """
    if solver == "auto":
        solver = available_solvers()[0]  # type: ignore[assignment]
    if solver not in ("splu", "pardiso", "cholmod"):
        raise ModelError(f"unknown solver {solver!r}; choose from auto, splu, pardiso, cholmod")
    cls = _BACKENDS.get(solver)
    if cls is None:
        warnings.warn(
            f"solver {solver!r} is not installed; falling back to splu",
            RuntimeWarning,
            stacklevel=2,
        )
        cls = Factor
    return cls(A, name=name)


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
