"""Rival reductions behind the same call as the paper's method.

Every rival is reached through `partcb.reduction.reduce` with ``method=`` one of

- ``"modal"``: modal truncation of the complete model (the paper's direct
  superposition DS-n), the lowest ``n_modes`` modes by a sparse shift-invert solve;
- ``"modal_static"``: the lowest ``n_modes - p`` modes plus ``p`` static correction
  vectors ``K^-1 B0`` (residual flexibility / mode acceleration), M-orthogonalised
  against the modes, so the basis has ``n_modes`` columns in all;
- ``"guyan"``: static (Guyan) condensation onto the retained DOF;
- ``"craig_bampton"``: classic Craig-Bampton with the interface DOF kept physical;
- ``"balanced"``: balanced truncation of the first-order model (python-control /
  slycot), for models of at most `BALANCED_MAX_DOF` DOF.

The first four are Ritz bases (`BASES`, each returning a `partcb.reduction.Basis` that
`reduce` projects like the paper's ``T``); balanced truncation has no second-order
basis and is built directly as a first-order `ReducedModel` (`MODELS`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Literal

import numpy as np
import scipy.sparse as sp

from .model import ModelError, StructuralModel, retained_dofs
from .partition import Partition
from .reduction import Basis, ReducedModel, _mass_shift, partitioned_basis
from .solvers import SingularMatrixError, dense_modes, factorize, lowest_modes

__all__ = [
    "BASES",
    "MODELS",
    "BALANCED_MAX_DOF",
    "DEFAULT_XI",
    "modal_basis",
    "modal_static_basis",
    "guyan_basis",
    "craig_bampton_basis",
    "interface_dofs",
    "spread_modes",
    "full_state_space",
    "balanced_model",
]

#: Largest model (DOF) balanced truncation is run on: its first-order model has 2N
#: states and the dense Gramians cost O((2N)^3). Measured here (2 cores, slycot ab09ad
#: via ``control.balred`` plus ``control.hsvd``): 168 states 1.2 s, 594 states 1.5 s,
#: 1026 states 5.7 s, 1566 states 23 s.
BALANCED_MAX_DOF = 1000

#: Default modal damping ratio of every mode when the comparison needs damping (an
#: undamped model has its poles on the imaginary axis and no Gramians).
DEFAULT_XI = 0.005


def _check_total(n_modes, name: str, n_max: int) -> int:
    if n_modes is None or not isinstance(n_modes, (int, np.integer)):
        raise ModelError(f"{name} needs n_modes as one int (the basis size)")
    n = int(n_modes)
    if not 1 <= n <= n_max:
        raise ModelError(f"{name}: n_modes must lie in 1..{n_max}, got {n}")
    return n


def _modes(model: StructuralModel, n: int, solver: str):
    """Lowest ``n`` modes of the complete model; a mass shift if K is singular."""
    try:
        return lowest_modes(model.K, model.M, n, solver=solver, name="K")
    except SingularMatrixError:
        shift = -_mass_shift(model.K, model.M)
        return lowest_modes(model.K, model.M, n, solver=solver, shift=shift, name="K")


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
    n = _check_total(n_modes, "modal truncation", model.n_dof)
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
    n = _check_total(n_modes, "modal_static", model.n_dof)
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


def spread_modes(total: int, caps: Sequence[int]) -> list[int]:
    """Spread ``total`` modes evenly over subdomains, at most ``caps[i]`` in subdomain i.

    Parameters
    ----------
    total : int
    caps : sequence of int
        Largest count each subdomain can take (its ordinary DOF).

    Returns
    -------
    list of int
        Counts summing to ``total``; the remainder goes to the first subdomains.
    """
    caps = [int(c) for c in caps]
    if total < 0 or total > sum(caps):
        raise ModelError(f"cannot spread {total} modes over subdomains of {caps} ordinary DOF")
    out = [0] * len(caps)
    left = total
    while left:
        open_ = [i for i, c in enumerate(caps) if out[i] < c]
        share, extra = divmod(left, len(open_))
        for k, i in enumerate(open_):
            add = min(share + (k < extra), caps[i] - out[i])
            out[i] += add
            left -= add
    return out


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
        Fixed-interface modes: in total (spread evenly with `spread_modes`) or per
        subdomain.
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
    is_s = np.zeros(model.n_dof, dtype=bool)
    is_s[s_cb] = True
    caps = [int((~is_s[partition.dofs(i)]).sum()) for i in range(partition.n_subdomains)]
    if n_modes is None:
        raise ModelError("Craig-Bampton needs n_modes (total int or one per subdomain)")
    if isinstance(n_modes, (int, np.integer)):
        counts = spread_modes(int(n_modes), caps)
    else:
        counts = [int(n) for n in n_modes]
    basis = partitioned_basis(
        model, partition, counts, retained=s_cb, solver=solver, executor=executor
    )
    info = dict(basis.info, method="craig_bampton", n_interface=int(b.size))
    info["interface"] = interface
    return Basis(basis.T, basis.retained, info)


BASES: dict[str, Callable[..., Basis]] = {
    "modal": modal_basis,
    "modal_static": modal_static_basis,
    "guyan": guyan_basis,
    "craig_bampton": craig_bampton_basis,
}


def full_state_space(
    model: StructuralModel, xi: float | np.ndarray = DEFAULT_XI, n: int | None = None
):
    """The complete model's first-order form in modal coordinates (all or ``n`` modes).

    ``x = [zeta; zeta']`` with every full mode damped by ``xi`` (Eq. 18 applied to the
    complete model, i.e. DS-N). If the model has a C, ``Phi' C Phi`` replaces the modal
    damping (it need not be diagonal). Dense: small models only.

    Parameters
    ----------
    model : StructuralModel
    xi : float or ndarray
        Modal damping ratio(s), used where the model has no C.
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
    k = w2.size
    xi = np.broadcast_to(np.asarray(xi, dtype=float), (k,))
    A = np.zeros((2 * k, 2 * k))
    A[:k, k:] = np.eye(k)
    A[k:, :k] = -np.diag(w2)
    if model.C is not None:
        A[k:, k:] = -(Phi.T @ (model.C @ Phi))
    else:
        A[k:, k:] = -np.diag(2 * xi * np.sqrt(np.clip(w2, 0, None)))
    G = np.asarray(model.B0.T @ Phi).T
    B = np.vstack([np.zeros_like(G), G])
    C = np.hstack([np.asarray(model.S1 @ Phi), np.asarray(model.S2 @ Phi)])
    D = np.zeros((C.shape[0], B.shape[1]))
    return (A, B, C, D), w2, Phi


def _pole_omega2(A: np.ndarray) -> np.ndarray:
    """``|lambda|^2`` of the poles, one per complex pair (the upper one), ascending.

    For a mode with modal damping ``xi``, ``|lambda|^2 = omega^2`` exactly.
    """
    lam = np.linalg.eigvals(A)
    scale = max(float(np.abs(lam).max(initial=0.0)), 1.0)
    keep = lam.imag >= -1e-12 * scale
    # a real pole pair of an overdamped mode is one "mode" each; complex pairs once
    return np.sort(np.abs(lam[keep]) ** 2)


def balanced_model(
    model: StructuralModel,
    *,
    partition: Partition | None = None,
    n_modes: int | None = None,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    executor: Executor | None = None,
    xi: float | np.ndarray = DEFAULT_XI,
    order: int | None = None,
) -> ReducedModel:
    """Balanced truncation of the first-order model (python-control ``balred``, slycot).

    The complete model is put in first-order modal form with modal damping ``xi``
    (`full_state_space`; the undamped model has poles on the imaginary axis and no
    Gramians, so damping is required; compare every method with the same ``xi``),
    then truncated by the square-root balanced truncation of SLICOT ``AB09AD``.
    Hankel singular values come from ``control.hsvd``.

    Parameters
    ----------
    model : StructuralModel
        At most `BALANCED_MAX_DOF` DOF; needs B0 and S1/S2.
    partition, retained, solver, executor
        Ignored (same call as the other methods).
    n_modes : int
        Size in second-order terms: the ROM has ``2 * n_modes`` states, as many as a
        second-order ROM of ``n_modes`` DOF.
    xi : float or ndarray
        Modal damping ratio(s) of the complete model (ignored if it has a C).
    order : int, optional
        Number of states directly (overrides ``n_modes``).

    Returns
    -------
    ReducedModel
        With ``ss = (A, B, C, D)`` set and no second-order matrices (``Phi``,
        ``K_red``, ``M_red``, ``T`` are None); ``omega2`` holds ``|lambda|^2`` of its
        poles. ``info["hsv"]`` are the complete model's Hankel singular values and
        ``info["order"]`` the order returned (slycot lowers it if the requested order
        exceeds the minimal order).
    """
    import control

    if model.n_dof > BALANCED_MAX_DOF:
        raise ModelError(
            f"balanced truncation runs on models of at most {BALANCED_MAX_DOF} DOF "
            f"(dense Gramians of 2N states); this one has {model.n_dof}"
        )
    if order is None:
        order = 2 * _check_total(n_modes, "balanced truncation", model.n_dof)
    order = int(order)
    if not 1 <= order <= 2 * model.n_dof:
        raise ModelError(f"balanced truncation: order must lie in 1..{2 * model.n_dof}")
    t0 = time.perf_counter()
    (A, B, C, D), _, _ = full_state_space(model, xi)
    sys = control.ss(A, B, C, D)
    t1 = time.perf_counter()
    hsv = np.real(control.hsvd(sys))
    t2 = time.perf_counter()
    if order == A.shape[0]:
        Ar, Br, Cr = A, B, C
    else:
        rom = control.balred(sys, order, method="truncate")
        Ar, Br, Cr = np.asarray(rom.A), np.asarray(rom.B), np.asarray(rom.C)
    t3 = time.perf_counter()
    info = {
        "method": "balanced",
        "order_requested": order,
        "order": int(Ar.shape[0]),
        "xi": np.asarray(xi, dtype=float).tolist(),
        "hsv": hsv.tolist(),
        "hsv_discarded_sum": float(hsv[Ar.shape[0] :].sum()),
        "times_s": {"full_modes": t1 - t0, "hsvd": t2 - t1, "balred": t3 - t2},
    }
    Dr = np.zeros((Cr.shape[0], Br.shape[1]))
    return ReducedModel(
        method="balanced",
        omega2=_pole_omega2(Ar),
        Phi=None,
        K_red=None,
        M_red=None,
        B_red=None,
        S1_red=None,
        S2_red=None,
        C_red=None,
        T=None,
        retained=np.zeros(0, dtype=np.int64),
        labels=(),
        n_full=model.n_dof,
        info=info,
        ss=(Ar, Br, Cr, Dr),
    )


#: Methods built directly as a `ReducedModel` (no second-order Ritz basis).
MODELS: dict[str, Callable[..., ReducedModel]] = {"balanced": balanced_model}
