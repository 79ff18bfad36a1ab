"""partcb's default path against the classic recipe for the same job (not a test).

The job: a control ROM of the ``scaling.py`` lattice (4 tip actuators, retained) whose
lowest k modes are accurate. Three ways, each in its own spawned child process (so each
peak memory is its own), factorization inside every timing:

- **eigsh + static** (the rival, as a competent user sets it up): one factorization of K
  with partcb's back end (`partcb.linalg.factorize`, MKL PARDISO here), ARPACK
  shift-invert Lanczos ``eigsh(K, k, M, sigma=0, OPinv=<the factor>)`` with the
  eigenvectors and the default tolerance, and the static correction ``K^-1 B0``
  M-orthonormalised against the modes (the ``modal_static`` ROM, N_r = k + p);
- with ``--rival-one-thread`` also the same rival with numpy's OpenBLAS on one thread
  (threadpoolctl), as partcb runs its dense products: beside MKL's solver threads, which
  spin between solves, two OpenBLAS threads on a 2-core machine slow both down;
- **LOBPCG**: scipy's ``lobpcg`` on ``(K, M)`` with the same factor of K as the
  preconditioner, a block of k + max(8, k/2), default tolerance (up to ``--lobpcg-max-k``);
- **partcb**: the default path exactly as ``partcb reduce --model m.npz --target-modes k
  --out rom.npz`` runs it (`partcb.methods.plan.choose_defaults`, then `partcb.reduce`
  with the plan's options, tol 1e-6 on the lowest k).

A run shorter than 5 s is repeated three times and the fastest kept (both sides alike).
The lowest-k error of each is measured against a reference: ``eigsh`` at
``max(k) + 10`` modes (eigenvalues only, ARPACK to machine precision) in its own child,
or with ``--reference rival`` the rival's own run at the largest k (saves one long run).

Usage::

    python benchmarks/rival.py --sizes 1e4 --k 20,100,200,500
    python benchmarks/rival.py --sizes 1e4,1e5 --k 20,100,200,500 --json rival.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scaling  # noqa: E402  (the lattice, the child processes, the machine line)

TOL = 1e-6


def _setup(n_dof, solver):
    scaling._warm(solver)  # MKL loaded before any clock starts
    model, _ = scaling.build_case(n_dof)
    return model


def stage_reference(n_dof, k, solver):
    import scipy.sparse.linalg as spla

    from partcb.linalg import factorize

    model = _setup(n_dof, solver)
    F = factorize(model.K, solver=solver, name="K")
    w = spla.eigsh(
        model.K, k=k, M=model.M, sigma=0, OPinv=F.linear_operator(), return_eigenvectors=False
    )
    return {"omega2": np.sort(w).tolist()}


def stage_eigsh(n_dof, k, solver, one_thread=False):
    import contextlib

    import scipy.sparse.linalg as spla

    from partcb.linalg import dense_one_thread, factorize
    from partcb.methods.modal import _m_orthonormalise

    model = _setup(n_dof, solver)
    # one_thread: the rival as a user who knows to keep OpenBLAS off MKL's cores
    threads = dense_one_thread() if one_thread else contextlib.nullcontext()
    t0 = time.perf_counter()
    with threads:
        F = factorize(model.K, solver=solver, name="K")
        t_factor = time.perf_counter() - t0
        w, V = spla.eigsh(model.K, k=k, M=model.M, sigma=0, OPinv=F.linear_operator())
        order = np.argsort(w)
        w, V = w[order], V[:, order]
        X = _m_orthonormalise(F.solve(model.B0.toarray()), model.M, V)  # static correction
    t = time.perf_counter() - t0
    return {
        "t": t,
        "t_factor": t_factor,
        "omega2": w.tolist(),
        "n_r": V.shape[1] + X.shape[1],
        "peak_mb": scaling._rss_mb()[0],
        "n_dof": model.n_dof,
    }


def stage_lobpcg(n_dof, k, solver):
    import scipy.sparse.linalg as spla

    from partcb.linalg import factorize

    model = _setup(n_dof, solver)
    b = k + max(8, k // 2)
    X0 = np.random.default_rng(0).standard_normal((model.n_dof, b))
    t0 = time.perf_counter()
    F = factorize(model.K, solver=solver, name="K")
    w, _ = spla.lobpcg(model.K, X0, B=model.M, M=F.linear_operator(), largest=False, maxiter=100)
    t = time.perf_counter() - t0
    return {"t": t, "omega2": np.sort(w)[:k].tolist(), "peak_mb": scaling._rss_mb()[0]}


def stage_partcb(n_dof, k, solver, keep, start=None, slice_modes=None):
    import dataclasses

    import partcb.methods.lanczos as pm
    from partcb.methods import reduce
    from partcb.methods.plan import choose_defaults, guard_columns
    from partcb.model import retained_dofs
    from partcb.parallel import make_executor
    from partcb.partition import metis_partition

    if slice_modes is not None:  # the spectrum-slicing lever against its default
        pm.SLICE_MODES = slice_modes
    model = _setup(n_dof, solver)
    retained = retained_dofs(model)
    t0 = time.perf_counter()  # what `partcb reduce --target-modes k` does after loading
    plan = choose_defaults(model, retained, n_target=k, tol=TOL, solver=solver)
    if start is not None and start != plan.start:  # a lever measured against the default
        plan = dataclasses.replace(plan, start=start, n_modes=k + guard_columns(k, start))
    part = metis_partition(model, plan.n_subdomains or 1)
    with make_executor(plan.jobs) as ex:
        rom = reduce(
            model,
            partition=part,
            retained=retained,
            solver=solver,
            executor=ex,
            keep_T=False,
            tol=TOL,
            keep=keep,
            **plan.reduce_options(),
        )
    t = time.perf_counter() - t0
    eb = np.asarray(rom.error_bound)
    bad = np.flatnonzero(eb > TOL)
    return {
        "t": t,
        "omega2": rom.omega2[:k].tolist(),
        "bound": float(eb[:k].max()),
        "n_r": rom.n_r,
        "n_certified": int(bad[0]) if bad.size else rom.n_r,
        "steps": rom.info["refine"]["steps"],
        "times_s": rom.info["times_s"],
        "plan": plan.summary(),
        "start": plan.start,
        "slices": pm.slices(plan.n_modes) if plan.start == "lanczos" else None,
        "peak_mb": scaling._rss_mb()[0],
    }


def _err(w, ref, k):
    w, ref = np.asarray(w)[:k], np.asarray(ref)[:k]
    return float(np.max(np.abs(w - ref) / ref))


#: Runs shorter than this are repeated (`REPEATS` in all) and the fastest is kept: a
#: sub-second run varies by 20-30 % from one child process to the next.
SHORT_S = 5.0
REPEATS = 3


def _best(stage, stage_args, timeout):
    """``stage`` in a child process; if short, the fastest of `REPEATS` runs."""
    best = scaling.run_child(stage, stage_args, timeout)
    for _ in range(REPEATS - 1):
        if best is None or best["t"] >= SHORT_S:
            break
        again = scaling.run_child(stage, stage_args, timeout)
        if again is not None and again["t"] < best["t"]:
            best = again
    return best


def _faster(a, b):
    """The faster of two stage records (either may be None: a timed-out child)."""
    return b if a is None or (b is not None and b["t"] < a["t"]) else a


def bench(n_dof, ks, args) -> list[dict]:
    recs = []
    ref = None
    if args.reference == "separate":
        ref = scaling.run_child(stage_reference, (n_dof, max(ks) + 10, args.solver))["omega2"]
    rivals = {}
    for k in sorted(ks, reverse=True):  # the largest first: it may be the reference
        rivals[k] = _best(stage_eigsh, (n_dof, k, args.solver), args.timeout)
        if ref is None:
            ref = rivals[k]["omega2"]
    for k in ks:
        r = rivals[k]
        r1 = None
        if args.rival_one_thread:
            r1 = _best(stage_eigsh, (n_dof, k, args.solver, True), args.timeout)
        lob = None
        if k <= args.lobpcg_max_k:
            lob = _best(stage_lobpcg, (n_dof, k, args.solver), args.timeout)
        p_args = (n_dof, k, args.solver, args.keep, args.start, args.slice_modes)
        p = _best(stage_partcb, p_args, args.timeout)
        for _ in range(args.rounds - 1):  # the sides alternated, each one's fastest kept
            r = _faster(r, _best(stage_eigsh, (n_dof, k, args.solver), args.timeout))
            if args.rival_one_thread:
                r1 = _faster(r1, _best(stage_eigsh, (n_dof, k, args.solver, True), args.timeout))
            p = _faster(p, _best(stage_partcb, p_args, args.timeout))
        rec = {
            "n_dof": r["n_dof"],
            "k": k,
            "eigsh": r,
            "lobpcg": lob,
            "partcb": p,
            "err_eigsh": _err(r["omega2"], ref, k),
            "err_lobpcg": None if lob is None else _err(lob["omega2"], ref, k),
            "err_partcb": None if p is None else _err(p["omega2"], ref, k),
            "ratio": None if p is None else p["t"] / r["t"],
            "eigsh_1t": r1,
            "ratio_1t": None if p is None or r1 is None else p["t"] / r1["t"],
            "mem_ratio": None if p is None else p["peak_mb"] / r["peak_mb"],
            "loadavg": os.getloadavg()[0],
        }
        recs.append(rec)
        print(row(rec), flush=True)
    return recs


HEAD = (
    "| N | k | eigsh+static s | err | N_r | peak MB | LOBPCG s | err | **partcb s** | err | "
    "bound | N_r (certified) | steps, start | peak MB | **partcb / eigsh** | memory ratio "
    "| eigsh+static, 1 BLAS thread s | partcb / that | load |\n"
    "|" + "---|" * 19
)


def _f(x, fmt="{:.2f}"):
    return "-" if x is None else fmt.format(x)


def row(r) -> str:
    e, lob, p = r["eigsh"], r["lobpcg"], r["partcb"]
    return (
        f"| {r['n_dof']:,} | {r['k']} | {e['t']:.2f} | {r['err_eigsh']:.0e} | {e['n_r']} "
        f"| {e['peak_mb']:.0f} | {_f(lob and lob['t'])} | {_f(r['err_lobpcg'], '{:.0e}')} "
        f"| **{_f(p and p['t'])}** | {_f(r['err_partcb'], '{:.0e}')} "
        f"| {_f(p and p['bound'], '{:.1e}')} "
        f"| {'-' if p is None else str(p['n_r']) + ' (' + str(p['n_certified'] + 4) + ')'} "
        f"| {_f(p and p['steps'], '{}')} {'' if p is None else p['start']}"
        f"{'' if p is None or not (p['slices'] or 0) > 1 else ' x' + str(p['slices'])} "
        f"| {_f(p and p['peak_mb'], '{:.0f}')} "
        f"| **{_f(r['ratio'])}** | {_f(r['mem_ratio'])} "
        f"| {_f(r.get('eigsh_1t') and r['eigsh_1t']['t'])} | {_f(r.get('ratio_1t'))} "
        f"| {r['loadavg']:.1f} |"
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1e4,1e5", help="comma-separated DOF counts")
    p.add_argument("--large", action="store_true", help="also run ~1e6 DOF")
    p.add_argument("--k", default="20,100,200,500", help="comma-separated mode counts")
    p.add_argument("--solver", default="auto", help="factorization back end (default auto)")
    p.add_argument("--keep", default="all", choices=("all", "certified"), help="partcb --keep")
    p.add_argument(
        "--start", choices=("lanczos", "krylov"), default=None,
        help="partcb's start instead of the default path's (to measure the other lever)",
    )  # fmt: skip
    p.add_argument(
        "--slice-modes", type=int, default=None,
        help="modes per spectrum slice of partcb's Lanczos (default: the library's; a "
        "large number turns slicing off)",
    )  # fmt: skip
    p.add_argument(
        "--rival-one-thread", action="store_true",
        help="also run eigsh + static with numpy's OpenBLAS on one thread (threadpoolctl), "
        "as partcb runs its dense products beside MKL's solver threads",
    )  # fmt: skip
    p.add_argument("--lobpcg-max-k", type=int, default=100, help="largest k for LOBPCG")
    p.add_argument(
        "--rounds", type=int, default=1,
        help="run eigsh and partcb this many times each, alternated, and keep each side's "
        "fastest (the machine's speed drifts between a row's two sides)",
    )  # fmt: skip
    p.add_argument(
        "--reference", default="separate", choices=("separate", "rival"),
        help="separate: eigsh at max(k)+10 in its own run; rival: the rival's largest-k run",
    )  # fmt: skip
    p.add_argument("--timeout", type=float, default=3600.0, help="per child process [s]")
    p.add_argument("--json", metavar="FILE", help="write the records")
    args = p.parse_args(argv)
    sizes = [float(s) for s in args.sizes.split(",") if s.strip()]
    if args.large:
        sizes.append(1e6)
    ks = [int(k) for k in args.k.split(",") if k.strip()]
    info = scaling.machine()
    print(
        f"# partcb default path vs eigsh + static correction, {info['date']}: {info['cpu']}, "
        f"{info['cores']} cores; scipy {info['scipy']}; load average at start "
        f"{info['loadavg_start']:.2f}; command: python benchmarks/rival.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        flush=True,
    )
    print(HEAD, flush=True)
    records = []
    for n in sizes:
        records += bench(n, ks, args)
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"machine": info, "records": records}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
