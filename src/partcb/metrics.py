"""Metrics of a ROM against the complete model, one rule for every method.

The `Reference` holds the complete model in modal form (DS-N: all modes, every mode
damped by the same modal ratio ``xi``), computed once; `eigen_metrics`,
`response_metrics` and `frf_metrics` judge a ROM against it (see `partcb.compare`).
The reference is built in `partcb.reference`, the exact first-order computations the
measures use (modal form, H2, responses, FRF) are `partcb.firstorder`; both are
re-exported here.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from .firstorder import h2_error, h2_inner, modal_form, sigma_max, ss_frf, ss_response
from .model import StructuralModel
from .reference import (
    COMPARE_MAX_DOF,
    RESPONSE_SAMPLES_MIN,
    Reference,
    check_xi,
    frequency_grid,
    reference,
)
from .response import (
    cumulative_error,
    frf_modal,
    mac,
    max_error,
    modal_response,
    rom_modal_system,
)
from .rom import ROM, StateSpaceROM

__all__ = [
    "COMPARE_MAX_DOF",
    "RESPONSE_SAMPLES_MIN",
    "MAC_RTOL",
    "Reference",
    "reference",
    "check_xi",
    "modal_form",
    "h2_inner",
    "h2_error",
    "frequency_grid",
    "ss_response",
    "ss_frf",
    "is_first_order",
    "match_modes",
    "eigen_metrics",
    "rom_response",
    "rom_frf",
    "response_metrics",
    "sigma_max",
    "frf_metrics",
]


def is_first_order(rom: ROM) -> bool:
    """Whether ``rom`` exists only in first-order form (balanced truncation)."""
    return isinstance(rom, StateSpaceROM)


# ------------------------------------------------------------------- metrics
def match_modes(w2_rom: np.ndarray, w2_full: np.ndarray) -> np.ndarray:
    """The complete model's mode matched to each ROM eigenvalue (one-to-one, Hungarian).

    The assignment minimises the total ``|ln omega*_i - ln omega_j|`` (log frequency,
    so a mismatch counts as much in a high band as in a low one); every ROM eigenvalue
    gets a distinct full mode. The same rule serves the eigenvalue error
    (`eigen_metrics`) and the residual modes of the spillover check
    (`closed_loop_check`), for every method.

    Parameters
    ----------
    w2_rom : ndarray
        The ROM's ``omega*^2`` (first-order ROMs: ``|lambda|^2`` of the poles).
    w2_full : ndarray
        The complete model's ``omega^2`` (all > 0).

    Returns
    -------
    ndarray of int, shape w2_rom.shape
        Index into ``w2_full`` per ROM eigenvalue; -1 where there are more ROM
        eigenvalues than full modes (left unmatched).
    """
    tiny = np.finfo(float).tiny
    lr = np.log(np.maximum(np.asarray(w2_rom, dtype=float), tiny))
    lf = np.log(np.maximum(np.asarray(w2_full, dtype=float), tiny))
    rows, cols = linear_sum_assignment(np.abs(lr[:, None] - lf[None, :]))
    out = np.full(lr.size, -1, dtype=int)
    out[rows] = cols
    return out


#: Full modes whose ``omega^2`` agree to this relative tolerance span one eigenspace
#: (repeated eigenvalue) for the MAC of `eigen_metrics`.
MAC_RTOL = 1e-6


def eigen_metrics(rom: ROM, ref: Reference, model: StructuralModel, k: int = 10) -> dict:
    """Relative eigenvalue errors and MAC of the ROM's lowest ``k`` modes (one rule).

    Every method: the ROM's lowest ``k`` eigenvalues ``omega*_i^2`` (first-order ROMs:
    ``|lambda|^2`` of the poles) are matched to full modes ``j(i)`` by `match_modes`;
    the error is ``|omega*_i^2 - omega_j(i)^2| / omega_j(i)^2``, and the MAC (second
    order, M-weighted) is taken between the expanded mode ``T phi*_i`` and the full
    mode ``phi_j(i)`` (summed over the full modes of the same eigenvalue, to
    `MAC_RTOL`, where it is repeated: the MAC with the eigenspace).

    The matched error says whether the ROM's eigenvalues are true eigenvalues; it
    does not see a skipped mode, and a low MAC flags a pair matched by frequency only.
    Second-order ROMs therefore also report the error by index,
    ``|omega*_j^2 - omega_j^2| / omega_j^2`` for ``j < k``, which does.

    Returns
    -------
    dict
        ``eig_err`` (max over the k, matched), ``eig_errs`` (list), ``eig_k``,
        ``eig_match`` (full-mode index per ROM eigenvalue), ``eig_err_index`` (by
        index; None for first-order ROMs), ``mac_min`` (smallest MAC of the matched
        pairs; None for first-order ROMs, which have no mode shapes).
    """
    order = np.argsort(rom.omega2, kind="stable")
    k = int(min(k, order.size, ref.omega2.size))
    order = order[:k]
    w2 = rom.omega2[order]
    idx = match_modes(w2, ref.omega2)
    w2_ref = ref.omega2[idx]
    err = np.abs(w2 - w2_ref) / w2_ref
    out = {
        "eig_err": float(err.max()),
        "eig_errs": err.tolist(),
        "eig_k": k,
        "eig_match": idx.tolist(),
        "eig_ref": "matched_modes",
        "eig_err_index": None,
        "mac_min": None,
    }
    if is_first_order(rom):
        return out
    out["eig_err_index"] = float(np.max(np.abs(w2 - ref.omega2[:k]) / ref.omega2[:k]))
    if rom.T is not None:
        # MAC against the eigenspace of the matched mode: where the complete model
        # has a repeated eigenvalue (symmetric structures) any basis of it is as good,
        # and the sum of the MACs over its M-orthonormal modes is basis independent
        same = np.abs(ref.omega2[None, :] - w2_ref[:, None]) <= MAC_RTOL * w2_ref[:, None]
        cols = np.flatnonzero(same.any(axis=0))
        m = mac(rom.T @ rom.Phi[:, order], ref.Phi[:, cols], model.M)
        out["mac_min"] = float(min(np.sum(m * same[:, cols], axis=1).min(), 1.0))
    return out


def rom_response(rom: ROM, t: np.ndarray, kind: str, xi: float) -> np.ndarray:
    """Step or impulse response of a ROM (unit input on every actuator)."""
    if is_first_order(rom):
        return ss_response(*rom.state_space(), t, kind)
    return modal_response(rom_modal_system(rom), t, kind=kind, xi=xi)


def rom_frf(rom: ROM, omega: np.ndarray, xi: float) -> np.ndarray:
    """FRF of a ROM at the angular frequencies ``omega``."""
    if is_first_order(rom):
        return ss_frf(*rom.state_space(), omega)
    return frf_modal(rom_modal_system(rom), omega, xi)


def response_metrics(rom: ROM, ref: Reference) -> dict:
    """Step and impulse errors at the sensors, normalised by the reference's maximum.

    Returns
    -------
    dict
        ``step_max``, ``impulse_max`` (``max |y - y_ref| / max |y_ref|``),
        ``step_cum``, ``impulse_cum`` (``eps / (max |y_ref| T_f)``), ``step_eps``
        (the paper's absolute ``eps``) and ``resp_err`` (= ``step_max``).
    """
    out = {}
    T_f = float(ref.t[-1] - ref.t[0])
    for kind, y_ref in (("step", ref.y_step), ("impulse", ref.y_impulse)):
        y = rom_response(rom, ref.t, kind, ref.xi)
        scale = float(np.abs(y_ref).max())
        eps = cumulative_error(ref.t, y, y_ref)
        out[f"{kind}_max"] = max_error(y, y_ref) / scale
        out[f"{kind}_cum"] = eps / (scale * T_f)
        out[f"{kind}_eps"] = eps
    out["resp_err"] = out["step_max"]
    return out


def frf_metrics(rom: ROM, ref: Reference) -> dict:
    """Relative H-infinity error over the sampled band and relative H2 error.

    Returns
    -------
    dict
        ``frf_err`` = ``max_w sigma(H - H_ref) / max_w sigma(H_ref)`` and ``h2_err`` =
        ``||G - G_ref||_2 / ||G_ref||_2`` (None where a ROM is not strictly proper).
    """
    H = rom_frf(rom, ref.omega, ref.xi)
    frf_err = float(sigma_max(H - ref.H).max() / sigma_max(ref.H).max())
    Ar, Br, Cr, Dr = rom.state_space(ref.xi)
    h2 = None
    if not np.any(Dr):
        h2 = h2_error(ref.form, modal_form(Ar, Br, Cr), ref.h2**2) / ref.h2
    return {"frf_err": frf_err, "h2_err": h2}
