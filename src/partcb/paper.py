"""The paper's four experiments on its 84-DOF space truss, and their report.

`run_experiments` computes every number of the four experiments (``docs/theory.md``,
section 10); `run_paper` also writes ``results.json``, ``summary.md`` and the figures.
Each paper claim is set beside our number with a verdict; claims that do not hold on
the reconstructed truss are reported, not hidden.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .errors import ModelError
from .methods import reduce
from .partition import Partition
from .response import (
    cumulative_error,
    direct_superposition,
    full_modes,
    mac,
    max_error,
    modal_response,
    rom_modal_system,
)
from .truss import paper_truss

__all__ = ["run_experiments", "run_paper", "claims_table"]

#: The paper's SRM34 split: n_1q = 10, n_2q = 20 (n_2s = 4 actuator DOF).
SRM34_MODES = (10, 20)
#: Tolerance of the refined SRM34 (not in the paper; `partcb.refine`).
REFINE_TOL = 1e-10
TF_RESPONSE = 0.01  # s, Fig. 4 and Fig. 6
TF_BALANCE = 0.1  # s, Fig. 5


def _time_grid(tf: float, omega2_max: float, per_period: int = 200) -> np.ndarray:
    # fine enough that the trapezoidal eps is exact to many digits for every mode
    w = np.sqrt(max(omega2_max, 1.0))
    n = max(2001, int(per_period * tf * w / (2 * np.pi)) + 1)
    return np.linspace(0.0, tf, n)


def run_experiments(**truss_options) -> dict:
    """Run experiments 1-4 of the paper (``docs/theory.md``, section 10) and return all numbers.

    Parameters
    ----------
    **truss_options
        Geometry options of `partcb.truss.paper_truss` (``bay``, ``width``,
        ``diagonals``, ``force_dir``, ``node_a``); its defaults otherwise.

    Returns
    -------
    dict
        ``eigenvalues``, ``response``, ``balance``, ``extreme``, ``truss`` sections
        (JSON-serialisable), plus private arrays under ``_curves`` for plotting.
    """
    pt = paper_truss(**truss_options)
    model = pt.model
    part = Partition.from_sets(pt.subdomains, model.n_dof)
    w_full, Phi_full = full_modes(model)
    ds = direct_superposition(model, w_full, Phi_full)

    def srm(n1q: int, n2q: int, tol: float | None = None):
        rom = reduce(model, partition=part, n_modes=[n1q, n2q], tol=tol)
        return rom, rom_modal_system(rom)

    def u_a(sys, t):
        return modal_response(sys, t)[:, 0]

    # 1. eigenvalues (Fig. 3)
    rom34, srm34 = srm(*SRM34_MODES)
    w_red = rom34.omega2
    n_lo = 10
    Phi_red_full = rom34.T @ rom34.Phi
    mac_lo = np.diag(mac(Phi_full[:, :n_lo], Phi_red_full[:, :n_lo], model.M))
    eig = {
        "full": w_full.tolist(),
        "reduced": w_red.tolist(),
        "full_first34_max": float(w_full[33]),
        "reduced_in_0_1000": int(np.sum(w_red < 1000)),
        "reduced_in_1000_2000": int(np.sum((w_red >= 1000) & (w_red < 2000))),
        "reduced_above_2000": int(np.sum(w_red >= 2000)),
        "reduced_max": float(w_red.max()),
        "relerr_lowest10": ((w_red[:n_lo] - w_full[:n_lo]) / w_full[:n_lo]).tolist(),
        "mac_lowest10": mac_lo.tolist(),
        "upper_bounds": bool(np.all(w_red >= w_full[: w_red.size] * (1 - 1e-12))),
    }

    # 2. response u_a over 0-0.01 s (Fig. 4)
    t = _time_grid(TF_RESPONSE, w_full.max())
    ref = u_a(ds, t)
    y_ds34, y_srm34 = u_a(ds.truncate(34), t), u_a(srm34, t)
    eps_srm = cumulative_error(t, y_srm34, ref)
    eps_ds_n = [cumulative_error(t, u_a(ds.truncate(n), t), ref) for n in range(1, 85)]
    match = next((n for n, e in enumerate(eps_ds_n, 1) if e <= eps_srm), None)
    resp = {
        "t_final": TF_RESPONSE,
        "eps_ds34": eps_ds_n[33],
        "eps_srm34": eps_srm,
        "maxerr_ds34": max_error(y_ds34, ref),
        "maxerr_srm34": max_error(y_srm34, ref),
        "u_ref_end": float(ref[-1]),
        "u_ds34_end": float(y_ds34[-1]),
        "u_srm34_end": float(y_srm34[-1]),
        "u_ref_max": float(np.abs(ref).max()),
        "ds_modes_to_match_srm34": match,
        "eps_ds_n": eps_ds_n,
    }

    # beyond the paper: the same N_r = 34 basis refined with the K_oo factor
    rom_r, srm34r = srm(*SRM34_MODES, tol=REFINE_TOL)
    y_srm34r = u_a(srm34r, t)
    w_r = rom_r.omega2
    refined = {
        "tol": REFINE_TOL,
        "steps": rom_r.info["refine"]["steps"],
        "n_target": rom_r.info["refine"]["n_target"],
        "relerr_lowest10": ((w_r[:n_lo] - w_full[:n_lo]) / w_full[:n_lo]).tolist(),
        "bound_lowest10": rom_r.error_bound[:n_lo].tolist(),
        "eps_srm34r": cumulative_error(t, y_srm34r, ref),
        "maxerr_srm34r": max_error(y_srm34r, ref),
    }

    # 3. balance index (Fig. 5), T_f = 0.1 s, n_1q + n_2q = 30
    t2 = _time_grid(TF_BALANCE, w_full.max())
    ref2 = u_a(ds, t2)
    eps_ds34_2 = cumulative_error(t2, u_a(ds.truncate(34), t2), ref2)
    balance = []
    for n2q in range(0, 31):
        _, sys = srm(30 - n2q, n2q)
        balance.append(
            {
                "n1q": 30 - n2q,
                "n2q": n2q,
                "r": (n2q + 4) / 34,
                "eps_srm": cumulative_error(t2, u_a(sys, t2), ref2),
                "eps_ds34": eps_ds34_2,
            }
        )

    # 4. extreme case (Fig. 6): n_1q = n_2q = 0, N_r = n_2s = 4
    _, srm4 = srm(0, 0)
    y_srm4, y_ds4 = u_a(srm4, t), u_a(ds.truncate(4), t)
    extreme = {
        "t_final": TF_RESPONSE,
        "u_ref_end": float(ref[-1]),
        "u_srm4_end": float(y_srm4[-1]),
        "u_ds4_end": float(y_ds4[-1]),
        "eps_srm4": cumulative_error(t, y_srm4, ref),
        "eps_ds4": cumulative_error(t, y_ds4, ref),
        "maxerr_srm4": max_error(y_srm4, ref),
        "maxerr_ds4": max_error(y_ds4, ref),
    }
    truss = {
        "n_dof": model.n_dof,
        "n_nodes": int(pt.members.max()) + 1,
        "n_members": int(len(pt.members)),
        "subdomain_sizes": part.sizes.tolist(),
        "actuator_dofs": [model.labels[i] for i in pt.actuator_dofs],
        "node_a_dof": model.labels[pt.node_a_dof],
        "options": truss_options,
        "total_mass_kg": float(model.M.diagonal().sum() / 3),
    }
    curves = {
        "t": t,
        "ref": ref,
        "ds34": y_ds34,
        "srm34": y_srm34,
        "srm34r": y_srm34r,
        "srm4": y_srm4,
        "ds4": y_ds4,
    }
    return {
        "truss": truss,
        "eigenvalues": eig,
        "response": resp,
        "balance": balance,
        "extreme": extreme,
        "refined": refined,
        "_curves": curves,
    }


def claims_table(res: dict) -> list[dict]:
    """Each claim of the paper beside our number, with a verdict ("holds" / "does not hold")."""
    eig, resp, bal, ext = res["eigenvalues"], res["response"], res["balance"], res["extreme"]
    eps_srm = np.array([b["eps_srm"] for b in bal])
    eps_ds = bal[0]["eps_ds34"]
    below = eps_srm < eps_ds
    r = np.array([b["r"] for b in bal])
    rel_srm4 = ext["maxerr_srm4"] / resp["u_ref_max"]
    rel_ds4 = ext["maxerr_ds4"] / resp["u_ref_max"]
    rows = [
        (
            "Fig. 3",
            "the first 34 CM eigenvalues lie in 0-1000",
            f"34th CM eigenvalue = {eig['full_first34_max']:.1f}",
            eig["full_first34_max"] < 1000,
        ),
        (
            "Fig. 3",
            "RM34: 29 eigenvalues in 0-1000",
            f"{eig['reduced_in_0_1000']} in 0-1000",
            eig["reduced_in_0_1000"] == 29,
        ),
        (
            "Fig. 3",
            "RM34: 5 eigenvalues in 1000-2000, none above 2000",
            f"{eig['reduced_in_1000_2000']} in 1000-2000, {eig['reduced_above_2000']} above "
            f"(max {eig['reduced_max']:.0f})",
            eig["reduced_in_1000_2000"] == 5 and eig["reduced_above_2000"] == 0,
        ),
        (
            "Fig. 3",
            "lower RM eigenpairs agree with the CM",
            f"lowest 10: max rel. error {max(eig['relerr_lowest10']):.1e}, "
            f"min MAC {min(eig['mac_lowest10']):.4f}",
            max(eig["relerr_lowest10"]) < 1e-2 and min(eig["mac_lowest10"]) > 0.99,
        ),
        (
            "Fig. 4",
            "SRM34 is much more accurate than DS34 (0-0.01 s)",
            f"eps SRM34 = {resp['eps_srm34']:.2e}, DS34 = {resp['eps_ds34']:.2e} m s "
            f"(x{resp['eps_ds34'] / resp['eps_srm34']:.0f})",
            resp["eps_srm34"] < 0.1 * resp["eps_ds34"],
        ),
        (
            "Fig. 4",
            "direct superposition needs at least 74 modes to match SRM34",
            f"{resp['ds_modes_to_match_srm34']} modes",
            (resp["ds_modes_to_match_srm34"] or 85) >= 74,
        ),
        (
            "Fig. 5",
            "eps(SRM) < eps(DS34) for every r from 4/34 to 34/34 (T_f = 0.1 s)",
            f"below for {int(below.sum())} of {below.size} r values"
            + (
                ""
                if below.all()
                else f"; above for r <= {r[~below].max():.2f} "
                f"(eps SRM at r=4/34: {eps_srm[0]:.2e} vs DS34 {eps_ds:.2e})"
            ),
            bool(below.all()),
        ),
        (
            "Fig. 5",
            "larger r gives lower SRM error",
            f"eps SRM {eps_srm[0]:.2e} at r=4/34 -> {eps_srm[-1]:.2e} at r=1 "
            f"(non-increasing in {int(np.sum(np.diff(eps_srm) <= 1e-12 * eps_srm[0]))}"
            f"/{eps_srm.size - 1} steps)",
            eps_srm[-1] < eps_srm[0] and np.corrcoef(r, np.log(eps_srm))[0, 1] < -0.8,
        ),
        (
            "Fig. 6",
            "N_r = 4: SRM4 compares well with the exact response",
            f"max error {100 * rel_srm4:.1f}% of max abs(u_a); u_a(10 ms) = "
            f"{1e3 * ext['u_srm4_end']:.3f} vs exact {1e3 * ext['u_ref_end']:.3f} mm",
            rel_srm4 < 0.05,
        ),
        (
            "Fig. 6",
            "N_r = 4: direct superposition DS4 is incorrect",
            f"max error {100 * rel_ds4:.0f}% of max abs(u_a); u_a(10 ms) = "
            f"{1e3 * ext['u_ds4_end']:.3f} mm",
            rel_ds4 > 0.2,
        ),
    ]
    out = [
        {"figure": f, "claim": c, "ours": o, "verdict": "holds" if ok else "does not hold"}
        for f, c, o, ok in rows
    ]
    ref = res.get("refined")
    if ref is not None:  # beyond the paper: no claim to hold, so no verdict
        out.append(
            {
                "figure": "beyond",
                "claim": f"refined SRM34 (same N_r = 34, tol {ref['tol']:.0e}; not in the paper)",
                "ours": f"{ref['steps']} refinement steps; lowest 10: max rel. error "
                f"{max(ref['relerr_lowest10']):.1e} (certified <= "
                f"{max(ref['bound_lowest10']):.1e}); eps = {ref['eps_srm34r']:.2e} m s "
                f"(SRM34 {resp['eps_srm34']:.2e})",
                "verdict": "not a claim",
            }
        )
    return out


def _markdown_table(rows: list[dict], keys: list[str], headers: list[str]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


#: The figures `run_paper` writes (with ``plots``).
PAPER_FIGURES = (
    "fig1_truss.png",
    "fig3_eigenvalues.png",
    "fig4_response.png",
    "fig5_balance.png",
    "fig6_extreme.png",
)


def _figures(res: dict, out: Path, truss_options: dict) -> list[str]:
    from . import plots

    c, eig = res["_curves"], res["eigenvalues"]
    pt = paper_truss(**truss_options)
    coords = pt.model.node_coords
    sub_of_node = np.full(len(coords), -1)
    for i, dofs in enumerate(pt.subdomains):
        sub_of_node[pt.model.dof_nodes[dofs]] = i
    direction = {"UX": [1, 0, 0], "UY": [0, 1, 0], "UZ": [0, 0, 1]}[
        pt.model.dof_dirs[pt.actuator_dofs[0]]
    ]
    ax = plots.truss_plot(
        coords,
        pt.members,
        node_group=sub_of_node,
        group_names={0: "subdomain 1 (36 DOF)", 1: "subdomain 2 (48 DOF)"},
        marks={
            "100 kg masses": np.unique(
                pt.model.dof_nodes[np.flatnonzero(pt.model.M.diagonal() > 50)]
            ),
            "node a": [pt.model.dof_nodes[pt.node_a_dof]],
            "clamped nodes": np.flatnonzero(sub_of_node < 0),
        },
        arrows=(pt.model.dof_nodes[pt.actuator_dofs], direction),
        title="Reconstructed space truss (91 members, 32 nodes)",
    )
    plots.save(ax, out / "fig1_truss.png")
    ax = plots.frequency_diagram(
        {
            "CM, first 34": np.array(eig["full"][:34]),
            "RM (partitioned), Nr = 34": np.array(eig["reduced"]),
        },
        ylim=(0, 1.05 * max(eig["reduced"])),
    )
    plots.save(ax, out / "fig3_eigenvalues.png")
    ax, _ = plots.response_figure(
        c["t"],
        {
            "DS84 (exact)": c["ref"],
            "DS34": c["ds34"],
            "SRM34": c["srm34"],
            "SRM34 refined": c["srm34r"],
        },
        title="Tip displacement under four 1000 N step forces",
    )
    plots.save(ax, out / "fig4_response.png")
    bal = res["balance"]
    ax = plots.balance_plot(
        np.array([b["r"] for b in bal]),
        {
            "SRM ($N_r$ = 34)": np.array([b["eps_srm"] for b in bal]),
            "DS34": np.array([b["eps_ds34"] for b in bal]),
        },
        title=r"Cumulative error of $u_a$, $T_f$ = 0.1 s",
    )
    plots.save(ax, out / "fig5_balance.png")
    ax, _ = plots.response_figure(
        c["t"],
        {"DS84 (exact)": c["ref"], "SRM4": c["srm4"], "DS4": c["ds4"]},
        title=r"Extreme case $N_r$ = 4 ($n_{1q} = n_{2q} = 0$)",
    )
    plots.save(ax, out / "fig6_extreme.png")
    return list(PAPER_FIGURES)


def run_paper(
    out: str | Path = "partcb-paper",
    *,
    plots: bool = True,
    rivals: bool = True,
    stage: Callable[[str], None] | None = None,
    **truss_options,
) -> dict:
    """Run the paper's experiments and write results.json, summary.md and the figures.

    Parameters
    ----------
    out : path
        Output folder (created).
    plots : bool
        Write the four PNG figures.
    rivals : bool
        Add the rival reductions (`partcb.compare`) to the summary.
    stage : callable, optional
        ``stage(text)`` at the start of each stage (the CLI prints it on stderr).
    **truss_options
        Geometry options of `partcb.truss.paper_truss`.

    Returns
    -------
    dict
        The results (as in results.json) plus ``summary_table`` (markdown).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ModelError(f"{out} exists and is not a folder: give another output folder")
    stage = stage or (lambda text: None)
    stage("the four experiments (Figs. 3-6)")
    res = run_experiments(**truss_options)
    # created only now: a failed run leaves no empty folder behind
    out.mkdir(parents=True, exist_ok=True)
    claims = claims_table(res)
    res["claims"] = claims
    table = _markdown_table(
        claims,
        ["figure", "claim", "ours", "verdict"],
        ["figure", "paper's claim", "partcb (reconstructed truss)", "verdict"],
    )
    tr = res["truss"]
    md = [
        "# partcb paper: Liu & Onoda's experiments on the reconstructed truss",
        "",
        f"Truss: {tr['n_nodes']} nodes, {tr['n_members']} members, {tr['n_dof']} DOF, "
        f"subdomains {tr['subdomain_sizes']}, geometry options {tr['options'] or 'defaults'} "
        "(bay 1 m, width 1 m, alternating diagonals, forces in UX); "
        f"actuators at {', '.join(tr['actuator_dofs'])}; u_a = {tr['node_a_dof']}.",
        "",
        table,
    ]
    if rivals:
        from importlib.util import find_spec

        if find_spec("control") is None or find_spec("slycot") is None:
            note = (
                "rival methods skipped: they need python-control and slycot "
                "(pip install 'partcb[control]')"
            )
            res["rivals_skipped"] = note
            md += ["", f"*{note}*"]
        else:
            from .compare import compare_paper

            stage("rival methods at N_r = 4, 10, 34")
            rv = compare_paper(sizes=(4, 10, 34), out=None, plots=False, **truss_options)
            res["rivals"] = rv["runs"]
            res["rivals_table"] = rv["table"]
            md += ["", "## Rival reductions at equal size", "", rv["table"]]
    if plots:
        stage("figures")
    figs = _figures(res, out, truss_options) if plots else []
    from .report import remove_stale_figures

    remove_stale_figures(out, figs, "results.json", known=PAPER_FIGURES)
    res["figures"] = figs
    curves = res.pop("_curves")
    (out / "results.json").write_text(json.dumps(res, indent=1, default=float))
    (out / "summary.md").write_text("\n".join(md) + "\n")
    res["_curves"] = curves
    res["summary_table"] = table
    return res
