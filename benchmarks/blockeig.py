"""ARPACK's shift-invert Lanczos against the block solver `partcb.linalg.blockeig` (not a test).

Both on the same factor of K of the ``scaling.py`` lattice, in one process, one after
the other for each k: ARPACK ``eigsh(K, k, M, sigma=0, OPinv=<the factor>)`` (one
right-hand side per solve) and `block_eigsh` (a block of right-hand sides per solve), at
the same relative residual tolerance (default: the default path's
``LANCZOS_TOL_FACTOR * sqrt(1e-6)``). For each: solve calls, solved columns, CPU time
(``time.process_time``, all threads) and wall time, the max relative error of the k
eigenvalues against a reference (ARPACK to machine precision at ``max(k) + 10`` modes,
eigenvalues only, same factor) and the M-orthonormality of the vectors.

The machine may be shared: solved columns are the measure that does not depend on load;
the times are of this run.

Usage::

    python benchmarks/blockeig.py --sizes 1e4 --k 20,100,200
    python benchmarks/blockeig.py --sizes 1e4,1e5 --k 20,100,200 --json blockeig.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scaling  # noqa: E402  (the lattice)


class Counted:
    """A block solve that counts its calls and columns."""

    def __init__(self, solve):
        self.solve, self.calls, self.columns = solve, 0, 0

    def __call__(self, Y):
        self.calls += 1
        self.columns += 1 if Y.ndim == 1 else Y.shape[1]
        return self.solve(Y)


def _timed(fn):
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - t0


def run_arpack(model, F, k, tol):
    import scipy.sparse.linalg as spla

    op = Counted(F.solve)
    N = model.n_dof
    OPinv = spla.LinearOperator((N, N), matvec=op, dtype=float)
    v0 = np.ones(N) / np.sqrt(N)  # as the default path
    (w, X), cpu, wall = _timed(
        lambda: spla.eigsh(model.K, k=k, M=model.M, sigma=0.0, OPinv=OPinv, v0=v0, tol=tol)
    )
    order = np.argsort(w)
    return w[order], X[:, order], op, cpu, wall


def run_block(model, F, k, tol, block, max_dim):
    from partcb.linalg.blockeig import block_eigsh

    op = Counted(F.solve)
    r, cpu, wall = _timed(
        lambda: block_eigsh(op, model.M, k, tol=tol, block=block, max_dim=max_dim)
    )
    return r.omega2, r.X, op, cpu, wall


def bench(n_dof, ks, args) -> list[dict]:
    import scipy.sparse.linalg as spla

    from partcb.linalg import factorize

    scaling._warm(args.solver)
    model, _ = scaling.build_case(n_dof)
    t0 = time.perf_counter()
    F = factorize(model.K, solver=args.solver, name="K")
    t_factor = time.perf_counter() - t0
    ref = np.sort(
        spla.eigsh(
            model.K,
            k=max(ks) + 10,
            M=model.M,
            sigma=0.0,
            OPinv=F.linear_operator(),
            return_eigenvectors=False,
        )  # fmt: skip
    )
    rows = []
    for k in ks:
        for method in args.methods:
            if method == "arpack":
                w, X, op, cpu, wall = run_arpack(model, F, k, args.tol)
            else:
                w, X, op, cpu, wall = run_block(model, F, k, args.tol, args.block, args.max_dim)
            err = float(np.max(np.abs(w[:k] - ref[:k]) / ref[:k]))
            orth = float(np.abs(X.T @ (model.M @ X) - np.eye(k)).max())
            rows.append({
                "n_dof": model.n_dof, "k": k, "method": method, "calls": op.calls,
                "columns": op.columns, "cpu_s": cpu, "wall_s": wall, "err": err,
                "orth": orth, "t_factor": t_factor,
            })  # fmt: skip
            print(row(rows[-1]), flush=True)
            del X
    return rows


HEADER = (
    f"{'N':>7} {'k':>4} {'method':>7} {'calls':>6} {'columns':>8} {'cpu s':>7} "
    f"{'wall s':>7} {'max rel err':>11} {'|XMX-I|':>8}"
)


def row(r) -> str:
    return (
        f"{r['n_dof']:>7} {r['k']:>4} {r['method']:>7} {r['calls']:>6} {r['columns']:>8} "
        f"{r['cpu_s']:>7.2f} {r['wall_s']:>7.2f} {r['err']:>11.1e} {r['orth']:>8.1e}"
    )


def main(argv=None) -> int:
    from partcb.methods.lanczos import LANCZOS_TOL_FACTOR

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1e4", help="comma-separated DOF counts")
    ap.add_argument("--k", default="20,100,200", help="comma-separated mode counts")
    ap.add_argument("--tol", type=float, default=LANCZOS_TOL_FACTOR * np.sqrt(1e-6))
    ap.add_argument("--block", type=int, default=None, help="block size (default: the solver's)")
    ap.add_argument("--max-dim", type=int, default=None, help="basis columns before a restart")
    ap.add_argument("--methods", default="arpack,block")
    ap.add_argument("--solver", default="auto")
    ap.add_argument("--json", default=None, help="write the rows to this file")
    args = ap.parse_args(argv)
    args.methods = args.methods.split(",")
    ks = [int(k) for k in args.k.split(",")]
    print(f"tol {args.tol:.1e}, solver {args.solver}, block {args.block or 'default'}")
    print(HEADER)
    rows = []
    for n in args.sizes.split(","):
        rows += bench(float(n), ks, args)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
