"""The certified FRF-error bound on the paper truss against the dense reference.

SRM34 (the paper's basis) and the refined SRM34, modal damping xi = 0.02, 400 frequencies
up to 1.2 x the 10th reduced frequency; the reference is the complete model's modal sum
(dense eigh, every mode damped by xi). Prints, per ROM and output set, the ratio bound /
true error (median and max where the true error is above round-off) and whether the bound
covers the true error everywhere.

With ``--small-gain``: the small-gain certificate of the LQG loop (default weights) on the
refined SRM34, and, for comparison, on a frequency grid: the product of the certified
pointwise bound with ``sigma_max(R)`` and the true product from the dense model (a
sampled lower limit of what any certificate built on that pointwise bound can prove).

    PYTHONPATH=src python benchmarks/frf_bound_paper.py [--small-gain]
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp

import partcb
from partcb.frfbound import frf_error_bound, residual_data
from partcb.lqg import LQGWeights, lqg_design
from partcb.metrics import reference
from partcb.partition import Partition
from partcb.response import full_modes
from partcb.smallgain import loop_transfer, small_gain_certificate

XI = 0.02


def dense_frf(model, omega, xi):
    lam, Phi = full_modes(model)
    g = np.asarray((model.B0.T @ Phi).T)
    c1 = np.asarray(model.S1 @ Phi)
    d = lam - omega[:, None] ** 2 + 2j * xi * np.sqrt(lam) * omega[:, None]
    return np.einsum("qn,wn,np->wqp", c1, 1 / d, g)


def _response(system, w):
    A, B, C, D = system
    return C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D


def small_gain(model, part) -> None:
    rom = partcb.reduce(model, partition=part, n_modes=[10, 20], tol=1e-10)
    ref = reference(model, xi=XI)
    ss = rom.state_space(XI)
    K, L = lqg_design(ss[0], ss[1], ss[2], LQGWeights(), ref.g0)
    d = residual_data(model, rom, xi=XI)
    cert = small_gain_certificate(ss, K, L, data=d)
    print(f"\nsmall gain, refined SRM34, xi = {XI}, LQGWeights() (q_y = 10, r_u = 1):")
    print(f"certified margin {cert['small_gain_margin']:.3g}: {cert['small_gain_note']}")
    R = loop_transfer(ss[0], ss[1], ss[2], K, L)
    top = np.sqrt(rom.omega2.max())
    omega = np.unique(np.concatenate([np.linspace(0, 3 * top, 3000), np.sqrt(rom.omega2)]))
    r = np.array([np.linalg.norm(_response(R, w), 2) for w in omega])
    fb = frf_error_bound(model, rom, omega, xi=XI, data=d)
    delta = np.sqrt((fb.bound**2).sum(axis=(1, 2)))  # >= sigma_max of the error
    full = (*ref.ss[:3], 0.0)
    true = np.array([np.linalg.norm(_response(full, w) - _response(ss, w), 2) for w in omega])
    k, j = np.argmax(delta * r), np.argmax(true * r)
    print(
        f"sampled on {omega.size} frequencies 0-{omega[-1]:.1f} rad/s: max bound x sigma(R) "
        f"{(delta * r)[k]:.3g} at {omega[k]:.2f} rad/s (rho there {fb.rho[k]:.3g}); "
        f"true max |G - G_r| sigma(R) {(true * r)[j]:.3g} at {omega[j]:.2f} rad/s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small-gain", action="store_true", help="also the small-gain margin")
    args = ap.parse_args()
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
    if args.small_gain:
        small_gain(base, part)


if __name__ == "__main__":
    main()
