"""Markdown and JSON writers of the reports (``partcb check``, ``partcb compare``)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from .check import CheckReport
from .frfplots import plot_check_frf, plot_frf_bound
from .io.common import jsonable
from .methods import METHOD_NAMES
from .plots import compare_figures, plot_mac

__all__ = [
    "fmt",
    "runs_table",
    "write_outputs",
    "write_check",
    "CHECK_FIGURES",
    "remove_stale_figures",
]


#: Every figure `write_check` may write (the ones a run does not write are removed).
CHECK_FIGURES = ("frf.png", "frf_bound.png", "mac.png")


def remove_stale_figures(
    out: str | Path, written: Sequence[str], index: str | None = None, known: Sequence[str] = ()
) -> list[str]:
    """Remove partcb's figures of an earlier run in ``out`` that this run did not rewrite.

    A reused output folder must not keep figures that look current but are not (an
    ``frf_20.png`` of sizes no longer compared, a ``mac.png`` of a ROM that had T).
    Only partcb's own outputs go: the ``known`` names, and those the earlier run's
    ``index`` JSON (``compare.json``, ``results.json``) lists under ``"figures"``;
    nothing else in the folder is touched.

    Returns
    -------
    list of str
        Names removed.
    """
    out = Path(out)
    names = set(known)
    if index is not None:
        try:
            old = json.loads((out / index).read_text(encoding="utf-8")).get("figures", [])
        except (OSError, ValueError, AttributeError):
            old = []  # no earlier run (or not partcb's): only the known names
        names.update(n for n in old if isinstance(n, str))
    removed = []
    for name in sorted(names - set(written)):
        # a bare PNG name only: an index is not trusted to point anywhere else
        if Path(name).name != name or not name.endswith(".png"):
            continue
        path = out / name
        if path.is_file():
            path.unlink()
            removed.append(name)
    return removed


def fmt(x, spec: str = ".2e") -> str:
    """A table cell: ``-`` for None, yes/**NO** for booleans, else ``format(x, spec)``."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "**NO**"
    return format(x, spec)


def runs_table(runs: Sequence[Mapping]) -> str:
    """The main comparison table (markdown): one row per method and size."""
    head = (
        "| N_r | method | eig err matched (k) | eig err by index | MAC min matched | step err "
        "| impulse err | FRF Hinf err | H2 err | build s | peak MB | CL max Re | CL stable "
        "| spillover | J/J_full | FRF bound Hinf | certified stable (margin) |"
    )
    lines = [head, "|" + "---|" * 17]
    for r in sorted(runs, key=lambda r: (r["size"], METHOD_NAMES.index(r["method"]))):
        lines.append(
            f"| {r['size']} | {r['method']} | {fmt(r['eig_err'])} ({r['eig_k']}) "
            f"| {fmt(r.get('eig_err_index'))} | {fmt(r['mac_min'], '.3f')} "
            f"| {fmt(r['step_max'])} | {fmt(r['impulse_max'])} "
            f"| {fmt(r['frf_err'])} | {fmt(r['h2_err'])} | {fmt(r['build_s'], '.3f')} "
            f"| {fmt(r['peak_mb'], '.1f')} | {fmt(r.get('cl_max_re'), '.2e')} "
            f"| {fmt(r.get('closed_loop_stable'))} | {fmt(r.get('spillover'), '.1e')} "
            f"| {fmt(r.get('J_ratio'), '.3f')} | {fmt(r.get('frf_bound_hinf'), '.2e')} "
            f"| {_certified(r)} |"
        )
    return "\n".join(lines)


def _certified(r: Mapping) -> str:
    """``true (0.42)`` / ``not proved (11)`` / ``-`` of a run's small-gain verdict."""
    if "certified_stable" not in r:
        return "-"
    m = r.get("small_gain_margin")
    word = "true" if r["certified_stable"] else "not proved"
    return word + ("" if m is None else f" ({m:.3g})")


def write_outputs(res: dict, out: str | Path, plots: bool = True) -> list[str]:
    """Write ``compare.json``, ``compare.md`` and (optionally) the PNG plots into ``out``.

    Returns
    -------
    list of str
        Names of the files written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = compare_figures(res, out) if plots else []
    remove_stale_figures(out, figs, "compare.json")
    data = {k: v for k, v in res.items() if not k.startswith("_") and k != "table"}
    data["figures"] = figs
    (out / "compare.json").write_text(json.dumps(jsonable(data), indent=1))
    md = [
        f"# partcb compare: {res['model']['name']} ({res['model']['n_dof']} DOF)",
        "",
        f"Reference: {_reference_words(res['reference'])}, modal damping xi = "
        f"{res['settings']['xi']} on every mode of every model; LQG weights "
        f"{res['settings']['weights']}; closed loops on {res['reference']['closed_loop_on']}.",
        "",
        res["table"],
    ]
    if res["skipped"]:
        md += ["", "Not applicable (left out):", ""]
        md += [f"- {s['method']} at N_r = {s['size']}: {s['reason']}" for s in res["skipped"]]
    notes = [r for r in res["runs"] if r.get("closed_loop_note")]
    if notes or res["reference"].get("J_full_note"):
        md += ["", "Closed loop not evaluated:", ""]
        if res["reference"].get("J_full_note"):
            md.append(f"- design on the complete model (J_full): {res['reference']['J_full_note']}")
        md += [f"- {r['method']} at N_r = {r['size']}: {r['closed_loop_note']}" for r in notes]
    certs = [r for r in res["runs"] if "certified_stable" in r]
    if certs:
        md += [
            "",
            "Closed loop certified on the complete model (small-gain theorem with the "
            "certified FRF error bound, over all frequencies; no reference needed). "
            "`certified stable: true` is a proof; `not proved` proves nothing either way:",
            "",
        ]
        md += [
            f"- {r['method']} at N_r = {r['size']}: certified_stable = "
            f"{str(r['certified_stable']).lower()}; {r['small_gain_note']}"
            + (f"; {r['frf_bound_note']}" if r.get("frf_bound_note") else "")
            for r in certs
        ]
    (out / "compare.md").write_text("\n".join(md) + "\n")
    return ["compare.json", "compare.md", *figs]


def write_check(report: CheckReport, out_dir: str | os.PathLike, *, plots: bool = True):
    """Write ``check.md``, ``check.json`` and (if ``plots``) the PNG figures.

    The figures: ``frf.png`` (every pair, full vs reduced), ``frf_bound.png`` (the
    certified FRF error bound) and ``mac.png``.

    ``mac.png`` is written only where there is a MAC (T kept and the full modes
    computed); the report's notices say why it is missing otherwise.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "check.md", out / "check.json"]
    files[0].write_text(report.to_markdown(), encoding="utf-8")
    files[1].write_text(json.dumps(report.to_dict(), indent=1), encoding="utf-8")
    if plots:
        figs = [("frf.png", plot_check_frf), ("frf_bound.png", plot_frf_bound)]
        if report.mac is not None:  # no empty placeholder image
            figs.append(("mac.png", plot_mac))
        for name, fn in figs:
            ax = fn(report)  # constrained layout (plots.new_axes) places the colorbar
            ax.figure.savefig(out / name, dpi=120)
            files.append(out / name)
    remove_stale_figures(out, [f.name for f in files], known=CHECK_FIGURES)
    return files


def _reference_words(ref: dict) -> str:
    """What the comparison's reference is, and its own error where it is not exact."""
    if ref.get("kind", "dense") == "dense":
        return "the complete model, all modes"
    e = ref["own_error"]
    return (
        f"the lowest {e['n_modes']} modes (up to {e['f_max_hz']:.4g} Hz) plus the static "
        f"response of the others; its own error (change from half as many modes): step "
        f"{e['step']:.1e}, impulse {e['impulse']:.1e}, FRF {e['frf']:.1e}"
    )
