"""The fixed-interface modes the automatic budget rules solve (Eq. 5 of every subdomain).

`SubdomainEigs` computes each subdomain's lowest modes on demand and grows them when a
rule asks for more, so that `partcb.methods.budget` solves every subdomain problem once
and hands the kept modes to the basis.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor

import numpy as np

from ..errors import ModelError
from ..linalg import spectrum
from ..model import StructuralModel
from ..partition import Partition
from .subdomains import SubdomainModes, subdomain_eig

__all__ = ["SubdomainEigs", "mode_capacity", "subdomain_blocks"]


def subdomain_blocks(
    model: StructuralModel, partition: Partition, retained: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Ordinary and retained DOF of every subdomain, as `fixed_interface_modes` splits them."""
    if partition.n_dof != model.n_dof:
        raise ModelError(
            f"the partition covers {partition.n_dof} DOF but the model has {model.n_dof}"
        )
    is_s = np.zeros(model.n_dof, dtype=bool)
    is_s[np.asarray(retained, dtype=np.int64)] = True
    out = []
    for i in range(partition.n_subdomains):
        d = partition.dofs(i)
        out.append((d[~is_s[d]], d[is_s[d]]))
    return out


def mode_capacity(
    model: StructuralModel, blocks: Sequence[tuple[np.ndarray, np.ndarray]]
) -> list[int]:
    """Most fixed-interface modes of each subdomain: its ordinary DOF that carry mass.

    A massless DOF (no row in ``m_i^o``) has no finite frequency, so it adds no mode.
    """
    return [spectrum.n_massive(model.M[o][:, o]) for o, _ in blocks]


class SubdomainEigs:
    """Lowest fixed-interface modes of every subdomain, computed on demand and grown."""

    def __init__(
        self,
        model: StructuralModel,
        blocks: Sequence[tuple[np.ndarray, np.ndarray]],
        solver: str,
        executor: Executor | None,
        progress: Callable | None,
    ):
        self.model, self.blocks = model, blocks
        self.solver, self.executor, self.progress = solver, executor, progress
        self.n_o = mode_capacity(model, blocks)
        self.res: list[tuple[np.ndarray, np.ndarray]] = [
            (np.zeros(0), np.zeros((o.size, 0))) for o, _ in blocks
        ]

    def ensure(self, counts: Sequence[int]) -> None:
        """Make sure subdomain i has at least ``counts[i]`` modes (capped by its size)."""
        todo = [
            (i, min(int(k), self.n_o[i]))
            for i, k in enumerate(counts)
            if min(int(k), self.n_o[i]) > self.res[i][0].size
        ]
        if not todo:
            return
        K, M = self.model.K, self.model.M
        args = [
            (K[self.blocks[i][0]][:, self.blocks[i][0]], M[self.blocks[i][0]][:, self.blocks[i][0]])
            for i, _ in todo
        ]
        if self.executor is None:
            it = (
                subdomain_eig(Ki, Mi, k, self.solver, 0.0)
                for (Ki, Mi), (_, k) in zip(args, todo, strict=True)
            )
            if self.progress is not None:
                it = self.progress(it, total=len(todo), desc="subdomain modes")
            results = list(it)
        else:
            results = list(
                self.executor.map(
                    subdomain_eig,
                    [a[0] for a in args],
                    [a[1] for a in args],
                    [k for _, k in todo],
                    [self.solver] * len(todo),
                    [0.0] * len(todo),
                )
            )
        for (i, _), r in zip(todo, results, strict=True):
            self.res[i] = r

    def modes(self, n_modes: Sequence[int]) -> tuple[SubdomainModes, ...]:
        """The lowest ``n_modes[i]`` computed modes of every subdomain i (copies)."""
        out = []
        for i, n in enumerate(n_modes):
            w, V = self.res[i]
            o, s = self.blocks[i]
            out.append(SubdomainModes(i, o, s, w[:n].copy(), V[:, :n].copy()))
        return tuple(out)
