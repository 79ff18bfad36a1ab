"""The default path: partition, mode budget and workers chosen from the model and the machine.

`choose_defaults` is the one place that decides what ``partcb reduce`` does when the user
gives only what they want (``--target-modes N`` or ``--fmax-hz F``) and not how to get it
(``--subdomains``, ``--modes``, ``--jobs``). It returns a `Plan` that says what it chose
and why; whatever the user did give is kept as given.

The fast path it picks when nothing else is said: one subdomain (the whole model less
the retained DOF), no fixed-interface eigen-solve, and the lowest ``n_target + guard``
modes of the full pencil by shift-invert Lanczos with ``K^-1`` applied through the one
factorization of ``K_oo`` (``start="lanczos"`` of
`partcb.methods.partitioned.partitioned_basis`), then the certificate of
`partcb.certify`. The factorization of ``K_oo`` is the same work as the factorization
of K a plain shift-invert Lanczos run needs, so the certified ROM costs that run plus
one block solve for its certificate.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError, option
from ..model import StructuralModel
from ..validate import reduce_options

__all__ = ["Plan", "check_request", "choose_defaults", "guard_columns", "count_below"]


#: How the default path starts its modal columns (`partcb.methods.partitioned.partitioned_basis`).
DEFAULT_START = "lanczos"


def guard_columns(n_target: int, start: str = DEFAULT_START) -> int:
    """Modal columns above the targets.

    The highest target's quadratic bound takes its gap from the next Ritz value, so the
    modes just above the targets must be accurate too, and a cluster (a double mode of
    a symmetric structure) may straddle the last target. Lanczos converges them all to
    its tolerance, so a few are enough: ``max(4, n_target // 50)`` (ARPACK's work grows
    with the square of the modes asked for). The random-block Krylov start needs a wider
    block (half the targets, at least 16) to converge in few steps.
    """
    if start == "lanczos":
        return max(4, int(n_target) // 50)
    return max(16, int(n_target) // 2)


@dataclass(frozen=True)
class Plan:
    """What `choose_defaults` chose, and why.

    Attributes
    ----------
    n_subdomains : int or None
        METIS subdomains (None: the user's partition file decides).
    n_modes : int, sequence of int or None
        The mode budget passed to `partcb.reduce` (``n_modes=``): with ``start="lanczos"``
        the number of modal columns the refinement starts from.
    fmax_hz : float or None
        The band rule's ``f_max`` (only when the user chose the fixed-interface band).
    n_target : int or None
        Modes the tolerance applies to.
    fmax_factor, max_modes : float, int or None
        The user's shape of the fixed-interface band of ``fmax_hz`` (None: the default).
    start : {"modes", "krylov", "lanczos"}
        Where the modal columns start (`partcb.methods.partitioned.partitioned_basis`).
    jobs : int
        Worker processes for per-subdomain work.
    reasons : tuple of str
        One line per choice, for the report.
    """

    n_subdomains: int | None
    n_modes: int | list[int] | None
    fmax_hz: float | None
    n_target: int | None
    start: str
    jobs: int
    reasons: tuple[str, ...] = ()
    fmax_factor: float | None = None
    max_modes: int | None = None

    def reduce_options(self) -> dict:
        """The keyword arguments of `partcb.reduce` this plan fixes."""
        out = {"n_target": self.n_target, "start": self.start}
        if self.fmax_hz is not None:
            out.update(fmax_hz=self.fmax_hz, fmax_factor=self.fmax_factor)
            out["max_modes"] = self.max_modes
        else:
            out["n_modes"] = self.n_modes
        return out

    def summary(self) -> str:
        """The report's lines: what was chosen and why."""
        return "\n".join(f"default: {r}" for r in self.reasons)


def count_below(model: StructuralModel, fmax_hz: float, solver: str = "auto") -> int:
    """Exact modes of ``(K, M)`` below ``fmax_hz`` (Sturm count: LDL' inertia of ``K - sigma M``).

    Parameters
    ----------
    model : StructuralModel
    fmax_hz : float
        Frequency [Hz].
    solver : str
        Back end of the indefinite factorization (`partcb.linalg.inertia`).

    Returns
    -------
    int
    """
    import scipy.sparse as sp

    from ..linalg import inertia

    sigma = (2 * np.pi * float(fmax_hz)) ** 2
    A = sp.csr_matrix(model.K - sigma * model.M)
    _, n_neg, n_zero, _ = inertia(A, solver=solver, name=f"K - (2 pi {fmax_hz:g})^2 M")
    return int(n_neg + n_zero)


def _explicit(n_modes, n_subdomains, partition_file) -> bool:
    # the user chose the paper's construction: fixed-interface modes of subdomains
    return n_modes is not None or bool(partition_file) or (n_subdomains or 1) > 1


def _refuse_unplannable(n_target, fmax_hz, n_modes, fmax_factor, max_modes, explicit, tol):
    if n_modes is None and fmax_hz is None and n_target is None:
        raise ModelError(
            f"say how many modes: {option('n_target', metavar='N')}, "
            f"{option('fmax_hz', metavar='F')} or {option('n_modes', metavar='N')}"
        )
    default_path = tol and not explicit  # no fixed-interface band there
    if default_path and (max_modes is not None or fmax_factor is not None):
        raise ModelError(
            f"{option('max_modes')} and {option('fmax_factor')} shape the fixed-interface "
            f"band: they go with {option('subdomains')}, {option('partition')} or "
            f"{option('n_modes')} (the default path certifies every mode below "
            f"{option('fmax_hz')})",
            param="max_modes" if max_modes is not None else "fmax_factor",
        )


def check_request(options: Mapping, *, partition_file: bool = False) -> dict:
    """Check a request of `choose_defaults` and `partcb.reduce` before any work.

    The options' own rules (`partcb.validate.reduce_options`) and the plan's: something
    says how many modes, and the band's shape (``fmax_factor``, ``max_modes``) is not
    given to the default path, which has no fixed-interface band. The CLI calls it
    before it loads the model.

    Parameters
    ----------
    options : dict
        `partcb.reduce` keywords (``n_target``, ``fmax_hz``, ``n_modes``, ``subdomains``,
        ``tol``, ...); ``tol`` absent is `partcb.methods.DEFAULT_TOL`.
    partition_file : bool
        The user gave a partition (``--partition``).

    Returns
    -------
    dict
        The options as `partcb.validate.reduce_options` returns them.

    Raises
    ------
    ModelError
        The first option that cannot be, naming it (``error.param``).
    """
    from . import DEFAULT_TOL  # the library's one default (not at import: a cycle)

    out = reduce_options(dict(options))
    get = out.get
    explicit = _explicit(get("n_modes"), get("subdomains"), partition_file)
    tol = out.get("tol", DEFAULT_TOL)
    _refuse_unplannable(
        get("n_target"), get("fmax_hz"), get("n_modes"), get("fmax_factor"), get("max_modes"),
        explicit, tol,
    )  # fmt: skip
    return out


def choose_defaults(
    model: StructuralModel,
    retained: np.ndarray,
    *,
    n_target: int | None = None,
    fmax_hz: float | None = None,
    n_modes: int | list[int] | None = None,
    fmax_factor: float | None = None,
    max_modes: int | None = None,
    n_subdomains: int | None = None,
    partition_file: bool = False,
    jobs: int | None = None,
    tol: float | None = 1e-6,
    solver: str = "auto",
    cores: int | None = None,
) -> Plan:
    """Choose what the user left open: partition, mode budget, workers, start.

    Parameters
    ----------
    model : StructuralModel
    retained : ndarray of int
        Retained DOF.
    n_target : int, optional
        Modes to certify (``--target-modes``).
    fmax_hz : float, optional
        Every mode below this frequency is wanted (``--fmax-hz``). With explicit
        subdomains or modes it is the fixed-interface band rule of
        `partcb.methods.budget.budget_band`, as before; on the default path the number
        of exact modes below it is counted (`count_below`) and they become the targets.
    n_modes : int or list of int, optional
        An explicit budget (``--modes``): the paper's fixed-interface modes.
    fmax_factor, max_modes : float or int, optional
        The shape of the fixed-interface band of ``fmax_hz`` (``--fmax-factor``,
        ``--max-modes``): only where the user chose the fixed-interface construction.
    n_subdomains : int, optional
        Explicit METIS subdomains (``--subdomains``).
    partition_file : bool
        The user gave a partition file.
    jobs : int, optional
        Explicit worker processes (``--jobs``).
    tol : float or None
        The refinement tolerance (None or 0: the paper's basis, not refined).
    solver : str
        Back end (for the Sturm count of ``fmax_hz``).
    cores : int, optional
        Cores of the machine (default ``os.cpu_count()``).

    Returns
    -------
    Plan

    Raises
    ------
    ModelError
        If nothing says how many modes are wanted, or the band's shape is given to the
        default path (which has no fixed-interface band).
    """
    cores = cores or os.cpu_count() or 1
    reasons: list[str] = []
    explicit = _explicit(n_modes, n_subdomains, partition_file)
    _refuse_unplannable(n_target, fmax_hz, n_modes, fmax_factor, max_modes, explicit, tol)
    if explicit or not tol:
        # the user chose the paper's construction (or the paper's basis, tol 0): keep it
        from . import DEFAULT_SUBDOMAINS  # the library's one default (not at import: a cycle)

        n_sub = None if partition_file else (n_subdomains or DEFAULT_SUBDOMAINS)
        if n_modes is None and fmax_hz is None:
            n_modes = int(n_target) + guard_columns(int(n_target))
            reasons.append(
                f"modes: {n_modes} fixed-interface modes in all ({n_target} targets + "
                f"{n_modes - n_target} above them)"
            )
        n_jobs = jobs or 1
        if jobs is None and n_sub and n_sub > 1 and cores > 1:
            n_jobs = min(cores, n_sub)
            reasons.append(
                f"jobs: {n_jobs} worker processes for the {n_sub} subdomain eigen-solves "
                f"({cores} cores)"
            )
        return Plan(
            n_sub, n_modes, fmax_hz, n_target, "modes", n_jobs, tuple(reasons),
            fmax_factor=fmax_factor, max_modes=max_modes,
        )  # fmt: skip
    if fmax_hz is not None:
        n_below = count_below(model, fmax_hz, solver)
        if n_below == 0:
            raise ModelError(
                f"{option('fmax_hz', fmax_hz)}: the model has no mode below {fmax_hz:g} Hz",
                param="fmax_hz",
            )
        reasons.append(
            f"targets: the {n_below} exact modes below {fmax_hz:g} Hz (Sturm count of "
            "K - (2 pi f)^2 M)"
        )
        n_target = n_below if n_target is None else n_target
    n_target = int(n_target)
    n_massive = int(np.count_nonzero(model.M.diagonal() > 0)) - len(retained)
    n_q = min(n_target + guard_columns(n_target), max(n_massive, 1))
    from ..linalg.blockeig import default_block
    from .lanczos import slices, uses_block

    n_sl = slices(n_q) if DEFAULT_START == "lanczos" else 1
    lanczos = "shift-invert Lanczos"
    if uses_block(n_q):
        lanczos = f"block shift-invert Lanczos (blocks of {default_block(n_q)})"
    how = (
        f"the lowest modes of the full pencil by {lanczos} with K^-1 through the K_oo factor"
        + (
            f", in {n_sl} spectrum slices (one LDL' factor and inertia count each)"
            if n_sl > 1
            else ""
        )
        + ", then certified"
        if DEFAULT_START == "lanczos"
        else "started from a fixed random block and refined by block Krylov steps with "
        "the K_oo factor"
    )
    if n_target > n_q:
        raise ModelError(f"cannot certify {n_target} modes: the model has {n_q} DOF with mass")
    reasons.append(
        "partition: 1 subdomain (the whole model less the retained DOF): one factorization "
        "of K_oo serves every solve, and on one subdomain the fixed-interface modes would "
        "be the global problem solved twice"
    )
    reasons.append(
        f"modes: {n_q} modal columns ({n_target} targets + {n_q - n_target} guard): {how} "
        "(no fixed-interface eigen-solve, no factor of K)"
    )
    n_jobs = jobs or 1
    if jobs is None:
        reasons.append(
            f"jobs: 1 process (no per-subdomain work to spread; the factorization and the "
            f"block solves use the {cores} cores through the solver's threads)"
        )
    return Plan(1, n_q, None, n_target, DEFAULT_START, n_jobs, tuple(reasons))
