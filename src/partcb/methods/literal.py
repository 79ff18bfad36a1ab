"""The partitioned reduction written literally, with dense matrices (Eq. 4-13): a test reference.

For tiny models only: it forms ``Km``, ``Kd`` and ``T~`` of the theorem as they are
written, to check `partcb.methods.partitioned.partitioned_basis` against.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model import StructuralModel
from ..partition import Partition
from .subdomains import SubdomainModes

__all__ = ["literal_matrices", "literal_basis"]


def literal_matrices(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    subs: Sequence[SubdomainModes],
) -> dict[str, np.ndarray]:
    """Dense ``Psi~``, ``T~``, ``Kd``, ``Km`` of Eq. (9)-(11), in global DOF order.

    For small models only: this is the literal construction the theorem path is
    tested against.

    Returns
    -------
    dict
        ``Psi``, ``Ttilde``, ``Kd``, ``Km`` (dense arrays).
    """
    N = model.n_dof
    K = model.K.toarray()
    is_s = np.zeros(N, dtype=bool)
    is_s[retained] = True
    Psi = np.zeros((N, N))
    n_r = sum(sm.n_q + sm.s.size for sm in subs)
    Tt = np.zeros((N, n_r))
    Kd = np.zeros((N, N))
    Km = np.zeros((N, N))
    o_all = np.flatnonzero(~is_s)
    Km[np.ix_(o_all, o_all)] = K[np.ix_(o_all, o_all)]
    c = 0
    for sm in subs:
        o, s = sm.o, sm.s
        k_o = K[np.ix_(o, o)]
        others = np.setdiff1d(np.arange(N), np.concatenate([o, s]))
        Psi[np.ix_(o, others)] = -np.linalg.solve(k_o, K[np.ix_(o, others)])  # Eq. 4
        Tt[o, c : c + sm.n_q] = sm.Phi
        c += sm.n_q
        Tt[np.ix_(o, np.arange(c, c + s.size))] = -np.linalg.solve(k_o, K[np.ix_(o, s)])
        Tt[s, np.arange(c, c + s.size)] = 1.0
        c += s.size
        Kd[np.ix_(o, o)] = k_o
        Kd[np.ix_(s, s)] = K[np.ix_(s, s)]
        Km[np.ix_(s, s)] = K[np.ix_(s, s)]
    return {"Psi": Psi, "Ttilde": Tt, "Kd": Kd, "Km": Km}


def literal_basis(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    subs: Sequence[SubdomainModes],
) -> np.ndarray:
    """``T = (I - Psi~)^-1 T~`` by a direct dense solve of Eq. (9) (small models only)."""
    L = literal_matrices(model, partition, retained, subs)
    return np.linalg.solve(np.eye(model.n_dof) - L["Psi"], L["Ttilde"])
