"""A closed loop designed on a ROM, certified stable on the complete model (small gain).

The complete plant is ``G = G_r + Delta``. A controller ``u = K_c y`` that stabilises the
ROM also stabilises the complete model if (small-gain theorem; Zhou, Doyle & Glover,
*Robust and Optimal Control*, ch. 9)::

    sup_{w >= 0} sigma_max(Delta(iw)) sigma_max(R(iw)) < 1,   R = K_c (I - G_r K_c)^-1

with ``Delta`` stable. Here the supremum is made rigorous without a frequency grid: the
primal-dual form of the FRF error (`partcb.frfbound`) factors the error as

    Delta(s) = V_d(s)^T Omega(s) V_p(s),

where ``V_p`` (``V_d``) stacks the ROM-computable residual coordinates of the primal
(dual) problems, finite state-space systems built on the ROM's own states, and
``Omega(s)`` holds the unknown part: ``K^1/2 A(s)^-1 K^1/2`` (norm ``<= rho(w) <=
1 / (2 xi sqrt(1 - xi^2))`` for every ``w``, every exact mode damped) and the damping
misfit of partcb's rule (bounded by the ROM modes' Ritz residuals). ``Omega`` is block
diagonal, and its bounds are folded into the finite system by constant block scalings
(`_block_scaling`; chosen on sampled frequencies, rigorous for any choice), so

    margin = ||S_o V_p R V_d^T S_i||_inf < 1

proves stability (``S_o, S_i`` diagonal; unscaled, ``2 rho ||V_p R V_d^T||_inf``). The
H-infinity norm of the finite system is computed by the state-space level-set algorithm
of slycot's ``ab13dd`` (python-control ``linfnorm``), over all ``w >= 0``.
For balanced truncation ``||Delta||_inf <= 2 sum (discarded Hankel singular values)``
and ``margin = 2 sum * ||R||_inf``.

A margin ``>= 1`` proves nothing either way: the verdict is then ``certified_stable =
False``, meaning "not proved".
"""

from __future__ import annotations

import numpy as np

from .errors import CertificateError, ModelError, PartcbError, require
from .frfbound import ResidualData, rho_global

__all__ = [
    "HINF_TOL",
    "loop_transfer",
    "hinf_norm",
    "small_gain_certificate",
    "certify_loop",
]

#: Relative tolerance of the H-infinity norms (``ab13dd``; 1e-10 costs 10x the time); the
#: norm used is inflated by ``1 + 10 HINF_TOL`` so that it is an upper bound of the exact one.
HINF_TOL = 1e-6


def loop_transfer(A_r, B_r, C_r, K, L):
    """``R = K_c (I - G_r K_c)^-1`` of the observer-based controller, as a state space.

    The controller is ``u = -K x_hat``, ``x_hat' = A_r x_hat + B_r u + L (y - C_r x_hat)``
    (`partcb.lqg.lqg_design`); ``R`` maps a disturbance ``d`` added to the measured
    output ``y = G_r u + d`` to the control ``u``, the loop the error ``Delta`` closes.

    Returns
    -------
    A, B, C, D : ndarray
    """
    n = A_r.shape[0]
    A = np.block([[A_r, -B_r @ K], [L @ C_r, A_r - B_r @ K - L @ C_r]])
    B = np.vstack([np.zeros((n, L.shape[1])), L])
    C = np.hstack([np.zeros((K.shape[0], n)), -K])
    return A, B, C, np.zeros((K.shape[0], L.shape[1]))


def _series(s1, s2):
    """``s2 * s1`` (the output of s1 feeds s2) as a state space."""
    A1, B1, C1, D1 = s1
    A2, B2, C2, D2 = s2
    A = np.block([[A1, np.zeros((A1.shape[0], A2.shape[0]))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def hinf_norm(A, B, C, D) -> float:
    """``sup_w sigma_max(C (iw - A)^-1 B + D)`` of a stable system (slycot ``ab13dd``).

    Raises
    ------
    CertificateError
        If the system is not stable (its norm is then infinite).
    """
    if A.size and np.linalg.eigvals(A).real.max() >= 0:
        raise CertificateError("the loop is not stable on the ROM: nothing to certify")
    control = require("control", "control", "the closed-loop certificate")
    g, _ = control.linfnorm(control.ss(A, B, C, D), tol=HINF_TOL)
    return float(g) * (1 + 10 * HINF_TOL)


def _misfit(d: ResidualData) -> tuple[np.ndarray, np.ndarray]:
    """Per-mode weights of partcb's damping misfit ``dC = C_xi - (ROM's modal damping)``.

    ``c_k >= ||K^-1/2 dC x_k||`` and ``u_k = e_k / theta_k^(1/4)`` with
    ``|x_j' dC x_k| <= 2 xi e_j e_k / (sqrt(theta_j) + sqrt(theta_k)) <= xi u_j u_k``.
    """
    sq = np.sqrt(d.theta)
    lam_lo = np.sqrt(max(d.spectrum.lambda_min, 0.0))
    c = 2 * d.xi * np.minimum(d.e / (sq + lam_lo), d.e_m)
    return c, d.e / np.sqrt(sq)


def _residual_systems(d: ResidualData, A_m: np.ndarray):
    """``V_p`` and ``V_d^T`` on the ROM's modal states ``x = [zeta; zeta']``.

    ``V_p = [L' b_p; sqrt(n) c zeta'; sqrt(xi n) u zeta']`` with ``L' b_p`` the residual
    coordinates of `partcb.frfbound` (``s^2 zeta = g f - Theta zeta - D zeta'`` makes them
    outputs of the state) and the misfit weights of `_misfit` on the velocities it acts
    on; ``V_d = [L' b_d; sqrt(n) c zeta_d'; sqrt(xi n) u zeta_d]`` for the loads ``S1'``.
    """
    n = d.theta.size
    Th = np.diag(d.theta)
    Z = np.zeros((n, n))
    c, u = _misfit(d)
    Wc, Wu = np.sqrt(n) * np.diag(c), np.sqrt(d.xi * n) * np.diag(u)

    def system(load, L_load, dual):
        # the mass slot: -(s^2 + s (a + D_xi)) zeta = -load + Theta zeta + b Theta zeta'
        rows = [np.hstack([d.L_M @ Th, d.L_M @ (d.b * Th)])]
        if d.xi > 0:
            rows.append(np.hstack([Z, Wc]))
            rows.append(np.hstack([Wu, Z]) if dual else np.hstack([Z, Wu]))
        C = np.vstack(rows)
        extra = np.zeros((C.shape[0] - L_load.shape[0], load.shape[1]))
        D = np.vstack([L_load - d.L_M @ load, extra])
        B = np.vstack([np.zeros_like(load), load])
        return A_m, B, C, D

    Vp = system(d.g, d.L_B, False)
    A, B, C, D = system(d.c1.T, d.L_1, True)
    return Vp, (A.T, C.T, B.T, D.T)


def _block_scaling(rows: int, n: int, rho: float, t: float, d: float):
    """Output and input scalings of ``H = V_p R V_d'`` that fold ``Omega``'s bounds into it.

    ``Omega = diag(J' Z J, E)``, ``J = [U, W]`` (`_residual_systems`' rows: ``m`` residual
    coordinates, ``n`` misfit columns ``W``, ``n`` misfit weights of ``E``): ``U`` has
    orthonormal columns, ``||W|| <= 1``, ``||Z|| <= rho``, ``||E|| <= 1``. With ``T =
    diag(I_m, t I_n)``, ``J = [U, W / t] T`` so ``J' Z J = T Omega_1 T`` with ``||Omega_1||
    <= beta = rho (1 + 1 / t^2)``; and ``diag(Omega_1 / beta, E)`` commutes with ``diag(I,
    d I_n)``. So ``det(I - Omega H) = det(I - Omega' Hs)`` with ``||Omega'||_inf <= 1`` and
    ``Hs = diag(beta, beta t, 1 / d) H diag(1, t, d)``: ``||Hs||_inf < 1`` proves the loop
    (small gain), for any ``t, d > 0``. ``n = 0``: no misfit rows, ``beta = rho``.
    """
    m = rows - 2 * n
    if n == 0:
        return np.full(rows, rho), np.ones(rows)
    beta = rho * (1 + 1 / t**2)
    out = np.concatenate([np.full(m, beta), np.full(n, beta * t), np.full(n, 1 / d)])
    inn = np.concatenate([np.ones(m), np.full(n, t), np.full(n, d)])
    return out, inn


def _choose_scaling(H, n: int, rho: float, A_r: np.ndarray) -> tuple[float, float]:
    """The block scalings ``(t, d)`` of `_block_scaling`, chosen on sampled frequencies.

    Only the choice is sampled (any ``t, d > 0`` gives a rigorous margin): a coordinate
    search over a logarithmic grid, from the unscaled ``t = d = 1``, of the sampled
    ``max_w ||[s_i ||H_ij(iw)|| s'_j]||`` (the 3 x 3 matrix of the scaled block norms,
    an upper bound of ``||Hs(iw)||`` that costs nothing per candidate).
    """
    if n == 0:
        return 1.0, 1.0
    A, B, C, D = H
    ev = np.abs(np.linalg.eigvals(A_r))
    ev = ev[ev > 0]
    lo, hi = (ev.min(), ev.max()) if ev.size else (1.0, 1.0)
    w = np.unique(np.concatenate([np.geomspace(lo / 10, 10 * hi, 200), ev]))
    m = C.shape[0] - 2 * n
    cuts = [slice(0, m), slice(m, m + n), slice(m + n, m + 2 * n)]
    eye = np.eye(A.shape[0])
    blocks = np.empty((w.size, 3, 3))
    for k, wk in enumerate(w):
        Hk = C @ np.linalg.solve(1j * wk * eye - A, B) + D
        for a, ra in enumerate(cuts):
            for b, cb in enumerate(cuts):
                sub = Hk[ra, cb]
                blocks[k, a, b] = np.linalg.norm(sub, 2) if sub.size else 0.0

    def peak(t, d):
        beta = rho * (1 + 1 / t**2)
        out, inn = np.array([beta, beta * t, 1 / d]), np.array([1.0, t, d])
        scaled = out[None, :, None] * blocks * inn[None, None, :]
        return np.linalg.norm(scaled, 2, axis=(1, 2)).max()

    t, d = 1.0, 1.0
    best = peak(t, d)
    grid = np.geomspace(1e-3, 1e3, 37)
    for _ in range(3):
        for which in ("d", "t"):
            for v in grid:
                cand = (t, v) if which == "d" else (v, d)
                val = peak(*cand)
                if val < best:
                    best, (t, d) = val, cand
    return float(t), float(d)


def small_gain_certificate(rom_ss, K, L, *, data: ResidualData | None = None, hsv_bound=None):
    """Certify that a controller designed on a ROM stabilises the complete model.

    Parameters
    ----------
    rom_ss : tuple of ndarray
        ``(A, B, C, D)`` the controller was designed on (`ReducedModel.state_space`).
    K, L : ndarray
        LQR and Kalman gains (`partcb.lqg.lqg_design`).
    data : ResidualData, optional
        `partcb.frfbound.residual_data` of a Galerkin ROM.
    hsv_bound : float, optional
        For balanced truncation: ``2 sum(discarded Hankel singular values)``.

    Returns
    -------
    dict
        ``certified_stable`` (True: proved; False: not proved), ``small_gain_margin``
        (the certified upper bound of ``sup_w sigma(Delta) sigma(R)``; None where no bound
        exists), ``small_gain_note`` (how it was obtained, or why not).
    """
    A_r, B_r, C_r, _ = rom_ss
    R = loop_transfer(A_r, B_r, C_r, K, L)
    try:
        if data is not None:
            if np.any(data.c2):
                raise CertificateError(
                    "velocity outputs: the residual of the dual problem grows with w, so no "
                    "bound holds over all frequencies"
                )
            rho = rho_global(data.xi_min)
            if not np.isfinite(rho):
                raise CertificateError("an exact mode may be undamped: Delta is not stable")
            Vp, VdT = _residual_systems(data, A_r)
            H = _series(_series(VdT, R), Vp)
            n = data.theta.size if data.xi > 0 else 0
            t, dsc = _choose_scaling(H, n, rho, A_r)
            out_s, in_s = _block_scaling(H[2].shape[0], n, rho, t, dsc)
            A, B, C, D = H
            margin = hinf_norm(A, B * in_s[None, :], out_s[:, None] * C, out_s[:, None] * D * in_s)
            how = (
                f"||S_o V_p R V_d' S_i||_inf with Omega's bounds in the block scalings (rho <= "
                f"{rho:.4g}, t = {t:.3g}, d = {dsc:.3g}; slycot ab13dd, all w >= 0)"
            )
        elif hsv_bound is not None:
            h = hinf_norm(*R)
            margin = float(hsv_bound) * h
            how = f"||Delta||_inf <= 2 sum(discarded HSV) = {hsv_bound:.4g}, ||R||_inf = {h:.4g}"
        else:
            raise CertificateError("the ROM has no certified error bound")
    except (PartcbError, ModelError, np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        return {
            "certified_stable": False,
            "small_gain_margin": None,
            "small_gain_note": f"not proved: {exc}",
        }
    ok = bool(margin < 1)
    note = ("proved" if ok else "not proved (margin >= 1 proves nothing either way)") + "; " + how
    return {"certified_stable": ok, "small_gain_margin": float(margin), "small_gain_note": note}


def certify_loop(model, rom, *, xi: float, g0: float, weights, omega: np.ndarray) -> dict:
    """The FRF bound's H-infinity over a band and the small-gain verdict of one ROM.

    The LQG controller is the one `partcb.lqg.closed_loop_check` designs on
    ``rom.state_space(xi)`` (`partcb.lqg.lqg_design`, the same weights and scale ``g0``).

    Parameters
    ----------
    model : StructuralModel
        The complete model (its C, if any, Rayleigh).
    rom : ReducedModel or StateSpaceROM
    xi : float
        Modal damping of every mode (the ROM's and the complete model's).
    g0 : float
        Output scale of the LQG weights.
    weights : LQGWeights
    omega : ndarray
        The band [rad/s] of the FRF bound's H-infinity.

    Returns
    -------
    dict
        ``frf_bound_hinf`` (max over ``omega`` of ``||bound(w)||_F``, None where there is no
        bound), ``frf_bound_note``, and `small_gain_certificate`'s keys.
    """
    from .frfbound import frf_error_bound, rom_residuals
    from .lqg import LQG_ERRORS, lqg_design

    out: dict = {"frf_bound_hinf": None, "frf_bound_note": None}
    data = hsv = None
    try:
        if hasattr(rom, "Phi"):
            data = rom_residuals(model, rom, xi=xi)
            out["frf_bound_hinf"] = frf_error_bound(model, rom, omega, data=data).hinf
        else:
            fb = frf_error_bound(model, rom, omega, xi=xi)
            out["frf_bound_hinf"] = fb.hinf
            hsv = 2 * float(rom.info["hsv_discarded_sum"])
    except PartcbError as exc:
        out["frf_bound_note"] = f"no certified FRF bound: {exc}"
    ss = rom.state_space(xi)
    try:
        K, L = lqg_design(ss[0], ss[1], ss[2], weights, g0)
    except LQG_ERRORS as exc:
        out.update(
            certified_stable=False,
            small_gain_margin=None,
            small_gain_note=f"not proved: the LQG design failed ({type(exc).__name__})",
        )
        return out
    out.update(small_gain_certificate(ss, K, L, data=data, hsv_bound=hsv))
    return out
