"""``partcb reduce``: parse, call `partcb.reduce`, save the ROM, print the report."""

from __future__ import annotations

import argparse
import sys

from ..errors import ModelError, PartcbError
from ..linalg import SOLVER_NAMES
from ..methods import DEFAULT_FMAX_FACTOR, DEFAULT_MAX_STEPS, DEFAULT_SUBDOMAINS, DEFAULT_TOL
from .common import (
    Stages,
    certificate_status,
    check_out_dir,
    check_writable,
    cli_message,
    cli_partition,
    command,
    executor,
    load_cli_model,
    model_files,
    model_options,
    partition_options,
    progress,
    say,
    unmet_certificates,
)

__all__ = [
    "parse_modes",
    "parse_xi",
]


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


@command(
    "reduce",
    "reduce a structural model (K, M files) to a control-ready ROM",
    epilog="Without --inputs the retained DOF act as unit force inputs (B0 = columns of the "
    "identity at the retained DOF). Without --sensors the outputs are collocated with "
    "the inputs, S1 = B0' (output i is the displacement at input i, in the order of "
    "B0's columns), so the state-space is never empty.",
)
def _reduce(p: argparse.ArgumentParser):
    model_options(p)
    g = p.add_argument_group("reduction")
    g.add_argument(
        "--retain",
        metavar="DOFS",
        default="",
        help="retained DOF by index or node:direction label, e.g. 12,40,1203:UY (added to "
        "the DOF of B0/S1)",
    )
    partition_options(g, None, f"chosen, see --target-modes; {DEFAULT_SUBDOMAINS} with --modes")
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
        "--evidence", action="store_true",
        help="also compute the FRF error bound's residual data with the build's factor (one "
        "Sturm count) and store them in the ROM: partcb check then bounds the FRF error "
        "with no solve and no --save-T",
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

        from ..methods.plan import check_request

        check_out_path(args.out)
        if args.check_out:
            args.check = True  # a report folder asks for the report
        if args.check:  # every output checked before any work
            args.check_out = args.check_out or os.path.splitext(args.out)[0] + "-check"
            check_out_dir(args.check_out, "--check-out")
        parse_xi(args.xi, 1)  # bad values fail before any work
        # the library's rules, before the model is loaded (that may take minutes)
        check_request(_request(args), partition_file=bool(args.partition))
        stages = Stages(args, ["load", "partition", "reduce", "save"])
        try:
            model, rom, times = _reduce_run(args, stages)
        finally:
            stages.close()
        unmet = _report(args, model, rom, times)
        refine = rom.info.get("refine")
        unmet += unmet_certificates(refine, rom.info.get("certificate", {}).get("sturm"))
        if args.evidence and rom.residuals is None:
            unmet.append(f"--evidence: no FRF evidence ({rom.info.get('evidence_error')})")
        n_cert = (refine or {}).get("n_target", 0)
        if args.tol and args.target_modes and n_cert < args.target_modes:  # --fmax-hz budget
            unmet.append(f"--target-modes {args.target_modes}: only {n_cert} modal columns")
        return certificate_status("reduce", f"ROM written to {args.out}", unmet)

    return run


def _request(args: argparse.Namespace) -> dict:
    """The options of `partcb.reduce` and of the plan that the command line gave."""
    return {
        "subdomains": args.subdomains,
        "n_modes": None if args.modes is None else parse_modes(args.modes),
        "tol": args.tol,
        "max_steps": args.max_steps,
        "n_target": args.target_modes,
        "fmax_hz": args.fmax_hz,
        "fmax_factor": args.fmax_factor,
        "max_modes": args.max_modes,
        "keep": args.keep,
        "jobs": args.jobs,
        "out_of_core": args.out_of_core,
        "sturm": args.sturm,
        "evidence": args.evidence,
    }


def _reduce_run(args: argparse.Namespace, stages: Stages):
    """Load, plan, partition, reduce and save: the model, the ROM and the stage times."""
    import time

    from ..check import default_io
    from ..io import save_rom
    from ..linalg import out_of_core
    from ..methods import reduce
    from ..methods.plan import choose_defaults
    from ..model import retained_dofs
    from ..partition import format_partition_report, partition_report
    from ..provenance import collocated, factorization_line, io_summary, provenance
    from ..summaries import format_budget

    req = _request(args)
    times: dict[str, float] = {}
    tic = time.perf_counter()
    model = load_cli_model(args)
    times["load"] = time.perf_counter() - tic
    stages.next()
    # outputs that are S1 = B0' were given so or are load_model's default: say so
    defaults = {
        "default_inputs": model.B0 is None,
        "default_outputs": model.S1 is None or collocated(model),
    }
    retained = retained_dofs(model, args.retain)
    if retained.size == 0:
        raise ModelError("nothing to retain: give --retain DOFS or --inputs B0")
    model = default_io(model, retained)
    say(args, io_summary(model, retained, **defaults))

    plan = choose_defaults(
        model,
        retained,
        n_target=req["n_target"],
        fmax_hz=req["fmax_hz"],
        n_modes=req["n_modes"],
        fmax_factor=req["fmax_factor"],
        max_modes=req["max_modes"],
        n_subdomains=req["subdomains"],
        partition_file=bool(args.partition),
        jobs=req["jobs"],
        tol=req["tol"],
        solver=args.solver,
    )
    if plan.reasons:
        say(args, plan.summary())
    t0 = time.perf_counter()
    partition = cli_partition(args, model, plan.n_subdomains or 1)
    times["partition"] = time.perf_counter() - t0
    stages.next()
    prep = partition_report(partition, model)
    say(args, format_partition_report(prep))
    say(args, factorization_line(model, retained, args.solver, out_of_core=bool(args.out_of_core)))
    free_free = "auto" if args.free_free else "error"
    with executor(args, jobs=plan.jobs) as ex, out_of_core(args.out_of_core):
        t0 = time.perf_counter()
        rom = reduce(
            model,
            partition=partition,
            retained=retained,
            solver=args.solver,
            free_free=free_free,
            executor=ex,
            progress=progress(args),
            tol=args.tol,
            max_steps=args.max_steps,
            sturm=args.sturm,
            keep=args.keep,
            evidence=args.evidence,
            # a line per step where a person watches (as the progress bars); the
            # report says how many steps it took in any case
            refine_progress=_step_line if not args.quiet and sys.stderr.isatty() else None,
            **plan.reduce_options(),
        )
        times["reduce"] = time.perf_counter() - t0
        stages.next()
    say(args, format_budget(rom.info["budget"]))
    xi = parse_xi(args.xi, rom.n_r)
    times.update({k: v for k, v in rom.info["times_s"].items() if k != "total"})
    settings = provenance(
        rom,
        partition=prep,
        xi=xi,
        files=model_files(args),
        free_free=free_free,
        tol=args.tol,
        out_of_core_mb=args.out_of_core,
        times=times,
        **defaults,
    )
    t0 = time.perf_counter()
    save_rom(rom, args.out, xi=xi, include_T=args.save_T, settings=settings)
    times["save"] = time.perf_counter() - t0
    stages.next()
    return model, rom, times


def _step_line(step: int, worst: float) -> None:
    print(f"refine: step {step}, largest target bound {worst:.1e}", file=sys.stderr)


def _report(args: argparse.Namespace, model, rom, times: dict) -> list[str]:
    """Print the report (and write the --check report); what of it failed."""
    import os

    from ..check import check_rom
    from ..provenance import rom_summary
    from ..report import write_check

    say(args, rom_summary(rom, times=times))
    stored = [w for w, on in (("T", args.save_T), ("FRF evidence", rom.residuals)) if on]
    say(args, f"wrote {args.out}" + (f" (with {' and '.join(stored)})" if stored else ""))
    if args.check:
        out_dir = args.check_out
        try:  # the ROM is written: a failed report is a partial result, not a refusal
            rep = check_rom(model, rom, solver=args.solver, progress=progress(args))
            files = write_check(rep, out_dir)
        except (PartcbError, OSError) as exc:
            return [f"the --check report failed: {cli_message(exc, args._flags)}"]
        say(args, "\n" + rep.to_markdown())
        names = ", ".join(os.path.basename(f) for f in files)
        say(args, f"wrote {out_dir.rstrip('/')}/ ({names})")
    return []
