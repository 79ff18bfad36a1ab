"""Command-line interface: ``partcb paper | reduce | check | compare``.

Every subcommand is a thin layer over the library: parse arguments, call one
function, print a table. Errors the user can fix (`PartcbError`, bad files) print one
line and exit with status 2, never a traceback; a result written without a
certificate that was asked for exits with status 3 (`partcb.cli.common.EXIT_STATUS_HELP`).
The subcommands live in `partcb.cli.reduce` and `partcb.cli.commands` and register in
`partcb.cli.common`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import EXTRAS, PartcbError
from . import commands, reduce  # noqa: F401  (importing registers the subcommands)
from .common import (
    COMMANDS,
    EXIT_INTERRUPTED,
    EXIT_REFUSED,
    EXIT_STATUS_HELP,
    cli_message,
    option_flags,
    with_exit_status,
)

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        if "expected one argument" in message:  # "--band-hz -1,1": read as an option
            message += " (a value that starts with '-' is written --flag=VALUE)"
        self.exit(
            EXIT_REFUSED, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} -h)\n"
        )


class _Paragraphs(argparse.HelpFormatter):
    """Help text reflowed to the terminal, paragraph by paragraph (blank lines kept)."""

    def _fill_text(self, text, width, indent):
        return "\n\n".join(
            super(_Paragraphs, self)._fill_text(par, width, indent) for par in text.split("\n\n")
        )


# ---------------------------------------------------------------- entry point
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``partcb`` command."""
    from ..version import __version__

    parser = _Parser(
        prog="partcb",
        description="Partitioned Craig-Bampton model reduction for structural control "
        "(Liu & Onoda).",
        epilog=EXIT_STATUS_HELP,
        formatter_class=_Paragraphs,
    )
    parser.add_argument("--version", action="version", version=f"partcb {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_, add) in COMMANDS.items():
        sp_ = sub.add_parser(name, help=help_, description=help_, formatter_class=_Paragraphs)
        sp_.set_defaults(_run=add(sp_))
        # the options the library's messages may name, spelled as this command's flags
        sp_.set_defaults(_flags=option_flags(sp_))
        sp_.epilog = with_exit_status(sp_.epilog)
    return parser


def _warning_line(args: argparse.Namespace):
    """``warnings.showwarning`` for the CLI: one line on stderr, none under --quiet."""

    def show(message, category, filename, lineno, file=None, line=None):
        if not getattr(args, "quiet", False):
            text = cli_message(message, args._flags)
            print(f"partcb {args.command}: warning: {text}", file=sys.stderr)

    return show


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


class _Reader:
    """A text stream that lets the command finish when its reader goes away (``| head``).

    The first write to a closed pipe raises `BrokenPipeError` (Python ignores SIGPIPE);
    from then on the output is dropped, and the file descriptor is pointed at
    ``/dev/null`` so that the interpreter's final flush does not fail either. The work
    goes on and its files are written: what is lost is only text nobody reads.
    """

    def __init__(self, stream) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._drop()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._drop()

    def _drop(self) -> None:
        import os

        self.broken = True
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, self._stream.fileno())
            os.close(null)
        except (OSError, ValueError):  # not a file descriptor (a test's StringIO)
            pass

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def _main(argv: Sequence[str] | None = None, n_ranks: int = 1) -> int:
    import warnings

    out, err = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _Reader(out), _Reader(err)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _warn_idle_ranks(args, n_ranks)
        with warnings.catch_warnings():
            # a fallback notice is one line, not a source excerpt; --quiet silences it
            warnings.showwarning = _warning_line(args)
            return _run(args)
    finally:
        sys.stdout, sys.stderr = out, err


def _run(args) -> int:
    try:
        return int(args._run(args) or 0)
    except (PartcbError, OSError) as exc:
        print(f"partcb {args.command}: error: {cli_message(exc, args._flags)}", file=sys.stderr)
        return EXIT_REFUSED
    except ModuleNotFoundError as exc:  # an optional extra is not installed
        extra = EXTRAS.get((exc.name or "").split(".")[0], "all")
        print(
            f"partcb {args.command}: error: this needs the optional package {exc.name!r}: "
            f"pip install 'partcb[{extra}]'",
            file=sys.stderr,
        )
        return EXIT_REFUSED
    except KeyboardInterrupt:
        print("partcb: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _warn_idle_ranks(args: argparse.Namespace, n: int) -> None:
    from ..linalg import DISTRIBUTED_NAMES

    if n > 1 and getattr(args, "solver", None) not in DISTRIBUTED_NAMES:
        print(
            f"partcb {args.command}: note: {n - 1} MPI rank(s) stay idle: only --solver mumps "
            "uses them",
            file=sys.stderr,
        )


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
