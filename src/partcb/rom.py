"""Reduced models and the projection that makes them (Eq. 14-18 of Liu & Onoda).

A reduction method produces a `Basis` ``D = T eta``; `project` turns it into a
`ReducedModel` (``K* = T'KT``, ``M* = T'MT``, the reduced eigenproblem and the control
matrices), whose `ReducedModel.state_space` is the first-order form of Eq. (18).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .errors import ModelError, SingularMatrixError, require
from .linalg import check_semidefinite, fix_signs, is_rigid, pencil_scale
from .model import StructuralModel
from .validate import damping_ratios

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


def modal_damping(
    omega2: np.ndarray, xi: float | np.ndarray = 0.0, C_modal: np.ndarray | None = None
) -> np.ndarray:
    """The modal damping matrix of Eq. (18): ``2 diag(xi omega) + Phi' C Phi``.

    The one damping rule of partcb: modal damping ratios ``xi`` *add* to the projected
    viscous damping ``Phi' C Phi`` (``Phi' T' C T Phi`` for a ROM) where the model has a
    C. A ROM that keeps every mode therefore has the damping of
    ``M s^2 + (C + C_xi) s + K``, with ``C_xi`` the modal damping of the full model.

    Parameters
    ----------
    omega2 : ndarray, shape (n,)
        Modal eigenvalues (negative round-off counts as 0).
    xi : float or ndarray, shape (n,)
        Modal damping ratio(s).
    C_modal : ndarray, shape (n, n), optional
        ``Phi' C Phi`` (it need not be diagonal).

    Returns
    -------
    ndarray, shape (n, n)
    """
    n = np.asarray(omega2).size
    xi = np.broadcast_to(np.asarray(damping_ratios(xi, n), dtype=float), (n,))
    D = np.diag(2 * xi * np.sqrt(np.clip(omega2, 0, None)))
    return D if C_modal is None else D + C_modal


def modal_state_space(
    omega2: np.ndarray,
    G: np.ndarray,
    C1: np.ndarray,
    C2: np.ndarray,
    xi: float | np.ndarray = 0.0,
    C_modal: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """First-order modal form of Eq. (18), ``x = [zeta; zeta']``: the one builder.

    Parameters
    ----------
    omega2 : ndarray, shape (n,)
        Modal eigenvalues ``Omega``.
    G : ndarray, shape (n, p)
        Modal input ``Phi' B0``.
    C1, C2 : ndarray, shape (q, n)
        Modal outputs ``S1 Phi``, ``S2 Phi``.
    xi, C_modal
        Damping, combined by `modal_damping`.

    Returns
    -------
    A, B, C, D : ndarray
        ``A = [[0, I], [-Omega, -(2 xi Omega^(1/2) + Phi' C Phi)]]``, ``B = [0; G]``,
        ``C = [C1, C2]``, ``D = 0``.
    """
    n = np.asarray(omega2).size
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.diag(omega2)
    A[n:, n:] = -modal_damping(omega2, xi, C_modal)
    B = np.vstack([np.zeros_like(G), G])
    C = np.hstack([C1, C2])
    D = np.zeros((C.shape[0], B.shape[1]))
    return A, B, C, D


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
    """

    T: np.ndarray
    retained: np.ndarray
    info: dict = field(default_factory=dict)
    certifier: Callable[[np.ndarray, np.ndarray, np.ndarray], dict] | None = field(
        default=None, repr=False, compare=False
    )


def congruence(A: sp.spmatrix, T: np.ndarray, block: int = 16384) -> np.ndarray:
    """``T' A T`` (Eq. 14) summed over row blocks, so no second N x N_r array is ever held."""
    A = sp.csr_matrix(A)
    n = T.shape[1]
    out = np.zeros((n, n))
    for i in range(0, A.shape[0], block):
        out += T[i : i + block].T @ (A[i : i + block] @ T)
    return 0.5 * (out + out.T)


@dataclass(frozen=True, eq=False)
class ReducedModel:
    """A reduced control model: Eq. (14)-(16) and its modal form Eq. (17)-(18).

    Attributes
    ----------
    method : str
        Reduction method that made it.
    omega2 : ndarray, shape (N_r,)
        Reduced eigenvalues ``omega*^2``, ascending (Eq. 15).
    Phi : ndarray, shape (N_r, N_r)
        Reduced eigenvectors, ``Phi*' M* Phi* = I``, sign-fixed.
    K_red, M_red : ndarray, shape (N_r, N_r)
        ``K* = T'KT`` and ``M* = T'MT`` (Eq. 14).
    B_red : ndarray, shape (N_r, p) or None
        ``T' B0``.
    S1_red, S2_red : ndarray, shape (q, N_r) or None
        ``S1 T`` and ``S2 T``.
    C_red : ndarray, shape (N_r, N_r) or None
        ``T' C T`` where the model has a C.
    T : ndarray, shape (N, N_r) or None
        The basis (kept unless dropped to save memory).
    retained : ndarray of int
        Retained physical DOF of the full model.
    labels : tuple of str
        Labels of the retained DOF.
    n_full : int
        DOF of the full model.
    info : dict
        Settings and timings (a ROM read from a file: ``info["settings"]``).
    xi : float or ndarray
        Default modal damping ratio(s) of `state_space` (a ROM read from a file: the
        ``xi`` it was saved with).
    error_bound : ndarray, shape (N_r,) or None
        Certified bound of the relative eigenvalue error ``(omega*^2_j - omega^2_j) /
        omega^2_j`` of every reduced eigenvalue, same order as ``omega2``
        (`partcb.certify`; for rigid-body modes the absolute error over the largest
        ``omega*^2``). Per index once a Sturm count has shown that no mode is missing.
    """

    method: str
    omega2: np.ndarray
    Phi: np.ndarray
    K_red: np.ndarray
    M_red: np.ndarray
    B_red: np.ndarray | None
    S1_red: np.ndarray | None
    S2_red: np.ndarray | None
    C_red: np.ndarray | None
    T: np.ndarray | None
    retained: np.ndarray
    labels: tuple[str, ...]
    n_full: int
    info: dict = field(default_factory=dict)
    xi: float | np.ndarray = 0.0
    error_bound: np.ndarray | None = None

    @property
    def n_r(self) -> int:
        """Reduced dimension N_r."""
        return self.omega2.size

    @property
    def freq_hz(self) -> np.ndarray:
        """Natural frequencies [Hz] (negative round-off eigenvalues give 0)."""
        return np.sqrt(np.clip(self.omega2, 0, None)) / (2 * np.pi)

    def modal_input(self) -> np.ndarray:
        """``Phi*' T' B0`` (p columns), the modal input of Eq. (18)."""
        if self.B_red is None:
            raise ModelError("the model has no B0, so the reduced model has no input")
        return self.Phi.T @ self.B_red

    def modal_outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """``(S1 T Phi*, S2 T Phi*)``, the output matrices of Eq. (18)."""
        if self.S1_red is None:
            raise ModelError("the model has no S1/S2, so the reduced model has no output")
        return self.S1_red @ self.Phi, self.S2_red @ self.Phi

    def state_space(self, xi: float | np.ndarray | None = None):
        """First-order form of Eq. (18), ``x = [zeta; zeta']`` (`modal_state_space`).

        Parameters
        ----------
        xi : float or ndarray, shape (N_r,), optional
            Modal damping ratio(s) (default: the ROM's ``xi``).

        Returns
        -------
        A, B, C, D : ndarray
            ``A = [[0, I], [-Omega*, -2 xi Omega*^(1/2) - Phi*' C* Phi*]]``,
            ``B = [0; Phi*'T'B0]``, ``C = [S1 T Phi*, S2 T Phi*]``, ``D = 0``, where
            ``C* = T'CT`` is the projected viscous damping of a model that has a C (zero
            otherwise; the modal ratios ``xi`` add to it, `modal_damping`).
        """
        C1, C2 = self.modal_outputs()
        xi = self.xi if xi is None else xi
        return modal_state_space(
            self.omega2, self.modal_input(), C1, C2, xi, self.modal_viscous_damping()
        )

    def modal_viscous_damping(self) -> np.ndarray | None:
        """``Phi*' T'CT Phi*``, the projected viscous damping in modal coordinates (or None)."""
        return None if self.C_red is None else self.Phi.T @ self.C_red @ self.Phi

    def to_control(self, xi: float | np.ndarray | None = None):
        """The state-space model of Eq. (18) as a python-control ``StateSpace``."""
        control = require("control", "control", "to_control()")
        return control.ss(*self.state_space(xi))

    def frf_bound(
        self,
        model: StructuralModel,
        omega: np.ndarray,
        *,
        xi: float | None = None,
        rayleigh: tuple[float, float] | None = None,
        solver: str = "auto",
    ):
        """Certified bound of the FRF error of every input-output pair.

        ``|G_ij(w) - G_r,ij(w)|`` against the full ``model`` at the angular frequencies
        ``omega``: `partcb.frfbound.frf_error_bound` (its parameters; returns an
        `partcb.frfbound.FRFBound`).
        """
        from .frfbound import frf_error_bound  # the bound builds on this module's data

        return frf_error_bound(model, self, omega, xi=xi, rayleigh=rayleigh, solver=solver)

    def expand(self, eta: np.ndarray) -> np.ndarray:
        """Physical displacements ``D = T eta``."""
        if self.T is None:
            raise ModelError("this reduced model was built without keeping T")
        return self.T @ eta


@dataclass(frozen=True, eq=False)
class StateSpaceROM:
    """A reduced model that exists only in first-order form (balanced truncation).

    Attributes
    ----------
    method : str
        Reduction method that made it.
    A, B, C, D : ndarray
        ``x' = A x + B u``, ``y = C x + D u``; the damping is built in.
    omega2 : ndarray
        ``|lambda|^2`` of its poles, one per complex pair, ascending (compared with
        the ``omega^2`` of second-order models).
    n_full : int
        DOF of the full model.
    info : dict
        Settings and timings.
    """

    method: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    omega2: np.ndarray
    n_full: int
    info: dict = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def n_r(self) -> int:
        """Size in second-order terms: half the number of states."""
        return self.A.shape[0] // 2

    @property
    def freq_hz(self) -> np.ndarray:
        """``|lambda| / 2 pi`` of its poles [Hz]."""
        return np.sqrt(np.clip(self.omega2, 0, None)) / (2 * np.pi)

    def state_space(self, xi: float | np.ndarray | None = None):
        """``(A, B, C, D)``. ``xi`` is ignored: the damping is part of ``A``.

        It is accepted so that every ROM answers the same call (`partcb.compare`).
        """
        return self.A, self.B, self.C, self.D

    def to_control(self):
        """The model as a python-control ``StateSpace``."""
        control = require("control", "control", "to_control()")
        return control.ss(self.A, self.B, self.C, self.D)


#: Either kind of reduced model.
ROM = ReducedModel | StateSpaceROM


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
    K_red = congruence(model.K, T)
    M_red = congruence(model.M, T)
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
    labels = model.labels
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
        labels=tuple(labels[i] for i in basis.retained),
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
