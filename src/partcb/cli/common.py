"""What every subcommand shares: the registry, model options, progress bars, messages."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Callable, Iterator, Sequence

from ..errors import ModelError
from ..io.formats import MODEL_EXTENSIONS, SINGLE_MATRIX

__all__ = [
    "EXIT_OK",
    "EXIT_REFUSED",
    "EXIT_UNCERTIFIED",
    "EXIT_INTERRUPTED",
    "EXIT_STATUS_HELP",
    "with_exit_status",
    "certificate_status",
    "unmet_certificates",
    "COMMANDS",
    "command",
    "model_options",
    "model_files",
    "load_cli_model",
    "progress",
    "Stages",
    "say",
    "executor",
    "cli_partition",
    "check_out_dir",
    "check_writable",
    "option_flags",
    "cli_message",
    "partition_options",
    "stage_line",
    "log_to_stderr",
]


_log = logging.getLogger("partcb.cli")

# ------------------------------------------------------------------- exit status
#: Everything asked for was done (and every requested certificate reached).
EXIT_OK = 0
#: Refused: a bad input, option or path, or the work failed; nothing was written.
EXIT_REFUSED = 2
#: The result was written, but a certificate that was asked for was not reached.
EXIT_UNCERTIFIED = 3
#: Interrupted (Ctrl-C); nothing half-written is left (writes are atomic).
EXIT_INTERRUPTED = 130

#: The exit statuses, for the end of every subcommand's ``--help``.
EXIT_STATUS_HELP = (
    "Exit status: 0 done, everything asked for reached; 2 refused (bad input, option or "
    "path, or the work failed), nothing written; 3 written, but not all that was asked: "
    "--tol not reached within --max-steps, a failed --sturm count, no FRF evidence for "
    "--evidence, or reduce's --check report failed (a line on stderr says which); 130 "
    "interrupted."
)


def with_exit_status(epilog: str | None) -> str:
    """A subcommand's epilog followed by `EXIT_STATUS_HELP`."""
    return f"{epilog}\n\n{EXIT_STATUS_HELP}" if epilog else EXIT_STATUS_HELP


def certificate_status(command: str, what: str, unmet: Sequence[str]) -> int:
    """`EXIT_UNCERTIFIED`, with one line on stderr naming what was not reached, or `EXIT_OK`.

    Parameters
    ----------
    command : str
        The subcommand (for the message).
    what : str
        What was written (``"ROM written to rom.npz"``).
    unmet : sequence of str
        The requested certificates that were not reached (empty: full success).
    """
    if not unmet:
        return EXIT_OK
    print(
        f"partcb {command}: {what}, but not certified as asked: {'; '.join(unmet)} "
        f"(exit status {EXIT_UNCERTIFIED})",
        file=sys.stderr,
    )
    return EXIT_UNCERTIFIED


def unmet_certificates(refine: dict | None = None, sturm: dict | None = None) -> list[str]:
    """The requested certificates a result lacks, one phrase each (empty: all reached).

    Parameters
    ----------
    refine : dict, optional
        ``info["refine"]`` of a refined ROM (present only where ``--tol`` asked for one).
    sturm : dict, optional
        A `partcb.certify.SturmResult` dict (present only where ``--sturm`` asked for one).
    """
    unmet = []
    if refine is not None and not refine["converged"]:
        bad = refine["uncertified_modes"]
        unmet.append(
            f"--tol {refine['tol']:g} not reached in {refine['steps']} refinement steps by "
            f"{len(bad)} of the lowest {refine['n_target']} modes (raise --max-steps)"
        )
    if sturm is not None and not sturm["passed"]:  # failed, or inconclusive
        from ..certify import SturmResult

        unmet.append(f"--sturm: {SturmResult.from_dict(sturm).summary()}")
    elif sturm is not None and not sturm.get("indexwise", True):
        unmet.append(
            "--sturm: the count passed, but a Ritz value below its shift is too poor to tell "
            "which exact mode it approximates: the bounds are not per mode"
        )
    return unmet


# --------------------------------------------------------- the library's options
#: Python parameters whose option has another name here (argparse ``dest``); the rest
#: are their own dest (``max_steps`` is ``--max-steps``).
PARAM_DESTS = {"n_target": "target_modes", "n_modes": "modes", "k_eig": "k", "t_final": "tf"}
#: A parameter set to a value that a flag of its own says.
SETTING_FLAGS = {
    ("free_free", "'auto'"): "--free-free",
    ("free_free", "'error'"): "--no-free-free",
}


def option_flags(parser: argparse.ArgumentParser) -> dict[str, str]:
    """``dest -> --long-flag`` of every option of ``parser`` (from its own actions)."""
    return {
        a.dest: next(s for s in a.option_strings if s.startswith("--"))
        for a in parser._actions
        if any(s.startswith("--") for s in a.option_strings)
    }


def cli_message(exc: BaseException | str, flags: dict[str, str]) -> str:
    """One line: a library error or warning with the options it names as ``flags`` say.

    The library's messages name options by fields (`partcb.errors.option`); here a field
    becomes the flag of the same option (``tol`` -> ``--tol``, ``n_target`` ->
    ``--target-modes``, ``free_free='auto'`` -> ``--free-free``, ``keep='certified'`` ->
    ``--keep certified``). An option this command does not have keeps its Python name.
    """
    import ast

    def spell(name: str, value: str | None) -> str | None:
        flag = flags.get(PARAM_DESTS.get(name, name))
        if flag is None or value is None:
            return flag  # None: not an option of this command, said as in Python
        if (name, value) in SETTING_FLAGS:
            return SETTING_FLAGS[name, value]
        try:
            v = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            return f"{flag} {value}"
        if isinstance(v, (list, tuple)):  # as --modes takes it: 10,20
            return f"{flag} {','.join(map(str, v))}"
        return f"{flag} {v:g}" if isinstance(v, float) else f"{flag} {v}"

    render = getattr(exc, "render", None)
    text = render(spell) if render is not None else str(exc)
    return " ".join(text.split())  # one line, whatever the message held


# Subcommands register here: name -> (add-arguments function, run function).
COMMANDS: dict[str, tuple[Callable, Callable]] = {}


def command(name: str, help: str, epilog: str | None = None):
    """Register a subcommand whose ``add(parser)`` defines its options.

    ``epilog`` is the text at the end of its ``--help`` (before the exit statuses).
    Every subcommand also gets ``--verbose/-v`` (the library's log on stderr, `log_to_stderr`).
    """

    def deco(add: Callable[[argparse.ArgumentParser], Callable[[argparse.Namespace], int]]):
        def add_logged(p: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
            p.epilog = epilog
            run = add(p)
            p.add_argument(
                "--verbose",
                "-v",
                action="count",
                default=0,
                help="log what the library does on stderr (-vv: every factorization and "
                "eigen-solve); --quiet wins",
            )

            def run_logged(args: argparse.Namespace) -> int:
                with log_to_stderr(args.verbose, quiet=getattr(args, "quiet", False)):
                    return run(args)

            return run_logged

        COMMANDS[name] = (help, add_logged)
        return add

    return deco


@contextlib.contextmanager
def log_to_stderr(verbosity: int, *, quiet: bool = False) -> Iterator[None]:
    """Show the ``partcb.*`` loggers on stderr inside this context (progress bars kept whole).

    Parameters
    ----------
    verbosity : int
        0: nothing (the library logs at INFO and DEBUG only); 1: INFO (stages, partitions,
        distributed factorizations); 2 or more: DEBUG (every factorization and eigen-solve).
    quiet : bool
        ``--quiet``: nothing, whatever ``verbosity`` says.
    """
    if quiet or verbosity <= 0:
        yield
        return
    from tqdm.contrib.logging import logging_redirect_tqdm

    logger = logging.getLogger("partcb")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    level = logger.level
    logger.setLevel(logging.INFO if verbosity == 1 else logging.DEBUG)
    logger.addHandler(handler)
    try:
        # log lines go through tqdm.write, so a running bar is redrawn below them
        with logging_redirect_tqdm(loggers=[logger]):
            yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


# ------------------------------------------------------------ model and partition
#: The options that name a model file or single-matrix files: flags and help (the
#: model formats from the registry, so a new one is listed where it is registered).
MODEL_FILES = (
    (
        ("--model",),
        f"model file ({', '.join(e for e in MODEL_EXTENSIONS if e not in SINGLE_MATRIX)})",
    ),
    (("--stiffness", "-K"), "stiffness matrix K (e.g. K.mtx)"),
    (("--mass", "-M"), "mass matrix M (e.g. M.mtx)"),
    (("--damping",), "viscous damping matrix C (optional)"),
    (("--inputs",), "input matrix B0, N x p (optional)"),
    (("--sensors",), "displacement sensor matrix S1, q x N"),
)


def model_options(p: argparse.ArgumentParser) -> None:
    """The options that name a model file or single-matrix files (`MODEL_FILES`)."""
    g = p.add_argument_group("model (a model file, or single-matrix files)")
    for flags, help_ in MODEL_FILES:
        g.add_argument(*flags, metavar="FILE", help=help_)
    g.add_argument(
        "--symmetry-rtol",
        type=float,
        default=1e-10,
        metavar="RTOL",
        help="largest accepted max|A - A'| / max|A| of K, M, C (default 1e-10; exporters "
        "writing both triangles in single precision need about 1e-6); an accepted asymmetric "
        "matrix A is replaced by (A + A')/2, with a warning",
    )


def model_files(args: argparse.Namespace) -> dict[str, str]:
    """The model files given: option name (``"stiffness"``) -> path."""
    names = (flags[0].lstrip("-") for flags, _ in MODEL_FILES)
    return {n: getattr(args, n) for n in names if getattr(args, n)}


def partition_options(g, default: int | None, says: str | None = None) -> None:
    """Add ``--subdomains N`` or ``--partition FILE``, and ``--seed``, to ``g``.

    Every command that partitions takes these: ``default`` is its ``--subdomains``
    default (None: chosen by the command, which ``says`` describes for the help).
    """
    part = g.add_mutually_exclusive_group()
    part.add_argument(
        "--subdomains",
        type=int,
        default=default,
        metavar="N",
        help=f"METIS subdomains (default: {default if says is None else says})",
    )
    part.add_argument("--partition", metavar="FILE", help="partition file (node/DOF -> subdomain)")
    g.add_argument("--seed", type=int, default=0, help="METIS seed (default 0)")


def load_cli_model(args: argparse.Namespace):
    """The model of ``--model`` or ``--stiffness``/``--mass``/... files."""
    from ..io import load_model

    if args.model is None and (args.stiffness is None or args.mass is None):
        raise ModelError("give --model FILE, or both --stiffness K.mtx and --mass M.mtx")
    return load_model(
        args.model,
        stiffness=args.stiffness,
        mass=args.mass,
        damping=args.damping,
        inputs=args.inputs,
        sensors=args.sensors,
        symmetry_rtol=args.symmetry_rtol,
    )


def progress(args: argparse.Namespace):
    """A tqdm wrapper on stderr (off with --quiet or when stderr is not a terminal)."""
    if getattr(args, "quiet", False):
        return None
    import functools

    from tqdm import tqdm

    return functools.partial(tqdm, file=sys.stderr, disable=None, leave=False)


class Stages:
    """A progress bar over the stages of a command (which one is running, how long)."""

    def __init__(self, args: argparse.Namespace, names: Sequence[str]) -> None:
        wrap = progress(args)
        self.names, self.i = list(names), 0
        self.bar = None if wrap is None else wrap(total=len(names), desc=names[0], unit="stage")

    def next(self) -> None:
        """Mark the current stage done."""
        if self.bar is not None:
            self.i += 1
            self.bar.update(1)
            if self.i < len(self.names):
                self.bar.set_description(self.names[self.i])

    def close(self) -> None:
        """Remove the bar (safe to call once the work is done or failed)."""
        if self.bar is not None:
            self.bar.close()


def check_writable(folder: str, flag: str, path: str) -> None:
    """Refuse ``path`` if a file cannot be created in ``folder`` (tried, then removed).

    A real attempt, not ``os.access``: root passes every permission test, and a
    read-only mount or ``/proc`` is only found by writing.
    """
    import os
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".partcb-probe-")
    except OSError as exc:
        raise ModelError(
            f"{flag} {path}: cannot write in {folder} ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.remove(probe)


def check_out_dir(path: str, flag: str = "--out") -> None:
    """Refuse an output folder that cannot be one or cannot be written, before any work."""
    import os

    if os.path.exists(path) and not os.path.isdir(path):
        raise ModelError(f"{flag} {path}: exists and is not a folder; give a folder")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):  # one missing level is created, a wrong path is not
        raise ModelError(f"{flag} {path}: no such folder {parent}")
    check_writable(path if os.path.isdir(path) else parent, flag, path)


def stage_line(args: argparse.Namespace):
    """``stage(text)``: one line per stage of a long command on stderr (off with --quiet)."""
    import time

    t0 = time.perf_counter()

    def stage(text: str) -> None:
        # like the progress bars: on a terminal, unless --quiet
        if not getattr(args, "quiet", False) and sys.stderr.isatty():
            print(f"[{time.perf_counter() - t0:5.1f} s] {text} ...", file=sys.stderr, flush=True)
        else:  # not on a terminal: in the log, shown with --verbose
            _log.info("[%5.1f s] %s", time.perf_counter() - t0, text)

    return stage


def say(args: argparse.Namespace, text: str) -> None:
    """Print ``text`` unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(text)


def executor(args: argparse.Namespace, jobs: int | None = None):
    """The executor of ``--jobs`` (or ``jobs``, the number chosen) / ``--dask`` (a context)."""
    from ..parallel import make_executor

    return make_executor(jobs=jobs or args.jobs, dask=args.dask)


def cli_partition(args: argparse.Namespace, model, n_subdomains: int | None = None):
    """The partition of ``--partition FILE``, or of METIS with ``--subdomains N``.

    ``n_subdomains`` (the number a command chose) stands for ``--subdomains`` where given.
    """
    from ..partition import metis_partition, read_partition_file

    if args.partition:
        return read_partition_file(args.partition, model)
    n = args.subdomains if n_subdomains is None else n_subdomains
    return metis_partition(model, n, seed=args.seed)
