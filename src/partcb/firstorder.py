"""Linear systems in first-order form ``x' = Ax + Bu, y = Cx + Du``, computed exactly.

Their modal form, the H2 inner product and error of two stable systems, the exact step
and impulse responses and the FRF, and the largest singular value of an FRF at each
frequency: what `partcb.metrics` measures errors with, for second-order and first-order
ROMs alike.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .errors import ModelError

__all__ = [
    "modal_form",
    "h2_inner",
    "h2_error",
    "ss_response",
    "ss_frf",
    "sigma_max",
]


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


def sigma_max(H: np.ndarray) -> np.ndarray:
    """Largest singular value of each frequency's ``q x p`` response matrix."""
    return np.linalg.norm(H, ord=2, axis=(1, 2))
