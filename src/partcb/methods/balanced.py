"""Balanced truncation of the complete model's first-order form (python-control, slycot).

It has no second-order Ritz basis: the result is a first-order ROM, for models of at
most `BALANCED_MAX_DOF` DOF.
"""

from __future__ import annotations

import time
from concurrent.futures import Executor

import numpy as np
import scipy.linalg as sla

from ..errors import ModelError, require
from ..model import StructuralModel
from ..partition import Partition
from ..rom import StateSpaceROM
from .modal import DEFAULT_XI, check_total, full_state_space

__all__ = ["BALANCED_MAX_DOF", "balanced_model", "balancing", "pole_omega2"]

#: Largest model (DOF) balanced truncation is run on: its first-order model has 2N
#: states and the dense Gramians cost O((2N)^3). Measured here (2 cores, slycot ab09ad
#: via ``control.balred`` plus ``control.hsvd``): 168 states 1.2 s, 594 states 1.5 s,
#: 1026 states 5.7 s, 1566 states 23 s.
BALANCED_MAX_DOF = 1000


def balancing(A: np.ndarray) -> np.ndarray:
    """Diagonal similarity scaling ``s`` that balances ``A`` (powers of 2, no round-off).

    ``diag(s)^-1 A diag(s)`` has rows and columns of comparable norm
    (`scipy.linalg.matrix_balance`, no permutation). In the modal state
    ``[zeta; zeta']`` of a structure with ``omega`` from ``1e2`` to ``1e5`` rad/s the
    entries of ``A`` span ten decades; balanced, each mode's block is about
    ``[[0, omega], [-omega, -2 xi omega]]`` (the energy coordinates
    ``[omega zeta; zeta']``) and Lyapunov and Riccati solves are accurate again.
    """
    _, (s, _) = sla.matrix_balance(A, permute=False, separate=True)
    return s


def pole_omega2(A: np.ndarray) -> np.ndarray:
    """``|lambda|^2`` of the poles, one per complex pair (the upper one), ascending.

    For a mode with modal damping ``xi``, ``|lambda|^2 = omega^2`` exactly.
    """
    lam = np.linalg.eigvals(A)
    scale = max(float(np.abs(lam).max(initial=0.0)), 1.0)
    keep = lam.imag >= -1e-12 * scale
    # a real pole pair of an overdamped mode is one "mode" each; complex pairs once
    return np.sort(np.abs(lam[keep]) ** 2)


def balanced_model(
    model: StructuralModel,
    *,
    partition: Partition | None = None,
    n_modes: int | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
    xi: float | np.ndarray = DEFAULT_XI,
    order: int | None = None,
) -> StateSpaceROM:
    """Balanced truncation of the first-order model (python-control ``balred``, slycot).

    The complete model is put in first-order modal form with modal damping ``xi``
    (`full_state_space`; the undamped model has poles on the imaginary axis and no
    Gramians, so damping is required; compare every method with the same ``xi``),
    then truncated by the square-root balanced truncation of SLICOT ``AB09AD``.
    Hankel singular values come from ``control.hsvd``.

    Parameters
    ----------
    model : StructuralModel
        At most `BALANCED_MAX_DOF` DOF; needs B0 and S1/S2.
    partition, retained, solver, executor
        Ignored (same call as the other methods).
    n_modes : int
        Size in second-order terms: the ROM has ``2 * n_modes`` states, as many as a
        second-order ROM of ``n_modes`` DOF.
    xi : float or ndarray
        Modal damping ratio(s) of the complete model (added to its C, if any).
    order : int, optional
        Number of states directly (overrides ``n_modes``).

    Returns
    -------
    StateSpaceROM
        ``omega2`` holds ``|lambda|^2`` of its poles. ``info["hsv"]`` are the complete
        model's Hankel singular values and ``info["order"]`` the order returned
        (slycot lowers it if the requested order exceeds the minimal order).
    """
    control = require("control", "control", "balanced truncation")

    if model.n_dof > BALANCED_MAX_DOF:
        raise ModelError(
            f"balanced truncation runs on models of at most {BALANCED_MAX_DOF} DOF "
            f"(dense Gramians of 2N states); this one has {model.n_dof}"
        )
    if order is None:
        order = 2 * check_total(n_modes, "balanced truncation", model.n_dof)
    order = int(order)
    if not 1 <= order <= 2 * model.n_dof:
        raise ModelError(f"balanced truncation: order must lie in 1..{2 * model.n_dof}")
    t0 = time.perf_counter()
    (A, B, C, D), _, _ = full_state_space(model, xi)
    # the Gramians in the balanced basis (the same system): in [zeta; zeta'] of a
    # physically scaled structure slycot's Lyapunov solver fails (sb03md INFO = N+1)
    s = balancing(A)
    A, B, C = A / s[:, None] * s[None, :], B / s[:, None], C * s[None, :]
    sys = control.ss(A, B, C, D)
    t1 = time.perf_counter()
    try:  # slycot reports a failed solve as a RuntimeError (SlycotError)
        with np.errstate(invalid="ignore"):  # see the NaN below
            hsv = np.real(control.hsvd(sys))
        # a Hankel singular value whose square came out negative by round-off is a NaN
        # from hsvd: it is below the round-off level sqrt(eps) * hsv_max, so count it
        # at that level (the a-priori bound 2 * sum(discarded) stays an upper bound)
        hsv = np.where(np.isfinite(hsv), hsv, np.sqrt(np.finfo(float).eps) * np.nanmax(hsv))
        t2 = time.perf_counter()
        if order == A.shape[0]:
            Ar, Br, Cr = A, B, C
        else:
            rom = control.balred(sys, order, method="truncate")
            Ar, Br, Cr = np.asarray(rom.A), np.asarray(rom.B), np.asarray(rom.C)
    except (RuntimeError, ArithmeticError, ValueError) as exc:
        raise ModelError(
            f"balanced truncation failed in slycot: {type(exc).__name__}: "
            + " ".join(str(exc).split())[:200]
        ) from exc
    t3 = time.perf_counter()
    info = {
        "method": "balanced",
        "order_requested": order,
        "order": int(Ar.shape[0]),
        "xi": np.asarray(xi, dtype=float).tolist(),
        "hsv": hsv.tolist(),
        "hsv_discarded_sum": float(hsv[Ar.shape[0] :].sum()),
        "times_s": {"full_modes": t1 - t0, "hsvd": t2 - t1, "balred": t3 - t2},
    }
    Dr = np.zeros((Cr.shape[0], Br.shape[1]))
    return StateSpaceROM("balanced", Ar, Br, Cr, Dr, pole_omega2(Ar), model.n_dof, info)
