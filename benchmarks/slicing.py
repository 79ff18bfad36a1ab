"""Spectrum slicing against one shift-invert Lanczos run, ARPACK only (an experiment).

Not on partcb's path: it measures the lever of ``docs/performance.md``. One run asks
ARPACK for the lowest k modes at ``sigma = 0``; the sliced run asks for ``k / s + 10``
modes at ``sigma = 0``, then places each next shift by a power-law fit of the
eigenvalues found so far, factors ``K - sigma M`` (LDL', its inertia counts the modes
below sigma) and asks ARPACK for as many nearest modes again, until k are found. Each
slice prints its inertia against the modes found below its shift: a difference is a
mode the slices missed.

Usage::

    python benchmarks/slicing.py --size 1e4 --k 200 --slices 2
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scaling  # noqa: E402

ARPACK_TOL = 1e-5


def main(argv=None) -> int:
    from partcb.linalg import factorize

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=float, default=1e4)
    p.add_argument("--k", type=int, default=200)
    p.add_argument("--slices", type=int, default=2)
    args = p.parse_args(argv)
    scaling._warm("auto")
    model, _ = scaling.build_case(args.size)
    K, M, k = model.K, model.M, args.k
    t0 = time.perf_counter()
    F = factorize(K, name="K")
    w0 = np.sort(spla.eigsh(K, k=k, M=M, sigma=0, OPinv=F.linear_operator(), tol=ARPACK_TOL)[0])
    t_one = time.perf_counter() - t0
    print(f"N = {model.n_dof}, one run for k = {k}: {t_one:.1f} s", flush=True)
    t0 = time.perf_counter()
    m = int(np.ceil(k / args.slices)) + 10
    w = spla.eigsh(K, k=m, M=M, sigma=0, OPinv=F.linear_operator(), tol=ARPACK_TOL)[0]
    found = np.sort(w)
    t_factor = 0.0
    while found.size < k:
        i = np.arange(1, found.size + 1)
        h = found.size // 2
        beta, log_a = np.polyfit(np.log(i[h:]), np.log(found[h:]), 1)
        sigma = float(np.exp(log_a) * (found.size + m / 2 - 5) ** beta)
        t1 = time.perf_counter()
        G = factorize(sp.csr_matrix(K - sigma * M), name="K - sigma M", definite=False)
        t_factor += time.perf_counter() - t1
        w = np.sort(spla.eigsh(K, k=m, M=M, sigma=sigma, OPinv=G.linear_operator(),
                               tol=ARPACK_TOL)[0])  # fmt: skip
        new = w[w > found[-1] * (1 + 1e-9)]
        below = found.size + int(np.sum(new < sigma))
        print(
            f"  slice at sigma {sigma:.4g}: found [{w[0]:.4g}, {w[-1]:.4g}], previous top "
            f"{found[-1]:.4g}; inertia {G.stats.get('n_neg')} modes below sigma, found {below}",
            flush=True,
        )
        found = np.concatenate([found, new])
    t_sl = time.perf_counter() - t0
    err = float(np.max(np.abs(found[:k] - w0) / w0))
    print(
        f"{args.slices} slices: {t_sl:.1f} s (indefinite factorizations {t_factor:.1f} s), "
        f"sliced / one run {t_sl / t_one:.2f}, largest relative difference {err:.1e}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
