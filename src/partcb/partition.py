"""Partitions of the DOF into subdomains (Eq. 2) and the retained/ordinary split (Eq. 3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .model import ModelError

__all__ = ["Partition"]


@dataclass(frozen=True, eq=False)
class Partition:
    """Disjoint subdomains covering all DOF.

    Parameters
    ----------
    subdomain : ndarray of int, shape (N,)
        Subdomain index (0 .. N_s-1) of every DOF.
    method : str
        How the partition was made (``"explicit"``, ``"metis"``, ``"file"``).
    """

    subdomain: np.ndarray
    method: str = "explicit"

    def __post_init__(self) -> None:
        sub = np.asarray(self.subdomain, dtype=np.int64)
        if sub.ndim != 1 or sub.size == 0:
            raise ModelError("a partition needs one subdomain index per DOF")
        if sub.min() < 0:
            raise ModelError("subdomain indices must be non-negative")
        counts = np.bincount(sub)
        if np.any(counts == 0):
            raise ModelError(f"subdomain {int(np.flatnonzero(counts == 0)[0])} is empty")
        sub.setflags(write=False)
        object.__setattr__(self, "subdomain", sub)

    @classmethod
    def from_sets(cls, sets: Sequence[Sequence[int]], n_dof: int) -> Partition:
        """Build a partition from explicit DOF sets; they must be disjoint and cover all DOF.

        Parameters
        ----------
        sets : sequence of sequences of int
            DOF indices of each subdomain.
        n_dof : int
            Number of DOF of the model.

        Returns
        -------
        Partition
        """
        sub = np.full(n_dof, -1, dtype=np.int64)
        for i, s in enumerate(sets):
            s = np.asarray(s, dtype=np.int64)
            if s.size == 0:
                raise ModelError(f"subdomain {i} is empty")
            if s.min() < 0 or s.max() >= n_dof:
                raise ModelError(f"subdomain {i} has a DOF out of range 0..{n_dof - 1}")
            if np.any(sub[s] >= 0):
                j = int(s[np.flatnonzero(sub[s] >= 0)[0]])
                raise ModelError(f"DOF {j} is in subdomain {sub[j]} and in subdomain {i}")
            sub[s] = i
        if np.any(sub < 0):
            raise ModelError(f"DOF {int(np.flatnonzero(sub < 0)[0])} is in no subdomain")
        return cls(sub)

    @property
    def n_subdomains(self) -> int:
        """Number of subdomains N_s."""
        return int(self.subdomain.max()) + 1

    @property
    def n_dof(self) -> int:
        """Number of DOF covered."""
        return self.subdomain.size

    def dofs(self, i: int) -> np.ndarray:
        """DOF indices of subdomain ``i`` (``d_i``), ascending."""
        return np.flatnonzero(self.subdomain == i)

    @property
    def sizes(self) -> np.ndarray:
        """Number of DOF of each subdomain."""
        return np.bincount(self.subdomain)

    def boundary(self, K: sp.spmatrix) -> np.ndarray:
        """Boolean mask of boundary DOF ``d^b``: DOF coupled through K to another subdomain."""
        C = sp.coo_matrix(K)
        cross = self.subdomain[C.row] != self.subdomain[C.col]
        mask = np.zeros(self.n_dof, dtype=bool)
        mask[C.row[cross & (C.data != 0)]] = True
        return mask

    def balance(self) -> float:
        """Balance index: largest subdomain size over the mean size (1 = perfect)."""
        s = self.sizes
        return float(s.max() / s.mean())
