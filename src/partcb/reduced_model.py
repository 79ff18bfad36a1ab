"""The reduced models: their matrices and modes (Eq. 14-17), their state space (Eq. 18).

A `ReducedModel` holds the projected matrices and the reduced eigenpairs that
`partcb.rom.project` makes; `modal_state_space` is the one builder of its state space
(Eq. 18), with the one damping rule `modal_damping`. A `StateSpaceROM` exists only in
first-order form (balanced truncation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError, require
from .model import StructuralModel
from .validate import damping_ratios

__all__ = [
    "ReducedModel",
    "StateSpaceROM",
    "ROM",
    "modal_damping",
    "modal_state_space",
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
    residuals : ResidualData or None
        The FRF bound's residual data, computed in the build (``evidence=True``,
        `partcb.frfbound.residual_data`): `frf_bound` then needs no solve and no ``T``.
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
    residuals: object | None = field(default=None, repr=False)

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
