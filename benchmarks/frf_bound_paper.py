"""The certified FRF-error bound on the paper truss against the dense reference.

SRM34 (the paper's basis) and the refined SRM34, modal damping xi = 0.02, 400 frequencies
up to 1.2 x the 10th reduced frequency; the reference is the complete model's modal sum
(dense eigh, every mode damped by xi). Prints, per ROM and output set, the ratio bound /
true error (median and max where the true error is above round-off) and whether the bound
covers the true error everywhere.

    PYTHONPATH=src python benchmarks/frf_bound_paper.py
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

import partcb
from partcb.frfbound import frf_error_bound
from partcb.partition import Partition
from partcb.response import full_modes

XI = 0.02


def dense_frf(model, omega, xi):
    lam, Phi = full_modes(model)
    g = np.asarray((model.B0.T @ Phi).T)
    c1 = np.asarray(model.S1 @ Phi)
    d = lam - omega[:, None] ** 2 + 2j * xi * np.sqrt(lam) * omega[:, None]
    return np.einsum("qn,wn,np->wqp", c1, 1 / d, g)


def main() -> None:
    pt = partcb.paper_truss()
    base = pt.model
    n, act = base.n_dof, pt.actuator_dofs
    collocated = base.with_(
        B0=sp.csr_matrix((np.ones(act.size), (act, np.arange(act.size))), shape=(n, act.size)),
        S1=sp.csr_matrix((np.ones(act.size), (np.arange(act.size), act)), shape=(act.size, n)),
        S2=None,
    )
    part = Partition.from_sets(pt.subdomains, n)
    print(f"{'ROM':<14}{'outputs':<12}{'covers':>7}{'median':>9}{'max':>9}{'min':>9}")
    for io_name, model in (("model's", base), ("4x4 coll.", collocated)):
        for name, tol in (("SRM34", 0), ("SRM34 refined", 1e-10)):
            rom = partcb.reduce(model, partition=part, n_modes=[10, 20], tol=tol)
            wmax = 1.2 * np.sqrt(rom.omega2[9])
            omega = np.linspace(wmax / 400, wmax, 400)
            fb = frf_error_bound(model, rom, omega, xi=XI)
            true = np.abs(dense_frf(model, omega, XI) - fb.g_r)
            g = np.abs(fb.g_r).max()
            above = true > 1e3 * np.finfo(float).eps * g
            ratio = fb.bound[above] / true[above]
            covers = bool(np.all(fb.bound >= true))
            print(
                f"{name:<14}{io_name:<12}{covers!s:>7}{np.median(ratio):9.2f}"
                f"{ratio.max():9.1f}{ratio.min():9.2f}"
            )


if __name__ == "__main__":
    main()
