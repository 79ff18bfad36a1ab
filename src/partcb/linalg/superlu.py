"""SuperLU (scipy): the factorization back end that always works (slow on large 3-D models)."""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SingularMatrixError
from .backend import PIVOT_RTOL, Backend, Built, check_pivots

__all__ = ["BACKEND", "build"]


def build(A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None) -> Built:
    """SuperLU LU with symmetric mode; the pivot signs give definiteness and inertia (`Build`)."""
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
        check_pivots(_diagonal_lu_pivots(A, name), name)
    if stats is not None and diagonal:
        # diagonal pivots only: P A P' = L U = L D L' with D = diag(U), so the signs of U_ii
        # are the inertia (Sylvester); after an off-diagonal pivot they are not
        stats.update(n_pos=int(np.sum(u > 0)), n_neg=int(np.sum(u < 0)), n_perturbed=0)
    # With diagonal pivoting only (perm_r == perm_c) U_ii are the LDL' pivots, whose
    # signs tell definiteness; after an off-diagonal pivot only |U_ii| means something.
    if definite:
        check_pivots(u if diagonal else np.abs(u), name)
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


BACKEND = Backend("splu", build)
