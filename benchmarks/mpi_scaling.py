"""MUMPS over MPI against single-process PARDISO: the ROM build of the scaling lattices.

One run measures, per size, in separate processes (each peak memory is its own):

- ``pardiso``: ``partcb.reduce`` in one process with PARDISO (the reference build);
- ``mumps`` on P = 1, 2, ... ranks (``--ranks 1,2``): the same build under
  ``mpirun -n P`` with ``solver="mumps"``; rank 0 does all the Python work, the other
  ranks only hold and compute their share of the K_oo factor.

Recorded: build time (wall time of ``reduce``), its K_oo factorization and T-solve stages,
peak RSS per rank (``ru_maxrss`` of each rank, read at the end), the K_oo factor per rank
(MUMPS ``INFO(9)``, 8 bytes per real; PARDISO ``iparm(18)``), and the lowest-20 eigenvalue
difference of the MUMPS ROM from the PARDISO one. Same case as ``scaling.py``: lattice
``(2a, a, a)``, METIS subdomains, 96 modes + 4 retained, the paper's basis (no refinement).

Options: ``--mumps-ooc`` puts MUMPS's factor out of core while PARDISO stays in core (two
ranks on one 24 GB machine cannot hold the 1e6 factor in core: MUMPS's analysis estimates
14.0 + 14.5 GB); ``--tol 1e-6`` builds the refined ROM (lowest ``--target`` 20 modes
certified) and records its bound; ``--no-pardiso`` skips the single-process build (2e6
does not fit in core).

Usage::

    python benchmarks/mpi_scaling.py --sizes 1e4,1e5 --ranks 1,2 --json mpi.json
    python benchmarks/mpi_scaling.py --sizes 1e6 --ranks 2 --mumps-ooc --json mpi1e6.json
    python benchmarks/mpi_scaling.py --sizes 2e6 --ranks 2 --mumps-ooc --no-pardiso --tol 1e-6

Root needs ``OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1`` (set here). BLAS
threads per rank: ``cores // P``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from scaling import (  # noqa: E402
    N_MODES_TOTAL,
    build_case,
    default_subdomains,
    machine,
    make_partition,
    spread_modes,
)


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def build(
    n_dof: float,
    solver: str,
    ooc_mb: float | None = None,
    tol: float = 0.0,
    n_target: int = 20,
    n_modes: int = N_MODES_TOTAL,
) -> dict:
    """One ROM build in this process (rank 0 under mpirun); ``ooc_mb``: out of core."""
    import scipy.sparse as sp

    from partcb.linalg import factorize, out_of_core
    from partcb.methods import reduce

    factorize(sp.identity(8, format="csr"), solver=solver).solve(np.ones(8))  # load libs
    model, shape = build_case(n_dof)
    part = make_partition(model, default_subdomains(model.n_dof))
    mem_model = _peak_mb()
    t0 = time.perf_counter()
    with out_of_core(ooc_mb):
        rom = reduce(model, partition=part, solver=solver, keep_T=False, tol=tol,
                     n_target=n_target if tol else None,
                     n_modes=spread_modes(n_modes, part.n_subdomains))  # fmt: skip
    t_build = time.perf_counter() - t0
    info = rom.info
    fs = info.get("factor_stats_K_oo") or {}
    rec = {
        "solver": solver,
        "n_dof": model.n_dof,
        "shape": shape,
        "n_subdomains": part.n_subdomains,
        "n_r": rom.n_r,
        "t_build": t_build,
        "t_factor_K_oo": info["times_s"]["factor_K_oo"],
        "t_solve_T": info["times_s"]["solve_T"],
        "t_subdomain_modes": info["times_s"]["subdomain_modes"],
        "omega2": rom.omega2[:20].tolist(),
        "peak_mb_rank0_before_reduce": mem_model,
        "ooc_mb": ooc_mb,
        "ooc_disk_mb": fs.get("ooc_disk_mb"),
        "ordering": fs.get("ordering", "metis (PARDISO's)"),
        "t_ordering": fs.get("t_ordering"),
        "tol": tol,
        "refine": info.get("refine"),
        "bound20": None if rom.error_bound is None else float(max(rom.error_bound[:20])),
    }
    if solver == "mumps":
        from partcb import mpi

        use = mpi.rank_usage()
        rec.update(
            ranks=len(use),
            peak_mb=[u["peak_rss_mb"] for u in use],
            cpu_s=[u["cpu_s"] for u in use],
            factor_mb=fs.get("factor_mb_per_rank"),
            est_incore_mb=fs.get("est_incore_mb_per_rank"),
            est_ooc_mb=fs.get("est_ooc_mb_per_rank"),
            t_analysis=fs.get("t_analysis"),
            t_mumps_factor=fs.get("t_factor"),
        )
    else:
        nnz = info.get("factor_nnz_K_oo")
        rec.update(ranks=1, peak_mb=[_peak_mb()], factor_mb=[None if nnz is None else 8e-6 * nnz])
    return rec


def child(args) -> int:
    if args.solver == "mumps":
        from partcb import mpi

        rec = mpi.run_distributed(
            build, args.ndof, "mumps", args.ooc, args.tol, args.target, args.modes
        )
        if rec is None:  # a worker rank
            return 0
    else:
        rec = build(args.ndof, args.solver, args.ooc, args.tol, args.target, args.modes)
    Path(args.out).write_text(json.dumps(rec))
    return 0


def run(cmd: list[str], env: dict, cwd: Path, out: Path, what: dict) -> dict:
    """One child run; its record, or ``what`` with ``failed`` (an OOM kill is a result)."""
    # cwd: PARDISO writes its out-of-core files (mkl_pardiso_*.bin) to the working folder
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    if r.returncode:
        tail = r.stderr.strip().splitlines()[-1:] or [""]
        why = "killed (SIGKILL: out of memory?)" if r.returncode in (-9, 137) else tail[0]
        print(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-3000:]}", file=sys.stderr)
        return what | {"failed": why, "returncode": r.returncode,
                       "wall_s": time.perf_counter() - t0}  # fmt: skip
    return json.loads(out.read_text())


def bench(n_dof: float, ranks: list[int], tmp: Path, args) -> list[dict]:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    env.setdefault("MUMPS_OOC_TMPDIR", str(tmp))
    me = [sys.executable, str(Path(__file__).resolve()), "--child", "--ndof", str(n_dof),
          "--tol", str(args.tol), "--target", str(args.target),
          "--modes", str(args.modes)]  # fmt: skip
    if args.ooc is not None:
        me += ["--ooc", str(args.ooc)]
    mumps_me = me + (["--ooc", "1"] if args.mumps_ooc and args.ooc is None else [])
    out = []
    for p in ranks:  # MUMPS first: a single-process build too big for the machine is last
        f = tmp / f"mumps{p}.json"
        threads = str(max(1, (os.cpu_count() or 1) // p))
        cmd = [shutil.which("mpirun") or "mpirun", "--oversubscribe", "-n", str(p),
               "-x", f"OPENBLAS_NUM_THREADS={threads}", "-x", "PYTHONPATH",
               *mumps_me, "--solver", "mumps", "--out", str(f)]  # fmt: skip
        rec = run(cmd, env, tmp, f, {"solver": "mumps", "ranks": p, "n_dof": n_dof})
        out.append(rec | {"load": os.getloadavg()[0], "blas_threads": threads})
    if not args.no_pardiso:
        ref = tmp / "pardiso.json"
        cmd = [*me, "--solver", "pardiso", "--out", str(ref)]
        rec = run(cmd, env, tmp, ref, {"solver": "pardiso", "ranks": 1, "n_dof": n_dof})
        out.insert(0, rec | {"load": os.getloadavg()[0]})
        if "omega2" in rec:
            for r in out[1:]:
                if "omega2" in r:
                    w0, w = np.asarray(rec["omega2"]), np.asarray(r["omega2"])
                    r["omega2_rel_diff_vs_pardiso"] = float(np.max(np.abs(w - w0) / np.abs(w0)))
    return out


def table(records: list[dict]) -> str:
    head = ("| N | solver | ranks | ordering | out of core | build s | K_oo factor s | solve T s | "
            "peak RSS MB per rank | K_oo factor MB per rank | MUMPS in-core estimate MB per rank | "
            "on disk MB | "
            "lowest-20 rel. diff vs PARDISO | refine steps | bound20 | load |")  # fmt: skip
    rows = [head, "|" + "---|" * 16]
    for r in records:
        if "failed" in r:
            rows.append(f"| {r['n_dof']:,.0f} | {r['solver']} | {r['ranks']} | failed: "
                        f"{r['failed']} after {r['wall_s']:.0f} s |")  # fmt: skip
            continue
        fac = "/".join("-" if v is None else f"{v:.0f}" for v in r["factor_mb"])
        d = r.get("omega2_rel_diff_vs_pardiso")
        ooc = r.get("ooc_mb") is not None
        ref = r.get("refine") or {}
        b = r.get("bound20")
        rows.append(
            f"| {r['n_dof']:,} | {r['solver']} | {r['ranks']} | {r.get('ordering', '-')} | "
            f"{'yes' if ooc else 'no'} | {r['t_build']:.1f} | "
            f"{r['t_factor_K_oo']:.1f} | {r['t_solve_T']:.1f} | "
            f"{'/'.join(f'{v:.0f}' for v in r['peak_mb'])} | {fac} | "
            f"{'/'.join(f'{v:.0f}' for v in r.get('est_incore_mb') or []) or '-'} | "
            f"{(r.get('ooc_disk_mb') or 0) if ooc else 0:.0f} | "
            f"{'-' if d is None else f'{d:.1e}'} | {ref.get('steps', '-')} | "
            f"{'-' if b is None else f'{b:.1e}'} | {r['load']:.1f} |"
        )
    return "\n".join(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1e4,1e5")
    p.add_argument("--ranks", default="1,2", help="MUMPS rank counts (comma-separated)")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--ooc", type=float, metavar="MB", help="out of core (PARDISO's in-core MB)")
    p.add_argument("--mumps-ooc", action="store_true", help="MUMPS out of core, PARDISO in core")
    p.add_argument("--no-pardiso", action="store_true", help="skip the single-process build")
    p.add_argument("--tol", type=float, default=0.0, help="refine to this tolerance (0: none)")
    p.add_argument("--target", type=int, default=20, help="modes --tol applies to")
    p.add_argument("--modes", type=int, default=N_MODES_TOTAL, help="fixed-interface modes in all")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--ndof", type=float, help=argparse.SUPPRESS)
    p.add_argument("--solver", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        return child(args)
    meta = machine()
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in args.sizes.split(","):
            recs = bench(float(s), [int(r) for r in args.ranks.split(",")], Path(tmp), args)
            records += recs
            print(table(recs), flush=True)
    meta["loadavg_end"] = os.getloadavg()[0]
    print(json.dumps(meta))
    print(table(records))
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": meta, "records": records}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
