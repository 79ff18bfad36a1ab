"""The primal-dual bound of a Galerkin ROM at a set of frequencies (small dense work).

`galerkin_bound` turns the `partcb.frfbound.ResidualData` of one ROM (its one block
solve) into the certified bound of every input-output pair at every frequency
(`partcb.frfbound.frf_error_bound` has the statement, ``docs/evidence.md`` the derivation).
"""

from __future__ import annotations

import numpy as np

from .frfmisfit import ROUNDOFF, misfit_gram_term, residual_bounds

__all__ = ["galerkin_bound", "spectral_split"]


def galerkin_bound(d, omega: np.ndarray):
    """Bound, floor, ROM FRF and rho at the frequencies ``omega`` (all small dense work)."""
    w = np.asarray(omega, dtype=float)
    th = d.theta
    sq = np.sqrt(th)
    # the ROM's modal denominators (partcb's damping rule: xi on the ROM's modes plus the
    # projected Rayleigh C, diagonal in the ROM's modes)
    cr = 2 * d.xi * sq + d.a + d.b * th
    dr = th[None, :] - w[:, None] ** 2 + 1j * w[:, None] * cr[None, :]  # (n_w, N_r)
    Yp = d.g[None, :, :] / dr[:, :, None]  # (n_w, N_r, p)
    c_out = d.c1[None] + 1j * w[:, None, None] * d.c2[None]  # (n_w, q, N_r)
    Zd = np.transpose(c_out, (0, 2, 1)) / dr[:, :, None]  # (n_w, N_r, q)
    G_r = np.einsum("wqn,wnp->wqp", c_out, Yp)
    # partcb's damping rule: the ROM's modal damping differs from the projection of the
    # full model's by the Ritz residuals of its modes (docs/evidence.md)
    lam_lo = np.sqrt(max(d.spectrum.lambda_min, 0.0))
    # ||K^-1/2 (C_xi - 2 xi sqrt(theta_k) M) x_k|| <= 2 xi min(e_k / (sqrt(theta_k) + sqrt(
    # lambda_1)), e_m,k): the function 1 / (sqrt(lambda) + sqrt(theta_k)) of the pencil is at
    # most 1 / (sqrt(theta_k) + sqrt(lambda_1)) and at most 1 / sqrt(lambda)
    ck = 2 * d.xi * np.minimum(d.e / (sq + lam_lo), d.e_m)
    # coefficient of the mass block: (w^2 - i w (a + 2 xi sqrt(theta))) per ROM mode
    ways = [(d.a + 2 * d.xi * sq, ck)]
    if d.g2 is not None:
        # or: C_xi x_k = 2 xi sqrt(theta_k) M x_k + (xi / sqrt(theta_k)) R_k - rem_k exactly
        # (sqrt(lambda) to first order about theta_k), K^-1 R_k = -theta_k P_M,k is in the
        # Gram, so the mass coefficient becomes a + xi sqrt(theta), and the remainder
        # ||rem_k||_{K^-1} <= (xi / sqrt(theta_k)) min(e_k, g2_k / theta_k)
        ways.append((d.a + d.xi * sq, d.xi / sq * np.minimum(d.e, d.g2 / th)))
    best = None
    for cm, cmis in ways:
        way = residual_bounds(d, w, Yp, Zd, cm, cmis)
        if best is None:
            best = way
            continue
        # each residual norm is bounded both ways: keep the smaller, column by column
        for i in (0, 3):
            take = sum(way[i : i + 3]) < sum(best[i : i + 3])
            best = tuple(
                np.where(take, way[j], best[j]) if i <= j < i + 3 else best[j] for j in range(6)
            )
    a_p, f_p, m_p, a_d, f_d, m_d = best
    cauchy = 1 / (sq[:, None] + sq[None, :])
    Bm = 2 * d.xi * np.outer(d.e, d.e) * cauchy
    t = w[:, None, None] * np.einsum("wnq,nk,wkp->wqp", np.abs(Zd), Bm, np.abs(Yp))
    if d.E is not None:
        t = np.minimum(t, misfit_gram_term(d, w, Yp, Zd, cauchy))
    rho = d.rho(w)
    main = spectral_split(d, w, Yp, Zd, a_p + m_p, a_d + m_d, roundoff=False) + t
    full = spectral_split(d, w, Yp, Zd, a_p + f_p + m_p, a_d + f_d + m_d) + t
    # the ROM's own FRF is known to a few ulps of its modal sum
    absum = np.einsum("wqn,wnp->wqp", np.abs(c_out), np.abs(Yp))
    floor = (full - main) + ROUNDOFF * th.size * absum
    return main + floor, floor, G_r, rho


def spectral_split(
    d,
    w: np.ndarray,
    Yp: np.ndarray,
    Zd: np.ndarray,
    n_p: np.ndarray,
    n_d: np.ndarray,
    *,
    roundoff: bool = True,
) -> np.ndarray:
    """``|r_d' A^-1 r_p|`` bounded with the exact spectrum split at the Sturm shift ``sigma``.

    Parameters
    ----------
    d : ResidualData
    w : ndarray, shape (n_w,)
    Yp, Zd : ndarray, shape (n_w, N_r, p), (n_w, N_r, q)
        The ROM's primal and dual solutions in its modal coordinates.
    n_p, n_d : ndarray, shape (n_w, p), (n_w, q)
        Upper bounds of ``||r_p||_{K^-1}`` and ``||r_d||_{K^-1}``.
    roundoff : bool
        Include the round-off of the computed ROM quantities (False: the exact-arithmetic
        part, for the split of a bound into its main part and its floor).

    Returns
    -------
    ndarray, shape (n_w, q, p)

    Notes
    -----
    In the exact modes ``r_d' A^-1 r_p = sum_j (phi_j' r_d)(phi_j' r_p) / d_j``: the ``n``
    modes below ``sigma`` contribute at most ``rho_lo l_d l_p``, the others
    ``rho_hi n_d n_p``, where ``l = ||P_n K^-1 r||_K`` is the residual's part in the exact
    modes below ``sigma`` (``P_n`` their spectral projector). With ``Q`` the K-orthogonal
    projector onto the first ``n`` Ritz vectors ``X_n``,

        l <= ||Q K^-1 r||_K + ||P_n (1 - Q)||_K ||r||_{K^-1}
          = ||Theta_n^-1/2 X_n' r|| + s ||r||_{K^-1},

    and ``X_n' r_p = -i w D_n y`` exactly (the Galerkin defect of partcb's damping rule,
    bounded entrywise: ``|D_kl| <= 2 xi e_k e_l / (sqrt(theta_k) + sqrt(theta_l))``).
    ``s`` is the sine of the largest angle between the equal-dimensional spaces
    ``range(P_n)`` and ``span(X_n)``, so ``s = ||(1 - P_n) Q||_K <= sqrt(sum_k sigma^2
    e_k^2 / (theta_k (sigma - theta_k)^2))`` (the exact-mode coefficients of ``x_k`` above
    ``sigma`` are ``rho_kj / (lambda_j - theta_k)``, and ``lambda / (lambda - theta_k)``
    is largest at ``sigma``). Where ``s >= 1`` or nothing is proved, the plain
    ``max(rho_lo, rho_hi) n_d n_p`` is returned; else the smaller of the two.
    """
    rho_lo, rho_hi = d.rho_parts(w)
    plain = np.maximum(rho_lo, rho_hi)[:, None, None] * n_d[:, :, None] * n_p[:, None, :]
    sp_ = d.spectrum
    n = sp_.lower.size
    if sp_.sigma is None or n == 0:
        return plain
    th, sig = d.theta[:n], sp_.sigma
    if np.any(th >= sig):
        return plain
    s = float(np.sqrt(np.sum(sig**2 * d.e[:n] ** 2 / (th * (sig - th) ** 2))))
    if not s < 1:
        return plain
    isq = 1 / np.sqrt(th)
    sq = np.sqrt(d.theta)
    Bm = 2 * d.xi * np.outer(d.e[:n], d.e) / (sq[:n, None] + sq[None, :])
    # the computed X_n is K-orthogonal to round-off: Q's norm is known to that much of ||r||
    s = s + float(roundoff) * ROUNDOFF * d.theta.size

    def low(V, norm):  # (n_w, N_r, k) ROM solutions -> bound of l per column
        dy = np.einsum("nm,wmk->wnk", Bm, np.abs(V)) * isq[None, :, None]
        out = w[:, None] * np.linalg.norm(dy, axis=1) + s * norm
        if roundoff:  # X_n' r = g - d_r y - i w D y: the first two cancel to round-off
            tm = d.theta.max()
            big = tm + w**2 + w * (2 * d.xi * np.sqrt(tm) + d.a + d.b * tm)
            mag = np.linalg.norm(np.abs(V), axis=1) * big[:, None]
            out = out + 4 * ROUNDOFF * d.theta.size * isq.max() * mag
        return out

    l_p, l_d = low(Yp, n_p), low(Zd, n_d)
    split = (
        rho_hi[:, None, None] * n_d[:, :, None] * n_p[:, None, :]
        + rho_lo[:, None, None] * l_d[:, :, None] * l_p[:, None, :]
    )
    return np.minimum(plain, split)
