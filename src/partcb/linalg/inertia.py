"""Inertia of a sparse symmetric matrix (Sylvester's law), for Sturm counts."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import PartcbError, SingularMatrixError
from . import eigen
from .factor import Factor, Solver, is_available, resolve_solver

__all__ = ["inertia"]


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
        If ``A`` is singular to working precision (the shift sits on an eigenvalue), or
        the factorization perturbed a pivot (its count would be another matrix's).
    PartcbError
        If no available back end can report the inertia of this matrix.
    """
    n = A.shape[0]
    if n <= eigen.DENSE_EIG_MAX:
        ev = sla.eigvalsh(sp.csr_matrix(A).toarray())
        tol = 1e-13 * max(float(np.abs(ev).max()), 1e-300)
        n_zero, n_neg = int(np.sum(np.abs(ev) <= tol)), int(np.sum(ev < -tol))
        return n - n_zero - n_neg, n_neg, n_zero, "dense"
    solver = resolve_solver(solver, definite=False)
    tried = []
    for backend in dict.fromkeys([solver if is_available(solver) else "splu", "splu"]):
        f = Factor(A, name=name, backend=backend, definite=False)
        if "n_neg" in f.stats and f.stats["n_pos"] + f.stats["n_neg"] == n:
            if f.stats.get("n_perturbed", 0):
                # PARDISO replaced tiny pivots by 1e-8 ||A||: its count is that of another
                # matrix, and a pivot that small means a shift on or next to an eigenvalue
                raise SingularMatrixError(
                    f"{name} is numerically singular: {backend} perturbed "
                    f"{f.stats['n_perturbed']} pivots, so its inertia proves nothing"
                )
            return f.stats["n_pos"], f.stats["n_neg"], 0, backend
        tried.append(backend)
    raise PartcbError(
        f"no inertia for {name}: {', '.join(tried)} did not report one (SuperLU pivoted "
        "off the diagonal); install PARDISO (pip install pypardiso) for Sturm counts"
    )
