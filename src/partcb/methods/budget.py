"""Mode budget: how many fixed-interface modes (Eq. 5) each subdomain keeps.

Three rules, each returning a `ModeBudget` that says which rule chose what:

- `budget_explicit`: the designer gives ``n_iq`` per subdomain (the paper's way:
  ``n_1q = 10, n_2q = 20``);
- `budget_total`: a total number of modes, spread over the subdomains by frequency:
  the globally lowest ``total`` fixed-interface eigenvalues are kept, i.e. every
  subdomain is cut at one common frequency;
- `budget_band`: every fixed-interface mode below ``factor * f_max`` (the usual
  Craig-Bampton rule), with an optional total cap.

The automatic rules solve the subdomain eigenproblems (`partcb.methods.budget_eigs`);
the modes they keep are returned in `ModeBudget.modes` so that
`partcb.methods.partitioned.partitioned_basis` (``subdomain_modes=``) does not solve them
again. The report line of a budget is `partcb.summaries.format_budget`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ..linalg import eigen, factorize
from ..model import StructuralModel, retained_dofs
from ..partition import Partition
from ..refine import DEFAULT_MAX_STEPS
from ..rom import Basis
from ..summaries import format_budget
from .budget_eigs import SubdomainEigs, mode_capacity, subdomain_blocks
from .partitioned import SubdomainModes, partitioned_basis

__all__ = [
    "DEFAULT_FMAX_FACTOR",
    "ModeBudget",
    "budget_explicit",
    "budget_total",
    "budget_band",
    "format_budget",
    "mode_budget",
    "budgeted_basis",
]

#: Default ``factor`` of the band rule: keep fixed-interface modes below 1.5 x f_max.
#: Craig-Bampton practice keeps component modes up to 1.5-2 times the highest frequency
#: of interest, because coupling the components lowers the frequencies and the modes
#: just above the band still shape the response inside it. The partitioned basis adds
#: the static (constraint-mode) response of every retained DOF exactly, which covers
#: the residual flexibility of the truncated modes at low frequency, so the lower end
#: of the range is enough; raise it (``--fmax-factor 2``) for accuracy close to f_max.
DEFAULT_FMAX_FACTOR = 1.5


@dataclass(frozen=True, eq=False)
class ModeBudget:
    """The chosen mode counts and why.

    Attributes
    ----------
    n_modes : tuple of int
        ``n_iq`` per subdomain.
    rule : str
        ``"explicit"``, ``"total"``, ``"band"``, or ``"krylov"`` (no fixed-interface
        modes: the count of modal columns a ``start="krylov"`` refinement starts from).
    cutoff_hz : float or None
        The frequency the subdomains were cut at: ``factor * fmax_hz`` for the band
        rule (or lower, where the cap bit), the highest kept fixed-interface frequency
        for the total rule; None for explicit counts.
    fmax_hz, factor : float or None
        The band rule's ``f_max`` and factor.
    requested : int or None
        The total asked for (total rule) or the cap (band rule).
    capped : bool
        True if the band rule's cap removed modes below ``factor * f_max``.
    n_ordinary : tuple of int
        Ordinary DOF of each subdomain (the most modes it can keep).
    modes : tuple of SubdomainModes or None
        The kept fixed-interface modes (automatic rules), ready for
        ``partitioned_basis(..., subdomain_modes=budget.modes)``.
    """

    n_modes: tuple[int, ...]
    rule: str
    cutoff_hz: float | None = None
    fmax_hz: float | None = None
    factor: float | None = None
    requested: int | None = None
    capped: bool = False
    n_ordinary: tuple[int, ...] = ()
    modes: tuple[SubdomainModes, ...] | None = None

    @property
    def total(self) -> int:
        """Total number of fixed-interface modes kept."""
        return int(sum(self.n_modes))

    def to_dict(self) -> dict:
        """JSON-serialisable summary (no eigenvectors)."""
        return {
            "rule": self.rule,
            "n_modes": list(self.n_modes),
            "total": self.total,
            "cutoff_hz": self.cutoff_hz,
            "fmax_hz": self.fmax_hz,
            "factor": self.factor,
            "requested": self.requested,
            "capped": self.capped,
        }


def budget_explicit(
    model: StructuralModel, partition: Partition, retained: np.ndarray, n_modes: Sequence[int]
) -> ModeBudget:
    """Mode counts given per subdomain (checked against the ordinary DOF available).

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    retained : ndarray of int
        Retained DOF ``d^s``.
    n_modes : sequence of int
        ``n_iq`` for each subdomain.

    Returns
    -------
    ModeBudget
        ``rule="explicit"``, no eigen data (`partitioned_basis` computes it).
    """
    blocks = subdomain_blocks(model, partition, retained)
    n_modes = tuple(int(n) for n in n_modes)
    if len(n_modes) != len(blocks):
        raise ModelError(f"{len(n_modes)} mode counts given for {len(blocks)} subdomains")
    cap = mode_capacity(model, blocks)
    for i, (n, c) in enumerate(zip(n_modes, cap, strict=True)):
        if n < 0 or n > c:
            have = _dofs_text(c, blocks[i][0].size)
            raise ModelError(f"subdomain {i} has {have}; cannot keep {n} modes")
    return ModeBudget(n_modes, "explicit", n_ordinary=tuple(cap))


def _dofs_text(n_massive: int, n: int) -> str:
    if n_massive == n:
        return f"{n} ordinary DOF"
    return f"{n} ordinary DOF, {n_massive} of them with mass"


def _dense_first(n_o: Sequence[int], guess: Sequence[int]) -> list[int]:
    # small subdomains are solved densely anyway: take all their modes at once
    # read at call time: tests lower the threshold
    return [n if n <= eigen.DENSE_EIG_MAX else min(n, g) for n, g in zip(n_o, guess, strict=True)]


def _lowest(res: Sequence[tuple[np.ndarray, np.ndarray]], total: int):
    """Count per subdomain of the globally lowest ``total`` computed eigenvalues.

    Ties are broken by subdomain index, so the choice is deterministic.
    """
    w = np.concatenate([r[0] for r in res])
    sub = np.concatenate([np.full(r[0].size, i) for i, r in enumerate(res)])
    order = np.lexsort((sub, w))[:total]
    return np.bincount(sub[order], minlength=len(res)), (w[order].max() if total else None)


def _hz(omega2: float | None) -> float | None:
    if omega2 is None:
        return None
    return float(np.sqrt(max(omega2, 0.0)) / (2 * np.pi))


def budget_total(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    total: int,
    *,
    solver: str = "auto",
    executor: Executor | None = None,
    progress: Callable | None = None,
) -> ModeBudget:
    """Spread ``total`` fixed-interface modes over the subdomains by frequency.

    Keeps the ``total`` lowest eigenvalues of Eq. (5) over all subdomains together,
    so every subdomain is cut at one common frequency. Each subdomain's lowest modes
    are computed with some margin and the computation is grown (doubled) for any
    subdomain all of whose computed modes were kept, until the choice is exact.

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    retained : ndarray of int
        Retained DOF (clamped in the subdomain problems).
    total : int
        Total number of modes ``sum_i n_iq``.
    solver : str
        Factorization back end.
    executor : Executor, optional
        Runs the subdomain eigen-solves in parallel.
    progress : callable, optional
        ``tqdm``-like wrapper of the serial subdomain loop.

    Returns
    -------
    ModeBudget
        ``rule="total"``, ``cutoff_hz`` the highest kept frequency, with the modes.
    """
    total = int(total)
    blocks = subdomain_blocks(model, partition, retained)
    n_o = mode_capacity(model, blocks)
    if total < 0:
        raise ModelError(f"the number of modes must be non-negative, got {total}")
    if total > sum(n_o):
        raise ModelError(
            f"cannot keep {total} modes: the subdomains have {sum(n_o)} ordinary DOF with mass "
            "in all "
            f"({', '.join(map(str, n_o))})"
        )
    eig = SubdomainEigs(model, blocks, solver, executor, progress)
    share = math.ceil(1.5 * total / len(blocks)) + 2
    k = _dense_first(n_o, [min(share, total) for _ in n_o])
    while True:
        eig.ensure(k)
        counts, wcut = _lowest(eig.res, total)
        have = [r[0].size for r in eig.res]
        # all computed modes of a subdomain kept: its next one might be below the cut too
        grow = [i for i in range(len(k)) if counts[i] == have[i] and have[i] < min(n_o[i], total)]
        if not grow:
            break
        for i in grow:
            k[i] = min(n_o[i], max(2 * have[i], have[i] + 4), total)
    n_modes = tuple(int(c) for c in counts)
    return ModeBudget(
        n_modes,
        "total",
        cutoff_hz=_hz(wcut),
        requested=total,
        n_ordinary=tuple(n_o),
        modes=eig.modes(n_modes),
    )


def budget_band(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    fmax_hz: float,
    *,
    factor: float = DEFAULT_FMAX_FACTOR,
    max_modes: int | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
    progress: Callable | None = None,
) -> ModeBudget:
    """Keep every fixed-interface mode below ``factor * fmax_hz`` (Craig-Bampton rule).

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    retained : ndarray of int
        Retained DOF (clamped in the subdomain problems).
    fmax_hz : float
        Highest frequency of interest [Hz].
    factor : float
        Cut-off over ``fmax_hz`` (default `DEFAULT_FMAX_FACTOR`, see its note).
    max_modes : int, optional
        Cap on the total; where it bites, the globally lowest ``max_modes`` modes
        below the cut are kept (``capped=True``, ``cutoff_hz`` lowered accordingly).
    solver : str
        Factorization back end.
    executor : Executor, optional
        Runs the subdomain eigen-solves in parallel.
    progress : callable, optional
        ``tqdm``-like wrapper of the serial subdomain loop.

    Returns
    -------
    ModeBudget
        ``rule="band"`` with the modes.
    """
    fmax_hz, factor = float(fmax_hz), float(factor)
    if not (np.isfinite(fmax_hz) and fmax_hz > 0):
        raise ModelError(f"fmax must be a positive frequency in Hz, got {fmax_hz}")
    if not (np.isfinite(factor) and factor > 0):
        raise ModelError(f"the cut-off factor must be positive, got {factor}")
    if max_modes is not None and int(max_modes) < 0:
        raise ModelError(f"max_modes must be non-negative, got {max_modes}")
    cut_hz = factor * fmax_hz
    w_cut = (2 * np.pi * cut_hz) ** 2
    blocks = subdomain_blocks(model, partition, retained)
    n_o = mode_capacity(model, blocks)
    limit = [n if max_modes is None else min(n, int(max_modes)) for n in n_o]
    eig = SubdomainEigs(model, blocks, solver, executor, progress)
    k = _dense_first(n_o, [min(8, lim) for lim in limit])
    while True:
        eig.ensure(k)
        # a subdomain needs more modes if all those computed lie below the cut
        grow = []
        for i, (w, _) in enumerate(eig.res):
            if w.size < limit[i] and (w.size == 0 or w[-1] < w_cut):
                grow.append(i)
        if not grow:
            break
        for i in grow:
            k[i] = min(limit[i], max(2 * eig.res[i][0].size, 8))
    below = [int(np.count_nonzero(r[0] < w_cut)) for r in eig.res]
    capped = max_modes is not None and sum(below) > int(max_modes)
    if capped:
        trimmed = [(r[0][:b], r[1]) for r, b in zip(eig.res, below, strict=True)]
        counts, w_hi = _lowest(trimmed, int(max_modes))
        n_modes = tuple(int(c) for c in counts)
        cutoff = _hz(w_hi)
    else:
        n_modes = tuple(below)
        cutoff = cut_hz
    return ModeBudget(
        n_modes,
        "band",
        cutoff_hz=cutoff,
        fmax_hz=fmax_hz,
        factor=factor,
        requested=None if max_modes is None else int(max_modes),
        capped=bool(capped),
        n_ordinary=tuple(n_o),
        modes=eig.modes(n_modes),
    )


def mode_budget(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    n_modes: int | Sequence[int] | None = None,
    *,
    fmax_hz: float | None = None,
    fmax_factor: float | None = None,
    max_modes: int | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
    progress: Callable | None = None,
) -> ModeBudget:
    """The one dispatch of the three rules: per-subdomain counts, a total, or a band.

    Parameters
    ----------
    model, partition, retained
        As in `budget_total`.
    n_modes : int or sequence of int, optional
        A sequence: `budget_explicit`; an int: `budget_total`. Exclusive with ``fmax_hz``.
    fmax_hz, fmax_factor, max_modes : optional
        `budget_band` (``fmax_factor`` defaults to `DEFAULT_FMAX_FACTOR`).
    solver, executor, progress
        As in `budget_total`.

    Returns
    -------
    ModeBudget
    """
    if fmax_hz is None:
        if fmax_factor is not None or max_modes is not None:
            raise ModelError("fmax_factor and max_modes go with fmax_hz")
        if n_modes is None:
            raise ModelError("give n_modes (a total or one count per subdomain) or fmax_hz")
        if isinstance(n_modes, (int, np.integer)):
            return budget_total(
                model,
                partition,
                retained,
                int(n_modes),
                solver=solver,
                executor=executor,
                progress=progress,
            )
        return budget_explicit(model, partition, retained, n_modes)
    if n_modes is not None:
        raise ModelError("give either n_modes or fmax_hz, not both")
    factor = DEFAULT_FMAX_FACTOR if fmax_factor is None else fmax_factor
    return budget_band(
        model,
        partition,
        retained,
        fmax_hz,
        factor=factor,
        max_modes=max_modes,
        solver=solver,
        executor=executor,
        progress=progress,
    )


def budgeted_basis(
    model: StructuralModel,
    *,
    partition: Partition,
    n_modes: int | Sequence[int] | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
    free_free: str = "auto",
    fmax_hz: float | None = None,
    fmax_factor: float | None = None,
    max_modes: int | None = None,
    progress: Callable | None = None,
    tol: float | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    n_target: int | None = None,
    sturm: bool = False,
    refine_progress: Callable[[int, float], None] | None = None,
    start: str = "modes",
) -> Basis:
    """The partitioned basis (Eq. 13) with its mode budget chosen by `mode_budget`.

    The modes the budget solved for are reused, not solved again. ``info["budget"]``
    is `ModeBudget.to_dict`; ``info["times_s"]["subdomain_modes"]`` is its time (the
    fixed-interface eigen-solves it made), ``["solver_load"]`` the back end's first
    load. With ``tol`` the basis is refined (`partcb.refine`) until the reduced modes
    below the budget's cut-off (or the lowest ``n_target``) are certified to ``tol``;
    ``max_steps``, ``sturm``, ``refine_progress``, ``start`` as in `partitioned_basis`.
    With ``start="krylov"`` or ``"lanczos"`` no fixed-interface mode is computed:
    ``n_modes`` (a total on one subdomain) is the number of modal columns.

    Returns
    -------
    Basis
    """
    import time

    import scipy.sparse as sp

    retained = retained_dofs(model) if retained is None else np.unique(retained)
    # the back end's one-time load (MKL's is seconds) is a stage of its own, not part of
    # the first eigen-solve that would otherwise trigger it
    t0 = time.perf_counter()
    factorize(sp.identity(2, format="csr"), solver=solver)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    if start != "modes":
        if fmax_hz is not None or n_modes is None:
            raise ModelError(f"start={start!r} takes a number of modal columns, not fmax_hz")
        counts = [int(n_modes)] if np.isscalar(n_modes) else list(n_modes)
        budget = dataclasses.replace(
            budget_explicit(model, partition, retained, counts), rule="krylov"
        )
    else:
        budget = mode_budget(
            model,
            partition,
            retained,
            n_modes,
            fmax_hz=fmax_hz,
            fmax_factor=fmax_factor,
            max_modes=max_modes,
            solver=solver,
            executor=executor,
            progress=progress,
        )
    t_budget = time.perf_counter() - t0
    basis = partitioned_basis(
        model,
        partition,
        budget.n_modes,
        retained=retained,
        solver=solver,
        free_free=free_free,
        executor=executor,
        subdomain_modes=budget.modes,
        tol=tol,
        max_steps=max_steps,
        n_target=n_target,
        sturm=sturm,
        cutoff_omega2=None if budget.cutoff_hz is None else (2 * np.pi * budget.cutoff_hz) ** 2,
        refine_progress=refine_progress,
        start=start,
    )
    info = dict(basis.info, budget=budget.to_dict())
    # the budget solved the fixed-interface modes (the basis only checked and reused them):
    # their time is the budget's
    times = dict(basis.info.get("times_s", {}))
    times.pop("subdomain_modes", None)
    stages = {"subdomain_modes": t_budget} if start == "modes" else {}  # none solved else
    info["times_s"] = {"solver_load": t_load, **stages, **times}
    return dataclasses.replace(basis, info=info)
