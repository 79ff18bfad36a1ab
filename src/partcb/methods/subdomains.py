"""Fixed-interface normal modes of the subdomains (Eq. 5): the first stage of the partitioned build.

Shared by the partitioned basis (`partcb.methods.partitioned`) and the mode budget
(`partcb.methods.budget`), which solves them once for both.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from ..linalg import (
    local_solver,
    lowest_modes,
    n_massive,
    out_of_core,
)
from ..model import StructuralModel
from ..partition import Partition

__all__ = ["SubdomainModes", "subdomain_eig", "fixed_interface_modes", "check_subdomain_modes"]


#: How error messages name a subdomain's interior block.
SUB_NAME = "k_i^o (a subdomain's block of K)"


@dataclass(frozen=True, eq=False)
class SubdomainModes:
    """Fixed-interface normal modes of one subdomain (Eq. 5).

    Attributes
    ----------
    index : int
        Subdomain number i.
    o, s : ndarray of int
        Global indices of its ordinary and retained DOF.
    omega2 : ndarray, shape (n_iq,)
        Eigenvalues ``lambda^o`` (ascending).
    Phi : ndarray, shape (len(o), n_iq)
        Mass-normalised eigenvectors ``Phi_i^o``.
    """

    index: int
    o: np.ndarray
    s: np.ndarray
    omega2: np.ndarray
    Phi: np.ndarray

    @property
    def n_q(self) -> int:
        """Number of kept modes n_iq."""
        return self.Phi.shape[1]


def subdomain_eig(K_i: sp.spmatrix, M_i: sp.spmatrix, n_q: int, solver: str, shift: float):
    """Lowest ``n_q`` fixed-interface modes ``(lambda^o, Phi_i^o)`` of one subdomain, Eq. (5).

    A floating subdomain (singular ``k_i^o``) is solved with a negative mass shift.
    Module-level so that process pools and Dask can ship it. Always in core and on a local
    back end (`partcb.linalg.local_solver`): a distributed or out-of-core factor only pays
    for the one big ``K_oo``, not for ARPACK's one-vector solves with small blocks.
    """
    solver = local_solver(solver)
    with out_of_core(None):
        # a floating subdomain (k_i^o singular although K_oo is not) takes the mass shift
        shift = shift or "auto"
        return lowest_modes(K_i, M_i, n_q, solver=solver, shift=shift, name=SUB_NAME)


def fixed_interface_modes(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    n_modes: Sequence[int],
    *,
    solver: str = "auto",
    shift: float = 0.0,
    executor: Executor | None = None,
) -> list[SubdomainModes]:
    """Fixed-interface normal modes of every subdomain, Eq. (5).

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    retained : ndarray of int
        Retained DOF (clamped in every subdomain problem).
    n_modes : sequence of int
        n_iq for each subdomain.
    solver : str
        Factorization back end for the shift-invert eigen-solves.
    shift : float
        Spectral shift (negative for singular ``k_i^o``).
    executor : concurrent.futures.Executor, optional
        Runs the independent subdomain problems in parallel.

    Returns
    -------
    list of SubdomainModes
    """
    n_modes = [int(n) for n in n_modes]
    if len(n_modes) != partition.n_subdomains:
        raise ModelError(
            f"{len(n_modes)} mode counts given for {partition.n_subdomains} subdomains"
        )
    is_s = np.zeros(model.n_dof, dtype=bool)
    is_s[retained] = True
    jobs = []
    for i, n_q in enumerate(n_modes):
        d = partition.dofs(i)
        o, s = d[~is_s[d]], d[is_s[d]]
        cap = n_massive(model.M[o][:, o])  # a massless DOF has no finite mode
        if n_q < 0 or n_q > cap:
            raise ModelError(
                f"subdomain {i} has {o.size} ordinary DOF ({cap} with mass); "
                f"cannot keep {n_q} modes"
            )
        jobs.append((i, o, s, n_q))
    args = [(model.K[o][:, o], model.M[o][:, o], n_q, solver, shift) for _, o, _, n_q in jobs]
    if executor is None:
        results = [subdomain_eig(*a) for a in args]
    else:
        results = list(executor.map(subdomain_eig, *zip(*args, strict=True)))
    return [
        SubdomainModes(i, o, s, w, V) for (i, o, s, _), (w, V) in zip(jobs, results, strict=True)
    ]


def check_subdomain_modes(
    subdomain_modes: Sequence[SubdomainModes],
    partition: Partition,
    is_s: np.ndarray,
    n_modes: Sequence[int] | None,
) -> list[SubdomainModes]:
    """Check precomputed fixed-interface modes against the partition and retained set."""
    subs = list(subdomain_modes)
    if len(subs) != partition.n_subdomains:
        raise ModelError(
            f"{len(subs)} sets of subdomain modes given for {partition.n_subdomains} subdomains"
        )
    for i, sm in enumerate(subs):
        d = partition.dofs(i)
        if not (np.array_equal(sm.o, d[~is_s[d]]) and np.array_equal(sm.s, d[is_s[d]])):
            raise ModelError(f"the precomputed modes of subdomain {i} are for other DOF sets")
    if n_modes is not None and [int(n) for n in n_modes] != [sm.n_q for sm in subs]:
        raise ModelError("n_modes does not match the precomputed subdomain modes")
    return subs
