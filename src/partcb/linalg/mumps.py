"""MUMPS over MPI (`partcb.mpi`): the factor distributed over the ranks of ``mpirun -n P``.

Registered when ``mpi4py`` and ``pymumps`` are installed, never chosen by ``"auto"`` (it
needs the launcher), and used for ``K_oo`` and other global matrices only: the many small
subdomain factorizations stay on a local back end (`partcb.linalg.local_solver`).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from ..errors import SingularMatrixError
from .backend import PIVOT_RTOL, Backend, Built, ooc_budget

__all__ = ["BACKEND", "build"]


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


def build(A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None) -> Built:
    """MUMPS over the MPI ranks, with a test solve for SYM=1's missing pivots (`Build`)."""
    from ..mpi.mumps import MumpsFactor
    from ..mpi.session import release

    if definite and not np.all(A.diagonal() > 0):  # SPD: a positive, stored diagonal
        raise SingularMatrixError(f"{name} is not positive definite: a diagonal entry is <= 0")
    ooc_mb = ooc_budget()
    f = MumpsFactor(A, name, definite=definite, out_of_core=ooc_mb is not None)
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
    return f.solve, f.factor_nnz, functools.partial(release, f.fid)


BACKEND = Backend(
    "mumps",
    build,
    # found, not imported: MPI starts on use
    requires=("mpi4py", "mumps"),
    install="mpi4py and pymumps: apt-get install libmumps-dev openmpi-bin; "
    "pip install 'partcb[mpi]'",
    distributed=True,
)
