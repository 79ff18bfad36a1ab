"""The primal-dual bound of a Galerkin ROM at a set of frequencies (small dense work).

`galerkin_bound` turns the `partcb.frfbound.ResidualData` of one ROM (its one block
solve) into the certified bound of every input-output pair at every frequency
(`partcb.frfbound.frf_error_bound` has the statement, ``docs/evidence.md`` the derivation).
"""

from __future__ import annotations

import numpy as np

from .frfmisfit import ROUNDOFF, misfit_gram_term, residual_bounds

__all__ = ["galerkin_bound"]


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
    r = rho[:, None, None]
    main = r * (a_d[:, :, None] + m_d[:, :, None]) * (a_p[:, None, :] + m_p[:, None, :]) + t
    full = r * (a_d + f_d + m_d)[:, :, None] * (a_p + f_p + m_p)[:, None, :] + t
    # the ROM's own FRF is known to a few ulps of its modal sum
    absum = np.einsum("wqn,wnp->wqp", np.abs(c_out), np.abs(Yp))
    floor = (full - main) + ROUNDOFF * th.size * absum
    return main + floor, floor, G_r, rho
