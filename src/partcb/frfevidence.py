"""The FRF evidence of `partcb.check.check_rom`: samples, the certified bound, the truth.

`frequency_grid` places the samples (log-spaced, with a ladder at every resonance),
`off_resonance` keeps undamped samples off the peaks, `bound_evidence` computes the
certified FRF error bound (`partcb.frfbound`) and, where the complete model is small
enough to solve densely, its true error; `bound_summary` says it in one line.
"""

from __future__ import annotations

import numpy as np

from .errors import CertificateError, ModelError
from .frfbound import FRFBound, frf_error_bound
from .methods.modal import DEFAULT_XI
from .model import StructuralModel
from .response import FULL_DENSE_MAX, full_modes

__all__ = ["bound_evidence", "bound_summary", "dense_frf", "frequency_grid", "off_resonance"]


def off_resonance(w: np.ndarray, res: np.ndarray, rel: float = 5e-3) -> np.ndarray:
    """Samples ``w`` moved to ``rel`` (relative) off every resonance ``res`` they come near.

    An undamped FRF is infinite at a resonance.
    """
    res = np.sort(res[res > 0])
    if res.size == 0:
        return w
    w = w.copy()
    for _ in range(3):
        idx = np.clip(np.searchsorted(res, w), 1, res.size) - 1
        for cand in (idx, np.minimum(idx + 1, res.size - 1)):
            r = res[cand]
            close = np.abs(w - r) < rel * r
            w[close] = np.where(w[close] < r[close], r[close] * (1 - rel), r[close] * (1 + rel))
    return w


def frequency_grid(lo: float, hi: float, n: int, resonances: np.ndarray) -> np.ndarray:
    """FRF samples [Hz]: ``n`` log-spaced in the band, plus a ladder at every resonance.

    A lower end of 0 starts the log grid at ``hi / 1000`` (with 0 itself as a sample).
    Each resonance inside the band gets samples at ``f (1 +- d)``, ``d`` = 0.5, 1.5 and
    4 % (the peaks of a lightly damped FRF are that narrow).
    """
    start = lo if lo > 0 else hi / 1000
    grid = np.geomspace(start, hi, max(n, 2))
    r = np.asarray(resonances, dtype=float)
    r = r[(r > start) & (r < hi)]
    ladder = np.array([0.005, 0.015, 0.04])
    extra = np.concatenate([r * (1 - ladder[:, None]), r * (1 + ladder[:, None])]).ravel()
    extra = extra[(extra >= start) & (extra <= hi)]
    out = np.unique(np.concatenate([grid, extra] + ([[0.0]] if lo == 0 else [])))
    return out


def dense_frf(model: StructuralModel, fb: FRFBound) -> tuple[np.ndarray, np.ndarray]:
    """The complete model's FRF at ``fb.omega`` with the bound's damping (dense modes).

    Returns the FRF and its round-off: ``2 (N + kappa) eps`` times the sum of the terms'
    magnitudes, ``kappa = lambda_max / lambda_min`` (the modes' own error: the modal sum
    is a solve with ``K``, accurate to ``kappa eps`` only; on a 912-DOF lattice, kappa
    5e4, the static response was off by 1.4e-18 against a sparse solve, where ``N eps``
    alone gave 3e-20).
    """
    lam, Phi = full_modes(model)
    a, b = fb.rayleigh or (0.0, 0.0)
    g = np.asarray((model.B0.T @ Phi).T)
    c1 = np.asarray(model.S1 @ Phi)
    c2 = np.zeros_like(c1) if model.S2 is None else np.asarray(model.S2 @ Phi)
    w = fb.omega[:, None]
    lam_c = np.clip(lam, 0, None)
    d = lam - w**2 + 1j * w * (2 * fb.xi * np.sqrt(lam_c) + a + b * lam)
    c = c1[None] + 1j * w[:, :, None] * c2[None]
    G = np.einsum("wqn,wn,np->wqp", c, 1 / d, g)
    mag = np.einsum("wqn,wn,np->wqp", np.abs(c), 1 / np.abs(d), np.abs(g))
    pos = lam[lam > 0]
    kappa = float(pos.max() / pos.min()) if pos.size else 1.0
    return G, 2 * (lam.size + kappa) * np.finfo(float).eps * mag


def bound_evidence(
    model: StructuralModel,
    rom,
    freq_hz: np.ndarray,
    f_rom: np.ndarray,
    *,
    xi: float | None,
    dense: bool,
    solver: str,
):
    """The certified bound at ``freq_hz`` plus the resonances ``f_rom``, and its truth.

    Parameters
    ----------
    model : StructuralModel
        The complete model with the ROM's inputs and outputs.
    rom : ReducedModel
    freq_hz, f_rom : ndarray
        Samples and the ROM's natural frequencies [Hz].
    xi : float or None
        Modal damping of the bound (default: the ROM's if positive, else `DEFAULT_XI`).
    dense : bool
        Also solve the complete model densely where it has at most `FULL_DENSE_MAX` DOF.
    solver : str

    Returns
    -------
    fb : FRFBound or None
    true, floor : ndarray or None
        ``|G - G_r|`` of the dense complete model and its round-off (`dense_frf`).
    notices : list of str
    """
    notices: list[str] = []
    xi_b = xi if xi is not None else (float(np.max(rom.xi)) or DEFAULT_XI)
    res_in = f_rom[(f_rom >= freq_hz[0]) & (f_rom <= freq_hz[-1])]
    omega = 2 * np.pi * np.unique(np.concatenate([freq_hz, res_in]))
    try:
        fb = frf_error_bound(model, rom, omega, xi=xi_b, solver=solver)
    except (CertificateError, ModelError) as exc:
        return None, None, None, [f"no certified FRF bound: {exc}"]
    if dense and model.n_dof <= FULL_DENSE_MAX:
        G, floor = dense_frf(model, fb)
        return fb, np.abs(G - fb.g_r), floor, notices
    notices.append(
        f"the damped full FRF is not solved above {FULL_DENSE_MAX} DOF (or without the full "
        "solve): the certified bound is the evidence"
    )
    return fb, None, None, notices


def bound_summary(fb: FRFBound | None, true=None, floor=None) -> str | None:
    """One line on a certified FRF error bound (and its dense truth, if given)."""
    if fb is None:
        return None
    rel = fb.max_bound.max() / max(fb.g_max.max(), np.finfo(float).tiny)
    line = (
        f"certified FRF error bound ({fb.damping}; {fb.omega.size} frequencies "
        f"{fb.omega[0] / (2 * np.pi):.4g}-{fb.omega[-1] / (2 * np.pi):.4g} Hz): "
        f"max over pairs and band {fb.max_bound.max():.2e} ({rel:.1e} of max |G_r|), "
        f"H-inf over the samples {fb.hinf:.2e}"
    )
    if true is not None:
        covered = bool(np.all(true <= fb.bound + floor))
        line += (
            f"; dense true error max {true.max():.2e}, covered everywhere (to the dense "
            f"reference's round-off): {covered}"
        )
    return line
