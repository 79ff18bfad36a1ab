"""Time and frequency responses, and the error measures used to judge a reduced model.

Step and impulse responses are analytic, mode by mode (Duhamel's integral of a
constant or impulsive load on ``zeta'' + 2 xi w zeta' + w^2 zeta = f``), so they carry
no time-stepping error and serve as references for the numerical simulations.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.sparse as sp

from .errors import ModelError
from .linalg import dense_modes, factorize, is_rigid
from .model import StructuralModel
from .rom import modal_damping

__all__ = [
    "ModalSystem",
    "modal_response",
    "rom_modal_system",
    "direct_superposition",
    "full_modes",
    "cumulative_error",
    "max_error",
    "mac",
    "frf_full",
    "frf_modal",
]

#: Largest model whose complete eigen-decomposition is computed densely.
FULL_DENSE_MAX = 4000


def _oscillator(omega2: np.ndarray, xi: np.ndarray, t: np.ndarray):
    """Unit-step response ``s``, its rate ``s'`` and ``s''`` of every mode at times ``t``.

    ``s`` solves ``s'' + 2 xi w s' + w^2 s = 1``, ``s(0) = s'(0) = 0``; the unit-impulse
    response is ``s'``. Shapes: ``(len(t), n_modes)``.
    """
    t = np.asarray(t, dtype=float)[:, None]
    omega2 = np.asarray(omega2, dtype=float)
    scale = max(float(np.abs(omega2).max(initial=0.0)), np.finfo(float).tiny)
    # the one rigid-body rule of partcb (linalg.is_rigid), relative to the largest
    rigid = is_rigid(omega2, scale)
    if np.any(omega2[~rigid] < 0):
        raise ModelError("a mode has a negative eigenvalue omega^2; the model is unstable")
    w = np.sqrt(np.where(rigid, 1.0, np.abs(omega2)))
    wd = w * np.sqrt(1 - xi**2)
    a, b = xi * w * t, wd * t
    e = np.exp(-a)
    sb = np.sin(b)
    # 1 - e(cos b + xi/sqrt(1-xi^2) sin b), written without the cancellation of 1 - cos b
    s = (-np.expm1(-a) + e * (2 * np.sin(0.5 * b) ** 2 - xi / np.sqrt(1 - xi**2) * sb)) / w**2
    ds = e * sb / wd
    s = np.where(rigid, 0.5 * t**2, s)
    ds = np.where(rigid, t, ds)
    dds = 1 - np.where(rigid, 0.0, 2 * xi * w * ds + omega2 * s)
    return s, ds, dds


class ModalSystem:
    """Modal model ``zeta'' + D zeta' + w^2 zeta = G u``, ``y = C1 zeta + C2 zeta'``.

    Parameters
    ----------
    omega2 : ndarray, shape (n,)
        Modal eigenvalues ``omega^2``.
    G : ndarray, shape (n, p)
        Modal input matrix (``Phi' B0``).
    C1, C2 : ndarray, shape (q, n)
        Modal displacement and velocity output matrices.
    C_modal : ndarray, shape (n, n), optional
        Viscous damping in modal coordinates, ``Phi' C Phi``. The modal damping is
        ``D = 2 diag(xi w) + C_modal`` (`partcb.rom.modal_damping`); without a
        ``C_modal`` the modes are decoupled.
    """

    def __init__(self, omega2, G, C1, C2, C_modal=None) -> None:
        self.omega2 = np.asarray(omega2, dtype=float)
        self.G = np.atleast_2d(np.asarray(G, dtype=float))
        self.C1 = np.atleast_2d(np.asarray(C1, dtype=float))
        self.C2 = np.atleast_2d(np.asarray(C2, dtype=float))
        self.C_modal = None if C_modal is None else np.asarray(C_modal, dtype=float)
        n = self.omega2.size
        if self.G.shape[0] != n or self.C1.shape[1] != n or self.C2.shape != self.C1.shape:
            raise ModelError("modal matrices do not match the number of modes")
        if self.C_modal is not None and self.C_modal.shape != (n, n):
            raise ModelError("the modal damping matrix does not match the number of modes")

    def truncate(self, n: int) -> ModalSystem:
        """The first ``n`` modes (direct superposition DS-n)."""
        Cm = None if self.C_modal is None else self.C_modal[:n, :n]
        return ModalSystem(self.omega2[:n], self.G[:n], self.C1[:, :n], self.C2[:, :n], Cm)


def modal_response(
    sys: ModalSystem,
    t: np.ndarray,
    u: np.ndarray | float = 1.0,
    *,
    kind: Literal["step", "impulse"] = "step",
    xi: float | np.ndarray = 0.0,
) -> np.ndarray:
    """Analytic step or impulse response, superposed mode by mode (Duhamel's integral).

    Parameters
    ----------
    sys : ModalSystem
    t : ndarray
        Times [s], starting at the load's onset.
    u : float or ndarray, shape (p,)
        Input amplitudes (step height, or impulse area).
    kind : {"step", "impulse"}
    xi : float or ndarray
        Modal damping ratio(s), ``0 <= xi < 1``.

    Returns
    -------
    ndarray, shape (len(t), q)
        Outputs ``y(t)``.
    """
    n = sys.omega2.size
    xi = np.broadcast_to(np.asarray(xi, dtype=float), (n,))
    if np.any(xi < 0) or np.any(xi >= 1):
        raise ModelError("modal damping ratios must lie in [0, 1)")
    if sys.C_modal is not None:
        raise ModelError(
            "the analytic modal response needs decoupled modes: this system has a viscous "
            "C (use its state space, e.g. partcb.metrics.ss_response)"
        )
    f = sys.G @ np.broadcast_to(np.asarray(u, dtype=float), (sys.G.shape[1],))
    s, ds, dds = _oscillator(sys.omega2, xi, t)
    if kind == "step":
        z, dz = s * f, ds * f
    elif kind == "impulse":
        z, dz = ds * f, dds * f
    else:
        raise ModelError(f"kind must be 'step' or 'impulse', got {kind!r}")
    return z @ sys.C1.T + dz @ sys.C2.T


def rom_modal_system(rom) -> ModalSystem:
    """The modal system of Eq. (18) of a `ReducedModel` (with its projected C, if any)."""
    C1, C2 = rom.modal_outputs()
    return ModalSystem(rom.omega2, rom.modal_input(), C1, C2, rom.modal_viscous_damping())


def full_modes(model: StructuralModel, k: int | None = None):
    """Complete (or lowest ``k``) eigen-decomposition of the full model, densely.

    For small models only (N <= ``FULL_DENSE_MAX``): the reference of every test and of
    the paper's DS84.

    Returns
    -------
    omega2 : ndarray
    Phi : ndarray, shape (N, k)
        Mass-normalised, sign-fixed modes.
    """
    if model.n_dof > FULL_DENSE_MAX:
        raise ModelError(
            f"a complete eigen-solve of {model.n_dof} DOF is too large to do densely "
            f"(limit {FULL_DENSE_MAX}); use a sparse solve of the lowest modes"
        )
    return dense_modes(model.K.toarray(), model.M.toarray(), k)


def direct_superposition(
    model: StructuralModel, omega2: np.ndarray, Phi: np.ndarray
) -> ModalSystem:
    """The modal system of the complete model on the given modes (DS-n of the paper)."""
    if model.B0 is None or model.S1 is None:
        raise ModelError("direct superposition needs B0 and S1/S2")
    return ModalSystem(
        omega2,
        np.asarray((model.B0.T @ Phi).T),
        np.asarray(model.S1 @ Phi),
        np.asarray(model.S2 @ Phi),
        None if model.C is None else Phi.T @ (model.C @ Phi),
    )


def cumulative_error(t: np.ndarray, y: np.ndarray, y_ref: np.ndarray) -> float:
    """``eps = integral |y - y_ref| dt`` by the trapezoidal rule (the paper's measure)."""
    d = np.abs(np.asarray(y) - np.asarray(y_ref))
    if d.ndim > 1:
        d = d.sum(axis=tuple(range(1, d.ndim)))
    return float(np.trapezoid(d, t))


def max_error(y: np.ndarray, y_ref: np.ndarray) -> float:
    """``max |y - y_ref|`` over time and outputs."""
    return float(np.max(np.abs(np.asarray(y) - np.asarray(y_ref))))


def mac(
    Phi_a: np.ndarray, Phi_b: np.ndarray, M: sp.spmatrix | np.ndarray | None = None
) -> np.ndarray:
    """Modal assurance criterion matrix ``|a'Wb|^2 / ((a'Wa)(b'Wb))`` (W = M or I).

    Returns
    -------
    ndarray, shape (n_a, n_b)
        Entries in [0, 1]; 1 for parallel vectors.
    """
    Wb = Phi_b if M is None else M @ Phi_b
    Wa = Phi_a if M is None else M @ Phi_a
    num = np.abs(Phi_a.T @ Wb) ** 2
    den = np.outer(np.einsum("ij,ij->j", Phi_a, Wa), np.einsum("ij,ij->j", Phi_b, Wb))
    return num / den


def frf_full(
    model: StructuralModel, omega: np.ndarray, *, solver: str = "auto", progress=None
) -> np.ndarray:
    """Actuator-to-sensor frequency response of the full model by sparse solves.

    ``H(w) = (S1 + i w S2) (K - w^2 M + i w C)^-1 B0`` at each angular frequency.
    Each frequency factors ``K - w^2 M`` once: symmetric indefinite LDL' with the
    chosen back end (PARDISO where installed), or complex sparse LU with damping.

    Parameters
    ----------
    model : StructuralModel
    omega : ndarray
        Angular frequencies [rad/s].
    solver : str
        Factorization back end of the undamped solves.
    progress : callable, optional
        Wraps the frequency loop (e.g. ``tqdm``).

    Returns
    -------
    ndarray, shape (len(omega), q, p), complex
    """
    import scipy.sparse.linalg as spla

    if model.B0 is None or model.S1 is None:
        raise ModelError("the frequency response needs B0 and S1/S2")
    B = model.B0.toarray()
    out = np.empty((len(omega), model.n_outputs, model.n_inputs), dtype=complex)
    loop = progress(omega, desc="full FRF", unit="freq") if progress else omega
    for k, w in enumerate(loop):
        # K - w^2 M is indefinite above the first resonance: factor it as such
        A = model.K - w**2 * model.M
        if model.C is not None and w != 0:
            X = spla.splu(sp.csc_matrix(A + 1j * w * model.C)).solve(B.astype(complex))
        else:
            X = factorize(A, solver=solver, name=f"K - w^2 M at w = {w:g}", definite=False).solve(B)
        out[k] = (model.S1 @ X) + 1j * w * (model.S2 @ X)
    return out


def frf_modal(sys: ModalSystem, omega: np.ndarray, xi: float | np.ndarray = 0.0) -> np.ndarray:
    """Frequency response of a modal system (the FRF of Eq. 18).

    ``H(w) = (C1 + i w C2) (Omega - w^2 I + i w D)^-1 G`` with ``D`` the modal damping
    of `partcb.rom.modal_damping` (``2 diag(xi w)`` plus ``Phi' C Phi`` where there is
    one); without a C the modes decouple and ``D`` is diagonal.

    Returns
    -------
    ndarray, shape (len(omega), q, p), complex
    """
    n = sys.omega2.size
    w = np.asarray(omega, dtype=float)[:, None]
    if sys.C_modal is not None:
        Dm = modal_damping(sys.omega2, xi, sys.C_modal)
        out = np.empty((w.size, sys.C1.shape[0], sys.G.shape[1]), dtype=complex)
        for k, wk in enumerate(w[:, 0]):
            Z = np.diag(sys.omega2 - wk**2).astype(complex) + 1j * wk * Dm
            out[k] = (sys.C1 + 1j * wk * sys.C2) @ np.linalg.solve(Z, sys.G)
        return out
    xi = np.broadcast_to(np.asarray(xi, dtype=float), (n,))
    wj = np.sqrt(np.clip(sys.omega2, 0, None))
    d = 1.0 / (sys.omega2 - w**2 + 2j * xi * wj * w)  # (nw, n)
    H1 = np.einsum("qn,wn,np->wqp", sys.C1, d, sys.G)
    H2 = np.einsum("qn,wn,np->wqp", sys.C2, d * (1j * w), sys.G)
    return H1 + H2
