"""One-line summaries of a reduction for the reports and ``partcb reduce``.

Plain text from the records a reduction leaves (``ReducedModel.error_bound`` and
``info``: its certificate, refinement, Sturm count and mode budget); nothing is computed
here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["certificate_summary", "format_budget"]


def certificate_summary(
    error_bound: np.ndarray | None, refine: dict | None = None, sturm: dict | None = None
) -> str:
    """One line on the certified eigenvalue errors (and the refinement that got them).

    Parameters
    ----------
    error_bound : ndarray or None
        `partcb.rom.ReducedModel.error_bound`.
    refine : dict, optional
        ``info["refine"]`` of a refined basis (tol, steps, targets, uncertified modes).
    sturm : dict, optional
        ``info["certificate"]["sturm"]``: a failed count, or one that cannot assign the
        Ritz values to exact modes (``indexwise`` false), withdraws the per-mode claim.
    """
    if error_bound is None or len(error_bound) == 0:
        return "no certificate (the method or the file has none)"
    eb = np.asarray(error_bound)
    if sturm is not None and not sturm["passed"]:
        # imported here: `partcb.certify` re-exports this function, so importing the
        # package at module level would be circular
        from .certify.sturm import SturmResult

        res = SturmResult.from_dict(sturm)
        return (
            f"NOT certified per mode: the Sturm count finds {res.n_missing} exact mode(s) "
            f"below {np.sqrt(max(res.sigma, 0)) / (2 * np.pi):.4g} Hz missing from the ROM; "
            f"the bounds ({eb.max():.1e} at most) hold only for the nearest exact eigenvalue"
        )
    if sturm is not None and not sturm.get("indexwise", True):
        return (
            "NOT certified per mode: the Sturm count passed, but a Ritz value below its "
            "shift is too poor to tell which exact mode it approximates; the bounds "
            f"({eb.max():.1e} at most) hold only for the nearest exact eigenvalue"
        )
    if refine is None:
        k = min(10, eb.size)
        return (
            f"certified eigenvalue error (paper's basis, not refined): lowest {k} <= "
            f"{eb[:k].max():.1e}, all {eb.size} <= {eb.max():.1e}"
        )
    n, tol = refine["n_target"], refine["tol"]
    head = f"refined in {refine['steps']} steps: "
    if n == 0:  # no modal columns (no modes kept): nothing was refined
        head += "no modal columns to refine"
    elif refine["converged"]:
        head += f"lowest {n} modes certified <= {tol:.0e} (largest bound {eb[:n].max():.1e})"
    else:
        bad = refine["uncertified_modes"]
        head += (
            f"NOT all certified after the step limit: {len(bad)} of the lowest {n} modes "
            f"above {tol:.0e} (modes {', '.join(map(str, bad[:10]))}"
            + (" ...)" if len(bad) > 10 else ")")
            + f", largest bound {eb[:n].max():.1e}"
        )
    return head + f"; all {eb.size}: <= {eb.max():.1e}"


def format_budget(budget: Any) -> str:
    """One or two lines saying which rule chose which modes (for reports).

    Takes a `partcb.methods.budget.ModeBudget` or its `ModeBudget.to_dict` (as in
    ``ReducedModel.info["budget"]``).
    """
    # told from its dict without the ModeBudget class: `partcb.methods.budget` re-exports
    # this function, so importing from it here would close an import cycle
    b = budget if isinstance(budget, Mapping) else budget.to_dict()
    counts = ", ".join(map(str, b["n_modes"]))
    if b["rule"] == "explicit":
        head = f"mode budget (explicit): n_iq = {counts} (total {b['total']})"
    elif b["rule"] == "krylov":
        head = (
            f"mode budget: {b['total']} modal columns of the full pencil, no "
            "fixed-interface eigen-solve (every solve through the K_oo factor)"
        )
    elif b["rule"] == "total":
        head = (
            f"mode budget (total {b['requested']}, lowest fixed-interface modes over all "
            "subdomains, common cut-off "
            + ("none" if b["cutoff_hz"] is None else f"{b['cutoff_hz']:.4g} Hz")
            + f"): n_iq = {counts}"
        )
    else:
        head = (
            f"mode budget (band: fixed-interface modes below {b['factor']:g} x "
            f"{b['fmax_hz']:g} Hz = {b['factor'] * b['fmax_hz']:.4g} Hz): n_iq = {counts} "
            f"(total {b['total']})"
        )
        if b["capped"]:
            head += (
                f"\n  capped at max_modes = {b['requested']}: cut lowered to "
                f"{b['cutoff_hz']:.4g} Hz"
            )
    return head
