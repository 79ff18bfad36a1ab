"""How the paper's claims depend on the truss geometry the paper does not give.

Runs the four experiments for bay lengths, diagonal patterns and force directions and
prints one row per geometry: which claims hold. Not a test; run it by hand:

    python benchmarks/paper_sensitivity.py
"""

import itertools

from partcb.paper import claims_table, run_experiments


def main() -> None:
    import argparse

    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    print(
        "| bay [m] | diagonals | force | 34th CM eig | RM34 in 0-1k / 1k-2k / >2k "
        "| eps DS34/SRM34 | DS modes to match | r with SRM<DS34 | SRM4 / DS4 max err "
        "| claims holding |"
    )
    print("|" + "---|" * 10)
    for bay, diag, fdir in itertools.product([0.5, 1.0, 2.0], ["alternate", "same"], ["UX", "UY"]):
        res = run_experiments(bay=bay, diagonals=diag, force_dir=fdir)
        e, r, x = res["eigenvalues"], res["response"], res["extreme"]
        below = sum(b["eps_srm"] < b["eps_ds34"] for b in res["balance"])
        held = sum(c["verdict"] == "holds" for c in claims_table(res))
        print(
            f"| {bay} | {diag} | {fdir} | {e['full_first34_max']:.0f} "
            f"| {e['reduced_in_0_1000']} / {e['reduced_in_1000_2000']} / "
            f"{e['reduced_above_2000']} | {r['eps_ds34'] / r['eps_srm34']:.0f} "
            f"| {r['ds_modes_to_match_srm34']} | {below}/31 "
            f"| {x['maxerr_srm4'] / r['u_ref_max']:.1%} / {x['maxerr_ds4'] / r['u_ref_max']:.0%} "
            f"| {held}/10 |"
        )


if __name__ == "__main__":
    main()
