"""``partcb.paper``: the paper's experiments, the claims that hold on the reconstructed
truss, and the ``partcb paper`` command."""

import json

import numpy as np
import pytest

from partcb.cli import main
from partcb.paper import claims_table, run_experiments


@pytest.fixture(scope="module")
def res():
    return run_experiments()


def test_fig3_eigenvalue_claims_hold(res):
    eig = res["eigenvalues"]
    assert len(eig["full"]) == 84 and len(eig["reduced"]) == 34
    assert np.all(np.diff(eig["full"]) >= 0)
    assert eig["full_first34_max"] < 1000  # Fig. 3: first 34 CM eigenvalues in 0-1000
    assert eig["reduced_in_0_1000"] == 29  # Fig. 3: 29 RM eigenvalues below 1000
    assert eig["upper_bounds"]
    assert max(eig["relerr_lowest10"]) < 1e-2 and min(eig["mac_lowest10"]) > 0.99


def test_fig4_srm34_beats_ds34_and_ds_needs_74_modes(res):
    r = res["response"]
    # Fig. 4: SRM34 much more accurate than DS34, and DS needs >= 74 modes to match it
    assert r["eps_srm34"] < 0.1 * r["eps_ds34"]
    assert r["maxerr_srm34"] < 0.1 * r["maxerr_ds34"]
    assert r["ds_modes_to_match_srm34"] >= 74


def test_fig5_fig6_balance_trend_and_four_mode_extreme(res):
    bal = res["balance"]
    assert [b["n1q"] + b["n2q"] for b in bal] == [30] * 31
    eps = np.array([b["eps_srm"] for b in bal])
    assert eps[-1] < 0.1 * eps[0]  # larger r -> lower SRM error
    assert eps[-1] < bal[0]["eps_ds34"]  # at r = 1 SRM beats DS34
    ext = res["extreme"]
    umax = res["response"]["u_ref_max"]
    assert ext["maxerr_srm4"] < 0.05 * umax  # Fig. 6: SRM4 close to exact
    assert ext["maxerr_ds4"] > 0.2 * umax  # ... DS4 is not


def test_claims_table_reports_failures_honestly(res):
    rows = claims_table(res)
    verdict = {r["claim"]: r["verdict"] for r in rows}
    assert set(verdict.values()) <= {"holds", "does not hold", "not a claim"}
    # on the reconstructed truss these two do not reproduce (README says so, with numbers)
    assert verdict["eps(SRM) < eps(DS34) for every r from 4/34 to 34/34 (T_f = 0.1 s)"] == (
        "does not hold"
    )
    assert verdict["RM34: 5 eigenvalues in 1000-2000, none above 2000"] == "does not hold"


def test_paper_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--no-rivals"]) == 0
    printed = capsys.readouterr().out
    assert "SRM34 is much more accurate than DS34" in printed
    data = json.loads((out / "results.json").read_text())
    for key in (
        "eps_ds34",
        "eps_srm34",
        "maxerr_ds34",
        "maxerr_srm34",
        "u_ref_end",
        "ds_modes_to_match_srm34",
    ):
        assert key in data["response"]
    assert len(data["eigenvalues"]["full"]) == 84 and len(data["eigenvalues"]["reduced"]) == 34
    assert {"n1q", "n2q", "r", "eps_srm", "eps_ds34"} <= set(data["balance"][0])
    assert {"u_ref_end", "u_srm4_end", "u_ds4_end"} <= set(data["extreme"])
    for f in (
        "fig1_truss.png",
        "fig3_eigenvalues.png",
        "fig4_response.png",
        "fig5_balance.png",
        "fig6_extreme.png",
        "summary.md",
    ):
        assert (out / f).stat().st_size > 1000


def test_paper_without_python_control_skips_rivals_with_a_notice(tmp_path, monkeypatch):
    import importlib.util

    from partcb.paper import run_paper

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "control" else real(name, *a)
    )
    res = run_paper(tmp_path, plots=False)
    assert "partcb[control]" in res["rivals_skipped"] and "rivals" not in res
    assert "rival methods skipped" in (tmp_path / "summary.md").read_text()


def test_readme_claims_table_matches_a_fresh_run(res):
    # the README and the paper page quote this table: a change in the numbers must show
    from pathlib import Path

    from partcb.paper import _markdown_table

    root = Path(__file__).resolve().parents[1]
    table = _markdown_table(
        claims_table(res),
        ["figure", "claim", "ours", "verdict"],
        ["figure", "paper's claim", "partcb (reconstructed truss)", "verdict"],
    )
    for page in ("README.md", "docs/paper.md"):
        assert table in (root / page).read_text(), f"{page}: the claims table is out of date"


def test_refined_srm34_beyond_the_paper(res):
    ref = res["refined"]
    # refining SRM34 on the truss: lowest 10 within 1e-8, certified, better step response
    assert max(abs(e) for e in ref["relerr_lowest10"]) <= 1e-8
    assert all(
        abs(e) <= b for e, b in zip(ref["relerr_lowest10"], ref["bound_lowest10"], strict=True)
    )
    assert ref["eps_srm34r"] < res["response"]["eps_srm34"]
    row = claims_table(res)[-1]
    assert row["figure"] == "beyond" and row["verdict"] == "not a claim"
