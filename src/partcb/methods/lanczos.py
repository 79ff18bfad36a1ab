"""The global-mode start of the default path: modal columns without fixed-interface modes.

`lanczos_columns` (``start="lanczos"``) fills the modal columns with the lowest modes of
the full pencil, by ARPACK or, for many modes, the block solver of
`partcb.linalg.blockeig`, or by spectrum slicing; `krylov_start` (``start="krylov"``)
is the random start block of the block Krylov refinement.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from ..certify import Interior
from ..errors import ModelError, SingularMatrixError
from ..linalg import (
    dense_modes,
    dense_one_thread,
    dense_threads,
    eigen,
    factorize,
)
from ..model import StructuralModel
from ..partition import Partition
from .subdomains import SubdomainModes

__all__ = [
    "KRYLOV_SEED",
    "krylov_start",
    "LANCZOS_TOL_FACTOR",
    "lanczos_columns",
    "BLOCK_EIG_MIN",
    "uses_block",
    "block_modes",
    "SLICE_MODES",
    "slices",
    "sliced_modes",
]


#: Seed of the Krylov start block (deterministic bases).
KRYLOV_SEED = 0


def krylov_start(
    partition: Partition, is_s: np.ndarray, n_modes: Sequence[int], tol, n_target, start: str
) -> list[SubdomainModes]:
    """The one subdomain's start block ``G`` (in ``Phi``) for ``start="krylov"``."""
    if partition.n_subdomains != 1:
        raise ModelError(f"start={start!r} needs one subdomain (the whole model)")
    if not tol or not n_target:
        raise ModelError(f"start={start!r} needs a tolerance and a number of target modes")
    d = partition.dofs(0)
    o, s = d[~is_s[d]], d[is_s[d]]
    n_q = int(n_modes[0])
    if not 0 < n_q <= o.size:
        raise ModelError(f"start={start!r}: cannot start {n_q} columns on {o.size} DOF")
    if start == "lanczos":  # no start block: `lanczos_columns` fills the columns
        return [SubdomainModes(0, o, s, np.zeros(0), np.zeros((o.size, n_q)))]
    G = np.random.default_rng(KRYLOV_SEED).standard_normal((o.size, n_q))
    return [SubdomainModes(0, o, s, np.zeros(0), G)]


#: ARPACK's tolerance on the default path: ``LANCZOS_TOL_FACTOR * sqrt(tol)``. The
#: certified eigenvalue error is quadratic in the residual (Kato-Temple), so a residual
#: of sqrt(tol) / 100 relative to the eigenvalue leaves a wide margin; ARPACK's default
#: (machine precision) took 13-17% more solves at 24 and 210 modes of the 1e4 lattice.
LANCZOS_TOL_FACTOR = 1e-2


def lanczos_columns(
    model: StructuralModel,
    interior: Interior,
    n_q: int,
    psi_cols: np.ndarray,
    T: np.ndarray,
    tol: float,
    solver: str = "auto",
    n_target: int | None = None,
) -> np.ndarray:
    """Modal columns of ``start="lanczos"``: the lowest ``n_q`` modes less their ``Psi`` part.

    ARPACK's shift-invert Lanczos on ``(K, M)`` at ``sigma = 0`` (the certificate's mass
    shift where K is singular) with ``OPinv = K^-1``
    through the ``K_oo`` factor (`Interior.solve`: no factor of K), a fixed start vector,
    a tolerance of ``LANCZOS_TOL_FACTOR * sqrt(tol)``. Each mode ``x`` enters as
    ``x_o - Psi_o x_s``, which vanishes on the retained DOF: ``span(T)`` holds the modes.
    With ``n_target`` the block solver also stops as soon as the lowest ``n_target``
    modes' certificate bounds are within ``BOUND_TOL_FACTOR * tol``.
    """
    import scipy.sparse.linalg as spla

    N = interior.n

    def op(y):
        return interior.solve(y, interior_block=False)[0]

    v0 = np.ones(N) / np.sqrt(N)  # deterministic, as `lowest_modes`
    OPinv = spla.LinearOperator((N, N), matvec=op, dtype=float)
    # sigma: the certificate's shift (the mass shift of a singular K), whose inverse
    # `Interior.solve` applies
    sig = interior.shift
    if N <= eigen.DENSE_EIG_MAX or n_q >= N - 1:  # small: ARPACK cannot, dense is exact
        X = dense_modes(model.K.toarray(), model.M.toarray(), n_q, name="K")[1]
    else:
        a_tol = LANCZOS_TOL_FACTOR * np.sqrt(tol)
        X = None
        n_sl = slices(n_q) if sig == 0.0 else 1
        if n_sl > 1:
            X = sliced_modes(model, OPinv, n_q, a_tol, n_sl, v0, solver)
        if X is None and uses_block(n_q):
            bound = (n_target, BOUND_TOL_FACTOR * tol) if n_target and tol else None
            X = block_modes(interior, model.M, n_q, a_tol, bound)
        if X is None:  # one run (or the slices could not prove their count)
            with dense_one_thread():
                w, X = spla.eigsh(model.K, k=n_q, M=model.M, sigma=sig, OPinv=OPinv,
                                  v0=v0, tol=a_tol, ncv=arpack_ncv(n_q, N))  # fmt: skip
            X = X[:, np.argsort(w)]
    o, s = interior.o, interior.s
    Xs, Q = X[s], X[o]
    del X  # one N x n_q array at a time
    if s.size:
        Q -= T[np.ix_(o, psi_cols)] @ Xs
    Q /= np.linalg.norm(Q, axis=0)
    return Q


def arpack_ncv(n_q: int, n: int) -> int:
    """ARPACK's basis size for ``n_q`` modes: ``n_q + max(16, n_q // 2)``, at most scipy's.

    scipy's default, ``2 n_q + 1`` (at least 20), restarts seldom but each step
    reorthogonalises against the whole basis; the few dozen modes ARPACK finds on the
    default path (`uses_block`) need fewer solves with a smaller one. 1e4 lattice, 24
    modes, alternated: 81 solves in 0.134-0.138 s with 40 against 89 in 0.149-0.158 s
    with 49 (36: 0.142-0.147 s, 44: 0.139-0.149 s).
    """
    return int(min(max(2 * n_q + 1, 20), n_q + max(16, n_q // 2), n - 1))


#: Modal columns from which the Lanczos start solves by blocks (`block_modes`) instead
#: of ARPACK, on any model. ARPACK reorthogonalises with one vector at a time
#: (memory-bound) and solves one right-hand side per step; the block method solves a
#: block at once (13 ms a column in blocks of 28 against 52 ms alone on the 1e5 lattice),
#: orthogonalises by matrix products and stops on the targets' bounds, but solves
#: 1.5-3x as many columns. 1e5 lattice, 24 modes, the build's Lanczos stage: ARPACK
#: 5.2-5.5 s (76-89 solves), blocks of 8 4.1-4.3 s (18 calls); 1e4 lattice, in the build
#: (runs alternated, the fastest of three each): 24 modes 0.43-0.47 s against ARPACK's
#: 0.50-0.57 s, 16 modes 0.38 against 0.40 s; 3e3 DOF, 24 modes, 0.145-0.147 s against
#: 0.159-0.161 s; 104 modes at 1e4 1.18 s (blocks of 16) against ARPACK's 2.34 s.
BLOCK_EIG_MIN = 16


def uses_block(n_q: int) -> bool:
    """Whether ``n_q`` modes are found by blocks (else ARPACK)."""
    return n_q >= BLOCK_EIG_MIN


#: The block method's tolerance relative to ARPACK's (`block_modes`).
BLOCK_TOL_FACTOR = 0.1
#: The block method's bound on the targets relative to the certificate's ``tol``. The
#: certificate bounds the ROM's own Ritz pairs (the block's Ritz vectors with the static
#: modes beside them) from their own residuals, not from the Krylov relation; on the
#: lattices its bounds came out equal to the block method's estimate at the stop (1e5,
#: 24 modes: 1.27e-9 both; 1e4, 204 and 504 modes: 1.25e-7 and 2.31e-7 both), so half
#: of ``tol`` leaves room for a difference without a refinement step.
BOUND_TOL_FACTOR = 0.5


def block_modes(
    interior: Interior, M, n_q: int, a_tol: float, bound: tuple[int, float] | None = None
) -> np.ndarray | None:
    """The lowest ``n_q`` modes by `partcb.linalg.blockeig.block_eigsh`, or None.

    ``bound = (n_target, bound_tol)``: the block solver also stops once the lowest
    ``n_target`` pairs' bounds, as the certificate computes them, are within
    ``bound_tol`` (`block_eigsh`'s ``bound``).

    The block solve is `Interior.solve` (the ``K_oo`` factor and the Guyan system on the
    retained DOF, at the certificate's shift); None if the restarts run out (ARPACK then
    takes over) or if the space is too small for the block basis.
    """
    from ..linalg.blockeig import BlockEigNoConvergence, block_eigsh, fits

    if not fits(interior.n, n_q):
        return None

    def solve(Y):
        return interior.solve(Y, interior_block=False)[0]

    try:
        with dense_threads(n_q):
            # a tenth of ARPACK's tolerance: ARPACK stops at a restart, with most pairs far
            # below its tol; the block method stops as soon as the last pair is at tol,
            # which left a certificate above 1e-6 at 200 modes of the 1e5 lattice (one
            # refinement step, 52 s) where ARPACK's pairs needed none
            r = block_eigsh(solve, M, n_q, sigma=interior.shift, tol=BLOCK_TOL_FACTOR * a_tol,
                            bound=bound and (*bound, interior.K))  # fmt: skip
    except BlockEigNoConvergence:
        return None
    return r.X


#: Modes per spectrum slice of the Lanczos start (`slices`); below twice this, one run.
#: Off by default: at 1e4 DOF and 500 modes four slices of 150 took 75.8 s against
#: 70.0 s for one run (same benchmark, shared machine) and 8% more memory.
SLICE_MODES = 10**9


def slices(n_q: int) -> int:
    """Spectrum slices for ``n_q`` modes: one per `SLICE_MODES` (one run below 2x that).

    ARPACK's work for k modes grows like k^2 (it reorthogonalises ~2k Lanczos vectors,
    memory-bound); s slices of k/s modes each cost one more LDL' factorization apiece.
    """
    return 1 if n_q < 2 * SLICE_MODES else int(np.ceil(n_q / SLICE_MODES))


def sliced_modes(model, OPinv0, n_q: int, a_tol: float, n_sl: int, v0, solver: str):
    """The lowest ``n_q`` modes by spectrum slicing, every slice's count proved, or None.

    The first slice is the lowest ``m = n_q / n_sl + 10`` modes at ``sigma = 0`` (the
    ``K_oo`` factor's ``K^-1``). Each next shift is placed by a power-law fit of the
    eigenvalues found, ``K - sigma M`` is factored (LDL', whose inertia counts the exact
    modes below sigma, Sylvester) and ARPACK finds the ``m`` modes nearest it. A slice
    whose new modes below sigma fall short of the count (a copy of a multiple eigenvalue
    that Lanczos missed, or a gap between slices) is searched again with the modes found
    deflated; if the count still fails, None (the caller runs one Lanczos instead).
    """
    import scipy.sparse.linalg as spla

    K, M = model.K, model.M
    N = K.shape[0]
    m = int(np.ceil(n_q / n_sl)) + 10
    w, X = spla.eigsh(K, k=m, M=M, sigma=0.0, OPinv=OPinv0, v0=v0, tol=a_tol)
    order = np.argsort(w)
    W, V = [w[order]], [X[:, order]]
    count = m  # the lowest m, all of them (K - 0 M is positive definite)
    while count < n_q:
        found = np.concatenate(W)
        i = np.arange(1, found.size + 1)
        h = found.size // 2
        beta, log_a = np.polyfit(np.log(i[h:]), np.log(found[h:]), 1)
        # a third of the slice below its shift: the density grows with the frequency, so
        # the m nearest modes reach less far below sigma than above
        sigma = float(np.exp(log_a) * (count + m / 3) ** beta)
        try:
            G = factorize(sp.csr_matrix(K - sigma * M), solver=solver, name="K - sigma M",
                          definite=False)  # fmt: skip
        except SingularMatrixError:
            return None  # sigma on an eigenvalue
        n_below = G.stats.get("n_neg")
        if n_below is None or G.stats.get("n_perturbed"):
            return None  # no inertia from this back end, or a perturbed one: no proof
        top = float(found[-1])
        w, X = spla.eigsh(K, k=m, M=M, sigma=sigma, OPinv=G.linear_operator(), v0=v0,
                          tol=a_tol)  # fmt: skip
        new = w > top * (1 + 1e-9)
        W_new, V_new = w[new], X[:, new]
        missing = n_below - count - int(np.sum(W_new < sigma))
        if 0 < missing <= m // 2:
            # search again with every mode found so far deflated (M-orthogonal projection)
            Y = np.hstack([*V, V_new])
            MY = M @ Y

            def op(y, G=G, Y=Y, MY=MY):
                z = G.solve(y - MY @ (Y.T @ y))
                return z - Y @ (MY.T @ z)

            P = spla.LinearOperator((N, N), matvec=op, dtype=float)
            w2, X2 = spla.eigsh(K, k=missing + 2, M=M, sigma=sigma, OPinv=P, v0=v0,
                                tol=a_tol)  # fmt: skip
            keep = (w2 > top * (1 + 1e-9)) & (w2 < sigma)
            W_new = np.concatenate([W_new, w2[keep]])
            V_new = np.hstack([V_new, X2[:, keep]])
            missing = n_below - count - int(np.sum(W_new < sigma))
        del G
        if missing != 0:
            return None
        order = np.argsort(W_new)
        W.append(W_new[order])
        V.append(V_new[:, order])
        count = n_below + int(np.sum(W_new >= sigma))
    w = np.concatenate(W)
    X = np.hstack(V)
    order = np.argsort(w)[:n_q]
    return X[:, order]
