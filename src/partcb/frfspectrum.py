"""What the FRF bound may assume of the complete model: its damping and its spectrum.

`damping_of` accepts modal damping ``xi`` on every mode, Rayleigh ``C = a M + b K`` or
both (the forms whose C is diagonal in the undamped modes) and refuses any other;
`certified_spectrum` proves where the exact eigenvalues lie (certified Ritz intervals and
a Sturm count, `partcb.certify`), which bounds the spectral factor ``rho(w)`` of
`partcb.frfbound`; `rho_global` bounds it over all frequencies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .certify import SturmResult, ritz_bounds, ritz_residuals, sturm_check, sturm_shift
from .errors import CertificateError, ModelError, SingularMatrixError

__all__ = [
    "RAYLEIGH_RTOL",
    "Spectrum",
    "certified_spectrum",
    "damping_of",
    "rayleigh_coefficients",
    "rho_global",
]

#: Largest relative misfit ``||C - a M - b K|| / ||C||`` accepted as Rayleigh damping.
RAYLEIGH_RTOL = 1e-10


def rho_global(xi_min: float) -> float:
    """``sup_{w, lambda} lambda / |lambda - w^2 + 2 i xi w sqrt(lambda)|`` for ``xi >= xi_min``.

    ``1 / (2 xi sqrt(1 - xi^2))`` below ``xi = 1/sqrt(2)``, 1 above; infinite without damping.
    """
    if not xi_min > 0:
        return np.inf
    if xi_min >= 1 / np.sqrt(2):
        return 1.0
    return 1.0 / (2 * xi_min * np.sqrt(1 - xi_min**2))


def rayleigh_coefficients(
    C: sp.spmatrix, K: sp.spmatrix, M: sp.spmatrix, rtol: float = RAYLEIGH_RTOL
) -> tuple[float, float] | None:
    """``(a, b)`` with ``C = a M + b K`` to ``rtol``, or None if C is not of that form.

    A least-squares fit on the union of the three sparsity patterns.
    """
    C, K, M = (sp.csr_matrix(A) for A in (C, K, M))
    pattern = abs(C) + abs(K) + abs(M)
    pattern = pattern.tocoo()
    rows, cols = pattern.row, pattern.col

    def vals(A):
        return np.asarray(A[rows, cols]).ravel()

    c, k, m = vals(C), vals(K), vals(M)
    sk, sm = max(np.abs(k).max(initial=0), 1e-300), max(np.abs(m).max(initial=0), 1e-300)
    coef, *_ = np.linalg.lstsq(np.column_stack([m / sm, k / sk]), c, rcond=None)
    a, b = coef[0] / sm, coef[1] / sk
    misfit = np.abs(c - a * m - b * k).max(initial=0.0)
    if misfit > rtol * max(np.abs(c).max(initial=0.0), 1e-300) or a < 0 or b < 0:
        return None
    return float(a), float(b)


@dataclass(frozen=True)
class Spectrum:
    """What is proved of the exact eigenvalues: where ``rho(w)`` may be taken.

    Attributes
    ----------
    lower, upper : ndarray, shape (n,)
        ``lambda_j`` in ``[lower_j, upper_j]`` for ``j < n`` (Ritz values above, certified
        lower bounds below).
    sigma : float or None
        ``lambda_{n+1} >= sigma`` (a passed Sturm count); None: nothing is proved, so
        ``rho`` is the global bound at every frequency.
    lambda_min : float
        A lower bound of the lowest exact eigenvalue (0 if none is proved).
    """

    lower: np.ndarray
    upper: np.ndarray
    sigma: float | None
    lambda_min: float


def damping_of(model, rom, xi, rayleigh) -> tuple[float, float, float]:
    """``(xi, a, b)`` the bound may assume, or a `CertificateError` saying why not."""
    xi = rom.xi if xi is None else xi
    xi_arr = np.asarray(xi, dtype=float)
    if xi_arr.ndim and np.unique(xi_arr).size > 1:
        raise CertificateError(
            "xi: per-mode damping ratios apply to the ROM's modes, not the full model's; "
            "no certified FRF bound is available (give one ratio for every mode)"
        )
    xi = float(xi_arr.ravel()[0]) if xi_arr.size else 0.0
    if not 0 <= xi < 1:
        raise ModelError(f"xi must lie in [0, 1), got {xi}")
    if model.C is None:
        if rayleigh is not None and any(rayleigh):
            raise ModelError("rayleigh=(a, b) was given, but the model has no C")
        return xi, 0.0, 0.0
    if getattr(rom, "C_red", None) is None:
        raise ModelError("the model has a C but the ROM has none: it was made from another model")
    fit = rayleigh_coefficients(model.C, model.K, model.M)
    if rayleigh is not None:
        a, b = (float(v) for v in rayleigh)
        ok = fit is not None and np.allclose(fit, (a, b), rtol=1e-8, atol=0)
        if not ok:
            raise CertificateError(
                f"the model's C is not a M + b K with (a, b) = ({a:g}, {b:g}): no certified "
                "FRF bound is available for this damping"
            )
    elif fit is None:
        raise CertificateError(
            "the model's C is neither Rayleigh (a M + b K, a, b >= 0) nor absent: its modes "
            "are not the undamped ones, so no certified FRF bound is available"
        )
    else:
        a, b = fit
    return xi, a, b


def certified_spectrum(
    model, theta, X, interior, MX, V, solver, rom_info, mass=(None, None)
) -> tuple[Spectrum, dict | None, np.ndarray]:
    """Certified eigenvalue intervals, proved complete by a Sturm count where it passes.

    Parameters
    ----------
    model : StructuralModel
    theta : ndarray, shape (N_r,)
        The ROM's eigenvalues; ``X`` (N x N_r) its M-orthonormal Ritz vectors, ``MX`` and
        ``V = K^-1 M X`` already computed with ``interior`` (`partcb.certify.Interior`).
    solver : str
        Back end of the Sturm counts.
    rom_info : dict
        The ROM's ``info`` (a passed Sturm count there is reused).
    mass : (ndarray, ndarray) or (None, None)
        ``R' M^-1 R`` of the Ritz residuals and its column round-off (`partcb.frfmisfit.
        mass_gram`): Lehmann's lower bounds, which need no index argument.

    Returns
    -------
    Spectrum, dict or None, ndarray
        What is proved, the Sturm count that proved it (None: nothing), and the Gram
        matrix of the Ritz residuals (`partcb.certify.RitzResiduals.G`).
    """
    rr = ritz_residuals(theta, X, interior, MX=MX, V=V)
    first = ritz_bounds(theta, X, interior, residuals=rr)
    n_r = theta.size
    tries = []
    old = (rom_info or {}).get("certificate", {}).get("sturm")
    if old is not None and old.get("passed"):
        tries.append(SturmResult.from_dict(old))
    # shifts where the count can pass: after a mode n whose next certified interval starts
    # clearly above it (a double or close pair, common in symmetric structures, cannot be
    # split); the highest such n first, then the widest gap
    if n_r >= 2:
        ratio = first["lower"][1:] / np.maximum(theta[:-1], np.finfo(float).tiny)
        gapped = [int(n) for n in np.flatnonzero(ratio > 1.02)[::-1] + 1]
        widest = int(np.argmax(ratio)) + 1
        tries += list(dict.fromkeys(gapped[:2] + [widest]))
    for t in tries:
        if isinstance(t, SturmResult):
            res = t
        else:
            sigma = sturm_shift(theta, first["lower"], t)
            try:
                res = sturm_check(model.K, model.M, theta, sigma, solver=solver)
            except (CertificateError, SingularMatrixError):
                continue
        if res.passed and res.n_below >= 1 and res.n_below <= n_r:
            n = res.n_below
            # the index-wise intervals of ritz_bounds hold where the Ritz intervals lie below
            # sigma; Lehmann's bounds hold whenever lambda_{n+1} >= sigma
            lower = np.full(n, -np.inf)
            if _below_shift(rr, n, res.sigma):
                b = ritz_bounds(theta, X, interior, residuals=rr, proved=(n, res.sigma))
                lower = b["lower"][:n]
            if mass[0] is not None and np.all(theta[:n] < res.sigma):
                lower = np.maximum(lower, _lehmann(rr, n, res.sigma, *mass))
            if not np.all(np.isfinite(lower)):
                continue
            lower = np.maximum(lower, 0.0)
            spec = Spectrum(lower, theta[:n].copy(), float(res.sigma), float(lower[0]))
            return spec, res.to_dict(), rr.G
    return Spectrum(np.zeros(0), np.zeros(0), None, 0.0), None, rr.G


def _below_shift(rr, n: int, sigma: float) -> bool:
    """Whether the residual intervals of the ``n`` lowest Ritz values lie below ``sigma``.

    A passed count says that ``n`` exact eigenvalues lie below ``sigma``, not that they are
    the ones the lowest ``n`` Ritz values approximate: a poor Ritz vector may sit between
    an exact mode below ``sigma`` and one just above. In the inverted pencil (``mu =
    1 / theta``) the Ritz values are grouped into clusters whose Kahan intervals
    ``[min mu - e_c, max mu + e_c]`` (``e_c^2 = lambda_max`` of the cluster's residual Gram
    matrix) are disjoint; each holds at least as many exact eigenvalues as it has members.
    If all of them lie below ``sigma`` (in ``lambda``), the count makes those exactly
    ``lambda_1 .. lambda_n``, in order, and the index-wise intervals of
    `partcb.certify.ritz_bounds` hold; otherwise the count proves nothing about indices.
    """
    G = 0.5 * (rr.G[:n, :n] + rr.G[:n, :n].T)
    mu = 1.0 / rr.rho[:n]  # descending: the Ritz values ascend

    def spread(g):
        return float(np.sqrt(max(np.linalg.eigvalsh(G[np.ix_(g, g)])[-1], 0.0)))

    groups = [[k] for k in range(n)]
    while True:
        merged = [groups[0]]
        for g in groups[1:]:
            prev = merged[-1]
            if mu[g].max() + spread(g) >= mu[prev].min() - spread(prev):
                merged[-1] = prev + g
            else:
                merged.append(g)
        if len(merged) == len(groups):
            break
        groups = merged
    e = np.empty(n)
    for g in groups:
        e[g] = spread(g)
    if np.any(mu <= e):
        return False
    shift = rr.sigma
    upper = (1.0 + rr.floor[:n]) / (mu - e) + shift + np.abs(rr.theta[:n] - shift - rr.rho[:n])
    return bool(np.all(upper < sigma))


def _lehmann(rr, n: int, sigma: float, F0: np.ndarray, fl: np.ndarray) -> np.ndarray:
    """Lehmann's lower bounds of ``lambda_1 .. lambda_n`` given ``lambda_{n+1} >= sigma``.

    For the M-orthonormal Ritz vectors of the ``n`` lowest Ritz values (``A0 = I``, ``A1 =
    Theta``, ``A2 = X' K M^-1 K X = F0 + Theta^2``, ``F0 = R' M^-1 R``), the eigenvalues
    ``tau_1 <= .. <= tau_n < 0`` of ``(Theta - sigma) v = tau (F0 + (Theta - sigma)^2) v``
    give ``lambda_{n+1-i} >= sigma + 1 / tau_i`` (Lehmann; Temple's inequality for one
    vector): no assumption on which exact mode a Ritz vector approximates. The round-off of
    ``F0`` is added on the diagonal (a larger matrix only lowers the bounds), that of the
    Rayleigh quotients as in `partcb.certify.ritz_bounds`.
    """
    t = rr.theta[:n] - sigma
    F = 0.5 * (F0[:n, :n] + F0[:n, :n].T)
    sq = np.sqrt(np.clip(np.diag(F), 0, None))
    f = fl[:n]
    dF = np.outer(f, sq) + np.outer(sq, f) + np.outer(f, f)
    Bm = F + np.diag(t**2 + dF.sum(axis=1))
    tau = sla.eigh(np.diag(t), Bm, eigvals_only=True)
    if not np.all(tau < 0):
        return np.full(n, -np.inf)
    lower = sigma + 1.0 / tau[::-1]
    shift = rr.sigma
    return lower * (1 - rr.floor[:n]) - np.abs(rr.theta[:n] - shift - rr.rho[:n])
