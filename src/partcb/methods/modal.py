"""Modal truncation (the paper's direct superposition DS-n) and its static correction.

- `modal_basis`: the lowest ``n_modes`` modes of the complete model by a sparse
  shift-invert solve;
- `modal_static_basis`: the lowest ``n_modes - p`` modes plus ``p`` static correction
  vectors ``K^-1 B0`` (residual flexibility / mode acceleration), M-orthogonalised
  against the modes, so the basis has ``n_modes`` columns in all;
- `full_state_space`: the complete model's modal first-order form (Eq. 18 on all modes).
"""

from __future__ import annotations

import time
from concurrent.futures import Executor

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError, SingularMatrixError
from ..linalg import dense_modes, factorize, lowest_modes
from ..model import StructuralModel, retained_dofs
from ..partition import Partition
from ..rom import Basis, modal_state_space

__all__ = [
    "DEFAULT_XI",
    "check_total",
    "modal_basis",
    "modal_static_basis",
    "full_state_space",
]

#: Default modal damping ratio of every mode when the comparison needs damping (an
#: undamped model has its poles on the imaginary axis and no Gramians).
DEFAULT_XI = 0.005


def check_total(n_modes, name: str, n_max: int) -> int:
    """``n_modes`` as one basis size in ``1..n_max``, or a `ModelError` naming ``name``."""
    if n_modes is None or not isinstance(n_modes, (int, np.integer)):
        raise ModelError(f"{name} needs n_modes as one int (the basis size)")
    n = int(n_modes)
    if not 1 <= n <= n_max:
        raise ModelError(f"{name}: n_modes must lie in 1..{n_max}, got {n}")
    return n


def _modes(model: StructuralModel, n: int, solver: str):
    """Lowest ``n`` modes of the complete model; a mass shift if K is singular."""
    return lowest_modes(model.K, model.M, n, solver=solver, shift="auto", name="K")


def modal_basis(
    model: StructuralModel,
    *,
    partition: Partition | None = None,
    n_modes: int | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
) -> Basis:
    """Modal truncation: the lowest ``n_modes`` eigenvectors of ``K phi = omega^2 M phi``.

    Parameters
    ----------
    model : StructuralModel
    partition, retained, executor
        Ignored (accepted so that every method takes the same call).
    n_modes : int
        Number of modes n (the reduced size).
    solver : str
        Factorization back end of the shift-invert solve.

    Returns
    -------
    Basis
        ``T = Phi_n`` (mass-normalised); no physical DOF are retained.
    """
    n = check_total(n_modes, "modal truncation", model.n_dof)
    t0 = time.perf_counter()
    w2, Phi = _modes(model, n, solver)
    info = {
        "method": "modal",
        "n_modes": n,
        "times_s": {"eig": time.perf_counter() - t0},
    }
    return Basis(Phi, np.zeros(0, dtype=np.int64), info)


def _load_vectors(model: StructuralModel, retained: np.ndarray | None) -> np.ndarray:
    if model.B0 is not None:
        return model.B0.toarray()
    s = retained_dofs(model) if retained is None else np.unique(retained)
    if s.size == 0:
        raise ModelError("modal_static needs B0 or retained DOF for its static load vectors")
    return sp.csr_matrix((np.ones(s.size), (s, np.arange(s.size))), (model.n_dof, s.size)).toarray()


def _m_orthonormalise(X: np.ndarray, M: sp.spmatrix, Phi: np.ndarray) -> np.ndarray:
    """M-orthogonalise ``X`` against ``Phi`` (twice, for round-off), then among itself."""
    for _ in range(2):
        X = X - Phi @ (Phi.T @ (M @ X))
    G = X.T @ (M @ X)
    G = 0.5 * (G + G.T)
    lam, V = np.linalg.eigh(G)
    if lam.size and lam.min() <= 1e-12 * max(lam.max(), np.finfo(float).tiny):
        raise ModelError(
            "the static correction vectors K^-1 B0 are (nearly) dependent on each other or "
            "on the kept modes; give fewer load vectors"
        )
    return X @ (V / np.sqrt(lam))


def modal_static_basis(
    model: StructuralModel,
    *,
    partition: Partition | None = None,
    n_modes: int | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
) -> Basis:
    """Modal truncation plus static correction of the actuator loads (residual vectors).

    The basis is ``[Phi_(n-p), X]`` with ``X`` the static responses ``K^-1 B0`` to the
    ``p`` actuator load patterns, M-orthogonalised against the kept modes and
    M-orthonormalised among themselves (the residual-flexibility, or mode-acceleration,
    correction). The *total* size is ``n = n_modes``, so it competes at equal size.

    Parameters
    ----------
    model : StructuralModel
        K must be non-singular (a restrained structure).
    partition, executor
        Ignored.
    n_modes : int
        Total basis size n (``n - p`` modes + ``p`` static vectors), ``n >= p``.
    retained : ndarray of int, optional
        Where the model has no B0, unit loads at these DOF (default: the DOF of S1/S2)
        are the load patterns.
    solver : str
        Factorization back end.

    Returns
    -------
    Basis
    """
    B = _load_vectors(model, retained)
    p = B.shape[1]
    n = check_total(n_modes, "modal_static", model.n_dof)
    if n < p:
        raise ModelError(f"modal_static needs n_modes >= {p} (one static vector per load)")
    t0 = time.perf_counter()
    w2, Phi = _modes(model, n - p, solver)
    t1 = time.perf_counter()
    try:
        F = factorize(model.K, solver=solver, name="K")
    except SingularMatrixError:
        raise ModelError(
            "modal_static needs a non-singular K: the static correction K^-1 B0 of a "
            "free-free structure is not defined (use the partitioned method)"
        ) from None
    X = _m_orthonormalise(F.solve(B), model.M, Phi)
    info = {
        "method": "modal_static",
        "n_modes": n - p,
        "n_static": p,
        "times_s": {"eig": t1 - t0, "static": time.perf_counter() - t1},
    }
    return Basis(np.hstack([Phi, X]), np.zeros(0, dtype=np.int64), info)


def full_state_space(
    model: StructuralModel, xi: float | np.ndarray = DEFAULT_XI, n: int | None = None
):
    """The complete model's first-order form in modal coordinates (all or ``n`` modes).

    ``x = [zeta; zeta']`` with every full mode damped by ``xi`` (Eq. 18 applied to the
    complete model, i.e. DS-N, by `partcb.rom.modal_state_space`). Where the model has
    a C, ``Phi' C Phi`` adds to the modal damping (`partcb.rom.modal_damping`, the rule
    of every ROM). Dense: small models only.

    Parameters
    ----------
    model : StructuralModel
    xi : float or ndarray
        Modal damping ratio(s).
    n : int, optional
        Keep the lowest ``n`` modes (default all).

    Returns
    -------
    (A, B, C, D) : tuple of ndarray
    omega2 : ndarray
    Phi : ndarray, shape (N, n)
    """
    if model.B0 is None or model.S1 is None:
        raise ModelError("a state-space model needs B0 (inputs) and S1/S2 (outputs)")
    w2, Phi = dense_modes(model.K.toarray(), model.M.toarray(), n)
    G = np.asarray(model.B0.T @ Phi).T
    C_modal = None if model.C is None else Phi.T @ (model.C @ Phi)
    ss = modal_state_space(
        w2, G, np.asarray(model.S1 @ Phi), np.asarray(model.S2 @ Phi), xi, C_modal
    )
    return ss, w2, Phi
