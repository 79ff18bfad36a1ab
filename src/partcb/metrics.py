"""Metrics of a ROM against the complete model, one rule for every method.

The `Reference` holds the complete model in modal form (DS-N: all modes, every mode
damped by the same modal ratio ``xi``), computed once; `eigen_metrics`,
`response_metrics` and `frf_metrics` judge a ROM against it (see `partcb.compare`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

from .errors import ModelError
from .linalg import factorize, is_rigid, lowest_modes
from .methods.modal import DEFAULT_XI, full_state_space
from .model import StructuralModel
from .response import (
    ModalSystem,
    cumulative_error,
    frf_modal,
    mac,
    max_error,
    modal_response,
    rom_modal_system,
)
from .rom import ROM, StateSpaceROM, modal_state_space

__all__ = [
    "COMPARE_MAX_DOF",
    "RESPONSE_SAMPLES_MIN",
    "MAC_RTOL",
    "Reference",
    "reference",
    "check_xi",
    "modal_form",
    "h2_inner",
    "h2_error",
    "frequency_grid",
    "ss_response",
    "ss_frf",
    "is_first_order",
    "match_modes",
    "eigen_metrics",
    "rom_response",
    "rom_frf",
    "response_metrics",
    "sigma_max",
    "frf_metrics",
]


#: Fewest time samples per period of the lowest mode in the response window.
RESPONSE_SAMPLES_MIN = 10

#: Largest complete model (DOF) the comparison runs on: the reference is the dense
#: complete eigen-decomposition and the closed loop has 2N plant states.
COMPARE_MAX_DOF = 1000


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
    kind : str
        ``"dense"`` (all N modes, exact) or ``"modal+static"`` (above `COMPARE_MAX_DOF`:
        the lowest ``omega2.size`` modes by shift-invert, plus the static response of the
        truncated ones in the step response and FRF).
    own_error : dict
        For ``"modal+static"``: the reference's own error, estimated as the change of
        its step response, impulse response and FRF from half as many modes (relative,
        the metrics' norms); empty for ``"dense"``.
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
    kind: str = "dense"
    own_error: dict = field(default_factory=dict)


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


def h2_error(f1: tuple, f2: tuple, n1_sq: float) -> float:
    """``||G1 - G2||_2`` from H2 inner products (``n1_sq = ||G1||_2^2`` known)."""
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
    n_modes: int | None = None,
    solver: str = "auto",
    dense: bool | None = None,
) -> Reference:
    """The complete model's reference quantities.

    Up to `COMPARE_MAX_DOF` DOF from the dense eigen-decomposition (exact). Above, a
    high-fidelity modal reference: the lowest ``n_modes`` modes by shift-invert with the
    fast factorization, plus the static response of the truncated modes
    (``S1 K^-1 B0 - C1 Omega^-1 G``, one sparse solve) added to the step response and
    the FRF; its own error is stated in ``own_error``.

    Parameters
    ----------
    model : StructuralModel
        Needs B0 and S1/S2.
    xi : float
        Modal damping ratio of every mode, ``0 < xi < 1`` (`check_xi`).
    t_final : float, optional
        Length of the response window [s] (default two periods of the lowest mode).
    n_t : int
        Number of time samples.
    band_modes, band_factor : int, float
        The FRF band is ``0 .. band_factor * omega_k`` with ``k = band_modes``.
    n_modes : int, optional
        Modes of a large model's reference (default ``max(40, 4 band_modes)``).
    solver : str
        Factorization back end of a large model's reference.
    dense : bool, optional
        Force the kind of reference (default: dense up to `COMPARE_MAX_DOF` DOF).

    Returns
    -------
    Reference
    """
    xi = check_xi(xi)
    if model.B0 is None or model.S1 is None:
        raise ModelError("compare needs actuators (B0) and sensors (S1/S2)")
    if dense is None:
        dense = model.n_dof <= COMPARE_MAX_DOF
    if dense:
        (A, B, C, D), w2, Phi = full_state_space(model, xi)
    else:
        n_ref = int(min(n_modes or max(40, 4 * band_modes), model.n_dof - 1))
        # one factor of K serves the shift-invert modes and the static gain below
        F_K = factorize(model.K, solver=solver, name="K")
        w2, Phi = lowest_modes(model.K, model.M, n_ref, factor=F_K)
    if is_rigid(w2[:1], w2[-1]).any():
        raise ModelError(
            "the complete model has rigid-body modes (omega^2 ~ 0): the responses, FRF "
            "and H2 norm of compare are not defined for a free-free structure"
        )
    modal = ModalSystem(w2, np.asarray((model.B0.T @ Phi).T), model.S1 @ Phi, model.S2 @ Phi)
    if not dense:
        (A, B, C, D) = modal_state_space(w2, modal.G, modal.C1, modal.C2, xi, None)
    res = np.linalg.norm(np.hstack([modal.C1, modal.C2]).reshape(-1, 2, w2.size), axis=(0, 1))
    res = res * np.linalg.norm(modal.G, axis=1)
    visible = res > 1e-8 * res.max()
    period = 2 * np.pi / np.sqrt(w2[0])
    if t_final is None:
        t_final = 2 * period
    t = np.linspace(0.0, float(t_final), int(n_t))
    if t[1] - t[0] > period / RESPONSE_SAMPLES_MIN:
        # coarser, the samples miss the motion of even the lowest mode: the response
        # errors would be those of a few aliased points (or 0 / 0)
        raise ModelError(
            f"the response window t_final = {float(t_final):.4g} s in {int(n_t)} samples has "
            f"a time step of {t[1] - t[0]:.3g} s, coarser than 1/{RESPONSE_SAMPLES_MIN} of the "
            f"lowest period ({period:.3g} s): shorten t_final (--tf) or use more samples"
        )
    k = min(band_modes, w2.size) - 1
    omega = frequency_grid(w2, band_factor * np.sqrt(w2[k]))
    if dense:
        F_K = factorize(model.K, solver=solver, name="K")
    G0 = np.asarray(model.S1 @ F_K.solve(model.B0.toarray()))

    def quantities(sys: ModalSystem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        y_s = modal_response(sys, t, kind="step", xi=xi)
        y_i = modal_response(sys, t, kind="impulse", xi=xi)
        H_ = frf_modal(sys, omega, xi)
        if not dense:  # the truncated modes respond statically (exact as omega -> 0)
            R = G0 - sys.C1 @ (sys.G / sys.omega2[:, None])
            # all inputs at once, as the responses are
            y_s = y_s + (t > 0)[:, None] * R.sum(axis=1)[None, :]
            H_ = H_ + R[None, :, :]
        return y_s, y_i, H_

    y_step, y_impulse, H = quantities(modal)
    own: dict = {}
    if not dense:
        ys2, yi2, H2 = quantities(modal.truncate(max(w2.size // 2, 1)))
        own = {
            "n_modes": int(w2.size),
            "f_max_hz": float(np.sqrt(w2[-1]) / (2 * np.pi)),
            "step": float(np.abs(y_step - ys2).max() / np.abs(y_step).max()),
            "impulse": float(np.abs(y_impulse - yi2).max() / np.abs(y_impulse).max()),
            "frf": float(sigma_max(H - H2).max() / sigma_max(H).max()),
            "note": "change from half as many modes; impulse without the truncated modes",
        }
    form = modal_form(A, B, C)
    return Reference(
        xi=float(xi),
        omega2=w2,
        Phi=Phi,
        modal=modal,
        ss=(A, B, C, D),
        visible=visible,
        t=t,
        y_step=y_step,
        y_impulse=y_impulse,
        omega=omega,
        H=H,
        h2=float(np.sqrt(h2_inner(form, form))),
        g0=float(np.linalg.norm(G0, 2)),
        form=form,
        poles=form[0],
        kind="dense" if dense else "modal+static",
        own_error=own,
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


def is_first_order(rom: ROM) -> bool:
    """Whether ``rom`` exists only in first-order form (balanced truncation)."""
    return isinstance(rom, StateSpaceROM)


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


def eigen_metrics(rom: ROM, ref: Reference, model: StructuralModel, k: int = 10) -> dict:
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
    if is_first_order(rom):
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


def rom_response(rom: ROM, t: np.ndarray, kind: str, xi: float) -> np.ndarray:
    """Step or impulse response of a ROM (unit input on every actuator)."""
    if is_first_order(rom):
        return ss_response(*rom.state_space(), t, kind)
    return modal_response(rom_modal_system(rom), t, kind=kind, xi=xi)


def rom_frf(rom: ROM, omega: np.ndarray, xi: float) -> np.ndarray:
    """FRF of a ROM at the angular frequencies ``omega``."""
    if is_first_order(rom):
        return ss_frf(*rom.state_space(), omega)
    return frf_modal(rom_modal_system(rom), omega, xi)


def response_metrics(rom: ROM, ref: Reference) -> dict:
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


def sigma_max(H: np.ndarray) -> np.ndarray:
    """Largest singular value of each frequency's ``q x p`` response matrix."""
    return np.linalg.norm(H, ord=2, axis=(1, 2))


def frf_metrics(rom: ROM, ref: Reference) -> dict:
    """Relative H-infinity error over the sampled band and relative H2 error.

    Returns
    -------
    dict
        ``frf_err`` = ``max_w sigma(H - H_ref) / max_w sigma(H_ref)`` and ``h2_err`` =
        ``||G - G_ref||_2 / ||G_ref||_2`` (None where a ROM is not strictly proper).
    """
    H = rom_frf(rom, ref.omega, ref.xi)
    frf_err = float(sigma_max(H - ref.H).max() / sigma_max(ref.H).max())
    Ar, Br, Cr, Dr = rom.state_space(ref.xi)
    h2 = None
    if not np.any(Dr):
        h2 = h2_error(ref.form, modal_form(Ar, Br, Cr), ref.h2**2) / ref.h2
    return {"frf_err": frf_err, "h2_err": h2}
