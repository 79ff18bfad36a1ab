"""SuiteSparse CHOLMOD through ``scikit-sparse``: supernodal Cholesky (definite only)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import PartcbError, SingularMatrixError
from . import superlu
from .backend import Backend, Built, check_pivots

__all__ = ["BACKEND", "build"]


def build(A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None) -> Built:
    """CHOLMOD supernodal Cholesky; an indefinite matrix goes to SuperLU (`Build`)."""
    from sksparse.cholmod import CholmodError, CholmodNotPositiveDefiniteError, cholesky

    if not definite:  # Cholesky only: an indefinite matrix goes to LU
        return superlu.build(A, name, definite=False, stats=stats)

    A = sp.csc_matrix(A, dtype=np.float64)
    try:
        f = cholesky(A, mode="supernodal")  # uses the lower triangle
    except CholmodNotPositiveDefiniteError:
        raise SingularMatrixError(f"{name} is not positive definite (CHOLMOD)") from None
    except CholmodError as exc:
        raise PartcbError(f"CHOLMOD failed on {name}: {exc}") from None
    check_pivots(f.D(), name)

    def solve(B: np.ndarray) -> np.ndarray:
        return f.solve_A(B)

    # L() copies the supernodal factor into a simplicial one: compute it only when asked
    return solve, lambda: int(f.L().nnz), None


BACKEND = Backend(
    "cholmod",
    build,
    requires=("sksparse",),
    install="pip install 'scikit-sparse<0.5'",
    indefinite=False,
)
