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
    "plot_mac",
    "plot_errors",
    "plot_frf",
    "plot_poles",
    "compare_figures",
    "method_style",
    "METRIC_LABELS",
]

#: Line styles of the methods, in `METHOD_NAMES` order: with the colour they tell apart
#: curves that coincide (at N_r = 4 the partitioned ROM is Guyan condensation).
_LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)))
_MARKERS = ("o", "s", "^", "v", "D", "x", "P")

#: Axis labels of the compare metrics (keys of `partcb.metrics`).
METRIC_LABELS = {
    "eig_err": "largest relative eigenvalue error, lowest k modes",
    "step_max": "step response error, max |y - y_ref| / max |y_ref|",
    "frf_err": r"relative $H_\infty$ FRF error",
}

#: How the paper's labels name partcb's methods (DS: modal truncation, SRM: partitioned).
PAPER_METHODS = {"DS": "modal", "SRM": "partitioned"}


def method_style(method: str | None) -> dict:
    """Colour, line style and marker of a method, the same in every figure.

    ``None`` is the complete (reference) model: black, solid, thick.
    """
    if method is None:
        return {"color": "k", "ls": "-", "marker": None, "lw": 2.0}
    k = METHOD_NAMES.index(method)
    return {
        "color": f"C{k}",
        "ls": _LINESTYLES[k % len(_LINESTYLES)],
        "marker": _MARKERS[k % len(_MARKERS)],
        "lw": 1.3,
    }


def _paper_method(label: str) -> str | None:
    """The method of a paper-style label ("DS34", "SRM34 refined"); None for the exact one."""
    if "exact" in label:
        return None
    for prefix, method in PAPER_METHODS.items():
        if label.startswith(prefix):
            return method + ("_refined" if "refined" in label else "")
    raise ValueError(f"no method for the curve label {label!r}")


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
    for label, y in curves.items():
        st = method_style(_paper_method(label))
        ax.plot(t * 1e3, np.asarray(y) * scale, color=st["color"], ls=st["ls"], lw=st["lw"],
                label=label)  # fmt: skip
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
    for label, y in items[1:]:
        st = method_style(_paper_method(label))
        bot.plot(
            t * 1e3,
            (np.asarray(y) - ref) * scale,
            color=st["color"],
            ls=st["ls"],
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
    for label, e in eps.items():
        e = np.broadcast_to(np.asarray(e, dtype=float), np.shape(r))
        st = method_style(_paper_method(label))
        ax.semilogy(r, e, color=st["color"], ls=st["ls"], marker=st["marker"], ms=3, label=label)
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
    # outside the axes: constrained layout makes room, so the x label is not covered
    fig.legend(loc="outside lower center", fontsize=8, ncols=2)
    if title:
        ax.set_title(title)
    return ax


# ------------------------------------------------------------- check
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
    for m in METHOD_NAMES:
        rs = sorted(
            (r for r in runs if r["method"] == m and r.get(metric) is not None),
            key=lambda r: r["size"],
        )
        if rs:
            ax.semilogy(
                [r["size"] for r in rs],
                [max(r[metric], 1e-16) for r in rs],
                label=m,
                **method_style(m),
            )
    ax.set_xlabel("reduced size N_r")
    ax.set_ylabel(METRIC_LABELS.get(metric, metric.replace("_", " ")), fontsize="small")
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
    for label, H in curves.items():
        st = method_style(label)
        ax.semilogy(f, sigma_max(H), color=st["color"], ls=st["ls"], lw=st["lw"], label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(r"$\sigma_{max}(H)$ [sensor unit / input unit; m/N in SI]")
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
    for label, p in poles.items():
        p = p[p.imag >= 0]
        st = method_style(label)
        ax.plot(p.real, p.imag, st["marker"], mfc="none", color=st["color"], ms=4, ls="",
                label=label)  # fmt: skip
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
        ax.set_title(f"{METRIC_LABELS.get(metric, metric)} vs reduced size", fontsize="small")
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
