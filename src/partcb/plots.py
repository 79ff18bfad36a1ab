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
    "truss_plot",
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


def frequency_diagram(
    columns: Mapping[str, np.ndarray], *, ax=None, bands=(1000.0, 2000.0), ylim=None
):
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
    for k, w2 in enumerate(columns.values()):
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


def response_plot(
    t: np.ndarray,
    curves: Mapping[str, np.ndarray],
    *,
    ax=None,
    ylabel: str = r"$u_a$ [mm]",
    scale: float = 1e3,
    title: str = "",
):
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
        ax.plot(
            t * 1e3, np.asarray(y) * scale, styles[k % 4], lw=1.6 if k == 0 else 1.2, label=label
        )
    ax.set_xlabel("time [ms]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    return ax


def response_figure(
    t: np.ndarray,
    curves: Mapping[str, np.ndarray],
    *,
    title: str = "",
    ylabel: str = r"$u_a$ [mm]",
    scale: float = 1e3,
):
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
        bot.plot(
            t * 1e3,
            (np.asarray(y) - ref) * scale,
            ["-", "--", "-.", ":"][k % 4],
            color=f"C{k}",
            label=f"{label} - {ref_label}",
        )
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


def truss_plot(
    coords: np.ndarray,
    members: np.ndarray,
    *,
    node_group: np.ndarray | None = None,
    group_names: Mapping[int, str] | None = None,
    marks: Mapping[str, np.ndarray] | None = None,
    arrows: tuple[np.ndarray, np.ndarray] | None = None,
    title: str = "",
):
    """3-D view of a truss: members coloured by the group of their nodes (e.g. subdomain).

    Parameters
    ----------
    coords : ndarray, shape (n_nodes, 3)
    members : ndarray of int, shape (n_members, 2)
    node_group : ndarray of int, shape (n_nodes,), optional
        Group of each node (``-1``: clamped / none); a member takes its groups' max.
    group_names : mapping group -> label, optional
    marks : mapping label -> node indices, optional
        Nodes to mark (e.g. added masses).
    arrows : (nodes, direction), optional
        Force arrows at the given nodes along a unit direction vector.
    title : str

    Returns
    -------
    Axes3D
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 7.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    g = np.zeros(len(coords), int) if node_group is None else np.asarray(node_group)
    mg = np.maximum(g[members[:, 0]], g[members[:, 1]])
    names = dict(group_names or {})
    for grp in np.unique(mg):
        seg = members[mg == grp]
        for k, (a, b) in enumerate(seg):
            xyz = coords[[a, b]]
            ax.plot(
                *xyz.T,
                color="0.6" if grp < 0 else f"C{grp}",
                lw=1.2,
                label=names.get(int(grp)) if k == 0 else None,
            )
    for k, (label, nodes) in enumerate((marks or {}).items()):
        ax.scatter(*coords[nodes].T, s=40, color=f"C{k + 3}", label=label, depthshade=False)
    if arrows is not None:
        nodes, d = arrows
        span = np.ptp(coords, axis=0)
        length = 0.5 * np.min(span[span > 0])
        ax.quiver(
            *coords[nodes].T,
            *np.repeat(np.asarray(d, float)[None] * length, len(nodes), 0).T,
            color="k",
            label="forces",
            arrow_length_ratio=0.3,
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_box_aspect(np.ptp(coords, axis=0) + 0.3 * np.ptp(coords, axis=0).max())
    fig.legend(loc="lower center", fontsize=8, ncols=2)
    if title:
        ax.set_title(title)
    return ax
