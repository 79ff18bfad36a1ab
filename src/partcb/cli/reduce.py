"""``partcb reduce``: parse, call `partcb.reduce`, save the ROM, print the report."""

from __future__ import annotations

import argparse
import sys

from ..errors import ModelError, PartcbError
from ..linalg import SOLVER_NAMES
from ..methods import DEFAULT_FMAX_FACTOR, DEFAULT_MAX_STEPS, DEFAULT_SUBDOMAINS, DEFAULT_TOL
from ..validate import reduce_options
from .common import (
    Stages,
    certificate_status,
    check_out_dir,
    check_writable,
    cli_partition,
    command,
    executor,
    load_cli_model,
    model_options,
    progress,
    say,
    unmet_certificates,
)

__all__ = [
    "parse_modes",
    "parse_xi",
]

#: The flags of the options `partcb.validate.reduce_options` checks, for its messages.
FLAGS = {
    "subdomains": "--subdomains",
    "tol": "--tol",
    "max_steps": "--max-steps",
    "n_target": "--target-modes",
    "fmax_hz": "--fmax-hz",
    "fmax_factor": "--fmax-factor",
    "max_modes": "--max-modes",
}


def parse_modes(text: str) -> int | list[int]:
    """``--modes 40`` (a total) or ``10,20,...`` (one count per subdomain)."""
    import numpy as np

    try:
        modes = [int(v) for v in text.split(",") if v.strip()] if "," in text else int(text)
    except ValueError:
        modes = None
    if modes is None or min(np.atleast_1d(modes)) < 0:
        raise ModelError(
            f"--modes takes a total (40) or one count per subdomain (10,20,...), each >= 0, "
            f"got {text!r}"
        )
    return modes


def parse_xi(text: str, n_r: int):
    """``--xi 0.02`` for every mode, or ``0.01,0.02,...``: the lowest modes, the last repeated."""
    import numpy as np

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ModelError(
            f"--xi takes damping ratios such as 0.02 or 0.01,0.02; got {text!r}"
        ) from None
    if not vals or any(not (0 <= v < 1) for v in vals):
        raise ModelError(f"--xi: damping ratios must lie in [0, 1), got {text!r}")
    if len(vals) == 1:
        return vals[0]
    xi = np.full(n_r, vals[-1])
    xi[: min(len(vals), n_r)] = vals[:n_r]
    return xi


def check_out_path(path: str) -> None:
    import os

    if not path.lower().endswith((".npz", ".mat")):
        raise ModelError(f"--out {path}: the ROM file must end in .npz or .mat")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ModelError(f"--out {path}: no such folder {folder}")
    if os.path.isdir(path):
        raise ModelError(f"--out {path}: is a folder; give the ROM file's name")
    check_writable(folder, "--out", path)


def peak_rss_mb() -> float:
    import resource

    # ru_maxrss is in kilobytes on Linux (bytes on macOS)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024**2 if sys.platform == "darwin" else 1024)


def freqs(freq_hz, n: int = 8) -> str:
    return ", ".join(f"{f:.4g}" for f in freq_hz[:n]) + (" ..." if len(freq_hz) > n else "")


@command("reduce", "reduce a structural model (K, M files) to a control-ready ROM")
def _reduce(p: argparse.ArgumentParser):
    p.epilog = (
        "Without --inputs the retained DOF act as unit force inputs (B0 = columns of the "
        "identity at the retained DOF). Without --sensors the outputs are collocated with "
        "the inputs, S1 = B0' (output i is the displacement at input i, in the order of "
        "B0's columns), so the state-space is never empty."
    )
    model_options(p)
    g = p.add_argument_group("reduction")
    g.add_argument(
        "--retain",
        metavar="DOFS",
        default="",
        help="retained DOF by index or node:direction label, e.g. 12,40,1203:UY (added to "
        "the DOF of B0/S1)",
    )
    part = g.add_mutually_exclusive_group()
    part.add_argument(
        "--subdomains",
        type=int,
        default=None,
        metavar="N",
        help=f"METIS subdomains (default: chosen, see --target-modes; {DEFAULT_SUBDOMAINS} "
        "with --modes)",
    )
    part.add_argument("--partition", metavar="FILE", help="partition file (node/DOF -> subdomain)")
    g.add_argument("--seed", type=int, default=0, help="METIS seed (default 0)")
    budget = g.add_mutually_exclusive_group()
    budget.add_argument(
        "--modes",
        metavar="N|N1,N2,..",
        help="fixed-interface modes: a total spread over the subdomains by frequency "
        "(lowest first), or one count per subdomain",
    )
    budget.add_argument(
        "--fmax-hz",
        type=float,
        metavar="F",
        help="keep every fixed-interface mode below FACTOR x F Hz",
    )
    g.add_argument(
        "--fmax-factor",
        type=float,
        default=None,
        metavar="FACTOR",
        help=f"(default {DEFAULT_FMAX_FACTOR:g})",
    )
    g.add_argument("--max-modes", type=int, metavar="N", help="cap on the total with --fmax-hz")
    g.add_argument(
        "--free-free",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="handle a singular K_oo (free-free structure) by a mass-shifted factorization "
        "(default); --no-free-free makes it an error",
    )
    g.add_argument(
        "--solver",
        choices=SOLVER_NAMES,
        default="auto",
        help="sparse factorization back end (default auto; mumps: MUMPS over MPI, run "
        "under mpirun -n P, see docs/cluster.md)",
    )
    g.add_argument(
        "--out-of-core",
        type=float,
        metavar="MB",
        help="factor K_oo out of core: PARDISO keeps at most MB in memory and writes the rest "
        "to the working folder; MUMPS writes its whole factor to MUMPS_OOC_TMPDIR",
    )
    r = p.add_argument_group("refinement and certificates")
    r.add_argument(
        "--tol",
        type=float,
        default=DEFAULT_TOL,
        metavar="TOL",
        help="refine the basis with the K_oo factor until every mode below the budget's "
        f"cut-off has a certified relative eigenvalue error <= TOL (default {DEFAULT_TOL:g}; "
        "0: the paper's basis, not refined)",
    )
    r.add_argument(
        "--max-steps", type=int, default=DEFAULT_MAX_STEPS, metavar="N",
        help=f"most refinement steps (default {DEFAULT_MAX_STEPS})",
    )  # fmt: skip
    r.add_argument(
        "--target-modes", type=int, metavar="N",
        help="apply --tol to the lowest N modes; alone (no --modes, --subdomains, --jobs) it "
        "is the fast default path: partcb chooses the partition, the budget and the workers "
        "and prints why",
    )  # fmt: skip
    r.add_argument(
        "--keep", choices=("all", "certified"), default="all",
        help="all: every basis column (default); certified: only the certified modes plus "
        "the retained DOF's static part",
    )  # fmt: skip
    r.add_argument(
        "--sturm", action="store_true",
        help="prove by a Sturm count (LDL' inertia of K - sigma M) that no exact mode below "
        "the certified ones is missing from the ROM",
    )  # fmt: skip
    g.add_argument(
        "--jobs", type=int, default=None, metavar="N", help="parallel workers (default: chosen)"
    )
    g.add_argument("--dask", metavar="ADDR", help="Dask scheduler address")
    o = p.add_argument_group("output")
    o.add_argument("--out", required=True, metavar="FILE", help="ROM file, .npz or .mat")
    o.add_argument(
        "--xi",
        default="0",
        metavar="XI",
        help="modal damping ratio(s) of the state-space A: one for every mode (e.g. 0.02), "
        "or 0.01,0.02,... for the lowest modes, the last repeated (default 0: undamped A, "
        "plus the projected --damping where given)",
    )
    o.add_argument("--save-T", action="store_true", help="store the basis T (N x N_r, dense)")
    o.add_argument("--check", action="store_true", help="also write the evidence report")
    o.add_argument(
        "--check-out",
        metavar="DIR",
        help="folder of the report (implies --check; default: OUT without extension + '-check')",
    )
    o.add_argument("--quiet", "-q", action="store_true", help="no report, no progress bars")

    def run(args: argparse.Namespace) -> int:
        import os

        import numpy as np

        check_out_path(args.out)
        if args.check_out:
            args.check = True  # a report folder asks for the report
        if args.check:  # every output checked before any work
            args.check_out = args.check_out or os.path.splitext(args.out)[0] + "-check"
            check_out_dir(args.check_out, "--check-out")
        # the library's one rule for the options it shares with the Python API
        reduce_options(
            {
                "subdomains": args.subdomains,
                "tol": args.tol,
                "max_steps": args.max_steps,
                "n_target": args.target_modes,
                "fmax_hz": args.fmax_hz,
                "fmax_factor": args.fmax_factor,
                "max_modes": args.max_modes,
            },
            names=FLAGS,
        )
        parse_xi(args.xi, 1)  # bad values fail before any work
        if args.modes is not None:
            parse_modes(args.modes)
        if args.max_modes is not None and args.fmax_hz is None:
            raise ModelError("--max-modes goes with --fmax-hz")
        if args.fmax_factor is not None and args.fmax_hz is None:
            raise ModelError("--fmax-factor goes with --fmax-hz")
        if args.jobs is not None and args.jobs < 1:
            raise ModelError(f"--jobs must be at least 1, got {args.jobs}")
        if args.out_of_core is not None and not args.out_of_core > 0:
            raise ModelError(f"--out-of-core takes a positive MB budget, got {args.out_of_core}")
        if args.modes is None and args.fmax_hz is None and args.target_modes is None:
            raise ModelError("say how many modes: --target-modes N, --fmax-hz F or --modes N")
        if args.keep == "certified" and not args.tol:
            raise ModelError("--keep certified needs --tol > 0 (a refined, certified build)")
        if args.target_modes is not None and args.modes is not None:
            n_q = sum(np.atleast_1d(parse_modes(args.modes)))
            if args.target_modes > n_q:  # it would be cut to n_q without a word
                raise ModelError(
                    f"--target-modes {args.target_modes}: --modes {args.modes} keeps only "
                    f"{n_q} modal columns to certify"
                )
        stages = Stages(args, ["load", "partition", "reduce", "save"])
        try:
            model, rom, times, sturm = _reduce_run(args, stages)
        finally:
            stages.close()
        unmet = _report(args, model, rom, times, sturm)
        unmet += unmet_certificates(rom.info.get("refine"), sturm)
        n_cert = (rom.info.get("refine") or {}).get("n_target", 0)
        if args.tol and args.target_modes and n_cert < args.target_modes:  # --fmax-hz budget
            unmet.append(f"--target-modes {args.target_modes}: only {n_cert} modal columns")
        return certificate_status("reduce", f"ROM written to {args.out}", unmet)

    def _reduce_run(args: argparse.Namespace, stages: Stages):
        import time

        import numpy as np

        from ..check import default_io
        from ..io import save_rom
        from ..linalg import DISTRIBUTED_NAMES, out_of_core, resolve_solver
        from ..methods import reduce
        from ..methods.budget import format_budget
        from ..methods.plan import choose_defaults
        from ..model import retained_dofs
        from ..mpi import launcher_size
        from ..partition import format_partition_report, partition_report

        times: dict[str, float] = {}
        tic = time.perf_counter()
        model = load_cli_model(args)
        times["load"] = time.perf_counter() - tic
        stages.next()
        # outputs that are S1 = B0' were given so or are load_model's default: say so
        given_io = (model.B0 is not None, model.S1 is not None and not _collocated(model))
        retained = retained_dofs(model, args.retain)
        if retained.size == 0:
            raise ModelError("nothing to retain: give --retain DOFS or --inputs B0")
        model = default_io(model, retained)
        say(
            args,
            f"model {model.name}: {model.n_dof} DOF, {model.n_inputs} inputs"
            + ("" if given_io[0] else " (unit forces at the retained DOF)")
            + f", {model.n_outputs} outputs"
            + ("" if given_io[1] else " (collocated: S1 = B0', the displacements at the inputs)"),
        )
        labels = model.labels
        say(
            args,
            f"retained: {retained.size} DOF ({', '.join(labels[i] for i in retained[:12])}"
            + (" ...)" if retained.size > 12 else ")"),
        )

        plan = choose_defaults(
            model,
            retained,
            n_target=args.target_modes,
            fmax_hz=args.fmax_hz,
            n_modes=None if args.modes is None else parse_modes(args.modes),
            n_subdomains=args.subdomains,
            partition_file=bool(args.partition),
            jobs=args.jobs,
            tol=args.tol,
            solver=args.solver,
        )
        if plan.start != "modes" and (args.max_modes is not None or args.fmax_factor):
            raise ModelError(
                "--max-modes and --fmax-factor shape the fixed-interface band: they go with "
                "--subdomains, --partition or --modes (the default path certifies every "
                "mode below --fmax-hz)"
            )
        if plan.reasons:
            say(args, plan.summary())
        args.subdomains, args.jobs = plan.n_subdomains or 1, plan.jobs
        t0 = time.perf_counter()
        partition = cli_partition(args, model)
        times["partition"] = time.perf_counter() - t0
        stages.next()
        prep = partition_report(partition, model)
        say(args, format_partition_report(prep))

        budget_kw = plan.reduce_options()
        if "fmax_hz" in budget_kw:
            budget_kw.update(fmax_factor=args.fmax_factor, max_modes=args.max_modes)
        solver = resolve_solver(args.solver)
        ranks = f" on {launcher_size()} MPI rank(s)" if solver in DISTRIBUTED_NAMES else ""
        say(
            args,
            f"factorizing K_oo: {model.n_dof - retained.size} DOF, {solver}{ranks}"
            + (", out of core" if args.out_of_core is not None else ""),
        )
        with executor(args) as ex, out_of_core(args.out_of_core):
            t0 = time.perf_counter()
            rom = reduce(
                model,
                partition=partition,
                retained=retained,
                solver=args.solver,
                free_free="auto" if args.free_free else "error",
                executor=ex,
                progress=progress(args),
                tol=args.tol,
                max_steps=args.max_steps,
                sturm=args.sturm,
                keep=args.keep,
                # a line per step where a person watches (as the progress bars); the
                # report says how many steps it took in any case
                refine_progress=_step_line if not args.quiet and sys.stderr.isatty() else None,
                **budget_kw,
            )
            times["reduce"] = time.perf_counter() - t0
            stages.next()
        info = rom.info
        budget = info["budget"]
        say(args, format_budget(budget))
        xi = parse_xi(args.xi, rom.n_r)
        times.update({k: v for k, v in info["times_s"].items() if k != "total"})
        settings = {
            "command": "reduce",
            "files": {
                k: getattr(args, k)
                for k in ("model", "stiffness", "mass", "damping", "inputs", "sensors")
                if getattr(args, k)
            },
            "retained": retained.tolist(),
            "default_inputs": not given_io[0],
            "default_outputs": not given_io[1],
            "partition": prep,
            "budget": budget,
            "xi": np.asarray(xi).tolist(),
            "solver": info.get("solver"),
            "free_free": "auto" if args.free_free else "error",
            "n_rigid_null": info.get("n_rigid_null", 0),
            "n_dropped_rigid": info.get("n_dropped_rigid", 0),
            "shift": info.get("shift", 0.0),
            "tol": args.tol,
            "out_of_core_mb": args.out_of_core,
            "refine": info.get("refine"),
            "times_s": times,
        }
        sturm = info.get("certificate", {}).get("sturm")
        t0 = time.perf_counter()
        save_rom(rom, args.out, xi=xi, include_T=args.save_T, settings=settings)
        times["save"] = time.perf_counter() - t0
        stages.next()
        return model, rom, times, sturm

    def _collocated(model) -> bool:
        B0, S1, S2 = model.B0, model.S1, model.S2
        if B0 is None or S1 is None or S1.shape != B0.T.shape or S2.nnz:
            return False
        return (S1 != B0.T).nnz == 0

    def _step_line(step: int, worst: float) -> None:
        print(f"refine: step {step}, largest target bound {worst:.1e}", file=sys.stderr)

    def _report(args: argparse.Namespace, model, rom, times: dict, sturm=None) -> list[str]:
        """Print the report (and write the --check report); what of it failed."""
        import os

        import numpy as np

        from ..certify import certificate_summary
        from ..check import check_rom
        from ..linalg import is_rigid
        from ..report import write_check

        info = rom.info
        if info.get("n_rigid_null"):
            say(
                args,
                f"free-free: K_oo is singular; mass-shifted factorization (alpha = "
                f"{-info['shift']:.3g}), {info['n_rigid_null']} rigid-body vectors added to T",
            )
        n_rig = int(np.sum(is_rigid(rom.omega2)))
        n_modal = info["budget"]["total"] - info.get("n_dropped_rigid", 0)
        if "keep" in info:
            n_modal = info["keep"]["n_certified"]
        say(
            args,
            f"ROM: N_r = {rom.n_r} ({n_modal} modes"
            + (" certified" if "keep" in info else "")
            + f" + {rom.retained.size} retained"
            + (f" + {info['n_rigid_null']} rigid" if info.get("n_rigid_null") else "")
            + f"), {n_rig} rigid-body modes",
        )
        say(args, f"lowest reduced frequencies [Hz]: {freqs(rom.freq_hz)}")
        say(args, certificate_summary(rom.error_bound, info.get("refine"), sturm))
        if sturm is not None:
            from ..certify import SturmResult

            say(args, SturmResult.from_dict(sturm).summary())
        say(args, "timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in times.items()))
        fs = info.get("factor_stats_K_oo") or {}
        if fs.get("out_of_core"):
            say(args, f"out-of-core: {fs['ooc_disk_mb']:.0f} MB of the K_oo factor on disk")
        if fs.get("ranks", 1) > 1:
            per = " / ".join(f"{v:.0f}" for v in fs["factor_mb_per_rank"])
            say(
                args,
                f"K_oo factor per MPI rank [MB]: {per} ({info.get('solver')}, "
                f"{fs.get('ordering', '?')} ordering)",
            )
        say(args, f"peak memory: {peak_rss_mb():.0f} MB (this process; workers apart)")
        say(args, f"wrote {args.out}" + (" (with T)" if args.save_T else ""))
        if args.check:
            out_dir = args.check_out
            try:  # the ROM is written: a failed report is a partial result, not a refusal
                rep = check_rom(model, rom, solver=args.solver, progress=progress(args))
                files = write_check(rep, out_dir)
            except (PartcbError, OSError) as exc:
                return [f"the --check report failed: {' '.join(str(exc).split())}"]
            say(args, "\n" + rep.to_markdown())
            names = ", ".join(os.path.basename(f) for f in files)
            say(args, f"wrote {out_dir.rstrip('/')}/ ({names})")
        return []

    return run
