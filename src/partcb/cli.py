"""Command-line interface: ``partcb paper | reduce | check | compare``.

Every subcommand is a thin layer over the library: parse arguments, call one
function, print a table. Errors the user can fix (`PartcbError`, bad files) print one
line and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from .errors import EXTRAS, ModelError, PartcbError
from .methods import METHOD_NAMES
from .solvers import SOLVER_NAMES

__all__ = ["main", "build_parser"]

# Subcommands register here: name -> (add-arguments function, run function).
_COMMANDS: dict[str, tuple[Callable, Callable]] = {}


def command(name: str, help: str):
    """Register a subcommand whose ``add(parser)`` defines its options."""

    def deco(add: Callable[[argparse.ArgumentParser], Callable[[argparse.Namespace], int]]):
        _COMMANDS[name] = (help, add)
        return add

    return deco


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

    def run(args: argparse.Namespace) -> int:
        from .paper import run_paper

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
            **{k: v for k, v in geometry.items() if v != defaults[k]},
        )
        print(res["summary_table"])
        if "rivals_skipped" in res:
            print(f"\n{res['rivals_skipped']}")
        if "rivals_table" in res:
            print("\nRival reductions at equal size (partcb compare paper):\n")
            print(res["rivals_table"])
        figs = ", ".join(res["figures"])
        print(f"\nwrote {args.out}/: results.json, summary.md" + (f", {figs}" if figs else ""))
        return 0

    return run


# -------------------------------------------------------------------------- reduce
def _model_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("model (a model file, or single-matrix files)")
    g.add_argument("--model", metavar="FILE", help="model file (.npz, .mat, .op4, .full)")
    g.add_argument("--stiffness", "-K", metavar="FILE", help="stiffness matrix K (e.g. K.mtx)")
    g.add_argument("--mass", "-M", metavar="FILE", help="mass matrix M (e.g. M.mtx)")
    g.add_argument("--damping", metavar="FILE", help="viscous damping matrix C (optional)")
    g.add_argument("--inputs", metavar="FILE", help="input matrix B0, N x p (optional)")
    g.add_argument("--sensors", metavar="FILE", help="displacement sensor matrix S1, q x N")


def _load_cli_model(args: argparse.Namespace):
    from .io import load_model

    if args.model is None and (args.stiffness is None or args.mass is None):
        raise ModelError("give --model FILE, or both --stiffness K.mtx and --mass M.mtx")
    return load_model(
        args.model,
        stiffness=args.stiffness,
        mass=args.mass,
        damping=args.damping,
        inputs=args.inputs,
        sensors=args.sensors,
    )


def _progress(args: argparse.Namespace):
    """A tqdm wrapper on stderr (off with --quiet or when stderr is not a terminal)."""
    if getattr(args, "quiet", False):
        return None
    import functools

    from tqdm import tqdm

    return functools.partial(tqdm, file=sys.stderr, disable=None, leave=False)


class _Stages:
    """A progress bar over the stages of a command (which one is running, how long)."""

    def __init__(self, args: argparse.Namespace, names: Sequence[str]) -> None:
        wrap = _progress(args)
        self.names, self.i = list(names), 0
        self.bar = None if wrap is None else wrap(total=len(names), desc=names[0], unit="stage")

    def next(self) -> None:
        if self.bar is not None:
            self.i += 1
            self.bar.update(1)
            if self.i < len(self.names):
                self.bar.set_description(self.names[self.i])

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _say(args: argparse.Namespace, text: str) -> None:
    if not getattr(args, "quiet", False):
        print(text)


def _parse_modes(text: str) -> int | list[int]:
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


def _parse_xi(text: str, n_r: int):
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


def _check_out_path(path: str) -> None:
    import os

    if not path.lower().endswith((".npz", ".mat")):
        raise ModelError(f"--out {path}: the ROM file must end in .npz or .mat")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ModelError(f"--out {path}: no such folder {folder}")


def _peak_rss_mb() -> float:
    import resource

    # ru_maxrss is in kilobytes on Linux (bytes on macOS)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024**2 if sys.platform == "darwin" else 1024)


def _executor(args: argparse.Namespace):
    from .parallel import make_executor

    return make_executor(jobs=args.jobs, dask=args.dask)


def _cli_partition(args: argparse.Namespace, model):
    """The partition of ``--partition FILE`` or of METIS with ``--subdomains N``."""
    from .partition import metis_partition, read_partition_file

    if args.partition:
        return read_partition_file(args.partition, model)
    return metis_partition(model, args.subdomains, seed=args.seed)


def _freqs(freq_hz, n: int = 8) -> str:
    return ", ".join(f"{f:.4g}" for f in freq_hz[:n]) + (" ..." if len(freq_hz) > n else "")


@command("reduce", "reduce a structural model (K, M files) to a control-ready ROM")
def _reduce(p: argparse.ArgumentParser):
    p.epilog = (
        "Without --inputs the retained DOF act as unit force inputs (B0 = columns of the "
        "identity at the retained DOF) and, without --sensors, as displacement outputs "
        "(S1 = B0'), so the state-space is never empty."
    )
    _model_options(p)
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
        "--subdomains", type=int, default=1, metavar="N", help="METIS subdomains (default 1)"
    )
    part.add_argument("--partition", metavar="FILE", help="partition file (node/DOF -> subdomain)")
    g.add_argument("--seed", type=int, default=0, help="METIS seed (default 0)")
    budget = g.add_mutually_exclusive_group(required=True)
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
        "--fmax-factor", type=float, default=None, metavar="FACTOR", help="(default 1.5)"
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
        help="sparse factorization back end (default auto)",
    )
    g.add_argument("--jobs", type=int, default=1, metavar="N", help="parallel workers")
    g.add_argument("--dask", metavar="ADDR", help="Dask scheduler address")
    o = p.add_argument_group("output")
    o.add_argument("--out", required=True, metavar="FILE", help="ROM file, .npz or .mat")
    o.add_argument(
        "--xi",
        default="0",
        metavar="XI",
        help="modal damping ratio(s) of the state-space "
        "A (0.02, or 0.01,0.02,... for the lowest modes, the last repeated)",
    )
    o.add_argument("--save-T", action="store_true", help="store the basis T (N x N_r, dense)")
    o.add_argument("--check", action="store_true", help="also write the evidence report")
    o.add_argument(
        "--check-out",
        metavar="DIR",
        help="folder of the report (default: OUT without extension + '-check')",
    )
    o.add_argument("--quiet", "-q", action="store_true", help="no report, no progress bars")

    def run(args: argparse.Namespace) -> int:
        _check_out_path(args.out)
        _parse_xi(args.xi, 1)  # bad values fail before any work
        if args.modes is not None:
            _parse_modes(args.modes)
        if args.max_modes is not None and args.fmax_hz is None:
            raise ModelError("--max-modes goes with --fmax-hz")
        if args.fmax_factor is not None and args.fmax_hz is None:
            raise ModelError("--fmax-factor goes with --fmax-hz")
        if args.fmax_hz is not None and not args.fmax_hz > 0:
            raise ModelError(f"--fmax-hz must be positive, got {args.fmax_hz}")
        if args.jobs < 1:
            raise ModelError(f"--jobs must be at least 1, got {args.jobs}")
        stages = _Stages(args, ["load", "partition", "reduce", "save"])
        try:
            model, rom, times = _reduce_run(args, stages)
        finally:
            stages.close()
        _report(args, model, rom, times)
        return 0

    def _reduce_run(args: argparse.Namespace, stages: _Stages):
        import time

        import numpy as np

        from .check import default_io
        from .io import save_rom
        from .methods import reduce
        from .methods.budget import format_budget
        from .model import retained_dofs
        from .partition import format_partition_report, partition_report

        times: dict[str, float] = {}
        tic = time.perf_counter()
        model = _load_cli_model(args)
        times["load"] = time.perf_counter() - tic
        stages.next()
        given_io = (model.B0 is not None, model.S1 is not None)
        retained = retained_dofs(model, args.retain)
        if retained.size == 0:
            raise ModelError("nothing to retain: give --retain DOFS or --inputs B0")
        model = default_io(model, retained)
        _say(
            args,
            f"model {model.name}: {model.n_dof} DOF, {model.n_inputs} inputs"
            + ("" if given_io[0] else " (unit forces at the retained DOF)")
            + f", {model.n_outputs} outputs"
            + ("" if given_io[1] else " (displacements of the retained DOF)"),
        )
        labels = model.labels
        _say(
            args,
            f"retained: {retained.size} DOF ({', '.join(labels[i] for i in retained[:12])}"
            + (" ...)" if retained.size > 12 else ")"),
        )

        t0 = time.perf_counter()
        partition = _cli_partition(args, model)
        times["partition"] = time.perf_counter() - t0
        stages.next()
        prep = partition_report(partition, model)
        _say(args, format_partition_report(prep))

        if args.fmax_hz is not None:
            budget_kw = {
                "fmax_hz": args.fmax_hz,
                "fmax_factor": args.fmax_factor,
                "max_modes": args.max_modes,
            }
        else:
            budget_kw = {"n_modes": _parse_modes(args.modes)}
        with _executor(args) as executor:
            t0 = time.perf_counter()
            rom = reduce(
                model,
                partition=partition,
                retained=retained,
                solver=args.solver,
                free_free="auto" if args.free_free else "error",
                executor=executor,
                progress=_progress(args),
                **budget_kw,
            )
            times["reduce"] = time.perf_counter() - t0
            stages.next()
        info = rom.info
        budget = info["budget"]
        _say(args, format_budget(budget))
        xi = _parse_xi(args.xi, rom.n_r)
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
            "times_s": times,
        }
        t0 = time.perf_counter()
        save_rom(rom, args.out, xi=xi, include_T=args.save_T, settings=settings)
        times["save"] = time.perf_counter() - t0
        stages.next()
        return model, rom, times

    def _report(args: argparse.Namespace, model, rom, times: dict) -> None:
        import os

        import numpy as np

        from .check import check_rom
        from .report import write_check
        from .solvers import is_rigid

        info = rom.info
        if info.get("n_rigid_null"):
            _say(
                args,
                f"free-free: K_oo is singular; mass-shifted factorization (alpha = "
                f"{-info['shift']:.3g}), {info['n_rigid_null']} rigid-body vectors added to T",
            )
        n_rig = int(np.sum(is_rigid(rom.omega2)))
        _say(
            args,
            f"ROM: N_r = {rom.n_r} ({info['budget']['total'] - info.get('n_dropped_rigid', 0)} "
            f"modes + {rom.retained.size} retained"
            + (f" + {info['n_rigid_null']} rigid" if info.get("n_rigid_null") else "")
            + f"), {n_rig} rigid-body modes",
        )
        _say(args, f"lowest reduced frequencies [Hz]: {_freqs(rom.freq_hz)}")
        _say(args, "timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in times.items()))
        _say(args, f"peak memory: {_peak_rss_mb():.0f} MB (this process; workers apart)")
        _say(args, f"wrote {args.out}" + (" (with T)" if args.save_T else ""))
        if args.check:
            out_dir = args.check_out or os.path.splitext(args.out)[0] + "-check"
            rep = check_rom(model, rom, solver=args.solver, progress=_progress(args))
            write_check(rep, out_dir)
            _say(args, "\n" + rep.to_markdown())
            _say(args, f"wrote {out_dir}/ (check.md, check.json, frf.png, mac.png)")

    return run


# --------------------------------------------------------------------------- check
@command("check", "evidence report of an existing ROM against its full model")
def _check(p: argparse.ArgumentParser):
    p.add_argument("--rom", required=True, metavar="FILE", help="ROM file written by reduce")
    _model_options(p)
    p.add_argument("--k", type=int, default=10, help="modes to compare (default 10)")
    p.add_argument("--n-freq", type=int, default=200, help="FRF samples (default 200)")
    p.add_argument("--band-hz", metavar="LO,HI", help="FRF band [Hz] (default 0-1.5 f_k)")
    p.add_argument("--no-full", action="store_true", help="skip the full eigen-solve")
    p.add_argument("--solver", choices=SOLVER_NAMES, default="auto")
    p.add_argument("--out", metavar="DIR", help="write check.md/json and PNG plots here")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")

    def run(args: argparse.Namespace) -> int:
        from .check import check_rom
        from .io import load_rom
        from .report import write_check

        band = None
        if args.band_hz:
            try:
                lo, hi = (float(v) for v in args.band_hz.split(","))
            except ValueError:
                raise ModelError(f"--band-hz takes LO,HI in Hz, got {args.band_hz!r}") from None
            band = (lo, hi)
        rom = load_rom(args.rom)
        model = _load_cli_model(args)
        rep = check_rom(
            model,
            rom,
            k=args.k,
            n_freq=args.n_freq,
            band_hz=band,
            full=not args.no_full,
            solver=args.solver,
            progress=_progress(args),
        )
        print(rep.to_markdown())
        if args.out:
            files = write_check(rep, args.out, plots=not args.no_plots)
            print(f"wrote {', '.join(str(f) for f in files)}")
        return 0

    return run


# ------------------------------------------------------------------------- compare
@command("compare", "rival reductions side by side at equal size, with a closed-loop check")
def _compare(p: argparse.ArgumentParser):
    p.epilog = (
        "'partcb compare paper' runs the paper's truss. On your model, --sizes are reduced "
        "sizes N_r in DOF (balanced truncation keeps 2 N_r states); a method that has no "
        "model of a size (Guyan off N_r = retained DOF, Craig-Bampton below interface + "
        "retained) is left out. Without --inputs/--sensors the retained DOF are unit force "
        "inputs and displacement outputs."
    )
    p.add_argument("source", nargs="?", choices=["paper"], help="'paper': the paper's truss")
    _model_options(p)
    g = p.add_argument_group("comparison")
    g.add_argument("--sizes", metavar="N,N,..", help="reduced sizes (paper default 4,10,34)")
    g.add_argument(
        "--methods",
        default=",".join(METHOD_NAMES),
        metavar="M,M,..",
        help="methods to run (default all)",
    )
    g.add_argument("--retain", metavar="DOFS", default="", help="retained DOF (as in reduce)")
    part = g.add_mutually_exclusive_group()
    part.add_argument(
        "--subdomains", type=int, default=2, metavar="N", help="METIS subdomains (default 2)"
    )
    part.add_argument("--partition", metavar="FILE", help="partition file (node/DOF -> subdomain)")
    g.add_argument("--seed", type=int, default=0, help="METIS seed (default 0)")
    g.add_argument(
        "--xi", type=float, default=0.005, help="modal damping of every mode (default 0.005)"
    )
    g.add_argument("--k", type=int, default=10, help="lowest modes compared (default 10)")
    g.add_argument("--tf", type=float, metavar="S", help="response window [s]")
    g.add_argument("--q-y", type=float, default=10.0, help="LQG output weight (default 10)")
    g.add_argument("--solver", choices=SOLVER_NAMES, default="auto")
    p.add_argument("--out", default="partcb-compare", metavar="DIR", help="output folder")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")

    def run(args: argparse.Namespace) -> int:
        from .compare import (
            CompareSettings,
            LQGWeights,
            compare_model,
            compare_paper,
        )
        from .model import retained_dofs
        from .report import write_outputs

        if args.source == "paper" and (args.model or args.stiffness or args.mass):
            raise ModelError("give either 'paper' or a model (--model / --stiffness --mass)")
        sizes = args.sizes or ("4,10,34" if args.source == "paper" else None)
        if sizes is None:
            raise ModelError("give --sizes N,N,... (reduced sizes in DOF)")
        try:
            sizes = [int(v) for v in sizes.split(",") if v.strip()]
        except ValueError:
            raise ModelError(f"--sizes takes integers such as 4,10,34, got {sizes!r}") from None
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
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
            )
        else:
            from .check import default_io

            model = _load_cli_model(args)
            retained = retained_dofs(model, args.retain)
            if retained.size == 0:
                raise ModelError("nothing to retain: give --retain DOFS or --inputs B0")
            model = default_io(model, retained)
            partition = _cli_partition(args, model)
            res = compare_model(
                model,
                sizes,
                partition=partition,
                retained=retained,
                methods=methods,
                settings=settings,
                solver=args.solver,
                progress=_progress(args),
            )
        files = write_outputs(res, args.out, plots=not args.no_plots)
        print(res["table"])
        for s in res["skipped"]:
            print(f"  (no {s['method']} at N_r = {s['size']}: {s['reason']})")
        print(f"\nwrote {args.out}/ ({', '.join(files)})")
        return 0

    return run


# ---------------------------------------------------------------- entry point
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``partcb`` command."""
    from .version import __version__

    parser = argparse.ArgumentParser(
        prog="partcb",
        description="Partitioned Craig-Bampton model reduction for structural control "
        "(Liu & Onoda).",
    )
    parser.add_argument("--version", action="version", version=f"partcb {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_, add) in _COMMANDS.items():
        sp_ = sub.add_parser(name, help=help_, description=help_)
        sp_.set_defaults(_run=add(sp_))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``partcb`` command; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (PartcbError, OSError) as exc:
        print(f"partcb {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an optional extra is not installed
        extra = EXTRAS.get((exc.name or "").split(".")[0], "all")
        print(
            f"partcb {args.command}: error: this needs the optional package {exc.name!r}: "
            f"pip install 'partcb[{extra}]'",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("partcb: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
