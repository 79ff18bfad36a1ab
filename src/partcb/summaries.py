"""One-line summaries of a reduction for the reports and ``partcb reduce``.

Plain text from the records a reduction leaves (``ReducedModel.error_bound`` and
``info``): nothing is computed here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["certificate_summary"]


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
        ``info["certificate"]["sturm"]``: a failed count withdraws the per-mode claim.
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
