"""Certified bounds of Ritz values from their residuals in the ``K^-1`` norm.

`ritz_residuals` makes the one solve per Ritz vector the bounds need; `ritz_bounds`
turns it into the residual, cluster (Kahan) and quadratic (Kato-Temple) bounds listed in
`partcb.certify`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import CertificateError
from ..linalg.spectrum import gap_bounds, residual_clusters
from .interior import SOLVE_CHUNK, Interior, column_chunks

__all__ = ["CHUNK", "RitzResiduals", "ritz_residuals", "ritz_bounds"]

#: Columns per chunk of the certificate's N x k temporaries.
CHUNK = 32


def _abs_entries(A: sp.spmatrix) -> sp.csr_matrix:
    """``|A|`` entrywise; a CSR ``A`` keeps its index arrays (only the values are new)."""
    if getattr(A, "format", None) != "csr":
        return abs(sp.csr_matrix(A))
    return sp.csr_matrix((np.abs(A.data), A.indices, A.indptr), shape=A.shape, copy=False)


@dataclass(frozen=True)
class RitzResiduals:
    """What the bounds need of Ritz pairs (`ritz_residuals`).

    Rayleigh quotients, round-off floors and the Gram matrix of the inverted-pencil
    residuals in the ``K^-1`` norm.
    """

    theta: np.ndarray
    sigma: float
    rho: np.ndarray
    floor: np.ndarray
    G: np.ndarray


def ritz_residuals(
    theta: np.ndarray,
    X: np.ndarray,
    interior: Interior,
    MX: np.ndarray | None = None,
    V: np.ndarray | None = None,
    Phi: np.ndarray | None = None,
) -> RitzResiduals:
    """The expensive part of `ritz_bounds` (one solve per Ritz vector), to reuse.

    Parameters are those of `ritz_bounds`.

    Returns
    -------
    RitzResiduals
    """
    theta = np.asarray(theta, dtype=float)
    k = theta.size
    sigma = interior.shift
    if np.any(theta - sigma <= 0):
        raise CertificateError("a Ritz value lies below the build's shift: K is indefinite")

    # One pass over column chunks: at 1e6 DOF and N_r = 100 every N x k array is 0.8 GB;
    # the residual R is the only one held whole (for its Gram matrix with D = K^-1 R).
    # Solve-sized chunks (an out-of-core factor is read from disk once per solve), each
    # in CHUNK-column pieces for the round-off floor's temporaries.
    # |K - sigma M| <= |K| + |sigma| |M| entrywise: the floor from the right side is a
    # little larger (safe), and |K|, |M| share K's and M's index arrays (no copies)
    Ka, Ma = _abs_entries(interior.K), _abs_entries(interior.M)
    xMx, rho, floor = np.empty(k), np.empty(k), np.empty(k)
    R = np.empty((interior.n, k), order="F")
    G = np.zeros((k, k))
    chunks = column_chunks(k, SOLVE_CHUNK)
    for J in chunks:
        XJ = X[:, J] if Phi is None else X @ Phi[:, J]  # the chunk's Ritz vectors
        MXJ = interior.M @ XJ if MX is None else MX[:, J]
        for L in column_chunks(J.stop - J.start, CHUNK):
            P = slice(J.start + L.start, J.start + L.stop)  # the piece's columns
            XL, MXL = XJ[:, L], MXJ[:, L]
            KX = interior.K @ XL - sigma * MXL
            # The quadratic bound is about the Rayleigh quotient of X; theta (from the
            # dense reduced eigen-solve) may differ from it by round-off, added back below.
            xMx[P] = np.einsum("ij,ij->j", XL, MXL)
            rho[P] = np.einsum("ij,ij->j", XL, KX) / xMx[P]
            if np.any(rho[P] <= 0):
                raise CertificateError("a Ritz vector has no positive energy: K is indefinite")
            # Round-off floor: the energies are sums of terms up to |x|'|K||x|, so theta
            # itself is only known to a few ulps of that (dominant for low modes of stiff
            # models).
            Xa = np.abs(XL)
            MXa = Ma @ Xa
            KXa = Ka @ Xa + abs(sigma) * MXa
            floor[P] = (
                16
                * np.finfo(float).eps
                * (
                    np.einsum("ij,ij->j", Xa, KXa) / (rho[P] * xMx[P])
                    + np.einsum("ij,ij->j", Xa, MXa) / xMx[P]
                )
            )
            del Xa, MXa, KXa
            # the inverted-pencil residual x sqrt(th)
            R[:, P] = MXL / np.sqrt(xMx[P]) - KX * (1.0 / rho[P] / np.sqrt(xMx[P]))
            del KX, XL, MXL
        # D = K_sigma^-1 R = (K_sigma^-1 M X - X / rho) / sqrt(x'Mx): no big difference
        D = V[:, J].copy() if V is not None else interior.solve(MXJ, interior_block=False)[0]
        del MXJ
        D -= XJ * (1.0 / rho[J])
        del XJ
        D /= np.sqrt(xMx[J])
        # G = R' K_sigma^-1 R is symmetric: its block upper triangle, J's column of it
        G[: J.stop, J] = R[:, : J.stop].T @ D
        del D
    del R, Ka, Ma
    G = G + G.T  # the diagonal blocks twice
    for J in chunks:
        G[J, J] *= 0.5
    G /= np.sqrt(np.outer(rho, rho))
    return RitzResiduals(theta, sigma, rho, floor, G)


def ritz_bounds(
    theta: np.ndarray,
    X: np.ndarray,
    interior: Interior,
    *,
    MX: np.ndarray | None = None,
    V: np.ndarray | None = None,
    proved: tuple[int, float] | None = None,
    Phi: np.ndarray | None = None,
    residuals: RitzResiduals | None = None,
) -> dict:
    """Certified bounds of the Ritz values ``theta`` with M-orthonormal Ritz vectors ``X``.

    Parameters
    ----------
    theta : ndarray, shape (k,)
        Ritz values of ``(K, M)``, ascending, ``X' K X = diag(theta)``.
    X : ndarray, shape (N, k)
        The Ritz vectors, ``X' M X = I``.
    interior : Interior
        The ``K^-1`` operator of the build.
    MX, V : ndarray, optional
        ``M X`` and ``K_sigma^-1 M X`` if already computed.
    Phi : ndarray, shape (n, k), optional
        Then ``X`` is a basis (N x n) and the Ritz vectors are ``X @ Phi``: they are formed
        a chunk of columns at a time and never held whole (a large model's certificate).
    residuals : RitzResiduals, optional
        `ritz_residuals` of these pairs, already computed (bounds again with ``proved``
        need no new solves).
    proved : (n, sigma), optional
        A passed Sturm count: exactly n exact eigenvalues lie below ``sigma``, so the
        intervals of the lowest n Ritz values hold ``lambda_1 .. lambda_n`` and
        ``lambda_{n+1} >= sigma``. The quadratic bounds of those n then use ``sigma`` as
        the gap below them and are rigorous per index. Without it they take the gap to
        the next Ritz value's interval, which assumes that no exact mode is missing
        there (what the Sturm count would prove).

    Returns
    -------
    dict
        ``error_bound`` (relative bound of ``(theta_j - lambda_j) / lambda_j``; absolute
        ``/ theta_max`` for rigid-body modes), ``linear_bound`` (the same from the residual
        bound alone, valid without the index argument), ``lower`` (certified lower bound
        of ``lambda_j``), ``eps`` (``||s_j||_{K^-1}``), ``rigid`` (bool mask),
        ``indexwise`` (True where ``proved`` made the bounds of the lowest n rigorous per
        index: only if the residual intervals of those n Ritz values lie below its
        ``sigma``; a poor Ritz value whose interval reaches above it may approximate
        ``lambda_{n+1}``, and then ``proved`` is not used).
    """
    theta = np.asarray(theta, dtype=float)
    if theta.size == 0:
        z = np.zeros(0)
        return {"error_bound": z, "linear_bound": z, "lower": z, "eps": z, "rigid": z > 0}
    r = residuals or ritz_residuals(theta, X, interior, MX, V, Phi)
    theta, sigma, G, floor = r.theta, r.sigma, r.G, r.floor
    k = theta.size
    th = r.rho
    mu = 1.0 / th
    groups, spread, eps = residual_clusters(mu, G)
    n_pr, sig_pr = proved if proved is not None else (0, None)
    if n_pr and not _below(groups, spread, mu, n_pr, r, sig_pr):
        n_pr = 0  # the count holds, but it does not tell which Ritz value is which mode
    # lambda_{n+1} >= sigma (proved): 1 / (sig_pr - sigma) in mu
    mu_pr = 1.0 / (sig_pr - sigma) if n_pr else None
    e, e_lin = gap_bounds(mu, eps, groups, spread, n_pr, mu_pr)
    out = {}
    for key, ee in (("error_bound", e), ("linear_bound", e_lin)):
        # certified lower bound of lambda_j: from the Rayleigh quotient, less round-off
        lower = (1.0 / (mu + ee)) * (1 - floor) + sigma - np.abs(theta - sigma - th)
        absolute = theta - lower
        # where no positive lower bound is proved (rigid-body modes) the bound is absolute,
        # relative to the largest reduced eigenvalue
        rigid = lower <= 0
        rel = np.empty(k)
        rel[~rigid] = absolute[~rigid] / lower[~rigid]
        rel[rigid] = absolute[rigid] / float(np.abs(theta).max())
        out[key] = rel
        if key == "error_bound":
            out["lower"] = lower
            out["rigid"] = rigid
    out["eps"] = eps
    out["indexwise"] = bool(n_pr)
    return out


def _below(groups, spread, mu, n: int, r: RitzResiduals, sigma: float) -> bool:
    """Whether the residual intervals of the ``n`` lowest Ritz values lie below ``sigma``.

    A passed Sturm count says that ``n`` exact eigenvalues lie below ``sigma``, not that
    they are the ones the lowest ``n`` Ritz values approximate: a poor Ritz vector may sit
    between an exact mode below ``sigma`` and one above, its interval holding the one
    above. The clusters' Kahan intervals are disjoint and each holds as many exact
    eigenvalues as it has members; if all of those of the lowest ``n`` lie below
    ``sigma`` (in ``lambda``), the count makes them ``lambda_1 .. lambda_n`` in order.
    A cluster that straddles ``n`` is handled by the caller (no gap below it).
    """
    for c, g in enumerate(groups):
        if g.min() >= n:
            break
        inner = mu[g].min() - spread[c]  # the interval's end nearest sigma, in 1 / lambda
        if inner <= 0:
            return False
        top = (
            (1.0 + r.floor[g].max()) / inner
            + r.sigma
            + np.abs(r.theta[g] - r.sigma - r.rho[g]).max()
        )
        if not top < sigma:
            return False
    return True
