"""Certified eigenvalue errors of a reduced model, and the Sturm count that proves the index.

A reduced model is a Rayleigh-Ritz approximation of the pencil ``(K, M)``: its eigenvalues
``theta_j`` are upper bounds of the exact ``lambda_j`` (Courant-Fischer). What is left to
bound is ``theta_j - lambda_j``. It is bounded from the Ritz residuals in the *inverted*
pencil ``M x = mu K x`` (``mu = 1/lambda``), whose natural norm is the ``K^-1`` norm. That
norm needs no factorization of K: with ``Psi_o = -K_oo^-1 K_os`` (the constraint columns of
the partitioned basis) and the Guyan stiffness ``S = K_ss + K_so Psi_o``::

    K^-1 y = [K_oo^-1 y_o + Psi_o a_s; a_s],    S a_s = y_s + Psi_o' y_o

so the factor of ``K_oo`` that built the basis is all that is needed. It also holds for a
singular M (massless DOF). For a free-free structure (singular K) the same is done for the
shifted pencil ``K + alpha M`` with the shifted factor the build already holds.

The bounds (see ``docs/theory.md``, "Refinement and certificates"):

- residual bound: with ``y = x / ||x||_K`` and ``s = M y - mu K y``, an exact ``mu_i`` lies
  within ``eps = ||s||_{K^-1}`` of ``mu``;
- clusters: Ritz values whose intervals overlap are bounded together by the spectral norm
  of their residual block (Kahan), so close or repeated frequencies get one honest bound;
- quadratic (Kato-Temple) sharpening ``eps^2 / gap``, with the gap to the neighbouring
  intervals: valid when every interval holds exactly the eigenvalue of its own index,
  which is what the Sturm count (`sturm_check`) proves;
- the bound on ``mu`` becomes one on ``lambda``: ``lambda_j >= 1 / (mu_j + e)``, and the
  stored figure is relative, ``(theta_j - lambda_j) / lambda_j``.

The Sturm count is Sylvester's law of inertia: the number of negative pivots of an
``LDL'`` factorization of ``K - sigma M`` is the number of eigenvalues below ``sigma``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .errors import CertificateError
from .linalg import Factor, inertia

#: Largest relative distance of the Sturm shift above the last mode it confirms.
SIGMA_MAX_REL = 0.05

__all__ = [
    "Interior",
    "CertificateError",
    "ritz_bounds",
    "ritz_residuals",
    "RitzResiduals",
    "SturmResult",
    "cluster_end",
    "sturm_check",
    "sturm_rom",
    "certificate_summary",
]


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
        V = np.zeros_like(Y)
        A_o = np.empty((self.o.size, Y.shape[1])) if interior_block else None
        for J in _chunks(Y.shape[1], SOLVE_CHUNK):
            # column blocks: the solver's copies of a block, not of all N_r columns
            A = self.factor.solve(np.asfortranarray(Y[self.o, J]))
            if A_o is not None:
                A_o[:, J] = A
            V[self.o, J] = A
        if self.s.size:
            g = Y[self.s] + self.Psi_o.T @ Y[self.o]
            if not self.definite:
                raise CertificateError(
                    "K is singular (a free structure): certify with a shifted Interior"
                )
            a_s = sla.cho_solve(self._guyan(), g)
            V[self.o] += self.Psi_o @ a_s
            V[self.s] = a_s
        return V, A_o


#: Columns per chunk of the certificate's N x k temporaries.
CHUNK = 32
#: Right-hand sides per solve of `Interior` (PARDISO reaches its per-vector speed by
#: ~32-64; an out-of-core factor is read once per solve).
SOLVE_CHUNK = 64


def _abs_entries(A: sp.spmatrix) -> sp.csr_matrix:
    """``|A|`` entrywise; a CSR ``A`` keeps its index arrays (only the values are new)."""
    if getattr(A, "format", None) != "csr":
        return abs(sp.csr_matrix(A))
    return sp.csr_matrix((np.abs(A.data), A.indices, A.indptr), shape=A.shape, copy=False)


def _chunks(k: int, size: int | None = None) -> list[slice]:
    size = size or CHUNK
    return [slice(j, min(j + size, k)) for j in range(0, k, size)]


def _clusters(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """Runs of consecutive intervals ``[lo_j, hi_j]`` (descending in j) that overlap."""
    groups, start = [], 0
    for j in range(1, lo.size):
        if hi[j] < lo[j - 1]:  # disjoint from the run above it
            groups.append(np.arange(start, j))
            start = j
    if lo.size:
        groups.append(np.arange(start, lo.size))
    return groups


@dataclass(frozen=True)
class RitzResiduals:
    """What the bounds need of Ritz pairs (`ritz_residuals`).

    Rayleigh quotients, round-off floors and the Gram matrix of the inverted-pencil
    residuals in the ``K^-1`` norm.
    """

    theta: np.ndarray
    sigma: float
    rho: np.ndarray
    floor: np.ndarray
    G: np.ndarray


def ritz_residuals(
    theta: np.ndarray,
    X: np.ndarray,
    interior: Interior,
    MX: np.ndarray | None = None,
    V: np.ndarray | None = None,
    Phi: np.ndarray | None = None,
) -> RitzResiduals:
    """The expensive part of `ritz_bounds` (one solve per Ritz vector), to reuse.

    Parameters are those of `ritz_bounds`.

    Returns
    -------
    RitzResiduals
    """
    theta = np.asarray(theta, dtype=float)
    k = theta.size
    sigma = interior.shift
    if np.any(theta - sigma <= 0):
        raise CertificateError("a Ritz value lies below the build's shift: K is indefinite")

    def cols(J, solve=False):
        # the Ritz vectors of chunk J, M times them, and (solve) K_sigma^-1 M X
        XJ = X[:, J] if Phi is None else X @ Phi[:, J]
        MXJ = interior.M @ XJ if MX is None else MX[:, J]
        if not solve:
            return XJ, MXJ, None
        VJ = interior.solve(MXJ, interior_block=False)[0] if V is None else V[:, J]
        return XJ, MXJ, VJ

    # Column chunks: at 1e6 DOF and N_r = 100 every N x k array is 0.8 GB; the residual R
    # is the only one held whole (for its Gram matrix with D), the solves are made chunk
    # by chunk in the second pass.
    # |K - sigma M| <= |K| + |sigma| |M| entrywise: the floor from the right side is a
    # little larger (safe), and |K|, |M| share K's and M's index arrays (no copies)
    Ka, Ma = _abs_entries(interior.K), _abs_entries(interior.M)
    xMx, rho, floor = np.empty(k), np.empty(k), np.empty(k)
    R = np.empty((interior.n, k), order="F")
    for J in _chunks(k):
        XJ, MXJ, _ = cols(J)
        KX = interior.K @ XJ - sigma * MXJ
        # The quadratic bound is about the Rayleigh quotient of X; theta (from the dense
        # reduced eigen-solve) may differ from it by round-off, which is added back below.
        xMx[J] = np.einsum("ij,ij->j", XJ, MXJ)
        rho[J] = np.einsum("ij,ij->j", XJ, KX) / xMx[J]
        if np.any(rho[J] <= 0):
            raise CertificateError("a Ritz vector has no positive energy: K is indefinite")
        # Round-off floor: the energies are sums of terms up to |x|'|K||x|, so theta itself
        # is only known to a few ulps of that (dominant for low modes of stiff models).
        Xa = np.abs(XJ)
        MXa = Ma @ Xa
        KXa = Ka @ Xa + abs(sigma) * MXa
        floor[J] = (
            16
            * np.finfo(float).eps
            * (
                np.einsum("ij,ij->j", Xa, KXa) / (rho[J] * xMx[J])
                + np.einsum("ij,ij->j", Xa, MXa) / xMx[J]
            )
        )
        del Xa, MXa, KXa
        # the inverted-pencil residual x sqrt(th)
        R[:, J] = MXJ / np.sqrt(xMx[J]) - KX * (1.0 / rho[J] / np.sqrt(xMx[J]))
        del KX
    del Ka, Ma
    mu = 1.0 / rho
    G = np.empty((k, k))
    # solve-sized chunks here: an out-of-core factor is read from disk once per solve
    for J in _chunks(k, SOLVE_CHUNK):
        XJ, _, VJ = cols(J, solve=True)
        D = (VJ - XJ * mu[J]) / np.sqrt(xMx[J])  # K_sigma^-1 R: no big difference
        G[:, J] = R.T @ D
    del R
    G = 0.5 * (G + G.T) / np.sqrt(np.outer(rho, rho))
    return RitzResiduals(theta, sigma, rho, floor, G)


def ritz_bounds(
    theta: np.ndarray,
    X: np.ndarray,
    interior: Interior,
    *,
    MX: np.ndarray | None = None,
    V: np.ndarray | None = None,
    proved: tuple[int, float] | None = None,
    Phi: np.ndarray | None = None,
    residuals: RitzResiduals | None = None,
) -> dict:
    """Certified bounds of the Ritz values ``theta`` with M-orthonormal Ritz vectors ``X``.

    Parameters
    ----------
    theta : ndarray, shape (k,)
        Ritz values of ``(K, M)``, ascending, ``X' K X = diag(theta)``.
    X : ndarray, shape (N, k)
        The Ritz vectors, ``X' M X = I``.
    interior : Interior
        The ``K^-1`` operator of the build.
    MX, V : ndarray, optional
        ``M X`` and ``K_sigma^-1 M X`` if already computed.
    Phi : ndarray, shape (n, k), optional
        Then ``X`` is a basis (N x n) and the Ritz vectors are ``X @ Phi``: they are formed
        a chunk of columns at a time and never held whole (a large model's certificate).
    residuals : RitzResiduals, optional
        `ritz_residuals` of these pairs, already computed (bounds again with ``proved``
        need no new solves).
    proved : (n, sigma), optional
        A passed Sturm count: exactly n exact eigenvalues lie below ``sigma``, so the
        intervals of the lowest n Ritz values hold ``lambda_1 .. lambda_n`` and
        ``lambda_{n+1} >= sigma``. The quadratic bounds of those n then use ``sigma`` as
        the gap below them and are rigorous per index. Without it they take the gap to
        the next Ritz value's interval, which assumes that no exact mode is missing
        there (what the Sturm count would prove).

    Returns
    -------
    dict
        ``error_bound`` (relative bound of ``(theta_j - lambda_j) / lambda_j``; absolute
        ``/ theta_max`` for rigid-body modes), ``linear_bound`` (the same from the residual
        bound alone, valid without the index argument), ``lower`` (certified lower bound
        of ``lambda_j``), ``eps`` (``||s_j||_{K^-1}``), ``rigid`` (bool mask).
    """
    theta = np.asarray(theta, dtype=float)
    if theta.size == 0:
        z = np.zeros(0)
        return {"error_bound": z, "linear_bound": z, "lower": z, "eps": z, "rigid": z > 0}
    r = residuals or ritz_residuals(theta, X, interior, MX, V, Phi)
    theta, sigma, G, floor = r.theta, r.sigma, r.G, r.floor
    k = theta.size
    th = r.rho
    mu = 1.0 / th
    eps = np.sqrt(np.clip(np.diag(G), 0.0, None))
    lo, hi = mu - eps, mu + eps
    e = np.empty(k)
    e_lin = np.empty(k)
    groups = _clusters(lo, hi)
    n_pr, sig_pr = proved if proved is not None else (0, None)
    for c, idx in enumerate(groups):
        # Kahan: the block residual norm bounds every member of a cluster
        eps_c = float(np.sqrt(max(sla.eigvalsh(G[np.ix_(idx, idx)])[-1], 0.0)))
        e_lin[idx] = eps_c
        # gaps to the neighbouring clusters' intervals (mu descends as j ascends)
        up = np.inf if c == 0 else lo[groups[c - 1]].min() - mu[idx].max()
        if idx.min() < n_pr <= idx.max():
            down = -np.inf  # the proof ends inside the cluster: no gap known
        elif idx.max() == n_pr - 1:
            down = mu[idx].min() - 1.0 / (sig_pr - sigma)  # lambda_{n+1} >= sigma, proved
        elif c + 1 < len(groups):
            down = mu[idx].min() - hi[groups[c + 1]].max()
        else:
            down = -np.inf  # the highest Ritz value: nothing proves a gap below it
        gap = min(up, down)
        e[idx] = min(eps_c, eps_c**2 / gap) if gap > 0 else eps_c
    out = {}
    for key, ee in (("error_bound", e), ("linear_bound", e_lin)):
        # certified lower bound of lambda_j: from the Rayleigh quotient, less round-off
        lower = (1.0 / (mu + ee)) * (1 - floor) + sigma - np.abs(theta - sigma - th)
        absolute = theta - lower
        # where no positive lower bound is proved (rigid-body modes) the bound is absolute,
        # relative to the largest reduced eigenvalue
        rigid = lower <= 0
        rel = np.empty(k)
        rel[~rigid] = absolute[~rigid] / lower[~rigid]
        rel[rigid] = absolute[rigid] / float(np.abs(theta).max())
        out[key] = rel
        if key == "error_bound":
            out["lower"] = lower
            out["rigid"] = rigid
    out["eps"] = eps
    return out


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
        still proves the index of modes 1..m if none is missing there. It never lies in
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
    return min(mid, a + SIGMA_MAX_REL * abs(a)) if a != 0 else mid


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


def certificate_summary(
    error_bound: np.ndarray | None, refine: dict | None = None, sturm: dict | None = None
) -> str:
    """One line on the certified eigenvalue errors (and the refinement that got them).

    Parameters
    ----------
    error_bound : ndarray or None
        `partcb.rom.ReducedModel.error_bound`.
    refine : dict, optional
        ``info["refine"]`` of a refined basis (tol, steps, targets, uncertified modes).
    sturm : dict, optional
        ``info["certificate"]["sturm"]``: a failed count withdraws the per-mode claim.
    """
    if error_bound is None or len(error_bound) == 0:
        return "no certificate (the method or the file has none)"
    eb = np.asarray(error_bound)
    if sturm is not None and not sturm["passed"]:
        res = SturmResult.from_dict(sturm)
        return (
            f"NOT certified per mode: the Sturm count finds {res.n_missing} exact mode(s) "
            f"below {np.sqrt(max(res.sigma, 0)) / (2 * np.pi):.4g} Hz missing from the ROM; "
            f"the bounds ({eb.max():.1e} at most) hold only for the nearest exact eigenvalue"
        )
    if refine is None:
        k = min(10, eb.size)
        return (
            f"certified eigenvalue error (paper's basis, not refined): lowest {k} <= "
            f"{eb[:k].max():.1e}, all {eb.size} <= {eb.max():.1e}"
        )
    n, tol = refine["n_target"], refine["tol"]
    head = f"refined in {refine['steps']} steps: "
    if n == 0:  # no modal columns (no modes kept): nothing was refined
        head += "no modal columns to refine"
    elif refine["converged"]:
        head += f"lowest {n} modes certified <= {tol:.0e} (largest bound {eb[:n].max():.1e})"
    else:
        bad = refine["uncertified_modes"]
        head += (
            f"NOT all certified after the step limit: {len(bad)} of the lowest {n} modes "
            f"above {tol:.0e} (modes {', '.join(map(str, bad[:10]))}"
            + (" ...)" if len(bad) > 10 else ")")
            + f", largest bound {eb[:n].max():.1e}"
        )
    return head + f"; all {eb.size}: <= {eb.max():.1e}"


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
