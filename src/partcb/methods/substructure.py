"""Substructuring rivals: Guyan condensation and classic Craig-Bampton.

Both are the paper's basis (Eq. 13, `partcb.methods.partitioned.partitioned_basis`)
with another retained set: Guyan on one subdomain with no modes, Craig-Bampton with the
interface DOF retained too, so they share its free-free handling.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor
from typing import Literal

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from ..model import StructuralModel, retained_dofs
from ..partition import Partition
from ..rom import Basis
from .budget import budget_total
from .partitioned import partitioned_basis

__all__ = ["guyan_basis", "craig_bampton_basis", "interface_dofs"]


def guyan_basis(
    model: StructuralModel,
    *,
    partition: Partition | None = None,
    n_modes: int | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
) -> Basis:
    """Guyan (static) condensation onto the retained DOF, ``T = [-K_oo^-1 K_os; I]``.

    Implemented as the paper's basis with no subdomain modes on a single subdomain
    (Eq. 13 with all ``n_iq = 0`` is exactly ``T[o, s] = -K_oo^-1 K[o, s]``,
    ``T[s, s] = I``), so it shares the free-free handling of `partitioned_basis`.
    Projected, ``K* = K_ss - K_so K_oo^-1 K_os``.

    Parameters
    ----------
    model : StructuralModel
    partition, executor
        Ignored.
    n_modes : int, optional
        ``None``, 0 or the number of retained DOF (the size is fixed by ``retained``).
    retained : ndarray of int, optional
        Retained DOF (default: DOF of B0, S1, S2).
    solver : str
        Factorization back end.

    Returns
    -------
    Basis
    """
    s = retained_dofs(model) if retained is None else np.unique(retained)
    if s.size == 0:
        raise ModelError("Guyan condensation needs at least one retained DOF")
    if n_modes not in (None, 0, s.size):
        raise ModelError(
            f"Guyan condensation has exactly {s.size} coordinates (the retained DOF); "
            f"n_modes={n_modes} does not apply"
        )
    one = Partition(np.zeros(model.n_dof, dtype=np.int64), method="single")
    b = partitioned_basis(model, one, [0], retained=s, solver=solver)
    info = dict(b.info, method="guyan")
    for key in ("n_subdomains", "subdomain_sizes", "n_modes", "subdomain_omega2"):
        info.pop(key, None)
    return Basis(b.T, b.retained, info)


def interface_dofs(
    model: StructuralModel,
    partition: Partition,
    interface: Literal["separator", "boundary"] = "separator",
) -> np.ndarray:
    """The interface DOF that classic Craig-Bampton keeps physical.

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    interface : {"separator", "boundary"}
        ``"boundary"``: every DOF coupled through K to another subdomain
        (`Partition.boundary`, both sides of each cut). ``"separator"``: only the
        boundary DOF of subdomain i coupled to a subdomain j > i, a vertex separator
        (every cross coupling has one end in it) of about half the size; it is the
        shared interface of an element-based substructuring of the same cut.

    Returns
    -------
    ndarray of int
        Sorted interface DOF.
    """
    C = sp.coo_matrix(model.K)
    sub = partition.subdomain
    cross = (sub[C.row] != sub[C.col]) & (C.data != 0)
    if interface == "boundary":
        return np.flatnonzero(partition.boundary(model.K))
    if interface == "separator":
        keep = cross & (sub[C.row] < sub[C.col])
        return np.unique(C.row[keep]).astype(np.int64)
    raise ModelError(f"interface must be 'separator' or 'boundary', got {interface!r}")


def craig_bampton_basis(
    model: StructuralModel,
    *,
    partition: Partition | None = None,
    n_modes: int | Sequence[int] | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
    interface: Literal["separator", "boundary"] = "separator",
) -> Basis:
    """Classic Craig-Bampton with the interface DOF kept physical.

    Each subdomain contributes its fixed-interface normal modes (interface and
    retained DOF clamped) and every interface/retained DOF one static constraint mode;
    the interface and retained DOF are global coordinates, so assembly is compatibility.
    Size: ``sum n_iq + n_interface + n_retained``.

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
        The subdomains.
    n_modes : int or sequence of int
        Fixed-interface modes: a total, spread over the subdomains by frequency as
        for the partitioned method (`partcb.methods.budget.budget_total`, one common
        cut-off), or one count per subdomain.
    retained : ndarray of int, optional
        Retained DOF besides the interface (default: DOF of B0, S1, S2).
    solver : str
        Factorization back end.
    executor : Executor, optional
        Parallel runner of the subdomain eigen-solves.
    interface : {"separator", "boundary"}
        Which DOF form the interface (`interface_dofs`).

    Returns
    -------
    Basis
        ``info["n_interface"]`` gives the interface size.

    Notes
    -----
    This is the paper's basis (Eq. 13) with ``retained := retained U interface``:
    then no ordinary DOF of subdomain i couples to another subdomain, ``K_oo`` is
    block diagonal, ``T[o_i, q_i] = (k_i^o)^-1 k_i^o Phi_i^o = Phi_i^o`` and
    ``T[o_i, s] = -(k_i^o)^-1 K[o_i, s]``: the fixed-interface modes and constraint
    modes of classic CB, exactly. ``tests/test_rivals.py`` checks it against a literal
    block-by-block CB construction.
    """
    if partition is None:
        raise ModelError("Craig-Bampton needs a partition (subdomains)")
    s = retained_dofs(model) if retained is None else np.unique(retained)
    b = interface_dofs(model, partition, interface)
    s_cb = np.union1d(s, b).astype(np.int64)
    if n_modes is None:
        raise ModelError("Craig-Bampton needs n_modes (total int or one per subdomain)")
    modes = None
    if isinstance(n_modes, (int, np.integer)):
        budget = budget_total(
            model, partition, s_cb, int(n_modes), solver=solver, executor=executor
        )
        counts, modes = list(budget.n_modes), budget.modes
    else:
        counts = [int(n) for n in n_modes]
    basis = partitioned_basis(
        model,
        partition,
        counts,
        retained=s_cb,
        solver=solver,
        executor=executor,
        subdomain_modes=modes,
    )
    info = dict(basis.info, method="craig_bampton", n_interface=int(b.size))
    info["interface"] = interface
    return Basis(basis.T, basis.retained, info)
