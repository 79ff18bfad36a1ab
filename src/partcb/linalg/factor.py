"""The Factor, the registry of back ends and the choice among them (``solver="auto"``).

Adding a back end: a module of this package defining ``BACKEND = Backend(...)``
(`partcb.linalg.backend`) and its line in `REGISTRY` below.
"""

from __future__ import annotations

import logging
import time
import warnings
import weakref
from typing import Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import MissingExtraError, ModelError, PartcbWarning, option
from . import cholmod, mumps, pardiso, superlu
from .backend import Backend, Build, installed

__all__ = [
    "Factor",
    "factorize",
    "available_solvers",
    "is_available",
    "local_solver",
    "resolve_solver",
    "REGISTRY",
    "BACKEND_NAMES",
    "DISTRIBUTED_NAMES",
    "SOLVER_NAMES",
]

#: Every back end, fastest first: ``"auto"`` takes the first installed local one.
REGISTRY: tuple[Backend, ...] = (
    pardiso.BACKEND,
    cholmod.BACKEND,
    superlu.BACKEND,
    mumps.BACKEND,
)

Solver = Literal["auto", "splu", "pardiso", "cholmod", "mumps"]

#: The local factorization back ends, fastest first (``"auto"`` takes the first installed).
BACKEND_NAMES: tuple[str, ...] = tuple(b.name for b in REGISTRY if not b.distributed)

#: Back ends whose factor is spread over MPI ranks: chosen by name only, never by "auto".
DISTRIBUTED_NAMES: tuple[str, ...] = tuple(b.name for b in REGISTRY if b.distributed)

#: What ``solver=`` / ``--solver`` accept.
SOLVER_NAMES: tuple[str, ...] = ("auto", *BACKEND_NAMES, *DISTRIBUTED_NAMES)

_log = logging.getLogger(__name__)

#: Back ends installed in this environment, name -> builder.
_BACKENDS: dict[str, Build] = {
    b.name: b.build for b in REGISTRY if all(installed(m) for m in b.requires)
}


def local_solver(solver: str) -> str:
    """The back end for a local (one-process) factorization when ``solver`` is asked for.

    The subdomain eigen-solves factor many small matrices and make one solve per Lanczos
    step: a distributed factor gains nothing there, and they may run on Dask workers that
    are no MPI ranks. A distributed back end therefore hands them to ``"auto"``.
    """
    return "auto" if solver in DISTRIBUTED_NAMES else solver


def is_available(solver: str) -> bool:
    """Whether back end ``solver`` is installed here (a distributed one included)."""
    return solver in _BACKENDS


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
        t0 = time.perf_counter()
        self._solve, self._nnz, release = _BACKENDS[backend](A, name, definite, self.stats)
        if release is not None:
            weakref.finalize(self, release)
        _log.debug(
            "factorized %s (n = %d, %s%s) in %.3f s",
            name,
            self.n,
            backend,
            "" if definite else ", indefinite",
            time.perf_counter() - t0,
        )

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


def available_solvers() -> list[str]:
    """Names of the factorization back ends usable here, fastest first."""
    return [s for s in BACKEND_NAMES if s in _BACKENDS]


def resolve_solver(solver: str, *, definite: bool = True) -> str:
    """The back end ``solver`` stands for: the one rule of ``"auto"``.

    ``"auto"`` is the first installed local back end, fastest first (`available_solvers`:
    pardiso, cholmod, splu); for an indefinite matrix (``definite=False``) the first of
    them that factors one itself (pardiso, splu: CHOLMOD hands it to SuperLU). Any other
    name is returned as it is (`factorize` checks it).
    """
    if solver != "auto":
        return solver
    indefinite = {b.name for b in REGISTRY if b.indefinite}
    return next(s for s in available_solvers() if definite or s in indefinite)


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
    solver = resolve_solver(solver)  # type: ignore[assignment]
    if solver not in BACKEND_NAMES + DISTRIBUTED_NAMES:
        raise ModelError(f"unknown solver {solver!r}; choose from {', '.join(SOLVER_NAMES)}")
    install = {b.name: b.install for b in REGISTRY}
    if solver in DISTRIBUTED_NAMES and solver not in _BACKENDS:
        # no silent fallback: under mpirun every rank would then do the whole job alone
        raise MissingExtraError(
            f"{option('solver', solver)} needs {install[solver]}", param="solver"
        )
    if solver not in _BACKENDS:
        warnings.warn(
            PartcbWarning(
                f"{option('solver', solver)} is not installed ({install[solver]}); falling "
                "back to splu",
                param="solver",
            ),
            stacklevel=2,
        )
        solver = "splu"
    return Factor(A, name=name, backend=solver, definite=definite)
