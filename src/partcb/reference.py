"""The complete model's reference quantities every ROM is compared with (computed once).

`reference` builds a `Reference`: the complete model in modal form (DS-N: all modes,
every mode damped by the same modal ratio ``xi``; above `COMPARE_MAX_DOF` DOF the lowest
modes plus the static response of the others), its responses, FRF and H2 norm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError
from .firstorder import h2_inner, modal_form, sigma_max
from .linalg import factorize, is_rigid, lowest_modes
from .methods.modal import DEFAULT_XI, full_state_space
from .model import StructuralModel
from .response import ModalSystem, frf_modal, modal_response
from .rom import modal_state_space

__all__ = [
    "COMPARE_MAX_DOF",
    "RESPONSE_SAMPLES_MIN",
    "Reference",
    "reference",
    "check_xi",
    "frequency_grid",
]


#: Fewest time samples per period of the lowest mode in the response window.
RESPONSE_SAMPLES_MIN = 10

#: Largest complete model (DOF) the comparison runs on: the reference is the dense
#: complete eigen-decomposition and the closed loop has 2N plant states.
COMPARE_MAX_DOF = 1000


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
