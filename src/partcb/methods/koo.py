"""The K_oo stage of the partitioned build: one factorization of K without the retained DOF.

`factor_K_oo` factors ``K_oo`` and, where it is singular (floating subdomains with
``free_free="auto"``), factors ``K_oo + alpha M_oo`` and finds the zero-energy modes
``Z``; `solve_K_oo` applies ``K_oo^-1`` with those modes solved by inertia relief.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import FreeFreeError, IndefiniteError, SingularMatrixError, option
from ..linalg import (
    Factor,
    factor_with_mass_shift,
    lowest_modes,
    mass_shift,
)

__all__ = ["MAX_NULL", "NULL_SHIFT_RTOL", "factor_K_oo", "solve_K_oo"]


#: Most zero-energy modes of K_oo searched for (6 per floating piece); more means mechanisms.
MAX_NULL = 64

#: A mode of K_oo below this fraction of the mass shift ``alpha`` goes into the null space
#: ``Z`` (solved by inertia relief). Not the rigid-mode rule (`partcb.linalg.is_rigid`):
#: the shifted solve refines by ``alpha / (w + alpha)`` per step, so a mode far below the
#: shift is one the refinement cannot resolve, whatever the spectrum's scale. (With the
#: rigid-mode rule instead, a K_oo mode at 2.7e-11 of the scale left the 240-DOF solve
#: for T stopped at relative residual 1.0.)
NULL_SHIFT_RTOL = 1e-3


def factor_K_oo(K_oo, M_oo, solver: str, free_free: str):
    """Factor ``K_oo``; detect singularity (rigid-body motion left free by the retained DOF).

    Returns ``(factor, Z, shift)`` where ``Z`` is an ``M_oo``-orthonormal basis of the
    null space of ``K_oo`` (empty if it is non-singular) and ``factor`` is of
    ``K_oo - shift M_oo``.
    """
    try:
        # singular (free-free) K_oo is positive definite once shifted; indefinite is not
        F, shift = factor_with_mass_shift(K_oo, M_oo, solver=solver, name="K_oo", probe=True)
    except SingularMatrixError:
        raise IndefiniteError(
            "K is not positive semi-definite: K_oo (K without the retained DOF) stays "
            f"singular or indefinite after a mass shift alpha = {mass_shift(K_oo, M_oo):.3g}; "
            "a stiffness matrix has no negative eigenvalue: check the element stiffnesses, "
            "their signs and the constraints"
        ) from None
    if shift == 0.0:
        return F, np.zeros((K_oo.shape[0], 0)), 0.0
    if free_free == "error":
        raise FreeFreeError(
            "K_oo (K without the retained DOF) is singular: the retained DOF do not restrain "
            f"every rigid-body motion (a free-free structure). Use {option('free_free', 'auto')} "
            "for a mass-shifted factorization with rigid-body modes kept.",
            param="free_free",
        )
    # 6 rigid-body modes per free piece: retained DOF that cut the structure into several
    # floating pieces leave more, so ask for more modes until a non-null one shows up
    n = K_oo.shape[0]
    k = min(7, n - 1)
    while True:
        w, V = lowest_modes(K_oo, M_oo, k, factor=F, shift=shift)
        null = np.abs(w) < NULL_SHIFT_RTOL * -shift
        if not null.all() or k >= n - 1:
            break
        if k >= MAX_NULL:  # asking for more would end in a dense solve of all of K_oo
            raise FreeFreeError(
                f"K_oo has more than {MAX_NULL} zero-energy modes: the model has "
                "mechanisms (unrestrained DOF), not only rigid-body motion"
            )
        k = min(2 * k, n - 1, MAX_NULL + 1)
    Z = V[:, null]
    return F, Z, shift


def solve_K_oo(F: Factor, K_oo, M_oo, Z: np.ndarray, shift: float, R: np.ndarray) -> np.ndarray:
    """``K_oo^-1 R``; for singular ``K_oo`` the M-orthogonal pseudo-solution of ``P R``.

    With a null space ``Z`` the right-hand side is made consistent by inertia relief
    (``P = I - M Z Z'``) and solved by iterative refinement on the shifted factor.
    """
    if Z.shape[1] == 0 and shift == 0.0:
        return F.solve(R)
    R = R - M_oo @ (Z @ (Z.T @ R))
    X = np.zeros_like(R)
    nrm = np.linalg.norm(R, axis=0)
    nrm[nrm == 0] = 1.0
    prev = np.inf
    for _ in range(100):
        res = R - K_oo @ X
        err = float(np.max(np.linalg.norm(res, axis=0) / nrm))
        # stop at 1e-13 or where round-off stalls the refinement (K_oo Z is only ~0)
        if err < 1e-13 or (err > 0.5 * prev and err < 1e-8):
            break
        prev = err
        X += F.solve(res)
        X -= Z @ (Z.T @ (M_oo @ X))
    else:
        warnings.warn(
            f"shifted solve for T stopped at relative residual {err:.1e}",
            RuntimeWarning,
            stacklevel=3,
        )
    return X
