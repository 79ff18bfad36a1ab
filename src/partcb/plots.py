"""Figures. Every function draws on an ``ax`` it is given (or a new one) and returns it.

matplotlib is imported lazily so that the numerical core does not need it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = [
    "new_axes",
    "frequency_diagram",
    "response_plot",
    "response_figure",
    "balance_plot",
    "save",
]


def new_axes(figsize=(6.4, 4.4)):
    """A fresh figure and axes on the non-interactive Agg canvas."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig.add_subplot()


def save(ax, path) -> None:
    """Write the figure holding ``ax`` to ``path`` (PNG, 150 dpi)."""
    ax.figure.savefig(path, dpi=150)


def frequency_diagram(columns: Mapping[str, np.ndarray], *, ax=None, bands=(1000.0, 2000.0),
                      ylim=None):
    """Frequency diagram (paper Fig. 3): one column of ticks per model, at each eigenvalue.

    Parameters
    ----------
    columns : mapping label -> eigenvalues ``omega^2`` [rad^2/s^2]
    ax : matplotlib Axes, optional
    bands : sequence of float
        Eigenvalue levels marked by dashed lines.
    ylim : (float, float), optional
        Range of the eigenvalue axis.

    Returns
    -------
    Axes
    """
    ax = ax or new_axes()
    for k, (label, w2) in enumerate(columns.items()):
        ax.hlines(w2, k - 0.3, k + 0.3, color=f"C{k}", lw=1.2)
    for b in bands:
        ax.axhline(b, color="0.5", ls="--", lw=0.8)
    ax.set_xticks(range(len(columns)), [f"{lab}\n({len(w)} values)" for lab, w in columns.items()])
    ax.set_xlim(-0.6, len(columns) - 0.4)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_ylabel(r"eigenvalue $\omega^2$ [rad$^2$/s$^2$]")
    ax.set_title("Frequency diagram of the eigenvalues")
    return ax


def response_plot(t: np.ndarray, curves: Mapping[str, np.ndarray], *, ax=None,
                  ylabel: str = r"$u_a$ [mm]", scale: float = 1e3, title: str = ""):
    """Time histories of one output, several models overlaid (paper Figs. 4 and 6).

    Parameters
    ----------
    t : ndarray
        Times [s].
    curves : mapping label -> ndarray of len(t)
        Responses [m].
    ax : Axes, optional
    ylabel : str
    scale : float
        Factor applied to the responses (1e3: metres to millimetres).
    title : str

    Returns
    -------
    Axes
    """
    ax = ax or new_axes()
    styles = ["-", "--", "-.", ":"]
    for k, (label, y) in enumerate(curves.items()):
        ax.plot(t * 1e3, np.asarray(y) * scale, styles[k % 4], lw=1.6 if k == 0 else 1.2,
                label=label)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    return ax


def response_figure(t: np.ndarray, curves: Mapping[str, np.ndarray], *, title: str = "",
                    ylabel: str = r"$u_a$ [mm]", scale: float = 1e3):
    """Responses on top and their errors against the first curve below.

    Parameters
    ----------
    t : ndarray
        Times [s].
    curves : mapping label -> ndarray
        The first entry is the reference.
    title, ylabel : str
    scale : float
        Factor applied to the responses (1e3: metres to millimetres).

    Returns
    -------
    (Axes, Axes)
        The response and the error axes.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 6.4), layout="constrained")
    top, bot = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    response_plot(t, curves, ax=top, ylabel=ylabel, scale=scale, title=title)
    top.set_xlabel("")
    items = list(curves.items())
    ref_label, ref = items[0]
    for k, (label, y) in enumerate(items[1:], 1):
        bot.plot(t * 1e3, (np.asarray(y) - ref) * scale, ["-", "--", "-.", ":"][k % 4],
                 color=f"C{k}", label=f"{label} - {ref_label}")
    bot.axhline(0, color="0.5", lw=0.8)
    bot.set_xlabel("time [ms]")
    bot.set_ylabel("error " + ylabel)
    bot.grid(alpha=0.3)
    bot.legend()
    return top, bot


def balance_plot(r: np.ndarray, eps: Mapping[str, np.ndarray], *, ax=None, title: str = ""):
    """Cumulative error against the balance index r (paper Fig. 5), log scale.

    Parameters
    ----------
    r : ndarray
        Balance index ``(n_2q + n_2s) / N_r``.
    eps : mapping label -> ndarray of len(r)
        Cumulative errors [m s].
    ax : Axes, optional
    title : str

    Returns
    -------
    Axes
    """
    ax = ax or new_axes()
    for k, (label, e) in enumerate(eps.items()):
        e = np.broadcast_to(np.asarray(e, dtype=float), np.shape(r))
        ax.semilogy(r, e, "o-" if k == 0 else "--", ms=3, label=label)
    ax.set_xlabel(r"balance index $r = (n_{2q} + n_{2s}) / N_r$")
    ax.set_ylabel(r"cumulative error $\varepsilon = \int_0^{T_f}|u_a - u_a^{DS84}|\,dt$ [m s]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    if title:
        ax.set_title(title)
    return ax
