"""Block shift-invert Krylov-Schur: the eigenpairs of ``K x = lambda M x`` nearest above a shift.

The operator is ``A = (K - sigma M)^-1 M``, self-adjoint in the M inner product, applied
to a block of ``b`` vectors per factor solve (a sparse factor solves many right-hand
sides at a lower cost per column than one, `partcb.linalg.Factor.solve`). Its largest
eigenvalues ``theta = 1 / (lambda - sigma)`` are the eigenvalues ``lambda`` just above
``sigma``: for ``sigma`` below the spectrum (``0`` for a positive definite K, a negative
mass shift for a singular one) the lowest.

The method is block Lanczos with full M-reorthogonalisation (classical Gram-Schmidt:
twice against the blocks the recurrence couples, once against the rest unless the DGKS
test asks for a second pass, `_orthogonalise`), the projected matrix kept whole (so the
restarted basis needs no tridiagonal form) and a thick restart on the Ritz vectors of
the largest ``theta`` (the Krylov-Schur restart of Stewart, SIAM J. Matrix Anal. Appl.
23, 2001; block form as in Zhou & Saad, SIAM J. Matrix Anal. Appl. 29, 2008). A Ritz
pair ``(theta, y)`` has the residual ``A y - theta y = W R s_b`` (``W`` the next block,
``s_b`` the last block's rows of the Ritz vector's coordinates), known without a solve;
it converges when that is at most ``tol * theta`` in the M norm, the criterion of
ARPACK's ``tol``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ..errors import PartcbError
from .spectrum import gap_bounds, residual_clusters

__all__ = ["BlockEigResult", "BlockEigNoConvergence", "block_eigsh", "default_block", "fits"]

#: Right-hand sides per block solve: MKL PARDISO's time per column on the 1e5 lattice
#: falls from 36 ms (one) to 16 ms (32) and 13 ms (128).
BLOCK = 32
#: Seed of the start block (deterministic results).
SEED = 0
#: A direction of a new block whose M-norm falls below this (relative to the block's
#: largest) after orthogonalisation is an invariant subspace: a random one replaces it.
RANK_RTOL = 1e-10


class BlockEigNoConvergence(PartcbError, ArithmeticError):
    """The restarts ran out; ``result`` holds the pairs with their residuals so far."""

    def __init__(self, message: str, result: BlockEigResult) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class BlockEigResult:
    """The eigenpairs of `block_eigsh` and what they cost.

    Attributes
    ----------
    omega2 : ndarray, shape (k,)
        Eigenvalues ``lambda``, ascending.
    X : ndarray, shape (N, k)
        Their eigenvectors, M-orthonormal (``X' M X = I``).
    residual : ndarray, shape (k,)
        ``||A x - theta x||_M / theta`` of each pair (the convergence criterion).
    n_calls : int
        Calls of the solve operator.
    n_columns : int
        Right-hand sides solved in all (the solve work).
    n_restarts : int
        Thick restarts made.
    """

    omega2: np.ndarray
    X: np.ndarray
    residual: np.ndarray
    n_calls: int
    n_columns: int
    n_restarts: int


def default_block(k: int) -> int:
    """The block size for ``k`` eigenpairs: 8 below 40 pairs, 16 below 300, else `BLOCK`.

    A wider block solves more columns per pair and holds a bigger basis (its dense
    work); a narrower one makes more solve calls and, for many pairs, more restarts.
    1e5 lattice, wall s (`benchmarks/blockeig.py --block`), blocks of 8/12/16/24 at 24
    pairs: 4.1/4.1/4.5/4.9; 16/32 at 54 pairs: 7.4/8.0; at 104: 11.3/11.6; at 204:
    18.8/19.4; at 504: 66.8/48.3 (97 against 52 solve calls). 1e4 at 204: 2.1/2.3.
    """
    return int(min(max(4, k), 8 if k < 40 else 16 if k < 300 else BLOCK))


def block_eigsh(
    solve: Callable[[np.ndarray], np.ndarray],
    M: sp.spmatrix | np.ndarray,
    k: int,
    *,
    sigma: float = 0.0,
    tol: float = 1e-12,
    block: int | None = None,
    max_dim: int | None = None,
    max_restarts: int = 200,
    seed: int = SEED,
    bound: tuple[int, float, sp.spmatrix] | None = None,
) -> BlockEigResult:
    """The ``k`` eigenpairs of ``K x = lambda M x`` nearest above ``sigma``, by block solves.

    Parameters
    ----------
    solve : callable
        ``Y -> (K - sigma M)^-1 Y`` for a block ``Y`` of shape (N, b), in one call.
    M : sparse or dense matrix, shape (N, N)
        The mass matrix, symmetric positive definite.
    k : int
        Number of eigenpairs.
    sigma : float
        The shift ``solve`` was factored at; below the wanted eigenvalues.
    tol : float
        Relative residual ``||A x - theta x||_M <= tol * theta`` of every pair, with
        ``A = (K - sigma M)^-1 M`` and ``theta = 1 / (lambda - sigma)`` (ARPACK's ``tol``).
        The eigenvalue error is of the order of the residual squared over the gap.
    block : int, optional
        Right-hand sides per solve (default `default_block`).
    max_dim : int, optional
        Basis columns before a thick restart (default ``2 k + 2 block``, rounded up to a
        multiple of ``block``).
    max_restarts : int
        Restarts before `BlockEigNoConvergence`.
    seed : int
        Seed of the random start block.
    bound : (n, bound_tol, K), optional
        Also stop once the lowest ``n`` pairs' error bounds, as the certificate will
        compute them (`partcb.linalg.spectrum.gap_bounds`: Kahan per cluster, Kato-Temple
        with the gap to the neighbouring intervals, residuals in the ``K - sigma M``
        energy norm), are at most ``bound_tol`` relative. The pairs above ``n`` (a
        guard) then need only be good enough for the gap below the ``n``-th.

    Returns
    -------
    BlockEigResult

    Raises
    ------
    ValueError
        If the space (N) is too small for ``k`` pairs with this block and basis.
    BlockEigNoConvergence
        If ``max_restarts`` restarts leave a pair above ``tol``.
    """
    N = M.shape[0]
    M = _lumped(M)
    b, m_max = _sizes(k, block, max_dim)
    if not fits(N, k, block, max_dim):
        raise ValueError(
            f"block_eigsh: {k} pairs with block {b} need a basis of {m_max} + {b} columns, "
            f"the space has {N}: use a dense eigen-solver"
        )
    rng = np.random.default_rng(seed)
    # the basis as the transpose of a C-ordered buffer: its first k columns are the
    # buffer's head, which `ndarray.resize` keeps in place at the end (no copy of X)
    Vt = np.empty((m_max + b, N))
    V = Vt.T
    H = np.zeros((m_max + b, m_max + b))
    V[:, :b], _, MV = _m_orthonormalise(rng.standard_normal((N, b)), M, V[:, :0], rng)
    calls = columns = restarts = since = 0
    every = 1 + k // (4 * b)
    j = 0  # the block V[:, j:j+b] is the one expanded next
    lo = 0  # A V[:, j:j+b] couples to V[:, lo:j+b] only, in exact arithmetic
    while True:
        W = np.asfortranarray(solve(MV))
        calls, columns = calls + 1, columns + b
        m = j + b
        Vm = V[:, :m]
        h = _orthogonalise(W, M, V, lo, m)
        W, R, MV = _m_orthonormalise(W, M, Vm, rng)
        H[:m, j:m] = h
        H[j:m, :m] = h.T
        full = m + b > m_max
        since += 1
        if not full and (m < k + b or since < every):
            # the projected eigen-solve is the dense cost that grows with m: convergence
            # is checked every `every` blocks, and always before a restart
            _extend(V, H, W, R, j, m, b)
            lo, j = j, m
            continue
        since = 0
        p = _kept(k, m, b) if full else k
        theta, S = _top_pairs(H[:m, :m], p)
        res = np.linalg.norm(R @ S[j:m, :], axis=0) / np.abs(theta)
        if np.all(res[:k] <= tol) or (
            bound is not None and _bounded(theta[:k], R @ S[j:m, :k], W, MV, sigma, bound)
        ):
            break
        if not full:
            _extend(V, H, W, R, j, m, b)
            lo, j = j, m
            continue
        if restarts == max_restarts:
            raise BlockEigNoConvergence(
                f"block_eigsh: {int(np.sum(res[:k] > tol))} of {k} pairs above tol = {tol:.1e} "
                f"after {restarts} restarts",
                _result(theta[:k], Vm @ S[:, :k], res[:k], sigma, calls, columns, restarts),
            )
        # thick restart: the Ritz vectors of the p largest theta, then the next block
        _rotate(V, m, S[:, :p])
        V[:, p : p + b] = W
        C = R @ S[j:m, :p]
        H[:] = 0.0
        H[:p, :p] = np.diag(theta[:p])
        H[p : p + b, :p] = C
        H[:p, p : p + b] = C.T
        lo, j = 0, p  # the new block couples to every kept Ritz vector
        restarts += 1
    _rotate(V, m, S[:, :k])
    del V, Vm
    try:
        Vt.resize((k, N))  # realloc shrinks it in place
    except ValueError:  # a view of it is still alive (a debugger's frame): copy instead
        Vt = Vt[:k].copy()
    X = Vt.T
    return _result(theta[:k], X, res[:k], sigma, calls, columns, restarts)


#: Bytes of each row block's product in `_rotate`: 32 MB (1e4 lattice, 504 pairs: peak
#: 369-370 MiB against 389 MiB in blocks of 8192 rows, Lanczos stage 11.0-11.2 s against
#: 12.1 s; blocks of 1024 rows: 364 MiB but 13.1 s).
ROTATE_BYTES = 32e6


@dataclass(frozen=True)
class _Diagonal:
    """A diagonal (lumped) mass matrix: ``M @ W`` as a row scaling."""

    d: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (self.d.size, self.d.size)

    def __matmul__(self, W: np.ndarray) -> np.ndarray:
        return self.d[:, None] * W if W.ndim == 2 else self.d * W


def _lumped(M):
    """``M`` as a `_Diagonal` if it is a sparse diagonal matrix, else unchanged.

    The basis products ``M @ W`` are several per block; scipy's CSR product copies a
    Fortran-ordered block to C order first (1e5 lattice, 16 columns: 6.2 ms against
    1.2 ms for the row scaling, 32: 13.5 against 2.3 ms).
    """
    if not sp.issparse(M) or M.nnz > M.shape[0]:
        return M
    A = sp.csr_matrix(M)
    rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    return _Diagonal(A.diagonal()) if np.array_equal(rows, A.indices) else M


#: DGKS criterion (Daniel, Gragg, Kaufman & Stewart, Math. Comp. 30, 1976): a pass of
#: Gram-Schmidt that leaves less than this fraction of a column's norm is repeated.
DGKS = 1 / np.sqrt(2)


def _orthogonalise(W: np.ndarray, M, V: np.ndarray, lo: int, m: int) -> np.ndarray:
    """``W -= V[:, :m] h`` with ``W`` M-orthogonal to ``V[:, :m]``; returns ``h``.

    In exact arithmetic ``W = A V[:, j:m]`` has components along ``V[:, lo:m]`` only (the
    block three-term recurrence; ``lo = 0`` right after a thick restart, where the first
    new block couples to every kept Ritz vector). Those large components go by classical
    Gram-Schmidt twice on the few local columns; what is left along the older ones is
    of the order of round-off, which one pass against them removes; a second pass,
    against the whole basis, only where the DGKS test says that pass cancelled much of
    a column. Two full passes (CGS2) took twice the dense products for the same
    orthogonality.
    """
    h = np.zeros((m, W.shape[1]))
    VL = V[:, lo:m]
    for _ in range(2):  # the local blocks: one pass leaves ~eps * ||A|| / theta behind
        c = VL.T @ (M @ W)
        W -= VL @ c
        h[lo:] += c
    if lo:
        MW = M @ W
        before = np.einsum("ij,ij->j", W, MW)
        c = V[:, :lo].T @ MW
        W -= V[:, :lo] @ c
        h[:lo] += c
        # Pythagoras: the norm left, without another product with M
        if np.any(before - np.einsum("ij,ij->j", c, c) < DGKS**2 * before):
            # much cancelled: the round-off of that pass is along every column, local too
            c = V[:, :m].T @ (M @ W)
            W -= V[:, :m] @ c
            h += c
    return h


def _bounded(theta, Z, W, MW, sigma, bound) -> bool:
    """Whether the lowest ``n`` pairs' certificate bounds are at most ``bound_tol``.

    The residual of pair ``y`` is ``W Z[:, y]`` (the Krylov relation); the certificate
    measures it in the ``K - sigma M`` norm, scaled by ``sqrt(theta)`` (`ritz_residuals`).
    ``MW = M W``, which the orthonormalisation has already made.
    """
    n, bound_tol, K = bound
    KW = K @ W - sigma * MW
    Gw = W.T @ KW
    G = Z.T @ (0.5 * (Gw + Gw.T)) @ Z
    r = np.sqrt(theta)
    G *= np.outer(r, r)
    groups, spread, eps = residual_clusters(theta, G)
    e, _ = gap_bounds(theta, eps, groups, spread)
    # relative in lambda, as `partcb.certify.ritz_bounds` reports it
    lower = 1.0 / (theta + e) + sigma
    absolute = 1.0 / theta - 1.0 / (theta + e)
    scale = np.where(lower > 0, lower, sigma + 1.0 / theta.min())  # rigid: to the largest
    return bool(np.all(absolute[:n] <= bound_tol * scale[:n]))


def _rotate(V: np.ndarray, m: int, S: np.ndarray) -> None:
    """``V[:, :p] = V[:, :m] @ S`` in place, by row blocks (no second N x p array)."""
    p = S.shape[1]
    rows = max(256, int(ROTATE_BYTES / (8 * max(p, 1))))
    for i in range(0, V.shape[0], rows):
        V[i : i + rows, :p] = V[i : i + rows, :m] @ S


def _sizes(k: int, block: int | None, max_dim: int | None) -> tuple[int, int]:
    """The block and the basis columns before a restart (a multiple of the block)."""
    b = int(block or default_block(k))
    m_max = int(max_dim or 2 * k + 2 * b)
    return b, b * int(np.ceil(max(m_max, k + 2 * b) / b))


def fits(N: int, k: int, block: int | None = None, max_dim: int | None = None) -> bool:
    """Whether `block_eigsh` can find ``k`` pairs in a space of dimension ``N``."""
    b, m_max = _sizes(k, block, max_dim)
    return 0 < k and m_max + b <= N


#: Pairs from which a thick restart keeps a quarter of the unwanted Ritz vectors, not half.
#: Fewer kept vectors make each restart's rotation ``V S`` (N m p) cheaper and leave more
#: room before the next one, for a few more solves. 1e5 lattice, stand-alone, alternated
#: (2026-12-24): 510 pairs 57.7 and 51.6 s (59 calls, 2 restarts) against 61.1 and
#: 58.8 s (56 calls, 3 restarts); 204 pairs 19.6 and 19.2 s against 23.4 and 18.5 s.
KEEP_QUARTER_MIN = 300


def _kept(k: int, m: int, b: int) -> int:
    """Ritz vectors kept at a restart: the ``k`` wanted, part of the rest, one block free.

    Half of the rest, a quarter from `KEEP_QUARTER_MIN` pairs.
    """
    share = 4 if k >= KEEP_QUARTER_MIN else 2
    return int(min(m - b, k + max(b, (m - k) // share)))


def _extend(V, H, W, R, j, m, b) -> None:
    """Append the next block ``W`` to the basis and its coupling ``R`` to ``H``."""
    V[:, m : m + b] = W
    H[m : m + b, j:m] = R
    H[j:m, m : m + b] = R.T


def _top_pairs(H: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``p`` largest eigenpairs of the projected matrix, largest first."""
    # all of them by divide and conquer: faster than a subset by MRRR (`evr`) here
    theta, S = sla.eigh(H, check_finite=False)
    return theta[: -p - 1 : -1], S[:, : -p - 1 : -1]


def _result(theta, X, res, sigma, calls, columns, restarts) -> BlockEigResult:
    order = np.argsort(sigma + 1.0 / theta)
    if not np.array_equal(order, np.arange(order.size)):
        X = X[:, order]
    return BlockEigResult(
        omega2=(sigma + 1.0 / theta)[order],
        X=X,
        residual=res[order],
        n_calls=calls,
        n_columns=columns,
        n_restarts=restarts,
    )


def _m_orthonormalise(
    W: np.ndarray, M, V: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``W = Q R`` with ``Q' M Q = I``, ``Q`` M-orthogonal to ``V``; returns ``(Q, R, M Q)``.

    SVQB (Stathopoulos & Wu, SIAM J. Sci. Comput. 23, 2002) twice, on one product
    ``M W`` (``M Q = (M W) C`` is exact). A direction ``W`` does not span (an invariant
    subspace reached) is replaced by a random one orthogonalised against ``V`` and the
    rest, with a zero row of ``R``.
    """
    b = W.shape[1]
    MW = M @ W
    R = np.eye(b)
    for _ in range(2):
        G = W.T @ MW
        G = 0.5 * (G + G.T)
        d = np.sqrt(np.maximum(np.diag(G), np.finfo(float).tiny))
        lam, U = np.linalg.eigh(G / np.outer(d, d))
        good = lam > RANK_RTOL**2 * max(float(lam.max()), 0.0) * b
        if not good.all():
            return _fill_rank(W, M, V, rng, R, d, lam, U, good)
        C = (U / np.sqrt(lam)) / d[:, None]
        W, MW = W @ C, MW @ C
        R = (np.sqrt(lam)[:, None] * U.T * d) @ R
    return np.asfortranarray(W), R, MW


def _fill_rank(W, M, V, rng, R, d, lam, U, good):
    """`_m_orthonormalise` of a rank-deficient ``W``: the deficient directions random."""
    b = W.shape[1]
    C = (U[:, good] / np.sqrt(lam[good])) / d[:, None]
    Q = W @ C
    R_good = (np.sqrt(lam[good])[:, None] * U[:, good].T * d) @ R
    Z = rng.standard_normal((W.shape[0], b - int(good.sum())))
    basis = np.hstack([V, Q])
    for _ in range(2):
        Z -= basis @ (basis.T @ (M @ Z))
    Z, _, _ = _m_orthonormalise(Z, M, basis, rng)
    Q = np.hstack([Q, Z])
    R = np.vstack([R_good, np.zeros((Z.shape[1], b))])
    return np.asfortranarray(Q), R, M @ Q
