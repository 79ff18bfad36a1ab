"""What a factorization back end is: the `Backend` record, its `Build` protocol, shared checks.

A back end is one module of `partcb.linalg` that defines ``BACKEND = Backend(...)``;
`partcb.linalg.factor` lists it in its registry. ``Backend.build`` factorizes a matrix
and returns ``(solve, factor_nnz, release)`` (`Built`), and raises `SingularMatrixError`
on a singular or indefinite matrix, which the free-free detection of
`partcb.methods.partitioned` relies on.
"""

from __future__ import annotations

import contextlib
import contextvars
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError, SingularMatrixError

__all__ = [
    "Backend",
    "Build",
    "Built",
    "PIVOT_RTOL",
    "check_pivots",
    "installed",
    "ooc_budget",
    "out_of_core",
]

#: Out-of-core budget in MB for the factorizations made inside `out_of_core` (None: in core).
_OOC_MB: contextvars.ContextVar[float | None] = contextvars.ContextVar("ooc_mb", default=None)


@contextlib.contextmanager
def out_of_core(mb: float | None):
    """Factorize out of core (factor on disk) inside this context.

    PARDISO (``iparm[59] = 2``) keeps at most ``mb`` MB in memory
    (``MKL_PARDISO_OOC_MAX_CORE_SIZE``) and writes the rest to files in the working
    folder; MUMPS (``ICNTL(22) = 1``) writes the whole factor to ``MUMPS_OOC_TMPDIR`` (or
    the temp folder) and needs no budget. CHOLMOD and SuperLU have no out-of-core mode
    and ignore it. ``Factor.stats["ooc_disk_mb"]`` tells how much went to disk.

    Parameters
    ----------
    mb : float or None
        In-core budget in MB; None turns it off (e.g. for the subdomain problems inside).
    """
    if mb is not None and not mb > 0:
        raise ModelError(f"out-of-core budget must be a positive number of MB, got {mb}")
    token = _OOC_MB.set(mb)
    try:
        yield
    finally:
        _OOC_MB.reset(token)


def ooc_budget() -> float | None:
    """The out-of-core budget in MB set by the enclosing `out_of_core` (None: in core)."""
    return _OOC_MB.get()


#: A pivot below this fraction of the largest one means "singular to working precision".
PIVOT_RTOL = 1e-13


def check_pivots(d: np.ndarray, name: str) -> None:
    """Raise `SingularMatrixError` unless all pivots ``d`` are clearly positive."""
    if d.size == 0:
        return
    if not np.all(np.isfinite(d)):
        raise SingularMatrixError(f"{name} is singular: its factor has non-finite pivots")
    lo, hi = float(d.min()), float(np.abs(d).max())
    if lo <= PIVOT_RTOL * hi:
        raise SingularMatrixError(
            f"{name} is singular or indefinite to working precision "
            f"(smallest pivot {lo:.3g}, largest {hi:.3g})"
        )


# Each builder factorizes ``A`` and returns ``(solve, factor_nnz, release)``: ``solve(B)``
# takes a float64 vector or block (n rows), ``factor_nnz`` is an int or a callable that
# computes it on demand, ``release`` (or None) frees foreign memory when the Factor dies.
Built = tuple[Callable[[np.ndarray], np.ndarray], "int | Callable[[], int]", "Callable | None"]


class Build(Protocol):
    """Factorize ``A`` (``definite``: positive definite, else symmetric indefinite).

    ``stats``, when given, receives what the back end reports of its factor (the
    inertia ``n_pos``, ``n_neg``, ``n_perturbed`` of an indefinite one, out-of-core
    figures). Raises `SingularMatrixError` on a singular or indefinite ``A``.
    """

    def __call__(
        self, A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None
    ) -> Built:
        """Factorize ``A``: ``(solve, factor_nnz, release)``."""
        ...


@dataclass(frozen=True)
class Backend:
    """A factorization back end, as the registry of `partcb.linalg.factor` lists it.

    Attributes
    ----------
    name : str
        What ``solver=`` / ``--solver`` call it.
    build : Build
        The factorization.
    requires : tuple of str
        Modules that must be importable for it to be available (found, not imported).
    install : str
        How to install them (in the message when it is asked for but missing).
    distributed : bool
        Its factor is spread over MPI ranks: chosen by name only, never by ``"auto"``.
    indefinite : bool
        It factors a symmetric indefinite matrix itself (``definite=False``) rather than
        handing it to another back end: what ``"auto"`` takes for an indefinite one.
    """

    name: str
    build: Build
    requires: tuple[str, ...] = ()
    install: str = ""
    distributed: bool = False
    indefinite: bool = True


def installed(module: str) -> bool:
    """Whether ``module`` can be imported (found, not imported)."""
    # find_spec does not import: keeps `import partcb` fast (MKL loads on first use)
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False
