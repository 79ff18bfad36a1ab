"""Figures of the FRF evidence of ``partcb check``: every input-output pair, and the bound.

`plot_check_frf` draws the full against the reduced FRF of every pair, log-log;
`plot_frf_bound` the certified FRF error bound (`partcb.frfbound`) with ``max |G_r|`` and,
where known, the true error.
"""

from __future__ import annotations

import numpy as np

from .plots import new_axes

__all__ = ["FRF_GRID_MAX", "plot_check_frf", "plot_frf_bound"]


#: Most input-output pairs `plot_check_frf` draws as a grid of panels; above, every pair
#: is overlaid on one axes.
FRF_GRID_MAX = 16


def plot_check_frf(report, ax=None):
    """Full and reduced FRF magnitudes of every input -> output pair, log-log.

    Up to `FRF_GRID_MAX` pairs get a panel each (outputs down, inputs across); more are
    overlaid on one axes. The samples are those of `partcb.check.check_rom` (log-spaced,
    with a ladder at every resonance).

    Parameters
    ----------
    report : partcb.check.CheckReport
    ax : matplotlib Axes, optional
        Where to draw a single-panel figure (then every pair is overlaid on it).

    Returns
    -------
    matplotlib Axes
        The first panel.
    """
    if report.H_rom is None:
        ax = ax or new_axes((7, 4))
        ax.text(0.5, 0.5, "no FRF (see notices)", ha="center", transform=ax.transAxes)
        return ax
    f = report.freq_hz
    pos = f > 0  # a log axis has no 0 Hz
    q, p = report.H_rom.shape[1:]
    grid = ax is None and q * p <= FRF_GRID_MAX
    if grid:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(max(6.4, 3.2 * p), max(4.0, 2.6 * q)), layout="constrained")
        axes = np.atleast_2d(fig.subplots(q, p, squeeze=False, sharex=True))
    else:
        ax = ax or new_axes((7, 4.4))
        axes = np.full((q, p), ax, dtype=object)
    for i in range(q):
        for j in range(p):
            a = axes[i, j]
            first = (i, j) == (0, 0)
            if report.H_full is not None:
                a.loglog(
                    f[pos],
                    np.abs(report.H_full[pos, i, j]),
                    "k-",
                    lw=1.2,
                    label="full" if first or grid else None,
                )
            a.loglog(
                f[pos],
                np.abs(report.H_rom[pos, i, j]),
                "r--",
                lw=0.9,
                label="reduced" if first or grid else None,
            )
            if grid:
                a.set_title(f"output {i} <- input {j}", fontsize=9)
            a.grid(True, which="both", alpha=0.3)
    for a in axes[-1]:
        a.set_xlabel("frequency [Hz]")
    for a in axes[:, 0]:
        a.set_ylabel("|H| [sensor / input unit]")
    axes[0, 0].legend(fontsize=8)
    what = f"{q} x {p} pairs" + ("" if grid else ", overlaid")
    axes[0, 0].figure.suptitle(
        f"FRF, undamped: N = {report.n_full} vs N_r = {report.n_r} ({what}"
        + ("" if report.H_full is not None else "; full FRF not solved")
        + ")",
        fontsize=10,
    )
    return axes[0, 0]


def plot_frf_bound(report, ax=None):
    """``max |G_r|``, the certified error bound and the dense true error, log-log.

    Each curve is the largest over the input-output pairs at each frequency (the
    ``frf_bound`` record of ``check.json``); the true error only where the complete model
    was solved densely.

    Returns
    -------
    matplotlib Axes
    """
    ax = ax or new_axes((7, 4.4))
    fb = report.frf_bound
    if fb is None:
        ax.text(
            0.5, 0.5, "no certified FRF bound (see notices)", ha="center", transform=ax.transAxes
        )
        return ax
    f = fb.omega / (2 * np.pi)
    pos = f > 0
    ax.loglog(f[pos], fb.g_max[pos], "k-", lw=1.2, label="max |G_r| (ROM, damped)")
    ax.loglog(f[pos], fb.max_bound[pos], "b-", lw=1.2, label="certified error bound")
    t = report.frf_bound_true
    if t is not None:
        tm = t.reshape(t.shape[0], -1).max(axis=1)
        ax.loglog(
            f[pos],
            np.maximum(tm[pos], 1e-300),
            "r--",
            lw=0.9,
            label="true error (dense complete model)",
        )
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("magnitude [sensor / input unit]")
    ax.set_title(f"certified FRF error bound: {fb.damping}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax
