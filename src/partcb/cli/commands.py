"""``partcb paper``, ``partcb check`` and ``partcb compare``: parse, call the library, print."""

from __future__ import annotations

import argparse

from ..errors import ModelError
from ..linalg import SOLVER_NAMES
from ..methods import METHOD_NAMES, get_method
from ..methods.modal import DEFAULT_XI
from ..validate import integer, real
from .common import (
    certificate_status,
    check_out_dir,
    cli_partition,
    command,
    load_cli_model,
    model_options,
    partition_options,
    progress,
    stage_line,
    unmet_certificates,
)


# --------------------------------------------------------------------------- paper
@command("paper", "run the paper's four experiments on its 84-DOF space truss")
def _paper(p: argparse.ArgumentParser):
    p.add_argument("--out", default="partcb-paper", help="output folder (default: %(default)s)")
    p.add_argument("--bay", type=float, default=1.0, help="bay length [m] (default: 1)")
    p.add_argument("--width", type=float, default=1.0, help="section width [m] (default: 1)")
    p.add_argument(
        "--diagonals",
        choices=["alternate", "same"],
        default="alternate",
        help="face-diagonal pattern (default: %(default)s)",
    )
    p.add_argument(
        "--force-dir",
        choices=["UX", "UY", "UZ"],
        default="UX",
        help="direction of the four tip forces (default: %(default)s)",
    )
    p.add_argument(
        "--no-plots", action="store_true", help="skip the PNG figures (faster, no matplotlib)"
    )
    p.add_argument("--no-rivals", action="store_true", help="skip the rival methods in the summary")
    p.add_argument("--quiet", "-q", action="store_true", help="no stage lines on stderr")

    def run(args: argparse.Namespace) -> int:
        from ..paper import run_paper

        check_out_dir(args.out)
        real(args.bay, "--bay", lo=0.0, lo_open=True)
        real(args.width, "--width", lo=0.0, lo_open=True)
        geometry = {
            "bay": args.bay,
            "width": args.width,
            "diagonals": args.diagonals,
            "force_dir": args.force_dir,
        }
        defaults = {"bay": 1.0, "width": 1.0, "diagonals": "alternate", "force_dir": "UX"}
        res = run_paper(
            args.out,
            plots=not args.no_plots,
            rivals=not args.no_rivals,
            stage=stage_line(args),
            **{k: v for k, v in geometry.items() if v != defaults[k]},
        )
        print(res["summary_table"])
        if "rivals_skipped" in res:
            print(f"\n{res['rivals_skipped']}")
        if "rivals_table" in res:
            print("\nRival reductions at equal size (partcb compare paper):\n")
            print(res["rivals_table"])
        figs = ", ".join(res["figures"])
        files = "results.json, summary.md" + (f", {figs}" if figs else "")
        print(f"\nwrote {args.out.rstrip('/')}/: {files}")
        return 0

    return run


# --------------------------------------------------------------------------- check
#: Most FRF samples ``partcb check --n-freq`` takes.
CHECK_MAX_FREQ = 100_000


@command("check", "evidence report of an existing ROM against its full model")
def _check(p: argparse.ArgumentParser):
    p.add_argument("--rom", required=True, metavar="FILE", help="ROM file written by reduce")
    model_options(p)
    p.add_argument("--k", type=int, default=10, help="modes to compare (default 10)")
    p.add_argument("--n-freq", type=int, default=200, help="FRF samples (default 200)")
    p.add_argument("--band-hz", metavar="LO,HI", help="FRF band [Hz] (default 0-1.5 f_k)")
    p.add_argument(
        "--no-full",
        action="store_true",
        help="skip the full eigen-solve and FRF solves (the certified bound remains)",
    )
    p.add_argument(
        "--sturm",
        action="store_true",
        help="Sturm count (LDL' inertia of K - sigma M) above the k-th mode: proves no mode "
        "below it is missing from the ROM",
    )
    p.add_argument(
        "--xi",
        type=float,
        help="modal damping ratio of the certified FRF error bound (default: the ROM's, "
        "else 0.005)",
    )
    p.add_argument("--no-bound", action="store_true", help="skip the certified FRF bound")
    p.add_argument("--solver", choices=SOLVER_NAMES, default="auto")
    p.add_argument("--out", metavar="DIR", help="write check.md/json and PNG plots here")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")

    def run(args: argparse.Namespace) -> int:
        from ..check import check_rom
        from ..io import load_rom
        from ..report import write_check

        integer(args.k, "--k", minimum=1)  # before the files are read
        # each sample is a complex solve of the full model: past this it runs for hours
        integer(args.n_freq, "--n-freq", minimum=1, maximum=CHECK_MAX_FREQ)
        if args.out:
            check_out_dir(args.out)
        band = None
        if args.band_hz:
            try:
                lo, hi = (float(v) for v in args.band_hz.split(","))
            except ValueError:
                raise ModelError(f"--band-hz takes LO,HI in Hz, got {args.band_hz!r}") from None
            band = (lo, hi)
        rom = load_rom(args.rom)
        model = load_cli_model(args)
        rep = check_rom(
            model,
            rom,
            k=args.k,
            n_freq=args.n_freq,
            band_hz=band,
            full=not args.no_full,
            solver=args.solver,
            progress=progress(args),
            sturm=args.sturm,
            xi=args.xi,
            bound=not args.no_bound,
        )
        print(rep.to_markdown())
        if args.out:
            files = write_check(rep, args.out, plots=not args.no_plots)
            print(f"wrote {', '.join(str(f) for f in files)}")
            if rep.mac is None:
                print("(no mac.png: the MAC needs T and the full modes, see the notices)")
        what = f"report written to {args.out}" if args.out else "report printed"
        return certificate_status("check", what, unmet_certificates(sturm=rep.sturm))

    return run


# ------------------------------------------------------------------------- compare
#: ``compare``'s METIS subdomains: two, as the paper's truss (`partcb.compare.paper_split`).
COMPARE_SUBDOMAINS = 2


@command("compare", "rival reductions side by side at equal size, with a closed-loop check")
def _compare(p: argparse.ArgumentParser):
    p.epilog = (
        "'partcb compare paper' runs the paper's truss. On your model, --sizes are reduced "
        "sizes N_r in DOF (balanced truncation keeps 2 N_r states); a method that has no "
        "model of a size (Guyan off N_r = retained DOF, Craig-Bampton below interface + "
        "retained) is left out. Without --inputs the retained DOF are unit force inputs; "
        "without --sensors the outputs are collocated with the inputs (S1 = B0')."
    )
    p.add_argument("source", nargs="?", choices=["paper"], help="'paper': the paper's truss")
    model_options(p)
    g = p.add_argument_group("comparison")
    g.add_argument("--sizes", metavar="N,N,..", help="reduced sizes (paper default 4,10,34)")
    g.add_argument(
        "--methods",
        default=",".join(METHOD_NAMES),
        metavar="M,M,..",
        help="methods to run (default all)",
    )
    g.add_argument("--retain", metavar="DOFS", default="", help="retained DOF (as in reduce)")
    partition_options(g, COMPARE_SUBDOMAINS)
    g.add_argument(
        "--xi",
        type=float,
        default=DEFAULT_XI,
        help=f"modal damping of every mode (default {DEFAULT_XI:g})",
    )
    g.add_argument("--k", type=int, default=10, help="lowest modes compared (default 10)")
    g.add_argument("--tf", type=float, metavar="S", help="response window [s]")
    g.add_argument("--q-y", type=float, default=10.0, help="LQG output weight (default 10)")
    g.add_argument("--solver", choices=SOLVER_NAMES, default="auto")
    p.add_argument("--out", default="partcb-compare", metavar="DIR", help="output folder")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")

    def run(args: argparse.Namespace) -> int:
        from ..compare import (
            CompareSettings,
            LQGWeights,
            check_methods,
            check_sizes,
            compare_model,
            compare_paper,
        )
        from ..model import retained_dofs
        from ..report import write_outputs

        check_out_dir(args.out)
        if args.source == "paper" and (args.model or args.stiffness or args.mass):
            raise ModelError("give either 'paper' or a model (--model / --stiffness --mass)")
        if args.source == "paper":  # the paper's truss brings its own; none is ignored
            mine = {
                "--damping": args.damping, "--inputs": args.inputs, "--sensors": args.sensors,
                "--retain": args.retain, "--partition": args.partition,
                "--subdomains": args.subdomains != COMPARE_SUBDOMAINS, "--seed": args.seed != 0,
                "--symmetry-rtol": args.symmetry_rtol != 1e-10,
            }  # fmt: skip
            given = [flag for flag, v in mine.items() if v]
            if given:
                raise ModelError(
                    f"{', '.join(given)}: 'compare paper' uses the paper's truss with its own "
                    "actuators, sensors and two subdomains; give a model to set these"
                )
        sizes = args.sizes or ("4,10,34" if args.source == "paper" else None)
        if sizes is None:
            raise ModelError("give --sizes N,N,... (reduced sizes in DOF)")
        try:
            sizes = [int(v) for v in sizes.split(",") if v.strip()]
        except ValueError:
            raise ModelError(f"--sizes takes integers such as 4,10,34, got {sizes!r}") from None
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        if not methods:
            raise ModelError("--methods: give at least one method")
        for m in methods:
            get_method(m)
        check_methods(methods, "--methods")
        if args.source == "paper":
            sizes = check_sizes(
                sizes, 84, "--sizes"
            )  # the paper's truss has 84 DOF, whatever its bay
        settings = CompareSettings(
            xi=args.xi,
            k_eig=args.k,
            t_final=args.tf if args.tf is not None or args.source != "paper" else 0.1,
            weights=LQGWeights(q_y=args.q_y),
        )
        if args.source == "paper":
            res = compare_paper(
                sizes,
                out=None,
                plots=False,
                settings=settings,
                solver=args.solver,
                methods=methods,
                progress=progress(args),
            )
        else:
            from ..check import default_io

            model = load_cli_model(args)
            retained = retained_dofs(model, args.retain)
            if retained.size == 0:
                raise ModelError("nothing to retain: give --retain DOFS or --inputs B0")
            model = default_io(model, retained)
            sizes = check_sizes(sizes, model.n_dof, "--sizes")  # before the partition's work
            partition = cli_partition(args, model)
            res = compare_model(
                model,
                sizes,
                partition=partition,
                retained=retained,
                methods=methods,
                settings=settings,
                solver=args.solver,
                progress=progress(args),
            )
        files = write_outputs(res, args.out, plots=not args.no_plots)
        print(res["table"])
        for s in res["skipped"]:
            print(f"  (no {s['method']} at N_r = {s['size']}: {s['reason']})")
        if res["reference"].get("J_full_note"):  # why J/J_full is '-': said, not left blank
            print(f"  (no J_full: {res['reference']['J_full_note']})")
        for r in res["runs"]:
            if r.get("closed_loop_note"):
                print(f"  ({r['method']} at N_r = {r['size']}: {r['closed_loop_note']})")
        print(f"\nwrote {args.out.rstrip('/')}/ ({', '.join(files)})")
        return 0

    return run


# ------------------------------------------------------------------------- example
@command("example", "write the paper's 84-DOF space truss as model files to try partcb on")
def _example(p: argparse.ArgumentParser):
    p.epilog = (
        "Writes truss.npz (the model with node labels, B0 = the four tip forces as one "
        "input, S1 = B0') and the single matrices K.mtx, M.mtx, B0.mtx, S1.mtx, so that every "
        "example of the README runs as written."
    )
    p.add_argument("--out", default=".", metavar="DIR", help="folder (default: here)")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing")

    def run(args: argparse.Namespace) -> int:
        import os

        from ..io import save_matrix, save_model
        from ..truss import paper_truss

        check_out_dir(args.out)
        os.makedirs(args.out, exist_ok=True)
        model = paper_truss().model
        files = [save_model(model, os.path.join(args.out, "truss.npz"))]
        for role in ("K", "M", "B0", "S1"):
            files.append(save_matrix(getattr(model, role), os.path.join(args.out, f"{role}.mtx")))
        if not args.quiet:
            print(
                f"wrote {', '.join(f.name for f in files)} in {args.out.rstrip('/') or '/'}/ "
                f"({model.n_dof} DOF, DOF 0-{model.n_dof - 1}, labels node:UX/UY/UZ, "
                f"B0 = the four tip forces, {model.n_inputs} input)"
            )
        return 0

    return run
