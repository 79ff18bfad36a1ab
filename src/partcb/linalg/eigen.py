"""Eigen-solves of symmetric pencils ``(K, M)``: dense (LAPACK) and sparse (ARPACK)."""

from __future__ import annotations

import contextlib
import logging
from typing import Literal

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import IndefiniteError, ModelError, SingularMatrixError
from .factor import Factor, Solver, factorize, is_available, resolve_solver
from .pardiso import load_mkl_rt
from .spectrum import (
    RIGID_RTOL,
    check_semidefinite,
    fix_signs,
    mass_shift,
    n_massive,
    pencil_scale,
)

__all__ = [
    "DENSE_EIG_MAX",
    "SINGLE_THREAD_MAX",
    "dense_modes",
    "factor_with_mass_shift",
    "looks_singular",
    "lowest_modes",
]

_log = logging.getLogger(__name__)

#: Below this size an eigen-problem is solved densely (LAPACK is faster and exact there).
DENSE_EIG_MAX = 600

#: Eigen-problems up to this size run on one BLAS/MKL thread. Their one-vector solves
#: and ARPACK's small vector operations gain nothing from threads, and the spinning
#: thread pools of OpenBLAS (ARPACK) and MKL (PARDISO) fighting over two cores made the
#: subdomain stage 4-6x slower (measured on 1e4-1e5 DOF lattices).
SINGLE_THREAD_MAX = 50_000


def _few_threads(n: int, solver: str):
    """A context running an eigen-problem of order ``n`` on one thread if it is small."""
    if n > SINGLE_THREAD_MAX:
        return contextlib.nullcontext()
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is optional
        return contextlib.nullcontext()
    if resolve_solver(solver) == "pardiso" and is_available("pardiso"):
        load_mkl_rt()  # threadpoolctl can only limit libraries already loaded
    return threadpool_limits(limits=1)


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


def looks_singular(F: Factor, K: sp.spmatrix, M: sp.spmatrix) -> bool:
    """Whether the factor ``F`` of ``K`` hides a (near-)null vector of ``(K, M)``.

    Two steps of inverse iteration: a null vector dominates at once if ``K`` is singular
    even when the factorization swallowed the zero pivot as round-off. Singular means a
    Rayleigh quotient rigid by the one rule (below ``RIGID_RTOL * pencil_scale``).
    """
    if K.shape[0] == 0:
        return False
    x = np.ones(K.shape[0]) + np.linspace(0, 1, K.shape[0])
    for _ in range(2):
        x = F.solve(M @ x)
        nrm = np.sqrt(x @ (M @ x))
        if not np.isfinite(nrm) or nrm == 0:
            return True
        x /= nrm
    lam = float(x @ (K @ x))
    return lam < RIGID_RTOL * pencil_scale(K, M)  # rigid by the one rule (or below)


def factor_with_mass_shift(
    K: sp.spmatrix,
    M: sp.spmatrix,
    *,
    solver: Solver = "auto",
    shift: float | Literal["auto"] = "auto",
    name: str = "K",
    probe: bool = False,
) -> tuple[Factor, float]:
    """A factor of ``K - shift M``; ``shift="auto"``: of ``K``, or mass-shifted if singular.

    The one "singular, so shift by the mass and retry" rule: a singular positive
    semi-definite ``K`` (free-free structure, floating subdomain) is factored as
    ``K + alpha M`` with ``alpha = mass_shift(K, M)``, i.e. ``shift = -alpha``.

    Parameters
    ----------
    K, M : sparse matrix
        Symmetric pencil.
    solver : str
        Factorization back end.
    shift : float or "auto"
        A given shift, or ``"auto"``.
    name : str
        Name of ``K`` in error messages (the shifted one is ``name + " + alpha M"``).
    probe : bool
        With ``"auto"``, also test a factor of ``K`` that succeeded by `looks_singular`.

    Returns
    -------
    factor : Factor
        Of ``K - shift M``.
    shift : float
        The shift used (0.0 or ``-alpha`` with ``"auto"``).

    Raises
    ------
    SingularMatrixError
        If ``K - shift M`` does not factor (``"auto"``: even after the mass shift).
    """
    if shift != "auto":
        return factorize(K - shift * M if shift else K, solver=solver, name=name), float(shift)
    try:
        F = factorize(K, solver=solver, name=name)
        if not (probe and looks_singular(F, K, M)):
            return F, 0.0
    except IndefiniteError:
        raise  # indefinite, not singular: no shift helps
    except SingularMatrixError:
        pass
    alpha = mass_shift(K, M)
    return factorize(K + alpha * M, solver=solver, name=f"{name} + alpha M"), -alpha


def lowest_modes(
    K: sp.spmatrix,
    M: sp.spmatrix,
    k: int,
    *,
    factor: Factor | None = None,
    solver: Solver = "auto",
    shift: float | Literal["auto"] = 0.0,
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
    shift : float or "auto"
        Spectral shift (a negative one for singular ``K``); ``"auto"``: none, or the
        mass shift of `factor_with_mass_shift` if ``K`` is singular (with ``factor``
        given, ``"auto"`` means 0).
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
            _log.debug("lowest %d modes of %s (n = %d): dense", k, name, n)
            return dense_modes(K.toarray(), M.toarray(), k, name=name)
        _log.debug("lowest %d modes of %s (n = %d): shift-invert Lanczos", k, name, n)
        if factor is None:
            factor, shift = factor_with_mass_shift(K, M, solver=solver, shift=shift, name=name)
        elif shift == "auto":
            shift = 0.0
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
