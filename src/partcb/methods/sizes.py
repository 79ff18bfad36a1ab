"""Size rules: what each method is asked for to make a reduced model of ``size`` DOF.

One rule per method, each a `SizeRule`: ``rule(size, model, partition=, retained=,
split=, solver=)`` returns the `partcb.methods.reduce` keyword arguments, or a reason
(str) when the method has no model of that size. `partcb.methods.Method` carries its
rule (``Method.size_options``), so `partcb.compare` loops over methods without knowing
their names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from ..errors import ModelError
from ..model import StructuralModel
from ..partition import Partition
from .balanced import BALANCED_MAX_DOF
from .budget import budget_total
from .substructure import interface_dofs

__all__ = [
    "SizeRule",
    "modal_size",
    "modal_static_size",
    "guyan_size",
    "balanced_size",
    "partitioned_size",
    "paper_partitioned_size",
    "craig_bampton_size",
]

#: ``split(N_r) -> per-subdomain mode counts`` (or None: the default split).
Split = Callable[[int], "list[int] | None"]


class SizeRule(Protocol):
    """``reduce`` options of one method at ``size`` DOF, or why it has no such model."""

    def __call__(
        self,
        size: int,
        model: StructuralModel,
        *,
        partition: Partition | None,
        retained: np.ndarray,
        split: Split | None,
        solver: str,
    ) -> dict | str:
        """Options for `partcb.methods.reduce`, or a reason (str)."""
        ...


def _by_frequency(model, partition, retained, total: int, solver: str) -> list[int]:
    """Per-subdomain counts keeping the ``total`` lowest fixed-interface modes overall."""
    return list(budget_total(model, partition, retained, total, solver=solver).n_modes)


def modal_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """Modal truncation keeps ``size`` modes."""
    return {"n_modes": size}


def modal_static_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """``size`` vectors, at least one static vector per load."""
    p = model.n_inputs or retained.size
    return {"n_modes": size} if size >= p else f"needs size >= {p} (static vectors)"


def guyan_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """Guyan condensation exists only at ``size = n_s`` (the retained DOF)."""
    n_s = retained.size
    return {"retained": retained} if size == n_s else f"only at size = {n_s} (retained DOF)"


def balanced_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """Balanced truncation keeps ``2 size`` states, up to `BALANCED_MAX_DOF` DOF."""
    if model.n_dof > BALANCED_MAX_DOF:
        return f"balanced truncation runs up to N = {BALANCED_MAX_DOF}"
    return {"n_modes": size}


def partitioned_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """The ``n_s`` retained DOF and ``size - n_s`` modes split by ``split``.

    Default split: the lowest fixed-interface modes over all subdomains
    (`partcb.methods.budget.budget_total`).
    """
    n_s = retained.size
    if size < n_s:
        return f"needs size >= {n_s} (retained DOF)"
    counts = split(size) if split is not None else None
    if counts is None:
        counts = _by_frequency(model, partition, retained, size - n_s, solver)
    return {"partition": partition, "n_modes": counts, "retained": retained}


def paper_partitioned_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """`partitioned_size` with ``tol=0``: the paper's basis, as published (reduce refines)."""
    opts = partitioned_size(
        size, model, partition=partition, retained=retained, split=split, solver=solver
    )
    return opts if isinstance(opts, str) else {**opts, "tol": 0.0}


def craig_bampton_size(size, model, *, partition, retained, split, solver) -> dict | str:
    """Interface and retained DOF, and ``size - n_interface - n_s`` modes, lowest first."""
    s_cb = np.union1d(interface_dofs(model, partition), retained).astype(np.int64)
    n_cb = s_cb.size
    if size < n_cb:
        return f"needs size >= {n_cb} (interface + retained DOF)"
    try:
        counts = _by_frequency(model, partition, s_cb, size - n_cb, solver)
    except ModelError as exc:
        return str(exc)
    return {"partition": partition, "n_modes": counts, "retained": retained}
