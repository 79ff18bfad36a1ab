"""Spectrum rules: rigid-body modes, scale, mass shift, signs, Ritz values' residual bounds."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import IndefiniteError

__all__ = [
    "RIGID_RTOL",
    "fix_signs",
    "n_massive",
    "pencil_scale",
    "check_semidefinite",
    "mass_shift",
    "is_rigid",
    "residual_clusters",
    "gap_bounds",
]

#: An eigenvalue is rigid-body (zero) when ``|omega^2| <= RIGID_RTOL * max |omega^2|``:
#: the round-off level of a symmetric eigen-solve, not a physical cut-off, so a soft
#: genuine mode beside a very stiff local one stays elastic (rigid-body modes of
#: partcb's ROMs come out at ~1e-16 of the largest).
RIGID_RTOL = 1e-12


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


def residual_clusters(
    mu: np.ndarray, G: np.ndarray
) -> tuple[list[np.ndarray], list[float], np.ndarray]:
    """The Ritz values' residual intervals, their clusters and each cluster's Kahan bound.

    Parameters
    ----------
    mu : ndarray, shape (k,)
        Ritz values of a self-adjoint operator, descending.
    G : ndarray, shape (k, k)
        Gram matrix of their residuals (in the operator's inner product).

    Returns
    -------
    groups : list of ndarray
        Runs of consecutive indices whose intervals ``mu_j +- ||s_j||`` overlap.
    spread : list of float
        Each run's block residual norm ``||S_c||_2``: the interval of that width around
        every member holds as many exact eigenvalues as the run has members (Kahan).
    eps : ndarray, shape (k,)
        The residual norms ``||s_j||``.
    """
    eps = np.sqrt(np.clip(np.diag(G), 0.0, None))
    lo, hi = mu - eps, mu + eps
    groups, start = [], 0
    for j in range(1, mu.size):
        if hi[j] < lo[j - 1]:  # disjoint from the run above it
            groups.append(np.arange(start, j))
            start = j
    if mu.size:
        groups.append(np.arange(start, mu.size))
    spread = [float(np.sqrt(max(sla.eigvalsh(G[np.ix_(g, g)])[-1], 0.0))) for g in groups]
    return groups, spread, eps


def gap_bounds(
    mu: np.ndarray,
    eps: np.ndarray,
    groups: list[np.ndarray],
    spread: list[float],
    n_proved: int = 0,
    mu_proved: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Absolute bounds of Ritz values ``mu`` (descending): Kato-Temple where a gap is known.

    Each cluster's members get ``min(s, s^2 / gap)`` (``s`` its Kahan bound, the gap to
    the neighbouring clusters' intervals), or ``s`` where no gap is known: below the
    lowest cluster, or inside a proof that ends within a cluster.

    Parameters
    ----------
    mu, eps, groups, spread
        As `residual_clusters` returns them.
    n_proved : int
        A count proves that exactly ``n_proved`` exact eigenvalues lie above
        ``mu_proved``: the gap below the cluster that ends at index ``n_proved - 1`` is to
        ``mu_proved``.
    mu_proved : float, optional
        The proven separation (with ``n_proved``).

    Returns
    -------
    bound, linear : ndarray, shape (k,)
        The bounds with gaps, and the Kahan bounds alone.
    """
    lo, hi = mu - eps, mu + eps
    e, e_lin = np.empty(mu.size), np.empty(mu.size)
    for c, idx in enumerate(groups):
        s = spread[c]
        e_lin[idx] = s
        up = np.inf if c == 0 else lo[groups[c - 1]].min() - mu[idx].max()
        if idx.min() < n_proved <= idx.max():
            down = -np.inf  # the proof ends inside the cluster: no gap known
        elif n_proved and idx.max() == n_proved - 1:
            down = mu[idx].min() - mu_proved
        elif c + 1 < len(groups):
            down = mu[idx].min() - hi[groups[c + 1]].max()
        else:
            down = -np.inf  # the lowest cluster: nothing proves a gap below it
        gap = min(up, down)
        e[idx] = min(s, s**2 / gap) if gap > 0 else s
    return e, e_lin
