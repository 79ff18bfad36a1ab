"""Every reduction method behind one call, `reduce`, and the records that describe them.

A `Method` says how to build a reduced model: ``basis`` methods return a
`partcb.rom.Basis` that `reduce` projects (Eq. 14-15) like the paper's ``T``;
``first_order`` methods (balanced truncation) return a first-order ROM directly.
`METHODS` lists them in the order they are reported; nothing else in partcb keeps a
list of method names.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import ModelError, option
from ..linalg import SOLVER_NAMES, dense_one_thread
from ..model import StructuralModel, parse_dofs
from ..partition import Partition, metis_partition
from ..refine import DEFAULT_MAX_STEPS
from ..rom import ROM, ReducedModel, project, project_subspace
from ..validate import choice, mode_counts, reduce_options
from .balanced import balanced_model
from .budget import DEFAULT_FMAX_FACTOR, budgeted_basis
from .modal import modal_basis, modal_static_basis
from .sizes import (
    SizeRule,
    balanced_size,
    craig_bampton_size,
    guyan_size,
    modal_size,
    modal_static_size,
    paper_partitioned_size,
    partitioned_size,
)
from .substructure import craig_bampton_basis, guyan_basis

_log = logging.getLogger(__name__)

__all__ = [
    "Method",
    "METHODS",
    "METHOD_NAMES",
    "REFINED_TOL",
    "DEFAULT_TOL",
    "DEFAULT_SUBDOMAINS",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_FMAX_FACTOR",
    "get_method",
    "keep_certified",
    "reduce",
]

# The defaults of `reduce`, which ``partcb reduce`` shows and passes through: one set for
# the Python API and the CLI (their validation is `partcb.validate.reduce_options`).

#: Certified relative eigenvalue error of ``"partitioned_refined"`` unless ``tol=`` says.
REFINED_TOL = 1e-6
#: ``tol`` of the partitioned methods unless given (``tol=0``: the paper's basis, as
#: published; ``partcb paper`` and `partcb.paper` use that).
DEFAULT_TOL = REFINED_TOL
#: Subdomains of the partition made (one METIS call) when ``partition=`` is not given.
DEFAULT_SUBDOMAINS = 1


@dataclass(frozen=True)
class Method:
    """One reduction method.

    Attributes
    ----------
    name : str
        The name `reduce` takes (``method=``).
    build : callable
        ``build(model, partition=, n_modes=, retained=, solver=, executor=, **options)``
        returning a `partcb.rom.Basis` or, if ``first_order``, a finished ROM.
    title : str
        One line for reports.
    size_options : SizeRule
        Its options at a reduced size of ``size`` DOF, or why it has none
        (`partcb.methods.sizes`; what ``partcb compare`` asks of it).
    first_order : bool
        No second-order basis (balanced truncation).
    needs_partition : bool
        Needs subdomains.
    free_free : bool
        ``build`` takes ``free_free=`` (the handling of a singular ``K_oo``).
    refines : bool
        ``build`` takes the refinement options (``tol``, default `DEFAULT_TOL`;
        ``max_steps``, ``n_target``, ``sturm``).
    requires : str, optional
        An optional package it needs (loaded by `partcb.compare` before any timing).
    """

    name: str
    build: Callable
    title: str
    size_options: SizeRule
    first_order: bool = False
    needs_partition: bool = False
    free_free: bool = False
    refines: bool = False
    requires: str | None = None


#: Every method, in the order reports list them.
METHODS: tuple[Method, ...] = (
    Method(
        "partitioned",
        budgeted_basis,
        "partitioned Craig-Bampton (Liu & Onoda)",
        paper_partitioned_size,
        needs_partition=True,
        free_free=True,
        refines=True,
    ),
    Method(
        "partitioned_refined",
        functools.partial(budgeted_basis, tol=REFINED_TOL),
        "partitioned, refined with the K_oo factor to a certified tolerance",
        partitioned_size,
        needs_partition=True,
        free_free=True,
        refines=True,
    ),
    Method("modal", modal_basis, "modal truncation (direct superposition)", modal_size),
    Method(
        "modal_static",
        modal_static_basis,
        "modal truncation + static correction",
        modal_static_size,
    ),
    Method("guyan", guyan_basis, "Guyan condensation", guyan_size),
    Method(
        "craig_bampton",
        craig_bampton_basis,
        "classic Craig-Bampton",
        craig_bampton_size,
        needs_partition=True,
    ),
    Method(
        "balanced",
        balanced_model,
        "balanced truncation",
        balanced_size,
        first_order=True,
        requires="control",
    ),
)

#: Their names, in the same order.
METHOD_NAMES: tuple[str, ...] = tuple(m.name for m in METHODS)


def get_method(name: str) -> Method:
    """The `Method` called ``name``, or a `ModelError` listing the known ones."""
    for m in METHODS:
        if m.name == name:
            return m
    raise ModelError(f"unknown reduction method {name!r}; known: {', '.join(METHOD_NAMES)}")


def reduce(
    model: StructuralModel,
    method: str = "partitioned",
    *,
    partition: Partition | None = None,
    subdomains: int = DEFAULT_SUBDOMAINS,
    n_modes: Sequence[int] | int | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    free_free: Literal["auto", "error"] = "auto",
    executor: Executor | None = None,
    keep_T: bool = True,
    keep: Literal["all", "certified"] = "all",
    evidence: bool = False,
    **options,
) -> ROM:
    """Reduce a structural control model. One entry point for every method.

    Parameters
    ----------
    model : StructuralModel
    method : str
        A name in `METHOD_NAMES`: ``"partitioned"`` (the paper's method, Eq. 13) or a
        rival.
    partition : Partition, optional
        Subdomains (partitioned and Craig-Bampton methods). Default: a METIS partition
        of the model into ``subdomains`` (as ``partcb reduce --subdomains``).
    subdomains : int
        Number of subdomains of the default partition (default `DEFAULT_SUBDOMAINS`, 1:
        what ``partcb reduce`` does without ``--subdomains``).
    n_modes : int or sequence of int
        Modes kept. Partitioned method: one count per subdomain, or an int, the total
        spread over the subdomains by frequency (the globally lowest fixed-interface
        modes, one common cut-off: `partcb.methods.budget.budget_total`), or None with
        ``fmax_hz=`` (every fixed-interface mode below ``fmax_factor * fmax_hz``,
        `partcb.methods.budget.budget_band`, capped by ``max_modes``). Rivals: the
        basis size (Craig-Bampton also takes one count per subdomain).
    retained : ndarray of int, optional
        Retained DOF (default: DOF of B0, S1, S2).
    solver : str
        Factorization back end.
    free_free : {"auto", "error"}
        Handling of a singular ``K_oo`` (see `partitioned_basis`).
    executor : Executor, optional
        Parallel runner of per-subdomain work.
    keep_T : bool
        Keep ``T`` in the result.
    keep : {"all", "certified"}
        ``"all"``: every column of the basis. ``"certified"`` (a refined partitioned
        build): only the lowest modes certified to the tolerance, plus the static part of
        the retained DOF (`keep_certified`): N_r = n_certified + n_retained (+ rigid).
    evidence : bool
        Also compute the FRF bound's residual data in the build, with the build's
        ``K_oo`` factor (`partcb.frfbound.residual_data`; one Sturm count unless the
        build made one): the ROM stores them (``residuals``, saved with it), and its FRF
        bound then needs no solve and no ``T``, for any modal damping. Where no bound is
        available (a free structure, a C that is not Rayleigh) the ROM has none, a
        warning says why, and so does ``info["evidence_error"]``.
    **options
        Method-specific options (partitioned: ``fmax_hz``, ``fmax_factor``,
        ``max_modes``, ``progress``; and the refinement, `partcb.refine`: ``tol``
        (default `DEFAULT_TOL`, 1e-6, as the CLI; 0 or None: the paper's basis, not
        refined), ``max_steps`` (default `DEFAULT_MAX_STEPS`), ``n_target``, ``sturm``,
        ``refine_progress``, ``start``). Checked by `partcb.validate.reduce_options`, the
        CLI's rule too: ``tol`` in [0, 1), ``max_steps >= 0``, ``n_target >= 1``, ...

    Returns
    -------
    ReducedModel or StateSpaceROM
        A `partcb.rom.ReducedModel`; a `partcb.rom.StateSpaceROM` for a first-order
        method (balanced truncation). ``info["budget"]`` records the mode budget of the
        partitioned method.
    """
    m = get_method(method)
    # the one validation of the common options, for the API and the CLI alike
    if not isinstance(model, StructuralModel):
        raise ModelError(f"reduce needs a StructuralModel, got {type(model).__name__}")
    n_modes = mode_counts(n_modes)
    if retained is not None:
        retained = parse_dofs(model, retained)
    choice(solver, "solver", SOLVER_NAMES)
    choice(free_free, "free_free", ("auto", "error"))
    if partition is not None and not isinstance(partition, Partition):
        raise ModelError(f"partition must be a Partition, got {type(partition).__name__}")
    choice(keep, "keep", ("all", "certified"))
    if keep == "certified" and not m.refines:
        raise ModelError(
            f"{option('keep', 'certified')} needs a refined partitioned build, not {m.name}",
            param="keep",
        )
    if m.refines:
        options.setdefault("tol", DEFAULT_TOL)
    options = reduce_options(
        {**options, "subdomains": subdomains, "n_modes": n_modes, "keep": keep}
    )
    subdomains, n_modes = options.pop("subdomains"), options.pop("n_modes")
    del options["keep"]
    if m.needs_partition and partition is None:
        partition = metis_partition(model, subdomains)  # as the CLI's --subdomains
    if m.free_free:
        options["free_free"] = free_free
    # numpy's dense products on one thread: the sparse solver's threads (MKL's, which
    # spin between solves) keep the cores, and the products here are tall and thin
    with dense_one_thread():
        built = m.build(
            model,
            partition=partition,
            n_modes=n_modes,
            retained=retained,
            solver=solver,
            executor=executor,
            **options,
        )
        if m.first_order:
            return built
        keep_T_ = keep_T or bool(evidence)  # the evidence needs the Ritz vectors T Phi
        rom = project(model, built, method=m.name, keep_T=keep_T_)
        if keep == "certified":
            rom = keep_certified(model, rom, built, keep_T=keep_T_)
        if evidence:
            rom = _with_evidence(model, rom, built, solver)
        if not keep_T:
            rom = dataclasses.replace(rom, T=None)
    return rom


def _with_evidence(model: StructuralModel, rom: ReducedModel, basis, solver: str) -> ReducedModel:
    """``rom`` with its FRF residual data (`reduce`'s ``evidence``), or as it is, warned."""
    import time

    from ..errors import CertificateError
    from ..frfbound import residual_data

    t0 = time.perf_counter()
    try:
        d = residual_data(model, rom, xi=0.0, solver=solver, interior=basis.interior)
    except (CertificateError, ModelError) as exc:
        _log.warning("no FRF evidence in the ROM: %s", exc)
        return dataclasses.replace(rom, info={**rom.info, "evidence_error": str(exc)})
    info = dict(rom.info)
    info["times_s"] = {**info.get("times_s", {}), "evidence": time.perf_counter() - t0}
    return dataclasses.replace(rom, residuals=d, info=info)


def keep_certified(
    model: StructuralModel, rom: ReducedModel, basis, *, keep_T: bool = True
) -> ReducedModel:
    """The compact ROM: the lowest certified modes and the retained DOF's static part.

    The lowest ``n_c`` reduced modes whose certified bound is within the refinement's
    tolerance are kept as modal columns, less their part along the constraint columns
    ``Psi = T[:, s]`` (so they vanish on the retained DOF), beside ``Psi`` itself:
    ``T_c = [X_c - Psi X_c[s], Psi]``. The retained DOF stay physical (``T_c[s, s] = I``)
    and the static response at them stays exact. ``span(T_c)`` holds the kept Ritz
    vectors, so the new eigenvalues lie between the exact ones and the old (Cauchy
    interlacing); the certificate is computed again for every kept mode all the same.

    Parameters
    ----------
    model : StructuralModel
    rom : ReducedModel
        The refined ROM `partcb.rom.project` made of ``basis``.
    basis : Basis
        Its basis (``T``, certifier, ``info["refine"]["tol"]``).
    keep_T : bool
        Keep ``T_c`` in the result.

    Returns
    -------
    ReducedModel
        ``info["keep"]`` records ``n_certified`` and the N_r before.
    """
    tol = (basis.info.get("refine") or {}).get("tol")
    if not tol or rom.error_bound is None or basis.certifier is None:
        raise ModelError("keep='certified' needs a refined, certified build (a tolerance > 0)")
    T = basis.T
    s = np.asarray(basis.retained)
    Ts = T[s]  # zero on the modal and null-space columns, the identity on the constraint ones
    s_cols = np.argmax(np.abs(Ts), axis=1) if s.size else np.zeros(0, dtype=int)
    if s.size and not np.array_equal(Ts[:, s_cols], np.eye(s.size)):
        raise ModelError("keep='certified': the basis does not keep the retained DOF physical")
    bad = np.flatnonzero(np.asarray(rom.error_bound) > tol)
    n_c = int(bad[0]) if bad.size else rom.n_r
    n_c = min(n_c, rom.n_r - s.size)
    C_q = rom.Phi[:, :n_c].copy()
    C_q[s_cols] = 0.0  # less their Psi part: zero on the retained DOF
    E = np.zeros((T.shape[1], s.size))
    E[s_cols, np.arange(s.size)] = 1.0
    out = project_subspace(model, rom, basis, np.hstack([C_q, E]), keep_T=keep_T)
    out.info["keep"] = {"rule": "certified", "tol": float(tol), "n_certified": n_c,
                        "n_r_before": rom.n_r}  # fmt: skip
    return out
