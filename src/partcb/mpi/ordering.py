"""METIS nested-dissection ordering for MUMPS (``ICNTL(7)=1``, ``PERM_IN``)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["metis_order"]


def metis_order(U: sp.coo_matrix) -> np.ndarray:
    """One-based position of each variable in a METIS nested-dissection pivot order.

    That is MUMPS's ``PERM_IN`` (``PERM_IN(i)`` = position of variable i), METIS's
    ``iperm``; the graph is the matrix's pattern without its diagonal.
    """
    import pymetis

    n = U.shape[0]
    off = U.row != U.col
    r, c = U.row[off], U.col[off]
    G = sp.csr_matrix(
        (np.ones(2 * r.size, dtype=np.int8), (np.r_[r, c], np.r_[c, r])), shape=(n, n)
    )
    G.sum_duplicates()
    xadj, adjncy = G.indptr.astype(np.int32), G.indices.astype(np.int32)
    if hasattr(pymetis, "CSRAdjacency"):
        graph = {"adjacency": pymetis.CSRAdjacency(adj_starts=xadj, adjacent=adjncy)}
    else:  # pragma: no cover - pymetis < 2025.2
        graph = {"xadj": xadj, "adjncy": adjncy}
    _, iperm = pymetis.nested_dissection(**graph)
    return np.asarray(iperm, dtype=np.int32) + 1
