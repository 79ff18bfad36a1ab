"""Command-line interface: ``partcb paper | reduce | check | compare``.

Every subcommand is a thin layer over the library: parse arguments, call one
function, print a table. Errors the user can fix (`PartcbError`, bad files) print one
line and exit with status 2, never a traceback. The subcommands live in
`partcb.cli.reduce` and `partcb.cli.commands` and register in `partcb.cli.common`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import EXTRAS, PartcbError
from . import commands, reduce  # noqa: F401  (importing registers the subcommands)
from .common import COMMANDS

__all__ = ["main", "build_parser"]


# ---------------------------------------------------------------- entry point
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``partcb`` command."""
    from ..version import __version__

    parser = argparse.ArgumentParser(
        prog="partcb",
        description="Partitioned Craig-Bampton model reduction for structural control "
        "(Liu & Onoda).",
    )
    parser.add_argument("--version", action="version", version=f"partcb {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_, add) in COMMANDS.items():
        sp_ = sub.add_parser(name, help=help_, description=help_)
        sp_.set_defaults(_run=add(sp_))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``partcb`` command; returns the exit status.

    Under an MPI launcher with more than one rank (``mpirun -n P partcb ...``) rank 0 runs
    the command and the other ranks serve its MUMPS factorizations (`partcb.mpi`) until it
    ends; the launcher is recognised from its environment, so a plain run never loads MPI.
    """
    from .. import mpi

    if mpi.launcher_size() == 1:
        return _main(argv)
    try:
        n_ranks = mpi.world().size
        if n_ranks == 1:  # the variables said several ranks, MPI says one
            return _main(argv)
        status = mpi.run_distributed(_main, argv, n_ranks)
    except PartcbError as exc:  # MPI itself is missing or failed: one line, from rank 0
        if mpi.launcher_rank() == 0:
            print(f"partcb: error: {exc}", file=sys.stderr)
        return 2
    return 0 if status is None else status  # None: a worker rank


def _main(argv: Sequence[str] | None = None, n_ranks: int = 1) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _warn_idle_ranks(args, n_ranks)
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


def _warn_idle_ranks(args: argparse.Namespace, n: int) -> None:
    from ..solvers import DISTRIBUTED_NAMES

    if n > 1 and getattr(args, "solver", None) not in DISTRIBUTED_NAMES:
        print(
            f"partcb {args.command}: note: {n - 1} MPI rank(s) stay idle: only --solver mumps "
            "uses them",
            file=sys.stderr,
        )


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
