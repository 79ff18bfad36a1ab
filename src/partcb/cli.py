"""Command-line interface: ``partcb paper | reduce | check | compare``.

Every subcommand is a thin layer over the library: parse arguments, call one
function, print a table. Errors the user can fix (`PartcbError`, bad files) print one
line and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from .model import PartcbError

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
        "--no-plots", action="store_true", help="skip the PNG figures (faster, no matplotlib)"
    )
    p.add_argument(
        "--no-rivals", action="store_true", help="skip the rival methods in the summary"
    )

    def run(args: argparse.Namespace) -> int:
        from .paper import run_paper

        res = run_paper(
            args.out, bay=args.bay, width=args.width, plots=not args.no_plots,
            rivals=not args.no_rivals,
        )
        print(res["summary_table"])
        print(f"\nwrote {args.out}/ (results.json, summary.md" + (", fig3-6 PNGs)" if not args.no_plots else ")"))
        return 0

    return run


# ---------------------------------------------------------------- entry point
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``partcb`` command."""
    from . import __version__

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
    except KeyboardInterrupt:
        print("partcb: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
