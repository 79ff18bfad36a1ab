"""LQG controllers designed on a ROM and closed on the complete model (scipy CARE).

Both Riccati equations are solved by `scipy.linalg.solve_continuous_are`; python-control
is not needed. The cost of a closed loop is a Lyapunov solve in a balanced basis
(`lqg_cost`), checked before it is reported: on a physically scaled structure (steel,
``omega`` up to ``1e5`` rad/s) the modal state ``[zeta; zeta']`` spans ten decades and
a Lyapunov solve in it returns a wrong, even negative, cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

from .methods.balanced import balancing, pole_omega2
from .metrics import Reference, match_modes
from .validate import real

__all__ = [
    "LQGWeights",
    "LQG_ERRORS",
    "LYAPUNOV_RTOL",
    "J_RATIO_RTOL",
    "lqg_design",
    "closed_loop",
    "lqg_cost",
    "damping_ratio",
    "failed_loop",
    "closed_loop_check",
    "full_lqg_cost",
]


# --------------------------------------------------------------- closed loop
@dataclass(frozen=True)
class LQGWeights:
    """Weights of the LQG controller, the same for every ROM.

    The performance output is ``z = [sqrt(q_y) y / g0; sqrt(r_u) u]`` with ``y`` the
    physical sensor output and ``g0`` the largest static gain of the complete model,
    so the weights do not depend on the ROM's coordinates: LQR with
    ``Q = (q_y / g0^2) C_r' C_r``, ``R = r_u I``. The Kalman filter assumes process
    noise at the actuators of intensity ``w`` (``G = B``) and sensor noise of intensity
    ``v g0^2``. The cost ``J`` is the squared closed-loop H2 norm from ``[w; v]`` to
    ``z`` (the LQG cost), which the controller designed on the complete model minimises.

    Attributes
    ----------
    q_y, r_u, w, v : float
    """

    q_y: float = 10.0
    r_u: float = 1.0
    w: float = 1.0
    v: float = 1e-3

    def __post_init__(self) -> None:
        # a zero or negative weight gives no controller (or a Riccati failure later)
        for name in ("q_y", "r_u", "w", "v"):
            real(getattr(self, name), f"{name} (an LQG weight)", lo=0.0, lo_open=True)


def _riccati(A, B, C, weights: LQGWeights, g0: float):
    """The LQR and Kalman Riccati solutions ``X``, ``P`` of `lqg_design` (scaled output)."""
    p, q = B.shape[1], C.shape[0]
    Cs = C / g0
    # LQR: Q = (q_y / g0^2) C'C = q_y Cs'Cs, R = r_u I
    X = sla.solve_continuous_are(A, B, weights.q_y * (Cs.T @ Cs), weights.r_u * np.eye(p))
    # Kalman filter of y_s = y / g0: process noise w at the actuators, sensor noise v
    # (= v g0^2 on y)
    P = sla.solve_continuous_are(A.T, Cs.T, weights.w * (B @ B.T), weights.v * np.eye(q))
    return X, P, Cs


def _gains(B, X, P, Cs, weights: LQGWeights, g0: float):
    K = (B.T @ X) / weights.r_u
    # the gain on y is that on y_s = y / g0 divided by g0
    L = (P @ Cs.T) / (weights.v * g0)
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(L))):
        raise np.linalg.LinAlgError("the LQG Riccati solutions are not finite")
    return K, L


def lqg_design(A, B, C, weights: LQGWeights, g0: float):
    """LQR gain ``K`` and Kalman gain ``L`` of an LQG controller (scipy CARE).

    Both Riccati equations are solved by `scipy.linalg.solve_continuous_are` (Schur
    method on the balanced Hamiltonian pencil) with the output scaled to ``y / g0``,
    the coordinates the weights are defined in: on a physically scaled model
    (``g0 ~ 1e-7 m/N``, ``omega^2 ~ 1e7``) the unscaled weights span 30 decades and
    slycot's ``sb02md`` (python-control's ``lqr``/``lqe``) fails, while the scaled
    problem is of order one.

    Parameters
    ----------
    A, B, C : ndarray
        The (reduced) plant the controller is designed on.
    weights : LQGWeights
    g0 : float
        Output scale.

    Returns
    -------
    K : ndarray, shape (p, n)
        ``u = -K x_hat``.
    L : ndarray, shape (n, q)
        ``x_hat' = A x_hat + B u + L (y - C x_hat)``.

    Raises
    ------
    numpy.linalg.LinAlgError
        If a Riccati equation has no stabilising solution (to working precision).
    """
    X, P, Cs = _riccati(A, B, C, weights, g0)
    return _gains(B, X, P, Cs, weights, g0)


#: Numerical failures of an LQG design or of its cost, recorded as a skip (not raised).
LQG_ERRORS = (ArithmeticError, np.linalg.LinAlgError, ValueError)


def closed_loop(plant, ctrl, K, L, weights: LQGWeights, g0: float):
    """Closed loop of ``plant = (A, B, C)`` with the observer-based controller on ``ctrl``."""
    A, B, C = plant
    Ar, Br, Cr = ctrl
    A_cl = np.block([[A, -B @ K], [L @ C, Ar - Br @ K - L @ Cr]])
    B_cl = sla.block_diag(np.sqrt(weights.w) * B, np.sqrt(weights.v) * g0 * L)
    C_cl = sla.block_diag(np.sqrt(weights.q_y) / g0 * C, -np.sqrt(weights.r_u) * K)
    return A_cl, B_cl, C_cl


#: Largest relative residual ``||A P + P A' + B B'|| / (2 ||A|| ||P|| + ||B B'||)`` of
#: the closed-loop Lyapunov solve (balanced basis) whose cost `lqg_cost` reports.
LYAPUNOV_RTOL = 1e-10

#: ``J / J_full`` may fall below 1 (the complete model's controller is optimal) by this
#: much from round-off; further below, one of the two costs is wrong and is not reported.
J_RATIO_RTOL = 1e-6


def lqg_cost(A_cl, B_cl, C_cl, poles: np.ndarray | None = None) -> float | None:
    """LQG cost ``trace(C_cl P C_cl')`` of a closed loop, or None if it is unstable.

    ``P`` solves ``A_cl P + P A_cl' + B_cl B_cl' = 0``, in the basis that
    `partcb.methods.balanced.balancing` gives (the cost is basis independent):
    unbalanced, Bartels-Stewart on the closed loop of a physically scaled structure
    returns costs wrong by orders of magnitude, even negative. The solution is checked
    before its cost is returned.

    Raises
    ------
    numpy.linalg.LinAlgError
        If the Lyapunov residual exceeds `LYAPUNOV_RTOL`, ``P`` is not positive
        semi-definite (to round-off), or the cost is negative or not finite: no cost
        is reported rather than a wrong one.
    """
    poles = np.linalg.eigvals(A_cl) if poles is None else poles
    if poles.real.max() >= 0:
        return None
    s = balancing(A_cl)
    A = A_cl / s[:, None] * s[None, :]
    B = B_cl / s[:, None]
    C = C_cl * s[None, :]
    W = B @ B.T
    P = sla.solve_continuous_lyapunov(A, -W)
    P = (P + P.T) / 2
    res = np.linalg.norm(A @ P + P @ A.T + W) / (
        2 * np.linalg.norm(A) * np.linalg.norm(P) + np.linalg.norm(W)
    )
    if not res <= LYAPUNOV_RTOL:
        raise np.linalg.LinAlgError(
            f"the closed-loop Lyapunov solve is inaccurate (relative residual {res:.1e} "
            f"> {LYAPUNOV_RTOL:.0e}): the LQG cost is not reported"
        )
    lam = np.linalg.eigvalsh(P)
    if lam[0] < -np.sqrt(np.finfo(float).eps) * max(lam[-1], 0.0):
        raise np.linalg.LinAlgError(
            f"the closed-loop covariance is indefinite (eigenvalues {lam[0]:.2e} .. "
            f"{lam[-1]:.2e}): the LQG cost is not reported"
        )
    J = float(np.trace(C @ P @ C.T))
    if not (np.isfinite(J) and J >= 0):
        raise np.linalg.LinAlgError(f"the LQG cost came out as {J:.3g} (< 0 or not finite)")
    return J


def damping_ratio(p: np.ndarray) -> np.ndarray:
    """Damping ratio ``-Re(p) / |p|`` of each pole."""
    return -p.real / np.maximum(np.abs(p), np.finfo(float).tiny)


def failed_loop(exc: Exception) -> dict:
    """The `closed_loop_check` result of a design or loop that failed with ``exc``."""
    return {
        "cl_max_re": None,
        "closed_loop_stable": None,
        "closed_loop_note": f"LQG design or loop failed: {type(exc).__name__}: "
        + " ".join(str(exc).split()),
        "n_residual": None,
        "spillover": None,
        "spill_max_re": None,
        "J": None,
        "J_ratio": None,
        "poles": np.empty(0, dtype=complex),
    }


def closed_loop_check(
    rom_ss: tuple,
    ref: Reference,
    *,
    weights: LQGWeights | None = None,
    J_full: float | None = None,
) -> dict:
    """Design LQG on a ROM, close the loop on the complete model, judge it.

    Residual modes (the spillover check) are the full modes that no ROM pole stands
    for: the ROM's poles (``|lambda|^2``, one per complex pair) are matched one-to-one
    to full modes by `match_modes` (Hungarian, log frequency), and the unmatched full
    modes are residual. The same rule for every method: for modal truncation they are
    the modes above ``N_r``; for a ROM that skips a mode or approximates a high one
    they are the modes it really lacks.

    Parameters
    ----------
    rom_ss : tuple of ndarray
        ``(A, B, C, D)`` of the ROM (its modal state space, same damping ``xi``).
    ref : Reference
        The complete model (all N modes, the same modal damping).
    weights : LQGWeights, optional
    J_full : float, optional
        LQG cost of the controller designed on the complete model (for the ratio).

    Returns
    -------
    dict
        ``cl_max_re`` (largest real part of the closed-loop poles), ``closed_loop_stable``,
        ``n_residual`` (number of residual modes), ``spillover`` (largest loss of
        damping ratio, ``zeta_open - zeta_closed``, among the residual modes, each
        followed to the closed-loop pole it moved to by a one-to-one match; > 0 means
        the controller pumps energy into modes the ROM does not contain; None if there
        are none), ``spill_max_re`` (largest real part among them), ``J`` (LQG cost on
        the complete model, None if unstable) and ``J_ratio`` = ``J / J_full`` (>= 1
        to `J_RATIO_RTOL`; None if unstable or no ``J_full``), ``closed_loop_note``
        (None; or why the design failed: then ``closed_loop_stable`` and the other
        metrics are None; or why the cost is not reported: then ``J`` and
        ``J_ratio`` are None, the poles and verdicts stand), and
        ``poles`` (closed-loop poles, for plots; not JSON).
    """
    weights = weights or LQGWeights()
    A, B, C, _ = ref.ss
    Ar, Br, Cr, _ = rom_ss
    try:
        K, L = lqg_design(Ar, Br, Cr, weights, ref.g0)
        A_cl, B_cl, C_cl = closed_loop((A, B, C), (Ar, Br, Cr), K, L, weights, ref.g0)
        poles = np.linalg.eigvals(A_cl)
    except LQG_ERRORS as exc:
        return failed_loop(exc)
    note = None
    try:  # a cost that cannot be trusted is left out; the poles stand
        J = lqg_cost(A_cl, B_cl, C_cl, poles)
    except LQG_ERRORS as exc:
        J, note = None, "LQG cost not computed: " + " ".join(str(exc).split())
    ratio = None if (J is None or J_full is None) else J / J_full
    if ratio is not None and ratio < 1 - J_RATIO_RTOL:
        # the complete model's controller is the optimum: below it, a cost is wrong
        note = (
            f"LQG cost not reported: J / J_full = {ratio:.6g} < 1, below the optimum "
            "of the complete model's controller, so one of the two costs is inaccurate"
        )
        J = ratio = None
    scale = float(np.abs(poles).max())
    max_re = float(poles.real.max())
    # residual modes: full modes no ROM pole is matched to
    matched = match_modes(pole_omega2(Ar), ref.omega2)
    resid = np.ones(ref.omega2.size, dtype=bool)
    resid[matched[matched >= 0]] = False
    # open-loop poles of the complete model (upper half plane, in the order of
    # ref.omega2) matched one-to-one to closed-loop poles: how the loop moved each mode
    p_ol = ref.poles[ref.poles.imag > 0]
    p_ol = p_ol[np.argsort(np.abs(p_ol), kind="stable")]
    p_cl = poles[poles.imag >= -1e-12 * scale]
    cost = np.abs(p_cl[None, :] - p_ol[:, None]) / np.abs(p_ol)[:, None]
    rows, cols = linear_sum_assignment(cost)
    moved = resid[rows]
    spill = spill_re = None
    if moved.any():
        spill = float(np.max(damping_ratio(p_ol[rows[moved]]) - damping_ratio(p_cl[cols[moved]])))
        spill_re = float(np.max(p_cl[cols[moved]].real))
    return {
        "cl_max_re": max_re,
        "closed_loop_stable": bool(max_re < 0),
        "closed_loop_note": note,
        "n_residual": int(resid.sum()),
        "spillover": spill,
        "spill_max_re": spill_re,
        "J": J,
        "J_ratio": ratio,
        "poles": poles,
    }


def full_lqg_cost(ref: Reference, weights: LQGWeights | None = None) -> float:
    """LQG cost of the controller designed on the complete model itself (the optimum).

    The optimal cost follows from the two Riccati solutions (separation principle), in
    two equivalent forms that must agree: ``J = q_y tr(Cs P Cs') + tr(X P Cs' Cs P) / v``
    (state weight on the filter error plus the regulated estimate) and
    ``J = w tr(B' X B) + tr(B' X P X B) / r_u`` (the dual), with ``Cs = C / g0``. No
    Lyapunov solve of the ``4 N``-state loop is needed.

    Raises
    ------
    numpy.linalg.LinAlgError, ArithmeticError, ValueError
        If the design fails numerically, or the two forms disagree beyond
        `J_RATIO_RTOL` (`compare_model` records that as a note).
    """
    weights = weights or LQGWeights()
    A, B, C, _ = ref.ss
    X, P, Cs = _riccati(A, B, C, weights, ref.g0)
    _gains(B, X, P, Cs, weights, ref.g0)  # finite gains, the same test as every design
    XB, PC = X @ B, P @ Cs.T
    J_filter = weights.q_y * np.trace(Cs @ P @ Cs.T) + np.sum(PC * (X @ PC)) / weights.v
    J_control = weights.w * np.sum(B * XB) + np.sum(XB * (P @ XB)) / weights.r_u
    J = float(J_filter)
    if not (np.isfinite(J) and J > 0 and abs(J_control - J) <= J_RATIO_RTOL * J):
        raise np.linalg.LinAlgError(
            f"the complete model's LQG cost is inaccurate: its two Riccati forms give "
            f"{J_filter:.6g} and {J_control:.6g}"
        )
    return J
