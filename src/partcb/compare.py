"""Rival reductions side by side, and a closed-loop check: ``partcb compare``.

Every method is reached by the same `partcb.reduction.reduce` call and judged by the
same metrics against the same reference (the complete model in modal form, DS-N with
all modes, every mode damped by the same modal ratio ``xi``):

- eigenvalues, one rule for every method: each of the ROM's lowest ``k`` eigenvalues
  ``omega*^2`` (balanced truncation: ``|lambda|^2`` of its poles) is matched one-to-one
  (Hungarian, on log frequency) to a mode of the complete model (`match_modes`); the
  relative ``omega^2`` error and the MAC of the expanded modes (second-order ROMs
  only) are taken against the matched modes. Second-order ROMs also report the error
  by index (ROM mode ``j`` vs full mode ``j``), which also flags missing modes;
- step and impulse responses at the sensors (analytic Duhamel per mode for
  second-order ROMs, exact zero-order-hold stepping for a first-order ROM): maximum
  error and the paper's cumulative error ``eps = int |y - y_ref| dt``, normalised by
  ``max |y_ref|`` (and ``T_f`` for ``eps``);
- actuator-to-sensor FRF on sampled frequencies: relative H-infinity error
  ``max_w sigma(H - H_ref) / max_w sigma(H_ref)`` and relative H2 error
  ``||G - G_ref||_2 / ||G_ref||_2`` (python-control ``norm``; strictly proper, damped);
- closed loop: an LQG controller designed on the ROM, closed on the complete model
  (`closed_loop_check`); spillover is judged on the full modes no ROM pole is matched
  to (the same `match_modes` rule);
- reduced size, build time and peak Python-heap memory (``tracemalloc``).

The grid runner `compare_model` loops over methods and sizes; `compare_paper` runs it
on the paper's truss; `write_outputs` writes ``compare.json``, ``compare.md`` and PNGs.
"""

from __future__ import annotations

import json
import time
import tracemalloc
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

from .model import ModelError, PartcbError, StructuralModel, retained_dofs
from .partition import Partition
from .reduction import ReducedModel, reduce
from .response import (
    ModalSystem,
    cumulative_error,
    frf_modal,
    mac,
    max_error,
    modal_response,
    rom_modal_system,
)
from .rivals import (
    BALANCED_MAX_DOF,
    DEFAULT_XI,
    _pole_omega2,
    full_state_space,
    interface_dofs,
    spread_modes,
)
from .solvers import factorize

__all__ = [
    "METHODS",
    "LQGWeights",
    "Reference",
    "reference",
    "check_xi",
    "match_modes",
    "ss_response",
    "ss_frf",
    "eigen_metrics",
    "response_metrics",
    "frf_metrics",
    "lqg_design",
    "closed_loop_check",
    "evaluate",
    "method_options",
    "paper_split",
    "compare_model",
    "compare_paper",
    "runs_table",
    "write_outputs",
    "plot_errors",
    "plot_frf",
    "plot_poles",
]

#: Methods in the order they are reported.
METHODS = ("partitioned", "modal", "modal_static", "guyan", "craig_bampton", "balanced")

#: Largest complete model (DOF) the comparison runs on: the reference is the dense
#: complete eigen-decomposition and the closed loop has 2N plant states.
COMPARE_MAX_DOF = 1000

#: Largest complete model (DOF) an LQG controller is also designed on (for J / J_full).
FULL_DESIGN_MAX_DOF = 500


# ----------------------------------------------------------------- reference
@dataclass(frozen=True, eq=False)
class Reference:
    """The complete model's quantities every ROM is compared with (computed once).

    Attributes
    ----------
    xi : float
        Modal damping ratio of every mode (of the full model and of every ROM).
    omega2 : ndarray, shape (N,)
        All eigenvalues of the complete model.
    Phi : ndarray, shape (N, N)
        All mass-normalised modes.
    modal : ModalSystem
        DS-N: the complete modal system.
    ss : tuple of ndarray
        Its first-order form ``(A, B, C, D)``.
    visible : ndarray of bool, shape (N,)
        Modes with a non-negligible input-output residue ``|C phi| |phi' B|``.
    t : ndarray
        Times of the step and impulse responses [s].
    y_step, y_impulse : ndarray, shape (len(t), q)
        Reference responses to a unit step and a unit impulse of every input at once.
    omega : ndarray
        Angular frequencies of the FRF comparison [rad/s].
    H : ndarray, shape (len(omega), q, p)
        Reference FRF.
    h2 : float
        H2 norm of the complete model.
    g0 : float
        Largest singular value of the static gain ``S1 K^-1 B0`` (scales the LQG weights).
    form : tuple
        `modal_form` of ``ss``.
    poles : ndarray
        Open-loop poles of the complete model.
    """

    xi: float
    omega2: np.ndarray
    Phi: np.ndarray
    modal: ModalSystem
    ss: tuple
    visible: np.ndarray
    t: np.ndarray
    y_step: np.ndarray
    y_impulse: np.ndarray
    omega: np.ndarray
    H: np.ndarray
    h2: float
    g0: float
    form: tuple
    poles: np.ndarray


def modal_form(A, B, C) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diagonal form of ``(A, B, C)``: poles ``lam``, ``C V``, ``V^-1 B`` (``AV = V diag(lam)``)."""
    lam, V = np.linalg.eig(A)
    return lam, C @ V, np.linalg.solve(V, B)


def h2_inner(f1: tuple, f2: tuple) -> float:
    """H2 inner product ``trace int g1(t) g2(t)' dt`` of two stable systems in `modal_form`.

    With ``g(t) = C V exp(diag(lam) t) V^-1 B`` the time integral of each pair of poles
    is ``-1 / (lam_i + conj(mu_j))``; the H2 norm is ``sqrt(h2_inner(f, f))`` and the
    error norm ``||G1 - G2||^2 = <G1, G1> + <G2, G2> - 2 <G1, G2>`` (accurate to about
    ``1e-7`` relative, round-off of the difference of squares).
    """
    lam1, CV1, VB1 = f1
    lam2, CV2, VB2 = f2
    X = (VB1 @ VB2.conj().T) * (CV1.T @ CV2.conj())
    return float(np.real(np.sum(X / -(lam1[:, None] + lam2.conj()[None, :]))))


def _h2_error(f1: tuple, f2: tuple, n1_sq: float) -> float:
    e2 = n1_sq + h2_inner(f2, f2) - 2 * h2_inner(f1, f2)
    return float(np.sqrt(max(e2, 0.0)))


def frequency_grid(omega2: np.ndarray, w_max: float, n: int = 1500) -> np.ndarray:
    """Sampled angular frequencies: 0, a log grid up to ``w_max`` and every resonance below it.

    Parameters
    ----------
    omega2 : ndarray
        Eigenvalues of the complete model (their resonances are added to the grid).
    w_max : float
        Top of the band [rad/s].
    n : int
        Number of log-spaced points.

    Returns
    -------
    ndarray
        Sorted unique frequencies [rad/s].
    """
    w = np.sqrt(np.clip(omega2, 0, None))
    w_lo = max(float(w[w > 0].min(initial=w_max)) / 10, w_max * 1e-6)
    grid = np.concatenate([[0.0], np.geomspace(w_lo, w_max, n), w[(w > 0) & (w <= w_max)]])
    return np.unique(grid)


def check_xi(xi: float) -> float:
    """The modal damping ratio of a comparison, checked: ``0 < xi < 1``.

    Undamped modes (``xi = 0``) have no Gramians, H2 norm or asymptotically stable loop,
    and the responses assume under-damped modes.

    Raises
    ------
    ModelError
        If ``xi`` is not in ``(0, 1)``.
    """
    xi = float(xi)
    if not 0.0 < xi < 1.0:
        raise ModelError(
            f"compare needs modal damping xi > 0 (and < 1): undamped modes have no "
            f"Gramians, H2 norm or stable closed loop; got xi = {xi:g}"
        )
    return xi


def reference(
    model: StructuralModel,
    *,
    xi: float = DEFAULT_XI,
    t_final: float | None = None,
    n_t: int = 1001,
    band_modes: int = 10,
    band_factor: float = 1.2,
) -> Reference:
    """The complete model's reference quantities (dense, small models only).

    Parameters
    ----------
    model : StructuralModel
        Needs B0 and S1/S2; at most `COMPARE_MAX_DOF` DOF.
    xi : float
        Modal damping ratio of every mode, ``0 < xi < 1`` (`check_xi`).
    t_final : float, optional
        Length of the response window [s] (default two periods of the lowest mode).
    n_t : int
        Number of time samples.
    band_modes, band_factor : int, float
        The FRF band is ``0 .. band_factor * omega_k`` with ``k = band_modes``.

    Returns
    -------
    Reference
    """
    xi = check_xi(xi)
    if model.n_dof > COMPARE_MAX_DOF:
        raise ModelError(
            f"compare needs the complete model's dense eigen-decomposition as reference; "
            f"{model.n_dof} DOF is above the limit of {COMPARE_MAX_DOF}"
        )
    if model.B0 is None or model.S1 is None:
        raise ModelError("compare needs actuators (B0 or --inputs) and sensors (S1/S2)")
    (A, B, C, D), w2, Phi = full_state_space(model, xi)
    if w2[0] <= 1e-9 * w2[-1]:
        raise ModelError(
            "the complete model has rigid-body modes (omega^2 ~ 0): the responses, FRF "
            "and H2 norm of compare are not defined for a free-free structure"
        )
    modal = ModalSystem(w2, np.asarray((model.B0.T @ Phi).T), model.S1 @ Phi, model.S2 @ Phi)
    res = np.linalg.norm(np.hstack([modal.C1, modal.C2]).reshape(-1, 2, w2.size), axis=(0, 1))
    res = res * np.linalg.norm(modal.G, axis=1)
    visible = res > 1e-8 * res.max()
    if t_final is None:
        t_final = 2 * 2 * np.pi / np.sqrt(w2[0])
    t = np.linspace(0.0, float(t_final), int(n_t))
    k = min(band_modes, w2.size) - 1
    omega = frequency_grid(w2, band_factor * np.sqrt(w2[k]))
    G0 = np.asarray(model.S1 @ factorize(model.K, name="K").solve(model.B0.toarray()))
    form = modal_form(A, B, C)
    return Reference(
        xi=float(xi),
        omega2=w2,
        Phi=Phi,
        modal=modal,
        ss=(A, B, C, D),
        visible=visible,
        t=t,
        y_step=modal_response(modal, t, kind="step", xi=xi),
        y_impulse=modal_response(modal, t, kind="impulse", xi=xi),
        omega=omega,
        H=frf_modal(modal, omega, xi),
        h2=float(np.sqrt(h2_inner(form, form))),
        g0=float(np.linalg.norm(G0, 2)),
        form=form,
        poles=form[0],
    )


# ----------------------------------------------------- first-order responses
def ss_response(A, B, C, D, t: np.ndarray, kind: str = "step") -> np.ndarray:
    """Exact step or impulse response of ``x' = Ax + Bu``, ``y = Cx + Du`` (all inputs = 1).

    The matrix exponential of one time step propagates the state; a step is constant,
    so the zero-order hold is exact and no integration error enters (``t`` uniform,
    from 0).

    Parameters
    ----------
    A, B, C, D : ndarray
    t : ndarray
        Uniform times starting at 0.
    kind : {"step", "impulse"}

    Returns
    -------
    ndarray, shape (len(t), q)
    """
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0]
    if t[0] != 0 or not np.allclose(np.diff(t), dt, rtol=1e-9, atol=0):
        raise ModelError("ss_response needs uniform times starting at 0")
    n, p = B.shape
    E = sla.expm(np.block([[A, B], [np.zeros((p, n + p))]]) * dt)
    Ad, Bd = E[:n, :n], E[:n, n:]
    u = np.ones(p)
    x = np.zeros(n) if kind == "step" else B @ u
    if kind not in ("step", "impulse"):
        raise ModelError(f"kind must be 'step' or 'impulse', got {kind!r}")
    bu = Bd @ u if kind == "step" else np.zeros(n)
    X = np.empty((t.size, n))
    for i in range(t.size):
        X[i] = x
        x = Ad @ x + bu
    y = X @ C.T
    if kind == "step":
        y = y + D @ u
    return y


def ss_frf(A, B, C, D, omega: np.ndarray) -> np.ndarray:
    """``C (i w I - A)^-1 B + D`` at each angular frequency (eigen-decomposition of A).

    Returns
    -------
    ndarray, shape (len(omega), q, p), complex
    """
    lam, CV, VB = modal_form(A, B, C)
    d = 1.0 / (1j * np.asarray(omega)[:, None] - lam)
    return np.einsum("qn,wn,np->wqp", CV, d, VB) + D


def _is_first_order(rom: ReducedModel) -> bool:
    return rom.ss is not None


# ------------------------------------------------------------------- metrics
def match_modes(w2_rom: np.ndarray, w2_full: np.ndarray) -> np.ndarray:
    """The complete model's mode matched to each ROM eigenvalue (one-to-one, Hungarian).

    The assignment minimises the total ``|ln omega*_i - ln omega_j|`` (log frequency,
    so a mismatch counts as much in a high band as in a low one); every ROM eigenvalue
    gets a distinct full mode. The same rule serves the eigenvalue error
    (`eigen_metrics`) and the residual modes of the spillover check
    (`closed_loop_check`), for every method.

    Parameters
    ----------
    w2_rom : ndarray
        The ROM's ``omega*^2`` (first-order ROMs: ``|lambda|^2`` of the poles).
    w2_full : ndarray
        The complete model's ``omega^2`` (all > 0).

    Returns
    -------
    ndarray of int, shape w2_rom.shape
        Index into ``w2_full`` per ROM eigenvalue; -1 where there are more ROM
        eigenvalues than full modes (left unmatched).
    """
    tiny = np.finfo(float).tiny
    lr = np.log(np.maximum(np.asarray(w2_rom, dtype=float), tiny))
    lf = np.log(np.maximum(np.asarray(w2_full, dtype=float), tiny))
    rows, cols = linear_sum_assignment(np.abs(lr[:, None] - lf[None, :]))
    out = np.full(lr.size, -1, dtype=int)
    out[rows] = cols
    return out


#: Full modes whose ``omega^2`` agree to this relative tolerance span one eigenspace
#: (repeated eigenvalue) for the MAC of `eigen_metrics`.
MAC_RTOL = 1e-6


def eigen_metrics(rom: ReducedModel, ref: Reference, model: StructuralModel, k: int = 10) -> dict:
    """Relative eigenvalue errors and MAC of the ROM's lowest ``k`` modes (one rule).

    Every method: the ROM's lowest ``k`` eigenvalues ``omega*_i^2`` (first-order ROMs:
    ``|lambda|^2`` of the poles) are matched to full modes ``j(i)`` by `match_modes`;
    the error is ``|omega*_i^2 - omega_j(i)^2| / omega_j(i)^2``, and the MAC (second
    order, M-weighted) is taken between the expanded mode ``T phi*_i`` and the full
    mode ``phi_j(i)`` (summed over the full modes of the same eigenvalue, to
    `MAC_RTOL`, where it is repeated: the MAC with the eigenspace).

    The matched error says whether the ROM's eigenvalues are true eigenvalues; it
    does not see a skipped mode, and a low MAC flags a pair matched by frequency only.
    Second-order ROMs therefore also report the error by index,
    ``|omega*_j^2 - omega_j^2| / omega_j^2`` for ``j < k``, which does.

    Returns
    -------
    dict
        ``eig_err`` (max over the k, matched), ``eig_errs`` (list), ``eig_k``,
        ``eig_match`` (full-mode index per ROM eigenvalue), ``eig_err_index`` (by
        index; None for first-order ROMs), ``mac_min`` (smallest MAC of the matched
        pairs; None for first-order ROMs, which have no mode shapes).
    """
    order = np.argsort(rom.omega2, kind="stable")
    k = int(min(k, order.size, ref.omega2.size))
    order = order[:k]
    w2 = rom.omega2[order]
    idx = match_modes(w2, ref.omega2)
    w2_ref = ref.omega2[idx]
    err = np.abs(w2 - w2_ref) / w2_ref
    out = {
        "eig_err": float(err.max()),
        "eig_errs": err.tolist(),
        "eig_k": k,
        "eig_match": idx.tolist(),
        "eig_ref": "matched_modes",
        "eig_err_index": None,
        "mac_min": None,
    }
    if _is_first_order(rom):
        return out
    out["eig_err_index"] = float(np.max(np.abs(w2 - ref.omega2[:k]) / ref.omega2[:k]))
    if rom.T is not None:
        # MAC against the eigenspace of the matched mode: where the complete model
        # has a repeated eigenvalue (symmetric structures) any basis of it is as good,
        # and the sum of the MACs over its M-orthonormal modes is basis independent
        same = np.abs(ref.omega2[None, :] - w2_ref[:, None]) <= MAC_RTOL * w2_ref[:, None]
        cols = np.flatnonzero(same.any(axis=0))
        m = mac(rom.T @ rom.Phi[:, order], ref.Phi[:, cols], model.M)
        out["mac_min"] = float(min(np.sum(m * same[:, cols], axis=1).min(), 1.0))
    return out


def rom_response(rom: ReducedModel, t: np.ndarray, kind: str, xi: float) -> np.ndarray:
    """Step or impulse response of a ROM (unit input on every actuator)."""
    if _is_first_order(rom):
        return ss_response(*rom.ss, t, kind)
    return modal_response(rom_modal_system(rom), t, kind=kind, xi=xi)


def rom_frf(rom: ReducedModel, omega: np.ndarray, xi: float) -> np.ndarray:
    """FRF of a ROM at the angular frequencies ``omega``."""
    if _is_first_order(rom):
        return ss_frf(*rom.ss, omega)
    return frf_modal(rom_modal_system(rom), omega, xi)


def response_metrics(rom: ReducedModel, ref: Reference) -> dict:
    """Step and impulse errors at the sensors, normalised by the reference's maximum.

    Returns
    -------
    dict
        ``step_max``, ``impulse_max`` (``max |y - y_ref| / max |y_ref|``),
        ``step_cum``, ``impulse_cum`` (``eps / (max |y_ref| T_f)``), ``step_eps``
        (the paper's absolute ``eps``) and ``resp_err`` (= ``step_max``).
    """
    out = {}
    T_f = float(ref.t[-1] - ref.t[0])
    for kind, y_ref in (("step", ref.y_step), ("impulse", ref.y_impulse)):
        y = rom_response(rom, ref.t, kind, ref.xi)
        scale = float(np.abs(y_ref).max())
        eps = cumulative_error(ref.t, y, y_ref)
        out[f"{kind}_max"] = max_error(y, y_ref) / scale
        out[f"{kind}_cum"] = eps / (scale * T_f)
        out[f"{kind}_eps"] = eps
    out["resp_err"] = out["step_max"]
    return out


def _sigma_max(H: np.ndarray) -> np.ndarray:
    return np.linalg.norm(H, ord=2, axis=(1, 2))


def frf_metrics(rom: ReducedModel, ref: Reference) -> dict:
    """Relative H-infinity error over the sampled band and relative H2 error.

    Returns
    -------
    dict
        ``frf_err`` = ``max_w sigma(H - H_ref) / max_w sigma(H_ref)`` and ``h2_err`` =
        ``||G - G_ref||_2 / ||G_ref||_2`` (None where a ROM is not strictly proper).
    """
    H = rom_frf(rom, ref.omega, ref.xi)
    frf_err = float(_sigma_max(H - ref.H).max() / _sigma_max(ref.H).max())
    Ar, Br, Cr, Dr = rom.state_space(ref.xi)
    h2 = None
    if not np.any(Dr):
        h2 = _h2_error(ref.form, modal_form(Ar, Br, Cr), ref.h2**2) / ref.h2
    return {"frf_err": frf_err, "h2_err": h2}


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
    p, q = B.shape[1], C.shape[0]
    Cs = C / g0
    # LQR: Q = (q_y / g0^2) C'C = q_y Cs'Cs, R = r_u I
    X = sla.solve_continuous_are(A, B, weights.q_y * (Cs.T @ Cs), weights.r_u * np.eye(p))
    K = (B.T @ X) / weights.r_u
    # Kalman filter of y_s = y / g0: process noise w at the actuators, sensor noise v
    # (= v g0^2 on y); the gain on y is that on y_s divided by g0
    P = sla.solve_continuous_are(A.T, Cs.T, weights.w * (B @ B.T), weights.v * np.eye(q))
    L = (P @ Cs.T) / (weights.v * g0)
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(L))):
        raise np.linalg.LinAlgError("the LQG Riccati solutions are not finite")
    return K, L


#: Numerical failures of an LQG design or of its cost, recorded as a skip (not raised).
LQG_ERRORS = (ArithmeticError, np.linalg.LinAlgError, ValueError)


def _loop(plant, ctrl, K, L, weights: LQGWeights, g0: float):
    """Closed loop of ``plant = (A, B, C)`` with the observer-based controller on ``ctrl``."""
    A, B, C = plant
    Ar, Br, Cr = ctrl
    A_cl = np.block([[A, -B @ K], [L @ C, Ar - Br @ K - L @ Cr]])
    B_cl = sla.block_diag(np.sqrt(weights.w) * B, np.sqrt(weights.v) * g0 * L)
    C_cl = sla.block_diag(np.sqrt(weights.q_y) / g0 * C, -np.sqrt(weights.r_u) * K)
    return A_cl, B_cl, C_cl


def _lqg_cost(A_cl, B_cl, C_cl, poles: np.ndarray | None = None) -> float | None:
    poles = np.linalg.eigvals(A_cl) if poles is None else poles
    if poles.real.max() >= 0:
        return None
    P = sla.solve_continuous_lyapunov(A_cl, -B_cl @ B_cl.T)
    return float(np.trace(C_cl @ P @ C_cl.T))


def _damping(p: np.ndarray) -> np.ndarray:
    return -p.real / np.maximum(np.abs(p), np.finfo(float).tiny)


def _failed_loop(exc: Exception) -> dict:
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
        the complete model, None if unstable) and ``J_ratio`` = ``J / J_full`` (>= 1;
        None if unstable or no ``J_full``), ``closed_loop_note`` (None, or why the
        design failed: then ``closed_loop_stable`` and the other metrics are None), and
        ``poles`` (closed-loop poles, for plots; not JSON).
    """
    weights = weights or LQGWeights()
    A, B, C, _ = ref.ss
    Ar, Br, Cr, _ = rom_ss
    try:
        K, L = lqg_design(Ar, Br, Cr, weights, ref.g0)
        A_cl, B_cl, C_cl = _loop((A, B, C), (Ar, Br, Cr), K, L, weights, ref.g0)
        poles = np.linalg.eigvals(A_cl)
        J = _lqg_cost(A_cl, B_cl, C_cl, poles)
    except LQG_ERRORS as exc:
        return _failed_loop(exc)
    scale = float(np.abs(poles).max())
    max_re = float(poles.real.max())
    # residual modes: full modes no ROM pole is matched to
    matched = match_modes(_pole_omega2(Ar), ref.omega2)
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
        spill = float(np.max(_damping(p_ol[rows[moved]]) - _damping(p_cl[cols[moved]])))
        spill_re = float(np.max(p_cl[cols[moved]].real))
    ratio = None if (J is None or J_full is None) else J / J_full
    return {
        "cl_max_re": max_re,
        "closed_loop_stable": bool(max_re < 0),
        "closed_loop_note": None,
        "n_residual": int(resid.sum()),
        "spillover": spill,
        "spill_max_re": spill_re,
        "J": J,
        "J_ratio": ratio,
        "poles": poles,
    }


def full_lqg_cost(ref: Reference, weights: LQGWeights | None = None) -> float:
    """LQG cost of the controller designed on the complete model itself (the optimum).

    Raises
    ------
    numpy.linalg.LinAlgError, ArithmeticError, ValueError
        If the design fails numerically (`compare_model` records that as a note).
    """
    weights = weights or LQGWeights()
    A, B, C, _ = ref.ss
    K, L = lqg_design(A, B, C, weights, ref.g0)
    J = _lqg_cost(*_loop((A, B, C), (A, B, C), K, L, weights, ref.g0))
    if J is None:  # pragma: no cover - LQG on the exact plant is stable by separation
        raise np.linalg.LinAlgError("the LQG loop designed on the complete model is unstable")
    return J


# ------------------------------------------------------------------- one run
def evaluate(
    model: StructuralModel,
    rom: ReducedModel,
    ref: Reference,
    *,
    k_eig: int = 10,
    weights: LQGWeights | None = None,
    J_full: float | None = None,
    closed_loop: bool = True,
) -> dict:
    """Every metric of one ROM (see the module docstring). Keys with arrays start with ``_``."""
    out = {"size": int(rom.n_r)}
    out.update(eigen_metrics(rom, ref, model, k_eig))
    out.update(response_metrics(rom, ref))
    out.update(frf_metrics(rom, ref))
    if closed_loop:
        cl = closed_loop_check(rom.state_space(ref.xi), ref, weights=weights, J_full=J_full)
        out["_poles"] = cl.pop("poles")
        out.update(cl)
    return out


# ---------------------------------------------------------------- the grid
def paper_split(n_r: int, n_s: int = 4) -> list[int] | None:
    """The paper's mode split at size ``N_r``: ``n_1q = round((N_r - n_s) / 3)``, ``n_2q`` rest.

    The paper's SRM34 is ``n_1q = 10, n_2q = 20, n_2s = 4``: a third of the modes to
    subdomain 1 (no actuators), two thirds to subdomain 2. None if ``N_r < n_s``.
    """
    if n_r < n_s:
        return None
    n1 = round((n_r - n_s) / 3)
    return [n1, n_r - n_s - n1]


def _by_frequency(model, partition, retained, total: int, solver: str) -> list[int]:
    """Per-subdomain counts keeping the ``total`` lowest fixed-interface modes overall."""
    try:
        from .budget import budget_total
    except ImportError:  # pragma: no cover - budget module absent in a stripped build
        is_s = np.zeros(model.n_dof, dtype=bool)
        is_s[retained] = True
        caps = [int((~is_s[partition.dofs(i)]).sum()) for i in range(partition.n_subdomains)]
        return spread_modes(total, caps)
    return list(budget_total(model, partition, retained, total, solver=solver).n_modes)


def method_options(
    method: str,
    size: int,
    model: StructuralModel,
    *,
    partition: Partition | None,
    retained: np.ndarray,
    split: Callable[[int], list[int] | None] | None = None,
    solver: str = "auto",
) -> dict | str:
    """``reduce`` keyword arguments of ``method`` at size ``size``, or why it does not apply.

    Returns
    -------
    dict or str
        Options for `partcb.reduction.reduce`, or a reason (str) when the method has no
        model of that size (then it is left out of the results, not faked).

    Notes
    -----
    Sizes in DOF: modal and modal_static keep ``size`` vectors; Guyan exists only at
    ``size = n_s``; the partitioned method keeps the ``n_s`` retained DOF and
    ``size - n_s`` modes split by ``split`` (default: the lowest fixed-interface
    modes over all subdomains, `partcb.budget.budget_total`); Craig-Bampton keeps
    the interface and retained DOF and ``size - n_interface - n_s`` modes chosen the
    same lowest-first way; balanced truncation keeps ``2 size`` states.
    """
    N, n_s = model.n_dof, retained.size
    if size > N:
        return f"size {size} > N = {N}"
    if method == "modal":
        return {"n_modes": size}
    if method == "modal_static":
        p = model.n_inputs or n_s
        return {"n_modes": size} if size >= p else f"needs size >= {p} (static vectors)"
    if method == "guyan":
        return {"retained": retained} if size == n_s else f"only at size = {n_s} (retained DOF)"
    if method == "balanced":
        if N > BALANCED_MAX_DOF:
            return f"balanced truncation runs up to N = {BALANCED_MAX_DOF}"
        return {"n_modes": size}
    if partition is None:
        return "needs a partition"
    if method == "partitioned":
        if size < n_s:
            return f"needs size >= {n_s} (retained DOF)"
        counts = split(size) if split is not None else None
        if counts is None:
            counts = _by_frequency(model, partition, retained, size - n_s, solver)
        return {"partition": partition, "n_modes": counts, "retained": retained}
    if method == "craig_bampton":
        b = interface_dofs(model, partition)
        n_cb = np.union1d(b, retained).size
        if size < n_cb:
            return f"needs size >= {n_cb} (interface + retained DOF)"
        s_cb = np.union1d(b, retained).astype(np.int64)
        try:
            counts = _by_frequency(model, partition, s_cb, size - n_cb, solver)
        except ModelError as exc:
            return str(exc)
        return {"partition": partition, "n_modes": counts, "retained": retained}
    raise ModelError(f"unknown method {method!r}; known: {', '.join(METHODS)}")


def _timed_reduce(model, method, xi, solver, options) -> tuple[ReducedModel, float, float]:
    opts = dict(options, solver=solver)
    if method == "balanced":
        opts["xi"] = xi
    tracemalloc.start()
    try:
        t0 = time.perf_counter()
        rom = reduce(model, method, **opts)
        build_s = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return rom, build_s, peak / 2**20


@dataclass(frozen=True)
class CompareSettings:
    """Settings of a comparison (recorded in ``compare.json``)."""

    xi: float = DEFAULT_XI
    k_eig: int = 10
    t_final: float | None = None
    n_t: int = 1001
    band_modes: int = 10
    weights: LQGWeights = field(default_factory=LQGWeights)

    def __post_init__(self) -> None:
        check_xi(self.xi)


def compare_model(
    model: StructuralModel,
    sizes: Sequence[int],
    *,
    partition: Partition | None = None,
    retained: np.ndarray | None = None,
    methods: Sequence[str] = METHODS,
    split: Callable[[int], list[int] | None] | None = None,
    settings: CompareSettings | None = None,
    solver: str = "auto",
    progress: Callable | None = None,
) -> dict:
    """Run every method at every size and measure it against the complete model.

    Parameters
    ----------
    model : StructuralModel
        With B0 and S1/S2, at most `COMPARE_MAX_DOF` DOF. A C is replaced by the modal
        damping ``settings.xi`` (the same damping for every method).
    sizes : sequence of int
        Reduced sizes N_r (DOF; a first-order ROM of size N_r has 2 N_r states).
    partition : Partition, optional
        Subdomains of the partitioned and Craig-Bampton methods.
    retained : ndarray of int, optional
        Retained DOF (default: DOF of B0, S1, S2).
    methods : sequence of str
        Subset of `METHODS`.
    split : callable, optional
        ``split(N_r) -> per-subdomain mode counts`` of the partitioned method
        (default: the lowest fixed-interface modes over all subdomains).
    settings : CompareSettings, optional
    solver : str
        Factorization back end of every method.
    progress : callable, optional
        Wraps the run loop (e.g. ``tqdm``).

    Returns
    -------
    dict
        ``runs`` (list of JSON-ready dicts, one per method and size that applies),
        ``skipped`` (method, size, reason), ``settings``, ``reference`` (summary),
        ``table`` (markdown) and ``_curves`` (arrays for the plots; not JSON).
    """
    import control  # noqa: F401  (imported before any timing)
    import scipy.sparse as sp

    factorize(sp.identity(2, format="csr"), solver=solver)  # load the back end before timing

    settings = settings or CompareSettings()
    damping_note = "modal damping xi on every mode of every model"
    if model.C is not None:
        # second-order ROMs carry modal damping in their state space: so that every
        # method sees the same damping, the model's C is replaced by modal damping
        model = model.with_(C=None)
        damping_note += " (the model's C is ignored)"
    retained = retained_dofs(model) if retained is None else np.unique(retained)
    for m in methods:
        if m not in METHODS:
            raise ModelError(f"unknown method {m!r}; known: {', '.join(METHODS)}")
    ref = reference(
        model,
        xi=settings.xi,
        t_final=settings.t_final,
        n_t=settings.n_t,
        band_modes=settings.band_modes,
    )
    J_full = J_full_note = None
    if model.n_dof <= FULL_DESIGN_MAX_DOF:
        try:
            J_full = full_lqg_cost(ref, settings.weights)
        except LQG_ERRORS as exc:
            J_full_note = _failed_loop(exc)["closed_loop_note"]
    runs, skipped = [], []
    curves: dict = {"omega": ref.omega, "H_ref": ref.H, "t": ref.t, "y_ref": ref.y_step}
    curves.update(frf={}, step={}, poles={})
    curves["poles_open"] = ref.poles
    jobs = [(m, int(s)) for s in sizes for m in methods]
    for method, size in progress(jobs) if progress else jobs:
        opts = method_options(
            method,
            size,
            model,
            partition=partition,
            retained=retained,
            split=split,
            solver=solver,
        )
        if isinstance(opts, str):
            skipped.append({"method": method, "size": size, "reason": opts})
            continue
        try:
            rom, build_s, peak_mb = _timed_reduce(model, method, settings.xi, solver, opts)
        except PartcbError as exc:
            skipped.append({"method": method, "size": size, "reason": str(exc)})
            continue
        r = evaluate(model, rom, ref, k_eig=settings.k_eig, weights=settings.weights, J_full=J_full)
        poles = r.pop("_poles")
        r = {"method": method, **r, "build_s": build_s, "peak_mb": peak_mb}
        if method == "balanced":
            r["states"] = int(rom.ss[0].shape[0])
            r["hsv_discarded_sum"] = rom.info["hsv_discarded_sum"]
        if method in ("partitioned", "craig_bampton"):
            r["n_modes"] = rom.info["n_modes"]
        if method == "craig_bampton":
            r["n_interface"] = rom.info["n_interface"]
        runs.append(r)
        curves["frf"][(method, size)] = rom_frf(rom, ref.omega, ref.xi)
        curves["step"][(method, size)] = rom_response(rom, ref.t, "step", ref.xi)
        curves["poles"][(method, size)] = poles
    return {
        "model": {"name": model.name, "n_dof": model.n_dof, "n_retained": int(retained.size)},
        "settings": _jsonable(asdict(settings)),
        "reference": {
            "omega2_lowest": ref.omega2[: settings.k_eig].tolist(),
            "band_rad_s": [float(ref.omega[0]), float(ref.omega[-1])],
            "t_final_s": float(ref.t[-1]),
            "h2": ref.h2,
            "g0": ref.g0,
            "J_full": J_full,
            "J_full_note": J_full_note,
            "damping": damping_note,
        },
        "runs": runs,
        "skipped": skipped,
        "table": runs_table(runs),
        "_curves": curves,
    }


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _fmt(x, spec: str = ".2e") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "**NO**"
    return format(x, spec)


def runs_table(runs: Sequence[Mapping]) -> str:
    """The main comparison table (markdown): one row per method and size."""
    head = (
        "| N_r | method | eig err matched (k) | eig err by index | MAC min matched | step err "
        "| impulse err | FRF Hinf err | H2 err | build s | peak MB | CL max Re | CL stable "
        "| spillover | J/J_full |"
    )
    lines = [head, "|" + "---|" * 15]
    for r in sorted(runs, key=lambda r: (r["size"], METHODS.index(r["method"]))):
        lines.append(
            f"| {r['size']} | {r['method']} | {_fmt(r['eig_err'])} ({r['eig_k']}) "
            f"| {_fmt(r.get('eig_err_index'))} | {_fmt(r['mac_min'], '.3f')} "
            f"| {_fmt(r['step_max'])} | {_fmt(r['impulse_max'])} "
            f"| {_fmt(r['frf_err'])} | {_fmt(r['h2_err'])} | {_fmt(r['build_s'], '.3f')} "
            f"| {_fmt(r['peak_mb'], '.1f')} | {_fmt(r.get('cl_max_re'), '.2e')} "
            f"| {_fmt(r.get('closed_loop_stable'))} | {_fmt(r.get('spillover'), '.1e')} "
            f"| {_fmt(r.get('J_ratio'), '.3f')} |"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------- plots
def plot_errors(runs: Sequence[Mapping], metric: str = "eig_err", *, ax=None):
    """Error ``metric`` vs reduced size, one line per method (log scale)."""
    from .plots import new_axes

    ax = ax or new_axes()
    for k, m in enumerate(METHODS):
        rs = sorted(
            (r for r in runs if r["method"] == m and r.get(metric) is not None),
            key=lambda r: r["size"],
        )
        if rs:
            ax.semilogy(
                [r["size"] for r in rs],
                [max(r[metric], 1e-16) for r in rs],
                "o-",
                color=f"C{k}",
                label=m,
            )
    ax.set_xlabel("reduced size N_r")
    ax.set_ylabel(metric.replace("_", " "))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def plot_frf(
    omega: np.ndarray,
    H_ref: np.ndarray,
    curves: Mapping[str, np.ndarray],
    *,
    ax=None,
    title: str = "",
):
    """FRF magnitude (largest singular value) of the reference and of each ROM."""
    from .plots import new_axes

    ax = ax or new_axes()
    f = omega / (2 * np.pi)
    ax.semilogy(f, _sigma_max(H_ref), color="k", lw=2.0, label="complete model")
    for k, (label, H) in enumerate(curves.items()):
        ax.semilogy(f, _sigma_max(H), color=f"C{k}", lw=1.0, label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(r"$\sigma_{max}(H)$")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def plot_poles(
    poles: Mapping[str, np.ndarray],
    *,
    open_loop: np.ndarray | None = None,
    ax=None,
    title: str = "",
):
    """Closed-loop pole map (upper half plane, symmetric-log real axis)."""
    from .plots import new_axes

    ax = ax or new_axes()
    if open_loop is not None:
        p = open_loop[open_loop.imag >= 0]
        ax.plot(p.real, p.imag, "o", mfc="none", color="k", ms=6, label="open loop (complete)")
    for k, (label, p) in enumerate(poles.items()):
        p = p[p.imag >= 0]
        ax.plot(p.real, p.imag, "x", color=f"C{k}", ms=4, label=label)
    ax.axvline(0.0, color="r", lw=0.8)
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_xlabel("Re(s) [1/s]")
    ax.set_ylabel("Im(s) [rad/s]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def _figures(res: Mapping, out: Path) -> list[str]:
    from .plots import new_axes, save

    names = []
    runs = res["runs"]
    for metric in ("eig_err", "step_max", "frf_err"):
        ax = plot_errors(runs, metric, ax=new_axes())
        ax.set_title(f"{metric.replace('_', ' ')} vs reduced size")
        save(ax, out / f"error_{metric}.png")
        names.append(f"error_{metric}.png")
    c = res["_curves"]
    for size in sorted({s for _, s in c["frf"]}):
        frf = {m: H for (m, s), H in c["frf"].items() if s == size}
        ax = plot_frf(c["omega"], c["H_ref"], frf, ax=new_axes(), title=f"FRF at N_r = {size}")
        save(ax, out / f"frf_{size}.png")
        poles = {m: p for (m, s), p in c["poles"].items() if s == size}
        ax = plot_poles(
            poles,
            open_loop=c["poles_open"],
            ax=new_axes(),
            title=f"closed-loop poles (LQG on the ROM, complete plant), N_r = {size}",
        )
        save(ax, out / f"poles_{size}.png")
        names += [f"frf_{size}.png", f"poles_{size}.png"]
    return names


def write_outputs(res: dict, out: str | Path, plots: bool = True) -> list[str]:
    """Write ``compare.json``, ``compare.md`` and (optionally) the PNG plots into ``out``.

    Returns
    -------
    list of str
        Names of the files written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = _figures(res, out) if plots else []
    data = {k: v for k, v in res.items() if not k.startswith("_") and k != "table"}
    data["figures"] = figs
    (out / "compare.json").write_text(json.dumps(_jsonable(data), indent=1))
    md = [
        f"# partcb compare: {res['model']['name']} ({res['model']['n_dof']} DOF)",
        "",
        f"Reference: the complete model, all modes, modal damping xi = {res['settings']['xi']} "
        f"on every mode of every model; LQG weights {res['settings']['weights']}.",
        "",
        res["table"],
    ]
    if res["skipped"]:
        md += ["", "Not applicable (left out):", ""]
        md += [f"- {s['method']} at N_r = {s['size']}: {s['reason']}" for s in res["skipped"]]
    notes = [r for r in res["runs"] if r.get("closed_loop_note")]
    if notes or res["reference"].get("J_full_note"):
        md += ["", "Closed loop not evaluated:", ""]
        if res["reference"].get("J_full_note"):
            md.append(f"- design on the complete model (J_full): {res['reference']['J_full_note']}")
        md += [f"- {r['method']} at N_r = {r['size']}: {r['closed_loop_note']}" for r in notes]
    (out / "compare.md").write_text("\n".join(md) + "\n")
    return ["compare.json", "compare.md", *figs]


def compare_paper(
    sizes: Sequence[int] = (4, 10, 34),
    out: str | Path | None = None,
    plots: bool = True,
    *,
    settings: CompareSettings | None = None,
    solver: str = "auto",
    methods: Sequence[str] = METHODS,
    **truss_options,
) -> dict:
    """Every method on the paper's truss at the given sizes.

    The partitioned method at size N_r keeps the ``n_2s = 4`` actuator DOF and splits
    the ``N_r - 4`` modes as the paper (`paper_split`: SRM34 = 10 + 20 + 4). The
    response window is the paper's ``T_f = 0.1 s`` (Fig. 5).

    Parameters
    ----------
    sizes : sequence of int
    out : path, optional
        Folder for ``compare.json``, ``compare.md`` and the plots (nothing written if None).
    plots : bool
        Write the PNG plots (with ``out``).
    settings : CompareSettings, optional
    solver : str
        Factorization back end.
    methods : sequence of str
        Subset of `METHODS`.
    **truss_options
        Passed to `partcb.truss.paper_truss` (``bay``, ``width``, ...).

    Returns
    -------
    dict
        As `compare_model`; ``table`` is the markdown table, ``runs`` the runs.
    """
    from .truss import paper_truss

    pt = paper_truss(**truss_options)
    settings = settings or CompareSettings(t_final=0.1)
    part = Partition.from_sets(pt.subdomains, pt.model.n_dof)
    res = compare_model(
        pt.model,
        sizes,
        partition=part,
        retained=pt.actuator_dofs,
        split=lambda n: paper_split(n, pt.actuator_dofs.size),
        methods=methods,
        settings=settings,
        solver=solver,
    )
    if out is not None:
        res["files"] = write_outputs(res, out, plots)
    return res
