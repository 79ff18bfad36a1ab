"""The ``K_sigma^-1`` operator of a partitioned build, from its factor of ``K_oo``.

`Interior` applies the inverse of the full stiffness (or of the shifted ``K + alpha M``
of a free structure) with nothing but the factor that built the basis and the Guyan
stiffness of the retained DOF (the derivation is in `partcb.certify`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import CertificateError
from ..linalg import Factor

__all__ = ["Interior", "SOLVE_CHUNK", "column_chunks"]

#: Right-hand sides per solve of `Interior` (PARDISO reaches its per-vector speed by
#: ~32-64; an out-of-core factor is read once per solve).
SOLVE_CHUNK = 64

#: Runs of consecutive ordinary DOF up to which `Interior.solve` moves blocks by slices
#: (more: by index).
MAX_RUNS = 256


@dataclass(frozen=True, eq=False)
class Interior:
    """The parts of the basis build that apply ``K_sigma^-1`` without factoring K.

    Parameters
    ----------
    K, M : sparse matrix, shape (N, N)
        The full stiffness and mass.
    o, s : ndarray of int
        Ordinary and retained DOF.
    factor : Factor
        Factorization of ``K_oo - shift * M_oo`` (the one that built T).
    shift : float
        The build's spectral shift: 0, or ``-alpha < 0`` for a free-free structure.
    Psi_o : ndarray, shape (len(o), len(s))
        ``-(K_oo - shift M_oo)^-1 (K_os - shift M_os)``; the constraint columns of the
        basis when ``shift == 0``.
    """

    K: sp.csr_matrix
    M: sp.csr_matrix
    o: np.ndarray
    s: np.ndarray
    factor: Factor
    shift: float
    Psi_o: np.ndarray

    def __post_init__(self) -> None:
        if self.o.size + self.s.size != self.K.shape[0]:
            raise ValueError("Interior: o and s must split the model's DOF between them")
        # Fortran order: the Guyan correction of `solve` is one in-place BLAS product
        object.__setattr__(self, "Psi_o", np.asfortranarray(self.Psi_o, dtype=float))

    @classmethod
    def build(
        cls,
        K: sp.spmatrix,
        M: sp.spmatrix,
        o: np.ndarray,
        s: np.ndarray,
        factor: Factor,
        shift: float = 0.0,
        Psi_o: np.ndarray | None = None,
    ) -> Interior:
        """Assemble the operator; ``Psi_o`` is computed (one block solve) unless given."""
        K, M = sp.csr_matrix(K), sp.csr_matrix(M)
        if Psi_o is None or shift != 0.0:
            K_os = (K[o][:, s] - shift * M[o][:, s]).toarray()
            Psi_o = -factor.solve(K_os) if s.size else np.zeros((o.size, 0))
        return cls(K, M, np.asarray(o), np.asarray(s), factor, float(shift), Psi_o)

    @property
    def n(self) -> int:
        """Order N of the full model."""
        return self.K.shape[0]

    def guyan_stiffness(self) -> np.ndarray:
        """The Schur complement of ``K_sigma`` on the retained DOF (dense, symmetrised).

        Returns
        -------
        ndarray, shape (len(s), len(s))
        """
        s, o = self.s, self.o
        K_s = self.K[s] - self.shift * self.M[s]
        S = K_s[:, s].toarray() + K_s[:, o] @ self.Psi_o
        return 0.5 * (S + S.T)

    def _runs(self) -> np.ndarray | None:
        # o as runs of consecutive DOF (start in the full space, start in o, length):
        # o is every DOF but a few retained ones, and slice copies of a handful of runs
        # move a block at memory speed where a gather by index did not (1e5 lattice, a
        # block of 16: 0.6 ms against 7-12 ms each way)
        if "_r" not in self.__dict__:
            o = self.o
            cut = np.flatnonzero(np.diff(o) != 1) + 1
            starts = np.concatenate([[0], cut]).astype(np.int64)
            lengths = np.diff(np.concatenate([starts, [o.size]]))
            runs = np.column_stack([o[starts], starts, lengths]) if o.size else None
            object.__setattr__(self, "_r", runs if o.size and starts.size <= MAX_RUNS else None)
        return self.__dict__["_r"]

    def _guyan(self):
        # the Guyan stiffness's Cholesky factor (None if it is not positive definite:
        # K_sigma is singular)
        if "_S" not in self.__dict__:
            S = self.guyan_stiffness()
            ev = sla.eigvalsh(S) if S.size else np.ones(1)
            ok = ev[0] > 1e-10 * max(float(ev[-1]), 1e-300)
            object.__setattr__(self, "_S", sla.cho_factor(S) if ok else None)
        return self.__dict__["_S"]

    @property
    def definite(self) -> bool:
        """True if ``K - shift M`` is positive definite (its Guyan stiffness is)."""
        return self.s.size == 0 or self._guyan() is not None

    def solve(
        self, Y: np.ndarray, interior_block: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``K_sigma^-1 Y`` for a full-space block ``Y`` (N x k).

        Parameters
        ----------
        Y : ndarray, shape (N, k) or (N,)
        interior_block : bool
            Also return ``A_o`` (False: None, one N x k array less).

        Returns
        -------
        V : ndarray, shape (N, k)
            The solution.
        A_o : ndarray, shape (len(o), k), or None
            ``(K_oo - shift M_oo)^-1 Y_o``: for ``Y = M X`` this is the inverse-iteration
            block of the refinement.
        """
        Y = np.asarray(Y, dtype=float)
        if Y.ndim == 1:
            V, A_o = self.solve(Y[:, None], interior_block)
            return V[:, 0], None if A_o is None else A_o[:, 0]
        if self.s.size and not self.definite:
            raise CertificateError(
                "K is singular (a free structure): certify with a shifted Interior"
            )
        V = np.empty(Y.shape, order="F")  # every row is written below
        A_o = np.empty((self.o.size, Y.shape[1]), order="F") if interior_block else None
        runs = self._runs()
        for J in column_chunks(Y.shape[1], SOLVE_CHUNK):
            # column blocks, each finished before the next: a block's copies (the
            # solver's right-hand side, its solution, the Guyan correction) live at
            # once, never an N x k one beside V
            Y_o = _gather(Y[:, J], self.o, runs)
            if self.s.size:
                a_s = sla.cho_solve(
                    self._guyan(), Y[self.s, J] + self.Psi_o.T @ Y_o, check_finite=False
                )
            A = self.factor.solve(Y_o)
            del Y_o
            if A_o is not None:
                A_o[:, J] = A  # before the Guyan correction
            if self.s.size:
                # A += Psi_o a_s in place: numpy's `+=` of a C-ordered product into the
                # Fortran-ordered A took 88 ms for 64 columns at 1e5 DOF, this 2.4 ms
                if A.size:  # (BLAS refuses an empty one: every DOF retained)
                    A = sla.blas.dgemm(1.0, self.Psi_o, a_s, beta=1.0,
                                       c=np.asfortranarray(A), overwrite_c=True)  # fmt: skip
                V[self.s, J] = a_s
            _scatter(V[:, J], A, self.o, runs)
        return V, A_o


def _gather(Y: np.ndarray, o: np.ndarray, runs: np.ndarray | None) -> np.ndarray:
    """``Y[o]`` as a new Fortran-ordered array (the solver's layout)."""
    Y_o = np.empty((o.size, Y.shape[1]), order="F")
    if runs is None:
        np.take(Y, o, axis=0, out=Y_o, mode="clip")  # unbuffered
    else:
        for full, at, n in runs:
            Y_o[at : at + n] = Y[full : full + n]
    return Y_o


def _scatter(V: np.ndarray, A: np.ndarray, o: np.ndarray, runs: np.ndarray | None) -> None:
    """``V[o] = A`` in place."""
    if runs is None:
        V[o] = A
    else:
        for full, at, n in runs:
            V[full : full + n] = A[at : at + n]


def column_chunks(k: int, size: int) -> list[slice]:
    """Slices of ``size`` consecutive columns (the last one shorter) covering ``range(k)``."""
    return [slice(j, min(j + size, k)) for j in range(0, k, size)]
