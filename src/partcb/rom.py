"""Reduced models and the projection that makes them (Eq. 14-18 of Liu & Onoda).

A reduction method produces a `Basis` ``D = T eta``; `project` turns it into a
`ReducedModel` (``K* = T'KT``, ``M* = T'MT``, the reduced eigenproblem and the control
matrices), whose `ReducedModel.state_space` is the first-order form of Eq. (18). The
records themselves and their state space are `partcb.reduced_model` (re-exported here).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .errors import SingularMatrixError
from .linalg import check_semidefinite, fix_signs, is_rigid, pencil_scale
from .model import StructuralModel
from .reduced_model import ROM, ReducedModel, StateSpaceROM, modal_damping, modal_state_space

if TYPE_CHECKING:
    from .certify import Interior

__all__ = [
    "Basis",
    "ReducedModel",
    "StateSpaceROM",
    "ROM",
    "congruence",
    "modal_damping",
    "modal_state_space",
    "project",
    "project_subspace",
    "reduced_modes",
]


@dataclass(frozen=True, eq=False)
class Basis:
    """A reduction basis ``D = T eta`` and what made it.

    Attributes
    ----------
    T : ndarray, shape (N, N_r)
        The transformation (Eq. 13 for the partitioned method).
    retained : ndarray of int
        Retained physical DOF.
    info : dict
        Settings, sizes and timings (JSON-serialisable).
    certifier : callable, optional
        ``certifier(omega2, T, Phi)`` -> dict of certified bounds of the Ritz pairs
        ``(omega2, T Phi)``
        (`partcb.certify.ritz_bounds`), called by `project` on the reduced eigenpairs.
    interior : Interior, optional
        The build's ``K^-1`` (`partcb.certify.Interior`), for evidence computed in the
        build (`partcb.frfbound.residual_data`).
    grams : (ndarray, ndarray, ndarray), optional
        ``(T, T'KT, T'MT)`` where the build computed them already (its certificate):
        `project` uses them for this very ``T``.
    """

    T: np.ndarray
    retained: np.ndarray
    info: dict = field(default_factory=dict)
    certifier: Callable[[np.ndarray, np.ndarray, np.ndarray], dict] | None = field(
        default=None, repr=False, compare=False
    )
    interior: Interior | None = field(default=None, repr=False, compare=False)
    grams: tuple | None = field(default=None, repr=False, compare=False)


def congruence(A: sp.spmatrix, T: np.ndarray, block: int = 16384) -> np.ndarray:
    """``T' A T`` (Eq. 14) summed over row blocks, so no second N x N_r array is ever held."""
    A = sp.csr_matrix(A)
    n = T.shape[1]
    out = np.zeros((n, n))
    for i in range(0, A.shape[0], block):
        out += T[i : i + block].T @ (A[i : i + block] @ T)
    return 0.5 * (out + out.T)


def _exact_rigid(
    w: np.ndarray, Phi: np.ndarray, K_red: np.ndarray, M_red: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid-body modes made exactly rigid: ``omega^2 = 0`` and ``K* phi = 0`` for them.

    A rigid-body mode of a free structure comes out of the reduced eigen-solve at
    round-off, ``|omega^2| ~ 1e-16 max omega^2``, of either sign; a negative one is a
    real pole pair ``+-sqrt(|omega^2|)`` in the state space of Eq. (18), i.e. an unstable
    one. The modes the one rigid-mode rule (`partcb.linalg.is_rigid`) marks get
    ``omega^2 = 0`` exactly, and their part ``M* Phi_r diag(omega_r^2) Phi_r' M*`` (round-off)
    is taken out of ``K*``, so that ``Phi' K* Phi = diag(omega^2)`` still holds and A gets
    exact zero stiffness (a double pole at 0) for them.
    """
    rigid = is_rigid(w)
    if not rigid.any() or rigid.all():
        return w, K_red
    MP = M_red @ Phi[:, rigid]
    K_red = K_red - (MP * w[rigid]) @ MP.T
    w = w.copy()
    w[rigid] = 0.0
    return w, 0.5 * (K_red + K_red.T)


def reduced_modes(
    model: StructuralModel, K_red: np.ndarray, M_red: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reduced eigenproblem of Eq. (15): ``(omega2, Phi*, K*)``, ascending, sign-fixed.

    The one place it is solved, so that a build that needs the ROM's eigenpairs early
    (the certificate of a Lanczos-started basis) gets the very bits `project` will.
    Rigid-body modes are made exactly rigid (`_exact_rigid`), which changes ``K*``.
    """
    try:
        w, Phi = sla.eigh(K_red, M_red)
    except np.linalg.LinAlgError:
        raise SingularMatrixError(
            "the reduced mass matrix T'MT is not positive definite: the basis has a "
            "direction (almost) without mass, e.g. a massless retained DOF with every mode "
            "of its subdomain kept; keep fewer modes or retain DOF that carry mass"
        ) from None
    # the one definiteness test every back end and method shares: a reduced eigenvalue
    # is a Rayleigh quotient of K, so a negative one proves K indefinite
    check_semidefinite(w, pencil_scale(model.K, model.M), "the reduced stiffness T'KT")
    Phi = fix_signs(Phi)
    w, K_red = _exact_rigid(w, Phi, K_red, M_red)
    return w, Phi, K_red


def project(
    model: StructuralModel, basis: Basis, *, method: str, keep_T: bool = True
) -> ReducedModel:
    """Rayleigh-Ritz projection of the full model on ``T`` and the reduced eigenproblem.

    Implements Eq. (14) ``K* = T'KT``, ``M* = T'MT`` with the full (lumped or
    consistent) M, Eq. (15) by a dense symmetric solve, and the reduced control
    matrices of Eq. (16).

    Parameters
    ----------
    model : StructuralModel
    basis : Basis
    method : str
        Name recorded in the result.
    keep_T : bool
        Keep ``T`` in the result (it is N x N_r dense).

    Returns
    -------
    ReducedModel
    """
    T = basis.T
    t0 = time.perf_counter()
    if basis.grams is not None and basis.grams[0] is T:
        K_red, M_red = (g.copy() for g in basis.grams[1:])
    else:
        K_red, M_red = congruence(model.K, T), congruence(model.M, T)
    C_red = None if model.C is None else congruence(model.C, T)
    B_red = None if model.B0 is None else np.asarray((model.B0.T @ T).T)
    S1_red = None if model.S1 is None else np.asarray(model.S1 @ T)
    S2_red = None if model.S2 is None else np.asarray(model.S2 @ T)
    t1 = time.perf_counter()
    w, Phi, K_red = reduced_modes(model, K_red, M_red)
    t2 = time.perf_counter()
    info = dict(basis.info)
    times = dict(info.get("times_s", {}))
    times.update(project=t1 - t0, reduced_eig=t2 - t1)
    error_bound = None
    if basis.certifier is not None:
        b = basis.certifier(w, T, Phi)  # the Ritz vectors T Phi, formed in chunks
        error_bound = b["error_bound"]
        info["certificate"] = {
            "error_bound": b["error_bound"].tolist(),
            "linear_bound": b["linear_bound"].tolist(),
            "lower": b["lower"].tolist(),
            **({"sturm": b["sturm"]} if "sturm" in b else {}),
        }
        times["certify"] = time.perf_counter() - t2
    info["times_s"] = times
    return ReducedModel(
        method=method,
        omega2=w,
        Phi=Phi,
        K_red=K_red,
        M_red=M_red,
        B_red=B_red,
        S1_red=S1_red,
        S2_red=S2_red,
        C_red=C_red,
        T=T if keep_T else None,
        retained=basis.retained,
        labels=model.dof_labels(basis.retained),
        n_full=model.n_dof,
        info=info,
        error_bound=error_bound,
    )


def project_subspace(
    model: StructuralModel, rom: ReducedModel, basis: Basis, C: np.ndarray, *, keep_T: bool
) -> ReducedModel:
    """The ROM of the basis ``T C`` from the reduced matrices of the ROM of ``T``.

    Every reduced matrix follows by a small congruence (``C' K* C``, ``C' T'B0``, ...), so
    no N-sized product is formed but ``T C`` itself where ``keep_T``; the certificate of
    ``basis`` is recomputed for the new Ritz pairs ``(T C) Phi_c``.

    Parameters
    ----------
    model : StructuralModel
    rom : ReducedModel
        ``project(model, basis)``.
    basis : Basis
    C : ndarray, shape (N_r, n)
        Coefficients of the new columns in the old ones.
    keep_T : bool

    Returns
    -------
    ReducedModel
    """
    t0 = time.perf_counter()

    def cong(A):
        return None if A is None else 0.5 * (C.T @ A @ C + (C.T @ A @ C).T)

    K_red, M_red = cong(rom.K_red), cong(rom.M_red)
    w, Phi, K_red = reduced_modes(model, K_red, M_red)
    info = dict(rom.info)
    times = dict(info.get("times_s", {}))
    error_bound = None
    info.pop("certificate", None)
    if basis.certifier is not None:
        b = basis.certifier(w, basis.T, C @ Phi)
        error_bound = b["error_bound"]
        info["certificate"] = {
            "error_bound": b["error_bound"].tolist(),
            "linear_bound": b["linear_bound"].tolist(),
            "lower": b["lower"].tolist(),
            **({"sturm": b["sturm"]} if "sturm" in b else {}),
        }
    times["keep"] = time.perf_counter() - t0
    info["times_s"] = times
    return dataclasses.replace(
        rom,
        omega2=w,
        Phi=Phi,
        K_red=K_red,
        M_red=M_red,
        B_red=None if rom.B_red is None else C.T @ rom.B_red,
        S1_red=None if rom.S1_red is None else rom.S1_red @ C,
        S2_red=None if rom.S2_red is None else rom.S2_red @ C,
        C_red=cong(rom.C_red),
        T=basis.T @ C if keep_T else None,
        info=info,
        error_bound=error_bound,
    )
