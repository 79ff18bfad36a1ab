"""A certified bound on the frequency-response error of a reduced model.

For a Galerkin ROM (basis ``T``, Ritz vectors ``X = T Phi*``) of the full model
``A(w) u = B0 f``, ``A(w) = K - w^2 M + i w C_tot``, ``y = (S1 + i w S2) u``, the error
of every input-output pair is bounded at any frequency by the primal-dual estimate::

    |G_ij - G_r,ij| <= rho(w) ||r_d,i||_{K^-1} ||r_p,j||_{K^-1} + w |z_i' D y_j|

(`frf_error_bound`; ``docs/evidence.md`` has the derivation; the first term is tightened
by splitting the exact spectrum at the Sturm shift, `partcb.frfgalerkin.spectral_split`).
Here

- ``r_p,j`` is the residual of the ROM's solution ``X y_j`` of input ``j``, ``r_d,i`` the
  residual of its solution ``X z_i`` of the dual problem (load: output row ``i``);
- ``rho(w) = max_j lambda_j / |d_j(w)|`` over the exact spectrum, ``d_j`` the damped modal
  denominator: computed from certified spectral information (the Ritz intervals and a
  Sturm count, `partcb.certify`) and, over all ``w``, at most ``1 / (2 xi sqrt(1 - xi^2))``;
- the last term, and a part of each residual, come from partcb's damping rule: the ROM's
  modal damping ``xi`` acts on the ROM's modes, the full model's on the exact modes; the
  difference is bounded by the Gram matrices of the Ritz residuals of the ROM's modes
  (quadratically; ``D`` is that difference in the ROM's modes, `partcb.frfmisfit`).

The residual norms cost one block solve with ``K`` (``p + q + N_r`` columns) and one with
``M`` (``N_r`` columns, for the misfit), after which
every frequency costs ``O(N_r (p + q) m)`` small dense work. The full model's damping must
be diagonal in its modes: modal damping ``xi`` on every mode, Rayleigh ``C = a M + b K``,
or both; for any other C no certified bound is available (`CertificateError`). Balanced
truncation gets its classic a-priori bound, twice the sum of the discarded Hankel singular
values (an H-infinity bound of the error of every pair).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .certify import Interior
from .errors import CertificateError, ModelError, SingularMatrixError
from .frfgalerkin import galerkin_bound
from .frfmisfit import ROUNDOFF, mass_gram
from .frfspectrum import (
    Spectrum,
    certified_spectrum,
    damping_of,
    rayleigh_coefficients,
    rho_global,
)
from .linalg import factorize

__all__ = [
    "FRFBound",
    "ResidualData",
    "Spectrum",
    "frf_error_bound",
    "residual_data",
    "rom_residuals",
    "rayleigh_coefficients",
    "rho_global",
]


@dataclass(frozen=True, eq=False)
class ResidualData:
    """Everything a bound needs of one ROM, after its one block solve (`residual_data`).

    Attributes
    ----------
    theta : ndarray, shape (N_r,)
        ROM eigenvalues.
    g : ndarray, shape (N_r, p)
        Modal input ``Phi*' T' B0``.
    c1, c2 : ndarray, shape (q, N_r)
        Modal outputs ``S1 X``, ``S2 X``.
    xi, a, b : float
        Modal damping ratio and Rayleigh coefficients of ``C = a M + b K``.
    L_B, L_1, L_2, L_M : ndarray, shape (m, p), (m, q), (m, q), (m, N_r)
        Square-root factors of the K-Gram of the residual blocks: the residual of a ROM
        solution has ``||r||_{K^-1} = ||L_B f + L_1 s1 + L_2 s2 + L_M v||`` with the
        coefficients of `FRFBound`'s derivation.
    fl_B, fl_1, fl_2, fl_M : ndarray
        Round-off floors of those columns (added with the coefficients' magnitudes).
    e : ndarray, shape (N_r,)
        ``||K x_k - theta_k M x_k||_{K^-1}`` of every ROM mode.
    e_m : ndarray, shape (N_r,)
        ``||K^-1 (K x_k - theta_k M x_k)||_M`` of every ROM mode.
    E : ndarray, shape (N_r, N_r)
        Gram matrix ``R' K^-1 R`` of those eigen-residuals (``R = K X - M X Theta``, round-off
        not included: it is ``theta_k fl_M,k`` per column); ``e_k <= sqrt(E_kk) + theta_k fl_M,k``.
    F0, fl_F0 : ndarray, shape (N_r, N_r), (N_r,), or None
        Gram matrix ``R' M^-1 R`` and the round-off of its columns (``||.||_{M^-1}``); None
        where ``M`` is singular.
    g2 : ndarray, shape (N_r,), or None
        ``||(K M^-1 - theta_k) r_k||_{K^-1}`` of every eigen-residual, round-off included
        (None where ``M`` is singular).
    spectrum : Spectrum
    sturm : dict or None
        The Sturm count that proved `spectrum` (`SturmResult.to_dict`).
    digest : str or None
        The model's `partcb.model.StructuralModel.digest`.
    """

    theta: np.ndarray
    g: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    xi: float
    a: float
    b: float
    L_B: np.ndarray
    L_1: np.ndarray
    L_2: np.ndarray
    L_M: np.ndarray
    fl_B: np.ndarray
    fl_1: np.ndarray
    fl_2: np.ndarray
    fl_M: np.ndarray
    e: np.ndarray
    e_m: np.ndarray
    spectrum: Spectrum
    sturm: dict | None
    E: np.ndarray | None = None
    F0: np.ndarray | None = None
    fl_F0: np.ndarray | None = None
    g2: np.ndarray | None = None
    digest: str | None = None

    @property
    def xi_min(self) -> float:
        """A lower bound of the damping ratio of every exact mode."""
        lam = max(self.spectrum.lambda_min, 0.0)
        a, b = self.a, self.b
        if a > 0 and b > 0:  # min over w >= w_1 of a / (2w) + b w / 2
            w_star = np.sqrt(a / b)
            w1 = np.sqrt(lam)
            extra = np.sqrt(a * b) if w_star >= w1 else a / (2 * w1) + b * w1 / 2
        else:
            extra = b * np.sqrt(lam) / 2  # a > 0 alone gives no floor (a / 2w -> 0)
        return float(self.xi + extra)

    def damping(self, w: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Viscous coefficient ``c(lambda) = 2 xi sqrt(lambda) + a + b lambda`` (increasing)."""
        lam = np.clip(lam, 0, None)
        return 2 * self.xi * np.sqrt(lam) + self.a + self.b * lam + 0 * w

    def rho(self, omega: np.ndarray) -> np.ndarray:
        """Certified ``max_j lambda_j / |d_j(w)|`` over the exact spectrum at each ``w``."""
        return np.maximum(*self.rho_parts(omega))

    def rho_parts(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``max_j lambda_j / |d_j(w)|`` over the Sturm-proved modes and over the rest.

        The first is taken over the ``n`` exact modes below the Sturm shift ``sigma``
        (their certified intervals; 0 where nothing is proved), the second over every
        exact mode with ``lambda >= sigma``; both are at most the global bound.
        """
        w = np.asarray(omega, dtype=float)
        g = rho_global(self.xi_min)
        sp_ = self.spectrum
        if sp_.sigma is None:
            return np.zeros(w.shape), np.full(w.shape, g)
        w2 = w[:, None] ** 2
        lo, hi = sp_.lower[None, :], sp_.upper[None, :]
        # lambda in [lo, hi]: lambda <= hi, |d|^2 >= dist(w^2, [lo, hi])^2 + w^2 c(lo)^2
        dist = np.maximum(np.maximum(lo - w2, w2 - hi), 0.0)
        den = np.sqrt(dist**2 + w2 * self.damping(0.0, lo) ** 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            r_int = np.where(den > 0, hi / den, np.inf).max(axis=1, initial=0.0)
            # lambda >= sigma > w^2: lambda / |lambda - w^2| is largest at sigma
            s = sp_.sigma
            r_tail = np.where(w**2 < s, s / (s - w**2), np.inf)
        return np.minimum(r_int, g), np.minimum(r_tail, g)


@dataclass(frozen=True, eq=False)
class FRFBound:
    """A certified bound of ``|G_ij(w) - G_r,ij(w)|`` (`frf_error_bound`).

    Attributes
    ----------
    omega : ndarray, shape (n_w,)
        Angular frequencies [rad/s].
    bound : ndarray, shape (n_w, q, p)
        Certified bound of the error of every input-output pair, floor included.
    g_r : ndarray, shape (n_w, q, p), complex
        The ROM's frequency response (the damping of the bound).
    floor : ndarray, shape (n_w, q, p)
        The round-off part of ``bound``.
    rho : ndarray, shape (n_w,)
        The spectral factor ``max_j lambda_j / |d_j(w)|`` (nan for balanced truncation).
    rho_global : float
        Its bound over all ``w >= 0``.
    xi : float
        Modal damping ratio of every mode.
    rayleigh : (float, float) or None
        ``(a, b)`` of ``C = a M + b K``.
    damping : str
        What damping the bound assumes, in words.
    kind : str
        ``"primal-dual"`` (Galerkin ROMs) or ``"hankel"`` (balanced truncation).
    sturm : dict or None
        The Sturm count behind ``rho`` (None: ``rho`` is the global bound).
    """

    omega: np.ndarray
    bound: np.ndarray
    g_r: np.ndarray
    floor: np.ndarray
    rho: np.ndarray
    rho_global: float
    xi: float
    rayleigh: tuple[float, float] | None
    damping: str
    kind: str
    sturm: dict | None = None

    @property
    def max_bound(self) -> np.ndarray:
        """Largest bound over the input-output pairs at each frequency."""
        return self.bound.reshape(self.omega.size, -1).max(axis=1)

    @property
    def g_max(self) -> np.ndarray:
        """Largest ``|G_r,ij|`` at each frequency."""
        return np.abs(self.g_r).reshape(self.omega.size, -1).max(axis=1)

    @property
    def hinf(self) -> float:
        """``max_w ||bound(w)||_F`` over the samples: a bound of ``sigma_max(G - G_r)`` there."""
        return float(np.sqrt((self.bound**2).sum(axis=(1, 2))).max(initial=0.0))

    def to_dict(self) -> dict:
        """The ``frf_bound`` record of ``check.json``."""
        return {
            "omega": self.omega.tolist(),
            "bound": self.max_bound.tolist(),
            "g_max": self.g_max.tolist(),
            "xi": self.xi,
            "rayleigh": None if self.rayleigh is None else list(self.rayleigh),
            "damping": self.damping,
            "kind": self.kind,
            "rho_global": None if not np.isfinite(self.rho_global) else self.rho_global,
            "hinf_band": self.hinf,
            "sturm": self.sturm,
        }


def residual_data(
    model, rom, *, xi: float | None = None, rayleigh=None, solver: str = "auto",
    interior: Interior | None = None,
) -> ResidualData:  # fmt: skip
    """The block solves behind `frf_error_bound` (one with K, one with M; and the closed loop).

    Parameters
    ----------
    model : StructuralModel
        The full model, with the B0/S1/S2 the ROM was made with.
    rom : ReducedModel
        A second-order ROM that kept its basis ``T``.
    xi, rayleigh, solver
        As in `frf_error_bound`.
    interior : Interior, optional
        The build's ``K^-1`` (its ``K_oo`` factor and Guyan system, shift 0): no factor
        of K is made (`partcb.methods.reduce` with ``evidence=True``).

    Returns
    -------
    ResidualData
        ``digest`` is the model's (`partcb.model.StructuralModel.digest`): a ROM file that
        stores these data bounds its error against that model only.
    """
    T = getattr(rom, "T", None)
    if not hasattr(rom, "Phi"):
        raise CertificateError(f"a {rom.method} ROM has no Galerkin basis")
    if T is None:
        raise ModelError("the FRF bound needs the ROM's basis T (save the ROM with include_T)")
    if rom.n_full != model.n_dof or T.shape[0] != model.n_dof:
        raise ModelError(
            f"the ROM was made from a model with {rom.n_full} DOF, this model has {model.n_dof}"
        )
    if model.B0 is None or model.S1 is None or rom.B_red is None or rom.S1_red is None:
        raise ModelError("the FRF bound needs inputs and outputs (B0, S1) in the model and ROM")
    if model.B0.shape[1] != rom.B_red.shape[1] or model.S1.shape[0] != rom.S1_red.shape[0]:
        raise ModelError(
            f"the ROM has {rom.B_red.shape[1]} inputs and {rom.S1_red.shape[0]} outputs, the "
            f"model {model.B0.shape[1]} and {model.S1.shape[0]}"
        )
    xi, a, b = damping_of(model, rom, xi, rayleigh)
    K, M = sp.csr_matrix(model.K), sp.csr_matrix(model.M)
    N = K.shape[0]
    if interior is None or interior.shift != 0.0 or not interior.definite:
        try:
            F = factorize(K, solver=solver, name="K")
        except SingularMatrixError:
            raise CertificateError(
                "K is singular (a free structure): the FRF bound needs a supported model"
            ) from None
        interior = Interior.build(
            K, M, np.arange(N), np.zeros(0, dtype=np.int64), F, 0.0, np.zeros((N, 0))
        )
    theta = np.asarray(rom.omega2, dtype=float)
    if np.any(theta <= 0):
        raise CertificateError("a reduced eigenvalue is not positive: K is not definite")
    X = np.asarray(T) @ rom.Phi
    MX = M @ X
    B = model.B0.toarray()
    S1t = model.S1.T.toarray()
    S2t = np.zeros_like(S1t) if model.S2 is None else model.S2.T.toarray()
    q = S1t.shape[1]
    has_v = bool(np.any(S2t))
    Y = np.hstack([B, S1t] + ([S2t] if has_v else []) + [MX])
    W = interior.solve(np.asfortranarray(Y), interior_block=False)[0]
    # K-orthogonal projection onto span(X): coefficient Theta^-1 X' K W = Theta^-1 X' Y
    P = W - X @ ((X.T @ Y) / theta[:, None])
    unproj = np.sqrt(np.clip(np.einsum("ij,ij->j", Y, W), 0, None))  # ||W_j||_K
    KP = K @ P
    Gam = P.T @ KP
    Gam = 0.5 * (Gam + Gam.T)
    lam, U = np.linalg.eigh(Gam)
    Lt = np.sqrt(np.clip(lam, 0, None))[:, None] * U.T  # ||Lt c|| = sqrt(c' Gam c)
    fl = ROUNDOFF * np.sqrt(N) * unproj
    p = B.shape[1]
    iB = slice(0, p)
    i1 = slice(p, p + q)
    i2 = slice(p + q, p + 2 * q) if has_v else slice(0, 0)
    iM = slice(Y.shape[1] - theta.size, Y.shape[1])
    V_M = W[:, iM]
    # eigen-residual of ROM mode k: K^-1 r_k = -theta_k P_M,k
    e = theta * np.sqrt(np.clip(np.diag(Gam)[iM], 0, None)) + theta * fl[iM]
    # ||K^-1 r_k||_M: with ||K^-1 r_k||_K it bounds the damping misfit of mode k
    PM = P[:, iM]
    e_m = theta * np.sqrt(np.clip(np.einsum("ij,ij->j", PM, M @ PM), 0, None)) + theta * fl[iM]
    F0, fl_F0, g2 = mass_gram(K, M, X, theta, solver, -theta * PM, e)
    spec, sturm, _ = certified_spectrum(
        model, theta, X, interior, MX, V_M, solver, rom.info, mass=(F0, fl_F0)
    )
    c1 = np.asarray(rom.S1_red @ rom.Phi)
    c2 = np.zeros_like(c1) if rom.S2_red is None else np.asarray(rom.S2_red @ rom.Phi)
    zq = np.zeros((Lt.shape[0], q))
    return ResidualData(
        theta=theta,
        g=rom.Phi.T @ rom.B_red,
        c1=c1,
        c2=c2,
        xi=xi,
        a=a,
        b=b,
        L_B=Lt[:, iB],
        L_1=Lt[:, i1],
        L_2=Lt[:, i2] if has_v else zq,
        L_M=Lt[:, iM],
        fl_B=fl[iB],
        fl_1=fl[i1],
        fl_2=fl[i2] if has_v else np.zeros(q),
        fl_M=fl[iM],
        e=e,
        e_m=e_m,
        spectrum=spec,
        sturm=sturm,
        E=theta[:, None] * Gam[iM, iM] * theta[None, :],
        F0=F0,
        fl_F0=fl_F0,
        g2=g2,
        digest=model.digest(),
    )


def rom_residuals(model, rom, *, xi=None, rayleigh=None, solver: str = "auto") -> ResidualData:
    """`residual_data` of ``rom``: the ones it stores (built with ``evidence=True``), or solved.

    Stored data hold for the model they were computed on (same `digest`); the damping
    (``xi``, Rayleigh) is the one asked for, since no solve depends on it.
    """
    d = getattr(rom, "residuals", None)
    if d is None:
        return residual_data(model, rom, xi=xi, rayleigh=rayleigh, solver=solver)
    if rom.n_full != model.n_dof or d.digest != model.digest():
        raise ModelError(
            "the ROM's stored FRF evidence was computed on another model (its matrices or "
            "inputs and outputs differ from this one's)"
        )
    xi, a, b = damping_of(model, rom, xi, rayleigh)
    return dataclasses.replace(d, xi=xi, a=a, b=b)


#: The old name of `partcb.frfgalerkin.galerkin_bound`.
_galerkin_bound = galerkin_bound


def frf_error_bound(
    model,
    rom,
    omega: np.ndarray,
    *,
    xi: float | None = None,
    rayleigh: tuple[float, float] | None = None,
    solver: str = "auto",
    data: ResidualData | None = None,
) -> FRFBound:
    """Certified bound of ``|G_ij(w) - G_r,ij(w)|`` for every input-output pair.

    ``G`` is the full model damped the way partcb defines it (the model's C plus modal
    damping ``xi`` on every exact mode), ``G_r`` the ROM as partcb builds it (its projected
    C plus ``xi`` on every ROM mode, `partcb.rom.ReducedModel.state_space`).

    Parameters
    ----------
    model : StructuralModel
        The full model (B0, S1, optional S2 and C), the one the ROM was made from.
    rom : ReducedModel or StateSpaceROM
        A Galerkin ROM with its basis ``T`` (every second-order method), or a balanced
        truncation (its Hankel bound).
    omega : array_like
        Angular frequencies [rad/s], ``>= 0``.
    xi : float, optional
        Modal damping ratio of every mode (default: the ROM's ``xi``).
    rayleigh : (float, float), optional
        ``(a, b)`` of a model whose C is ``a M + b K`` (checked); default: detected.
    solver : str
        Back end of the factorizations of ``K`` and of the Sturm count.
    data : ResidualData, optional
        `residual_data` of this ROM, already computed (no new solves).

    Returns
    -------
    FRFBound

    Raises
    ------
    CertificateError
        Where no certified bound is available: a C that is neither Rayleigh nor absent,
        per-mode damping ratios, a free structure (singular K).
    """
    omega = np.asarray(omega, dtype=float).ravel()
    if omega.size == 0 or np.any(~np.isfinite(omega)) or np.any(omega < 0):
        raise ModelError("omega must be a non-empty array of frequencies >= 0 [rad/s]")
    if not hasattr(rom, "Phi"):
        return _hankel_bound(model, rom, omega, xi)
    d = data or rom_residuals(model, rom, xi=xi, rayleigh=rayleigh, solver=solver)
    bound, floor, G_r, rho = galerkin_bound(d, omega)
    words = f"modal damping xi = {d.xi:g} on every mode"
    if d.a or d.b:
        words += f" plus Rayleigh C = {d.a:g} M + {d.b:g} K"
    return FRFBound(
        omega=omega,
        bound=bound,
        g_r=G_r,
        floor=floor,
        rho=rho,
        rho_global=rho_global(d.xi_min),
        xi=d.xi,
        rayleigh=(d.a, d.b) if (d.a or d.b) else None,
        damping=words,
        kind="primal-dual",
        sturm=d.sturm,
    )


def _hankel_bound(model, rom, omega, xi) -> FRFBound:
    """Balanced truncation: ``||G - G_r||_inf <= 2 sum(discarded Hankel singular values)``."""
    info = rom.info
    if "hsv_discarded_sum" not in info:
        raise CertificateError(f"a {rom.method} ROM carries no error bound")
    xi_rom = np.asarray(info.get("xi", 0.0), dtype=float)
    if xi is not None and not np.allclose(xi_rom, xi):
        raise CertificateError(
            f"the balanced ROM was truncated with xi = {xi_rom.ravel()[0]:g}; its bound holds "
            "for that damping only"
        )
    if model.C is not None:
        raise CertificateError("balanced truncation replaces the model's C by modal damping")
    A, B, C, D = rom.state_space()
    n = A.shape[0]
    G_r = np.empty((omega.size, C.shape[0], B.shape[1]), dtype=complex)
    for k, w in enumerate(omega):
        G_r[k] = C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D
    floor = ROUNDOFF * n * np.abs(G_r) + 1e-12 * float(np.sum(info.get("hsv", [0.0])[:1]))
    bound = 2 * float(info["hsv_discarded_sum"]) + floor
    x = float(xi_rom.ravel()[0]) if xi_rom.size else 0.0
    return FRFBound(
        omega=omega,
        bound=np.broadcast_to(bound, G_r.shape).copy(),
        g_r=G_r,
        floor=np.broadcast_to(floor, G_r.shape).copy(),
        rho=np.full(omega.size, np.nan),
        rho_global=np.nan,
        xi=x,
        rayleigh=None,
        damping=f"modal damping xi = {x:g} on every mode (the balanced truncation's)",
        kind="hankel",
    )
