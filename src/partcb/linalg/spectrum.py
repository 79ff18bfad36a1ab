"""Spectrum rules: rigid-body modes, the spectrum's scale, the mass shift, eigenvector signs."""

from __future__ import annotations

import numpy as np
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
