"""The Sturm count: no exact eigenvalue below a shift is missing from the reduced model.

Sylvester's law of inertia: the number of negative pivots of an ``LDL'`` factorization
of ``K - sigma M`` is the number of eigenvalues below ``sigma``. `sturm_shift` places
``sigma`` in a certified gap of the reduced spectrum, `sturm_check` counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import CertificateError
from ..linalg import inertia

#: Largest relative distance of the Sturm shift above the last mode it confirms.
SIGMA_MAX_REL = 0.05
#: Relative width of a certified interval ``[lower_j, omega2_j]`` above which the Ritz
#: value says nothing of the gap below it (`sturm_shift`).
LOOSE_WIDTH = 1e-2

__all__ = [
    "SIGMA_MAX_REL",
    "LOOSE_WIDTH",
    "SturmResult",
    "cluster_end",
    "sturm_shift",
    "sturm_check",
    "sturm_rom",
]


@dataclass(frozen=True)
class SturmResult:
    """Outcome of a Sturm count ``nu(K - sigma M)``.

    Attributes
    ----------
    sigma : float
        The shift (an ``omega^2``).
    n_below : int
        Exact eigenvalues below ``sigma`` (negative pivots of the LDL' factor).
    n_rom_below : int
        Reduced eigenvalues below ``sigma``.
    backend : str
        Which factorization counted.
    n_uncertain : int
        Reduced eigenvalues above ``sigma`` whose certified interval ``[lower_j,
        omega2_j]`` reaches below it (0 where the shift lies in a real gap,
        `sturm_shift`): their exact eigenvalue may lie below ``sigma``, so that many
        extra exact ones are not "missing".
    """

    sigma: float
    n_below: int
    n_rom_below: int
    backend: str
    n_uncertain: int = 0

    @property
    def passed(self) -> bool:
        """True if no exact eigenvalue below ``sigma`` is missing from the ROM."""
        return self.n_below == self.n_rom_below

    @property
    def n_missing(self) -> int:
        """Exact eigenvalues below ``sigma`` that no certified interval of the ROM reaches."""
        return max(self.n_below - self.n_rom_below - self.n_uncertain, 0)

    @classmethod
    def from_dict(cls, d: dict) -> SturmResult:
        """The inverse of `to_dict`."""
        return cls(
            float(d["sigma"]),
            int(d["n_below"]),
            int(d["n_rom_below"]),
            d["backend"],
            int(d.get("n_uncertain", 0)),
        )

    def to_dict(self) -> dict:
        """JSON-serialisable summary."""
        return {
            "sigma": self.sigma,
            "n_below": self.n_below,
            "n_rom_below": self.n_rom_below,
            "backend": self.backend,
            "n_uncertain": self.n_uncertain,
            "passed": self.passed,
        }

    def summary(self) -> str:
        """One line for the report."""
        f = np.sqrt(max(self.sigma, 0.0)) / (2 * np.pi)
        if self.passed:
            return (
                f"Sturm check passed: {self.n_below} exact modes below {f:.4g} Hz, "
                f"all {self.n_rom_below} in the ROM ({self.backend} inertia)"
            )
        if self.n_missing == 0:  # the shift sat in a certified interval: no verdict
            return (
                f"Sturm check inconclusive: {self.n_below} exact modes below {f:.4g} Hz, the "
                f"ROM has {self.n_rom_below} and {self.n_uncertain} more whose certified "
                f"interval reaches below the shift ({self.backend} inertia)"
            )
        return (
            f"Sturm check FAILED: {self.n_below} exact modes below {f:.4g} Hz, "
            f"the ROM has {self.n_rom_below} ({self.n_missing} missing; {self.backend} inertia)"
        )


def cluster_end(omega2: np.ndarray, lower: np.ndarray, n: int) -> int:
    """``n`` moved up past every cluster it ends inside: the first index of a real gap.

    The certified interval of reduced eigenvalue j is ``[lower_j, omega2_j]`` (Ritz values
    are upper bounds). Consecutive intervals that overlap or touch form a cluster, as in
    `ritz_bounds`: a (numerically) double eigenvalue is one. A Sturm shift placed inside
    a cluster splits it, and then the exact eigenvalue of a member above the shift may lie
    below it (a false "missing mode"); so the count confirms whole clusters only.

    Parameters
    ----------
    omega2, lower : ndarray
        Reduced eigenvalues (ascending) and their certified lower bounds.
    n : int
        Modes asked for (1 <= n <= len(omega2)).

    Returns
    -------
    int
        The smallest ``m >= n`` with ``lower[m] > omega2[m-1]`` (``len(omega2)`` if none).
    """
    m = int(n)
    # "touch" with a relative margin: bounds at round-off level still make one cluster
    while m < omega2.size and lower[m] <= omega2[m - 1] + 1e-9 * abs(omega2[m - 1]):
        m += 1
    return m


def sturm_shift(omega2: np.ndarray, lower: np.ndarray, n: int) -> float:
    """A shift in the gap after reduced eigenvalue ``n`` (or after its cluster).

    Parameters
    ----------
    omega2 : ndarray
        Reduced eigenvalues, ascending.
    lower : ndarray
        Certified lower bounds of the exact eigenvalues (`ritz_bounds`' ``lower``).
    n : int
        Number of reduced eigenvalues the count should confirm (1 <= n <= len(omega2));
        moved up to the end of the cluster mode n belongs to (`cluster_end`).

    Returns
    -------
    float
        ``sigma`` in the middle of the gap between the cluster's top ``omega2[m-1]`` and the
        next lower bound ``lower[m]`` (geometric mean where both ends are positive), at
        most `SIGMA_MAX_REL` above ``omega2[m-1]``: the next reduced eigenvalue may be far
        above the next exact one (a mode the ROM misses), and a shift close to mode m
        still proves the index of modes 1..m if none is missing there; where the next
        Ritz value is poor (interval wider than `LOOSE_WIDTH`), at most half the mean
        spacing of the modes below (at least 1e-3 of ``omega2[m-1]``). It never lies in
        a certified interval of the consecutive run, so the count of reduced eigenvalues
        below it is that of whole clusters.
    """
    if not 1 <= n <= omega2.size:
        raise CertificateError(f"cannot place a Sturm shift after mode {n} of {omega2.size}")
    n = cluster_end(omega2, lower, n)
    a = float(omega2[n - 1])
    if n == omega2.size:
        return a * (1 + 1e-3) + 1e-3 * abs(a)
    b = float(lower[n])  # > a (cluster_end)
    mid = float(np.sqrt(a * b)) if a > 0 else 0.5 * (a + b)
    if a == 0:
        return mid
    reach = SIGMA_MAX_REL * abs(a)
    if n >= 2 and omega2[n] - b > LOOSE_WIDTH * abs(omega2[n]):
        # the next Ritz value is poor (a static column, a guard), so the gap above mode n
        # is not known, and exact modes the ROM lacks may lie close above it: half the
        # mean spacing of the modes below, not 5 % (1e5 lattice, modes 2 % apart: the count
        # 5 % above the 24th failed, 0.6 % above the 22nd passed)
        j = min(n - 1, 5)
        spacing = (a - float(omega2[n - 1 - j])) / j
        reach = min(reach, max(0.5 * spacing, 1e-3 * abs(a)))
    return min(mid, a + reach)


def sturm_check(
    K: sp.spmatrix,
    M: sp.spmatrix,
    omega2: np.ndarray,
    sigma: float,
    *,
    lower: np.ndarray | None = None,
    solver: str = "auto",
) -> SturmResult:
    """Count the exact eigenvalues below ``sigma`` and compare with the ROM's.

    Parameters
    ----------
    K, M : sparse matrix
        The full model's stiffness and mass.
    omega2 : ndarray
        The reduced eigenvalues.
    sigma : float
        The shift; put it in a gap of the spectrum (`sturm_shift`), never on a mode.
    lower : ndarray, optional
        Certified lower bounds of the exact eigenvalues (`ritz_bounds`' ``lower``): the
        reduced eigenvalues above ``sigma`` whose interval reaches below it are counted
        as uncertain (``SturmResult.n_uncertain``), not as modes the ROM lacks.
    solver : str
        Back end of the symmetric indefinite factorization (`partcb.linalg.inertia`).

    Returns
    -------
    SturmResult
    """
    A = sp.csr_matrix(K - sigma * M)
    n_pos, n_neg, n_zero, backend = inertia(A, solver=solver, name=f"K - {sigma:.6g} M")
    if n_zero:
        raise CertificateError(
            f"K - sigma M is singular at sigma = {sigma:.6g}: the shift sits on an eigenvalue"
        )
    w = np.asarray(omega2)
    n_rom = int(np.sum(w < sigma))
    n_unc = 0 if lower is None else int(np.sum((w >= sigma) & (np.asarray(lower) < sigma)))
    return SturmResult(float(sigma), int(n_neg), n_rom, backend, n_unc)


def sturm_rom(model, rom, n: int | None = None, *, solver: str = "auto") -> SturmResult:
    """The Sturm check of a reduced model: no exact mode missing below its n-th mode.

    Parameters
    ----------
    model : StructuralModel
        The full model.
    rom : ReducedModel
        With its certificate (``info["certificate"]["lower"]``), or at least its
        eigenvalues (the shift is then put halfway to the next reduced eigenvalue).
    n : int, optional
        Modes to confirm (default: the refinement's targets, else all but the last).
    solver : str
        Back end of the indefinite factorization.

    Returns
    -------
    SturmResult
    """
    w = np.asarray(rom.omega2)
    if w.size == 0:
        raise CertificateError("the reduced model has no eigenvalues to check")
    if n is None:
        n = rom.info.get("refine", {}).get("n_target") or max(w.size - 1, 1)
    n = int(min(max(n, 1), w.size))
    lower = rom.info.get("certificate", {}).get("lower")
    if lower is None:  # a ROM read from a file: the lower bounds from its stored bounds
        eb = getattr(rom, "error_bound", None)
        lower = w if eb is None else w / (1 + np.asarray(eb))
    lower = np.asarray(lower)
    sigma = sturm_shift(w, lower, n)
    return sturm_check(model.K, model.M, w, sigma, lower=lower, solver=solver)
