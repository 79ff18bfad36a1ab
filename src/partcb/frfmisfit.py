"""The damping misfit of a Galerkin ROM, bounded with the Gram matrices of its Ritz residuals.

partcb puts the modal damping ``xi`` on the ROM's modes; the complete model has it on its
exact modes. `partcb.frfbound` bounds the difference with what this module computes: the
Gram matrices ``R' K^-1 R`` and ``R' M^-1 R`` of the eigen-residuals ``R = K X - M X Theta``
(`mass_gram`), the residual norms of the ROM's solutions with the misfit split to first
order (`residual_bounds`), and the Galerkin defect ``z' D y`` (`misfit_gram_term`).
"""

from __future__ import annotations

import numpy as np

from .errors import SingularMatrixError
from .linalg import factorize

__all__ = ["EPS", "ROUNDOFF", "mass_gram", "misfit_gram_term", "residual_bounds"]

EPS = np.finfo(float).eps
#: Relative round-off of the solves and of the residual blocks (per column, in the K-norm
#: of the unprojected column); the measured round-off of the paper truss is ~1e-15.
ROUNDOFF = 64 * EPS


def mass_gram(K, M, X, theta, solver, Kinv_R, e):
    """``R' M^-1 R`` of the eigen-residuals ``R = K X - M X Theta``, and its round-off.

    Also ``||(K M^-1 - theta_k) r_k||_{K^-1} = ||M^-1 r_k - theta_k K^-1 r_k||_K`` (given
    ``K^-1 R`` and its K-norms ``e``). One factorization of ``M``; ``(None, None, None)``
    where ``M`` is singular.
    """
    try:
        FM = factorize(M, solver=solver, name="M")
    except SingularMatrixError:
        return None, None, None
    KX = K @ X
    U = FM.solve(np.asfortranarray(KX))  # M^-1 K X
    V = U - X * theta[None, :]  # M^-1 R
    F0 = V.T @ (M @ V)
    norm_u = np.sqrt(np.clip(np.einsum("ij,ij->j", U, KX), 0, None))  # ||M^-1 K x_k||_M
    fl = ROUNDOFF * np.sqrt(K.shape[0]) * (norm_u + theta)
    Wv = V - Kinv_R * theta[None, :]
    g2 = np.sqrt(np.clip(np.einsum("ij,ij->j", Wv, K @ Wv), 0, None))
    norm_ku = np.sqrt(np.clip(np.einsum("ij,ij->j", U, K @ U), 0, None))  # ||M^-1 K x_k||_K
    g2 = g2 + ROUNDOFF * np.sqrt(K.shape[0]) * (norm_ku + theta**1.5 + theta * e)
    return 0.5 * (F0 + F0.T), fl, g2


def residual_bounds(d, w, Yp, Zd, cm, cmis):
    """``(a_p, f_p, m_p, a_d, f_d, m_d)``: ``||r_p,j||_{K^-1} <= a_p + f_p + m_p`` (and dual).

    ``cm`` is the coefficient of the mass block's velocity term per ROM mode, ``cmis`` the
    bound of the misfit vector left out of the Gram form, per ROM mode (`partcb.frfbound`).
    """
    coef = w[:, None] ** 2 - 1j * w[:, None] * cm[None, :]
    cY, cZ = coef[:, :, None] * Yp, coef[:, :, None] * Zd
    Vp = d.L_B[None] + np.einsum("mn,wnp->wmp", d.L_M, cY)
    Vd = d.L_1[None] + 1j * w[:, None, None] * d.L_2[None]
    Vd = Vd + np.einsum("mn,wnq->wmq", d.L_M, cZ)
    return (
        np.linalg.norm(Vp, axis=1),
        d.fl_B[None] + np.einsum("n,wnp->wp", d.fl_M, np.abs(cY)),
        w[:, None] * np.einsum("n,wnp->wp", cmis, np.abs(Yp)),
        np.linalg.norm(Vd, axis=1),
        d.fl_1[None] + w[:, None] * d.fl_2[None] + np.einsum("n,wnq->wq", d.fl_M, np.abs(cZ)),
        w[:, None] * np.einsum("n,wnq->wq", cmis, np.abs(Zd)),
    )


def misfit_gram_term(d, w, Yp, Zd, cauchy) -> np.ndarray:
    """``w |z' D y|`` bounded with the whole Gram matrices of the eigen-residuals.

    ``D = X' C_xi X - 2 xi sqrt(Theta)`` is the damping misfit in the ROM's modes. With the
    residual coefficients ``R = Lambda C - C Theta`` in the exact modes (``C = Phi' M X``)
    and ``sqrt(lambda) = (2/pi) int_0^inf lambda / (lambda + s^2) ds``, exactly

        D = -(4 xi / pi) int_0^inf s^2 (Theta + s^2)^-1 Q(s) (Theta + s^2)^-1 ds,
        Q(s) = R' (Lambda + s^2)^-1 R,

    so ``|z' D y| <= 2 xi sqrt(z^H P z) sqrt(y^H P y)`` (Cauchy-Schwarz in the form and in
    ``s``) for any ``P`` that bounds the integral of ``Q`` in the Loewner order:

    - ``Q(s) <= R' Lambda^-1 R = E`` gives ``P = E o [1 / (a_k + a_l)]``
      (``a_k = sqrt(theta_k)``; Hadamard product; the integral of the weights);
    - splitting ``v = t(s) v + (1 - t(s)) v`` with ``t_k = theta_k / (theta_k + s^2)`` and
      ``(p + q)^2 / (lambda + s^2) <= p^2 / lambda + q^2 / s^2`` gives
      ``P = E o [a_k a_l / (2 (a_k + a_l)^3)] + F0 o [1 / (2 (a_k + a_l)^3)]``,
      ``F0 = R' M^-1 R``: exact where the residual lies at ``lambda = theta``, where the
      first form is 4x too large.

    The round-off of the computed Gram matrices is added column by column by Minkowski's
    inequality. The smaller of the two forms is returned per pair.
    """
    a = np.sqrt(d.theta)
    s3 = 1 / (2 * (a[:, None] + a[None, :]) ** 3)
    forms = [[(d.E, d.theta * d.fl_M, cauchy)]]
    if d.F0 is not None:
        forms.append([(d.E, d.theta * d.fl_M, np.outer(a, a) * s3), (d.F0, d.fl_F0, s3)])

    def half(V, parts):  # sqrt(v^H P v) for the columns of V (n_w, N_r, k), inflated
        sq = 0.0
        for G, phi, ker in parts:
            lam, U = np.linalg.eigh(0.5 * (G + G.T) * ker)
            Lh = np.sqrt(np.clip(lam, 0, None))[:, None] * U.T  # ||Lh v||^2 >= v^H (G o ker) v
            absv = np.abs(V)
            fl = np.sqrt(np.einsum("wnk,nl,wlk->wk", absv, np.outer(phi, phi) * ker, absv))
            sq = sq + (np.linalg.norm(np.einsum("mn,wnk->wmk", Lh, V), axis=1) + fl) ** 2
        return np.sqrt(sq)

    t = [half(Zd, f)[:, :, None] * half(Yp, f)[:, None, :] for f in forms]
    return 2 * d.xi * w[:, None, None] * np.minimum.reduce(t)
