"""Block shift-invert Krylov-Schur (`partcb.linalg.blockeig`) against dense eigen-solves."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from partcb.linalg.blockeig import BlockEigNoConvergence, block_eigsh


def _pencil(n, seed, lam=None):
    """A sparse SPD pencil (K, M) with eigenvalues ``lam`` (random if None)."""
    rng = np.random.default_rng(seed)
    if lam is None:
        lam = np.sort(rng.uniform(1.0, 1e3, n))
    # K = M L M: eigenvalues of (K, M) are those of L M (M diagonal, SPD)
    d = rng.uniform(0.5, 2.0, n)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    L = (Q * lam) @ Q.T
    Ms = np.sqrt(d)
    K = (Ms[:, None] * L) * Ms[None, :]
    K = 0.5 * (K + K.T)
    return sp.csr_matrix(K), sp.diags(d).tocsr(), lam


def _solver(K, M, sigma):
    lu = sla.cho_factor((K - sigma * M).toarray())
    return lambda Y: sla.cho_solve(lu, Y)


@pytest.mark.parametrize("k, block", [(5, None), (12, 4), (30, 8)])
def test_lowest_pairs_match_a_dense_eigen_solve(k, block):
    K, M, _ = _pencil(400, seed=k)
    ref = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)[:k]
    r = block_eigsh(_solver(K, M, 0.0), M, k, tol=1e-10, block=block)
    np.testing.assert_allclose(r.omega2, ref, rtol=1e-12)
    # the vectors are M-orthonormal eigenvectors to the stated residual
    np.testing.assert_allclose(r.X.T @ (M @ r.X), np.eye(k), atol=1e-11)
    res = np.linalg.norm(K @ r.X - (M @ r.X) * r.omega2, axis=0) / r.omega2
    assert res.max() < 1e-6
    assert (r.residual <= 1e-10).all()
    assert r.n_columns == r.n_calls * (block or min(32, max(4, k)))


def test_a_triple_eigenvalue_is_found_three_times():
    lam = np.concatenate([[2.0, 2.0, 2.0], np.linspace(3.0, 500.0, 297)])
    K, M, lam = _pencil(300, seed=1, lam=lam)
    r = block_eigsh(_solver(K, M, 0.0), M, 6, tol=1e-10, block=4)
    np.testing.assert_allclose(r.omega2, np.sort(lam)[:6], rtol=1e-11)
    # the three copies span the eigenspace (not one vector three times)
    assert np.linalg.matrix_rank(r.X[:, :3], tol=1e-8) == 3


def test_a_negative_shift_finds_the_rigid_modes_of_a_singular_pencil():
    lam = np.concatenate([[0.0, 0.0], np.linspace(1.0, 100.0, 248)])
    K, M, lam = _pencil(250, seed=2, lam=lam)
    r = block_eigsh(_solver(K, M, -0.5), M, 5, sigma=-0.5, tol=1e-11)
    np.testing.assert_allclose(r.omega2, np.sort(lam)[:5], atol=1e-9)


def test_same_input_gives_bitwise_the_same_pairs():
    K, M, _ = _pencil(300, seed=3)
    a = block_eigsh(_solver(K, M, 0.0), M, 10, tol=1e-8)
    b = block_eigsh(_solver(K, M, 0.0), M, 10, tol=1e-8)
    assert np.array_equal(a.omega2, b.omega2) and np.array_equal(a.X, b.X)


def test_restarts_converge_with_a_small_basis():
    K, M, _ = _pencil(400, seed=4)
    ref = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)[:20]
    r = block_eigsh(_solver(K, M, 0.0), M, 20, tol=1e-10, block=4, max_dim=28)
    assert r.n_restarts > 0
    np.testing.assert_allclose(r.omega2, ref, rtol=1e-12)


def test_no_convergence_raises_with_the_pairs_so_far():
    K, M, _ = _pencil(400, seed=5)
    with pytest.raises(BlockEigNoConvergence) as e:
        block_eigsh(_solver(K, M, 0.0), M, 20, tol=1e-14, block=4, max_dim=28, max_restarts=0)
    assert e.value.result.omega2.size == 20


def test_a_space_too_small_is_refused():
    K, M, _ = _pencil(40, seed=6)
    with pytest.raises(ValueError, match="dense"):
        block_eigsh(_solver(K, M, 0.0), M, 10, block=8)


def test_dense_threads_one_below_wide_min_all_from_it():
    # the wide products' thread rule: one OpenBLAS thread below WIDE_MIN columns, the
    # count partcb found at first look from it, and the count restored on leaving
    from threadpoolctl import threadpool_info

    from partcb.linalg import WIDE_MIN, dense_threads
    from partcb.linalg.threads import _openblas

    def counts():
        return [p["num_threads"] for p in threadpool_info() if p["internal_api"] == "openblas"]

    n = _openblas()[1]
    before = counts()
    with dense_threads(WIDE_MIN - 1):
        assert set(counts()) == {1}
    with dense_threads(WIDE_MIN):
        assert set(counts()) == {n}
    assert counts() == before


def test_one_pass_against_old_blocks_unless_dgks_asks_for_two():
    from partcb.linalg.blockeig import _orthogonalise

    rng = np.random.default_rng(7)
    n, lo, m, b = 300, 40, 48, 4
    M = sp.diags(rng.uniform(0.5, 2.0, n)).tocsr()
    V, _ = np.linalg.qr(np.sqrt(M.diagonal())[:, None] * rng.standard_normal((n, m)))
    V /= np.sqrt(M.diagonal())[:, None]  # M-orthonormal: V' M V = I
    np.testing.assert_allclose(V.T @ (M @ V), np.eye(m), atol=1e-13)
    # a block almost in span(V[:, :lo]): one pass against the old blocks would leave
    # ~eps * 1e8 of it behind, which only the second (DGKS) pass removes
    old, local = rng.standard_normal((lo, b)), np.ones((m - lo, b))
    W0 = V[:, :lo] @ old + V[:, lo:] @ local + 1e-8 * rng.standard_normal((n, b))
    W = W0.copy()
    h = _orthogonalise(W, M, V, lo, m)
    np.testing.assert_allclose(W0 - V @ h, W, atol=1e-13)  # W = W0 - V h (the recurrence)
    ortho = np.abs(V.T @ (M @ W)).max() / np.linalg.norm(W, axis=0).min()
    assert ortho < 1e-12


def test_a_lumped_mass_gives_the_pairs_of_the_sparse_one():
    # a diagonal M is applied as a row scaling: the same pairs as through the CSR product
    from partcb.linalg.blockeig import _Diagonal, _lumped

    K, M, _ = _pencil(300, seed=8)
    assert isinstance(_lumped(M), _Diagonal) and _lumped(K) is K
    a = block_eigsh(_solver(K, M, 0.0), M, 10, tol=1e-10)
    b = block_eigsh(_solver(K, M, 0.0), M.toarray(), 10, tol=1e-10)  # dense: not lumped
    np.testing.assert_allclose(a.omega2, b.omega2, rtol=1e-13)
    np.testing.assert_allclose(np.abs(a.X.T @ (M @ b.X)), np.eye(10), atol=1e-9)


def test_hundreds_of_pairs_restart_with_a_quarter_kept():
    from partcb.linalg.blockeig import KEEP_QUARTER_MIN, _kept

    k = KEEP_QUARTER_MIN
    assert _kept(k, k + 200, 32) == k + 50 and _kept(k - 1, k + 199, 16) == k - 1 + 100
    K, M, _ = _pencil(1000, seed=9)
    ref = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)[:k]
    r = block_eigsh(_solver(K, M, 0.0), M, k, tol=1e-9, max_dim=k + 128)
    assert r.n_restarts > 0
    np.testing.assert_allclose(r.omega2, ref, rtol=1e-10)
    np.testing.assert_allclose(r.X.T @ (M @ r.X), np.eye(k), atol=1e-10)


def test_a_bound_on_the_targets_stops_early_and_holds():
    # a double eigenvalue among the targets: the cluster's Kahan bound, not its members'
    # tiny gap, decides; the guard pairs above the targets need only be good enough
    # for the gap below the last target
    rng = np.random.default_rng(10)
    lam = np.sort(np.concatenate([[5.0, 5.0], rng.uniform(1.0, 1e3, 498)]))
    K, M, lam = _pencil(500, seed=10, lam=lam)
    n, bound_tol = 12, 1e-8
    full = block_eigsh(_solver(K, M, 0.0), M, 16, tol=1e-12, block=4)
    r = block_eigsh(_solver(K, M, 0.0), M, 16, tol=1e-12, block=4, bound=(n, bound_tol, K))
    assert r.n_calls < full.n_calls
    err = (r.omega2[:n] - lam[:n]) / lam[:n]
    assert (err >= -1e-13).all() and err.max() <= bound_tol  # Ritz values lie above
    assert r.residual[:n].max() > 1e-12  # stopped by the bound, not by the residual test
