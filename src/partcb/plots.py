"""Figures. Every function draws on an ``ax`` it is given (or a new one) and returns it.

matplotlib is imported lazily so that the numerical core does not need it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .methods import METHOD_NAMES
from .metrics import sigma_max

__all__ = [
    "new_axes",
    "frequency_diagram",
    "response_plot",
    "response_figure",
    "balance_plot",
    "truss_plot",
    "save",
    "plot_check_frf",
    "plot_mac",
    "plot_errors",
    "plot_frf",
    "plot_poles",
    "compare_figures",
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


# ------------------------------------------------------------- check
def plot_check_frf(report, ax=None, *, output: int = 0, input: int = 0):
    """Overlay the full and reduced FRF magnitudes of one input -> output pair.

    Parameters
    ----------
    report : partcb.check.CheckReport
    ax : matplotlib Axes, optional
        Where to draw (a new figure if None).
    output, input : int
        Which sensor and actuator.

    Returns
    -------
    matplotlib Axes
    """
    if ax is None:
        ax = new_axes((7, 4))
    if report.H_full is None:
        ax.text(0.5, 0.5, "no FRF (see notices)", ha="center", transform=ax.transAxes)
        return ax
    f = report.freq_hz
    ax.semilogy(f, np.abs(report.H_full[:, output, input]), "k-", lw=1.5, label="full")
    ax.semilogy(f, np.abs(report.H_rom[:, output, input]), "r--", lw=1.0, label="reduced")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"|H| (output {output}, input {input})")
    ax.set_title(f"FRF, undamped: N = {report.n_full} vs N_r = {report.n_r}")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_mac(report, ax=None):
    """Draw the MAC matrix (full modes vs expanded reduced modes) as an image.

    Returns
    -------
    matplotlib Axes
    """
    if ax is None:
        ax = new_axes((5, 4.5))
    if report.mac is None:
        ax.text(0.5, 0.5, "no MAC (see notices)", ha="center", transform=ax.transAxes)
        return ax
    k = report.mac.shape[0]
    im = ax.imshow(
        report.mac,
        vmin=0,
        vmax=1,
        cmap="viridis",
        origin="upper",
        extent=(0.5, k + 0.5, k + 0.5, 0.5),
    )
    ax.set_xlabel("reduced mode")
    ax.set_ylabel("full mode")
    ax.set_title("MAC")
    ax.figure.colorbar(im, ax=ax)
    return ax


# ------------------------------------------------------------- compare
# ------------------------------------------------------------------- plots
def plot_errors(runs: Sequence[Mapping], metric: str = "eig_err", *, ax=None):
    """Error ``metric`` vs reduced size, one line per method (log scale)."""
    ax = ax or new_axes()
    for k, m in enumerate(METHOD_NAMES):
        rs = sorted(
            (r for r in runs if r["method"] == m and r.get(metric) is not None),
            key=lambda r: r["size"],
        )
        if rs:
            ax.semilogy(
                [r["size"] for r in rs],
                [max(r[metric], 1e-16) for r in rs],
                "o-",
                color=f"C{k}",
                label=m,
            )
    ax.set_xlabel("reduced size N_r")
    ax.set_ylabel(metric.replace("_", " "))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def plot_frf(
    omega: np.ndarray,
    H_ref: np.ndarray,
    curves: Mapping[str, np.ndarray],
    *,
    ax=None,
    title: str = "",
):
    """FRF magnitude (largest singular value) of the reference and of each ROM."""
    ax = ax or new_axes()
    f = omega / (2 * np.pi)
    ax.semilogy(f, sigma_max(H_ref), color="k", lw=2.0, label="complete model")
    for k, (label, H) in enumerate(curves.items()):
        ax.semilogy(f, sigma_max(H), color=f"C{k}", lw=1.0, label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(r"$\sigma_{max}(H)$")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def plot_poles(
    poles: Mapping[str, np.ndarray],
    *,
    open_loop: np.ndarray | None = None,
    ax=None,
    title: str = "",
):
    """Closed-loop pole map (upper half plane, symmetric-log real axis)."""
    ax = ax or new_axes()
    if open_loop is not None:
        p = open_loop[open_loop.imag >= 0]
        ax.plot(p.real, p.imag, "o", mfc="none", color="k", ms=6, label="open loop (complete)")
    for k, (label, p) in enumerate(poles.items()):
        p = p[p.imag >= 0]
        ax.plot(p.real, p.imag, "x", color=f"C{k}", ms=4, label=label)
    ax.axvline(0.0, color="r", lw=0.8)
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_xlabel("Re(s) [1/s]")
    ax.set_ylabel("Im(s) [rad/s]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def compare_figures(res: Mapping, out: Path) -> list[str]:
    """Write the PNG figures of a `partcb.compare.compare_model` result into ``out``."""
    names = []
    runs = res["runs"]
    for metric in ("eig_err", "step_max", "frf_err"):
        ax = plot_errors(runs, metric, ax=new_axes())
        ax.set_title(f"{metric.replace('_', ' ')} vs reduced size")
        save(ax, out / f"error_{metric}.png")
        names.append(f"error_{metric}.png")
    c = res["_curves"]
    for size in sorted({s for _, s in c["frf"]}):
        frf = {m: H for (m, s), H in c["frf"].items() if s == size}
        ax = plot_frf(c["omega"], c["H_ref"], frf, ax=new_axes(), title=f"FRF at N_r = {size}")
        save(ax, out / f"frf_{size}.png")
        poles = {m: p for (m, s), p in c["poles"].items() if s == size}
        ax = plot_poles(
            poles,
            open_loop=c["poles_open"],
            ax=new_axes(),
            title=f"closed-loop poles (LQG on the ROM, complete plant), N_r = {size}",
        )
        save(ax, out / f"poles_{size}.png")
        names += [f"frf_{size}.png", f"poles_{size}.png"]
    return names
