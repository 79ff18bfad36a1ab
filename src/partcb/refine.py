"""Refinement of the partitioned basis to a stated accuracy, reusing the ``K_oo`` factor.

The constraint columns ``Psi = [Psi_o; I]`` of the partitioned basis span the static
response to loads at the retained DOF, so for any vector x the inverse iteration
``K^-1 M x`` lies in ``span{[K_oo^-1 (M x)_o; 0]} + span(Psi)``. Block Krylov iteration on
the full pencil therefore needs nothing but solves with the ``K_oo`` factor the build
already holds: the new block is ``W = K_oo^-1 (M X)_o`` for the current Ritz vectors X,
Rayleigh-Ritz runs over the accumulated space plus ``Psi``, and the lowest ``n_q`` Ritz
vectors, less their ``Psi`` part, replace the modal columns. ``T[s, q] = 0`` and
``T[s, s] = I`` stay, so the retained DOF stay physical and the static response at them
stays exact; N_r does not change. The lowest ``n_q`` Ritz pairs of the accumulated space
are exactly Ritz pairs of the refined basis (it contains them and is contained in it), so
the certificates computed during the iteration (`partcb.certify.ritz_bounds`) hold for
the refined reduced model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .certify import Interior, ritz_bounds

__all__ = [
    "RefineResult",
    "refine_basis",
    "target_count",
    "DEFAULT_MAX_STEPS",
]

#: Most Krylov steps when a tolerance is asked for.
DEFAULT_MAX_STEPS = 8

#: A new direction whose norm falls below this fraction after orthogonalisation is dropped.
DROP_RTOL = 1e-8


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What the refinement did.

    Attributes
    ----------
    T : ndarray, shape (N, N_r)
        The refined basis (same column layout as the input basis).
    steps : int
        Krylov steps taken.
    history : list of float
        Largest bound over the target modes before each step and after the last.
    bounds : ndarray
        Relative bounds of the lowest Ritz values at the end (targets first).
    n_target : int
        Modes the tolerance applies to.
    certified : ndarray of bool, shape (n_target,)
        Which target modes reached the tolerance.
    subspace_dim : int
        Size of the accumulated Krylov space (without ``Psi``).
    """

    T: np.ndarray
    steps: int
    history: list = field(default_factory=list)
    bounds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_target: int = 0
    certified: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    subspace_dim: int = 0

    @property
    def converged(self) -> bool:
        """True if every target mode is certified to the tolerance."""
        return bool(np.all(self.certified))

    def to_dict(self) -> dict:
        """JSON-serialisable summary."""
        return {
            "steps": self.steps,
            "history": [float(h) for h in self.history],
            "n_target": self.n_target,
            "converged": self.converged,
            "uncertified_modes": [int(j) + 1 for j in np.flatnonzero(~self.certified)],
            "subspace_dim": self.subspace_dim,
        }


def target_count(theta: np.ndarray, n_q: int, cutoff: float | None) -> int:
    """Modes a tolerance applies to: the Ritz values at or below the cut-off.

    At most ``n_q - max(2, n_q // 5)`` (at least one where there are modal columns): the
    modal columns above the targets are their guard. The quadratic bound of the highest
    target takes its gap from the next Ritz value, which is only a converging
    approximation of the next exact mode if it too lies in the modal columns' reach
    (on the paper's truss with all 30 columns as targets, the Sturm count found the next
    exact mode missing below the 30th).
    """
    if n_q == 0:
        return 0
    cap = max(1, n_q - max(2, n_q // 5))
    if cutoff is None:
        return cap
    return int(min(max(np.sum(theta <= cutoff), 1), cap))


def _small_eigh(K: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense generalized eigen-solve of a projected pencil, on one BLAS thread.

    Projected pencils are a few hundred wide: threads gain nothing there, and OpenBLAS's
    spinning threads on a busy 2-core machine made a 450 x 450 solve 30x slower.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return sla.eigh(0.5 * (K + K.T), 0.5 * (M + M.T))


def _svqb(W: np.ndarray) -> np.ndarray:
    """``P`` with ``W P`` orthonormal, spanning ``W`` less its dependent directions (SVQB).

    The eigen-decomposition of the small Gram matrix does it with matrix products only
    (Householder QR ran 10x slower on tall blocks here) and drops the directions whose
    singular value falls below ``DROP_RTOL`` of the largest.
    """
    from threadpoolctl import threadpool_limits

    nrm = np.linalg.norm(W, axis=0)
    scale = np.where(nrm > 0, 1.0 / np.where(nrm > 0, nrm, 1.0), 0.0)
    G = (W.T @ W) * np.outer(scale, scale)
    with threadpool_limits(limits=1, user_api="blas"):  # small and dense: see _small_eigh
        d, V = np.linalg.eigh(G)
    keep = d > (DROP_RTOL**2) * max(float(d.max(initial=0.0)), 1e-300) * W.shape[1]
    return scale[:, None] * (V[:, keep] / np.sqrt(d[keep]))


def _orthonormalise(W: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Columns spanning ``W`` less ``span(S)`` (``S`` orthonormal), orthonormal to both.

    Block classical Gram-Schmidt twice ("twice is enough"), dropping the columns that lost
    more than ``1 / DROP_RTOL`` of their norm (they were in ``span(S)`` and are round-off
    now), then `_svqb`; repeated while the result is not orthogonal to ``S`` to round-off
    (the new directions of a converging iteration are mostly in ``span(S)``, and
    normalising what is left magnifies any remainder of it).
    """
    for _ in range(3):
        nrm0 = np.linalg.norm(W, axis=0)
        for _ in range(2):
            W = W - S @ (S.T @ W)
        W = W[:, np.linalg.norm(W, axis=0) > DROP_RTOL * np.maximum(nrm0, 1e-300)]
        if W.shape[1] == 0:
            break
        W = W @ _svqb(W)
        if np.abs(S.T @ W).max(initial=0.0) < 1e-12:
            break
    return W


def refine_basis(
    T: np.ndarray,
    q_cols: np.ndarray,
    fixed_cols: np.ndarray,
    interior: Interior,
    solve_oo: Callable[[np.ndarray], np.ndarray],
    *,
    tol: float,
    n_target: int | None = None,
    cutoff: float | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    block: int | None = None,
    max_dim: int | None = None,
    refine_progress: Callable[[int, float], None] | None = None,
    blocks: tuple[sp.spmatrix, sp.spmatrix] | None = None,
    overwrite_T: bool = False,
) -> RefineResult:
    """Block Krylov refinement of the modal columns of a partitioned basis.

    Parameters
    ----------
    T : ndarray, shape (N, N_r)
        The basis of `partcb.reduction.partitioned_basis`.
    q_cols : ndarray of int
        Its modal columns (zero on the retained DOF): the ones refined.
    fixed_cols : ndarray of int
        Its constraint columns and rigid-body null-space columns: kept as they are.
    interior : Interior
        ``K^-1`` through the build's factor (for the certificates).
    solve_oo : callable
        ``K_oo^-1`` of an o-space block as the build solves it (the pseudo-inverse with
        inertia relief for a free-free structure).
    tol : float
        Certified relative eigenvalue error to reach.
    n_target : int, optional
        The lowest ``n_target`` modes must reach the tolerance (at most ``len(q_cols)``).
    cutoff : float, optional
        Without ``n_target``: the modes whose first Ritz value is at or below this
        ``omega^2`` (the mode budget's cut-off) are the target; without either, all the
        ``len(q_cols)`` kept ones.
    max_steps : int
        Most Krylov steps.
    block : int, optional
        Lowest Ritz vectors expanded per step (default: the targets and a guard band of
        half as many above them, at most ``len(q_cols)``); the certified ones among them
        are locked: they stay in the space but are not expanded again.
    max_dim : int, optional
        Most vectors the accumulated space holds (default ``4 len(q_cols) + 32``; never
        fewer than ``len(q_cols)`` plus one block): beyond, it is restarted from its
        lowest Ritz vectors (thick restart), so the memory stays at a few times that of T.
    refine_progress : callable, optional
        Called as ``refine_progress(step, largest_bound)`` after each step.
    blocks : (K_oo, M_oo), optional
        The build's interior blocks of K and M, if it holds them (else they are sliced
        again: two more copies of the matrices).
    overwrite_T : bool
        Write the refined columns into ``T`` itself instead of a copy (a large model's
        build, which discards the unrefined basis, saves one N x N_r array).

    Returns
    -------
    RefineResult
    """
    o = interior.o
    n_q = int(q_cols.size)
    if n_q == 0:
        return RefineResult(T, 0)
    K, M = interior.K, interior.M
    K_oo, M_oo = blocks if blocks is not None else (K[o][:, o], M[o][:, o])
    Fx = T[:, fixed_cols]  # N x f: Psi and the rigid-body null space, never changed
    KF, MF = K @ Fx, M @ Fx
    KFF, MFF = Fx.T @ KF, Fx.T @ MF
    cap = max_dim or 4 * n_q + 32
    # the space lives in one column-major buffer: growing it adds columns in place
    # (np.hstack copied the whole space each step, twice its size at the peak), and the
    # pages of columns never reached are never touched, so never resident. A restart keeps
    # at most max(n_q, cap - block) columns and a block is at most n_q wide.
    buf = np.empty((o.size, max(cap, 2 * n_q)), order="F")
    U = T[np.ix_(o, q_cols)]
    P = _svqb(U)
    np.matmul(U, P, out=buf[:, : P.shape[1]])
    del U
    S = buf[:, : P.shape[1]]
    KS = K_oo @ S
    KSS, MSS = S.T @ KS, S.T @ (M_oo @ S)
    del KS
    KSF, MSF = S.T @ KF[o], S.T @ MF[o]
    history: list[float] = []
    steps = 0
    while True:
        m = S.shape[1]
        KB = np.block([[KSS, KSF], [KSF.T, KFF]])
        MB = np.block([[MSS, MSF], [MSF.T, MFF]])
        theta, Y = _small_eigh(KB, MB)
        if n_target is None:
            n_target = target_count(theta, n_q, cutoff)
        n_target = int(min(max(n_target, 1), n_q))
        if block is None:  # the targets and a guard band above them, at most the kept ones
            block = n_target + max(8, n_target // 2)
        n_exp = int(min(max(block, n_target), n_q, theta.size))
        # Ritz vectors to expand, and one more than the targets (the gap of the last)
        k = min(max(n_exp, n_target + 1), theta.size)
        X = np.zeros((K.shape[0], k))
        X[o] = S @ Y[:m, :k]
        X += Fx @ Y[m:, :k]
        MX = M @ X
        V, A_o = interior.solve(MX)
        b = ritz_bounds(theta[:k], X, interior, MX=MX, V=V)
        bound = b["error_bound"]
        worst = float(bound[:n_target].max())
        history.append(worst)
        if refine_progress is not None:
            refine_progress(steps, worst)
        if worst <= tol or steps >= max_steps:
            break
        # lock what is certified: expand only the kept Ritz vectors still above tol
        todo = np.flatnonzero((bound[:n_exp] > tol) & ~b["rigid"][:n_exp])
        if interior.shift == 0.0:
            W = A_o[:, todo]  # K_oo^-1 (M X)_o, already computed by the certificate
        else:  # the shifted factor's solve is not K_oo^-1: K_oo W = (M X)_o needs this one
            W = solve_oo(np.asfortranarray(MX[o][:, todo]))
        W = _orthonormalise(W, S)
        if W.shape[1] == 0:
            break  # the space is invariant: nothing new to add
        if m + W.shape[1] > cap:
            # thick restart: keep the lowest Ritz vectors' S parts (W is orthogonal to the
            # old span, so to theirs too); the projections follow by small products
            Z = Y[:m, : max(n_q, min(m, cap - W.shape[1]))]
            Z = Z @ _svqb(S @ Z)
            buf[:, : Z.shape[1]] = S @ Z
            S = buf[:, : Z.shape[1]]
            KSS, MSS, KSF, MSF = Z.T @ KSS @ Z, Z.T @ MSS @ Z, Z.T @ KSF, Z.T @ MSF
        KW, MW = K_oo @ W, M_oo @ W
        KSW, MSW = S.T @ KW, S.T @ MW
        KSS = np.block([[KSS, KSW], [KSW.T, W.T @ KW]])
        MSS = np.block([[MSS, MSW], [MSW.T, W.T @ MW]])
        KSF = np.vstack([KSF, W.T @ KF[o]])
        MSF = np.vstack([MSF, W.T @ MF[o]])
        m = S.shape[1]
        buf[:, m : m + W.shape[1]] = W
        S = buf[:, : m + W.shape[1]]
        steps += 1
    if steps == 0:
        # certified (or invariant) on the basis as given: keep its columns. The lowest
        # Ritz vectors less their Psi part span the same space, but can be far worse
        # conditioned (with every mode kept, cond(T'MT) went from 5e5 to 3e13 and the top
        # reduced eigenvalues lost 1e-4 of their accuracy)
        ok = bound[:n_target] <= tol
        return RefineResult(T, 0, history, bound, n_target, ok, int(S.shape[1]))
    Q = _modal_part(S, Y[:m], n_q, M_oo)
    n_space = int(S.shape[1])
    del S, buf
    T_new = T if overwrite_T else T.copy()
    T_new[np.ix_(o, q_cols)] = Q
    ok = bound[:n_target] <= tol
    return RefineResult(T_new, steps, history, bound, n_target, ok, n_space)


def _modal_part(S: np.ndarray, Y_S: np.ndarray, n_q: int, M_oo) -> np.ndarray:
    """The lowest n_q Ritz vectors less their ``Psi`` / null-space part, M-normalised.

    That part is zero on the retained DOF, so ``T[s, q] = 0`` holds. A Ritz vector that
    lies (almost) in the span of ``Psi`` adds nothing to it and is passed over for the
    next one, so the basis keeps full rank.
    """
    cand = S @ Y_S[:, :n_q]
    # the M-Gram matrix in column chunks: M_oo @ cand whole would be one more N x n_q
    Gm = np.empty((n_q, n_q))
    for j in range(0, n_q, 16):
        Gm[:, j : j + 16] = cand.T @ (M_oo @ cand[:, j : j + 16])
    nrm = np.sqrt(np.maximum(np.diag(Gm), 0.0))
    if np.all(nrm > 0) and np.linalg.eigvalsh(Gm / np.outer(nrm, nrm))[0] > 1e-12:
        cand /= nrm
        return cand  # the usual case: the lowest n_q are independent
    cand = S @ Y_S
    nrm = np.sqrt(np.einsum("ij,ij->j", cand, M_oo @ cand))
    chosen: list[int] = []
    Qe = np.zeros((S.shape[0], 0))
    for j in range(cand.shape[1]):
        if len(chosen) == n_q:
            break
        if nrm[j] == 0:
            continue
        v = cand[:, j] - Qe @ (Qe.T @ cand[:, j])
        if np.linalg.norm(v) > 1e-8 * np.linalg.norm(cand[:, j]):
            chosen.append(j)
            Qe = np.hstack([Qe, (v / np.linalg.norm(v))[:, None]])
    Q = cand[:, chosen] / nrm[chosen]
    if Q.shape[1] < n_q:  # cannot happen for a basis of full rank; keep the shape honest
        raise ArithmeticError("the refined modal columns lost rank")
    return Q
