"""Rival reductions against independent dense references."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from helpers import random_model

from partcb.linalg import fix_signs
from partcb.methods import reduce
from partcb.methods.balanced import BALANCED_MAX_DOF
from partcb.methods.modal import full_state_space
from partcb.methods.substructure import craig_bampton_basis, interface_dofs
from partcb.model import ModelError, StructuralModel
from partcb.partition import Partition
from partcb.rom import StateSpaceROM


def _dense_eig(model):
    return sla.eigh(model.K.toarray(), model.M.toarray(), eigvals_only=True)


def _halves(model):
    n = model.n_dof
    return Partition.from_sets([np.arange(n // 2), np.arange(n // 2, n)], n)


@pytest.mark.parametrize("consistent", [False, True])
def test_modal_truncation_gives_the_exact_lowest_eigenvalues(consistent):
    model = random_model(50, seed=3, consistent_mass=consistent)
    rom = reduce(model, "modal", n_modes=8)
    w_ref = _dense_eig(model)[:8]
    np.testing.assert_allclose(rom.omega2, w_ref, rtol=1e-11)
    # mass-normalised Ritz basis: the reduced mass is the identity
    np.testing.assert_allclose(rom.M_red, np.eye(8), atol=1e-11)
    assert rom.retained.size == 0


def test_modal_truncation_sparse_path_on_a_larger_model():
    # above the dense threshold of lowest_modes (600 DOF): shift-invert eigsh
    model = random_model(700, seed=1, consistent_mass=True)
    rom = reduce(model, "modal", n_modes=6, solver="splu")
    w = sla.eigh(model.K.toarray(), model.M.toarray(), eigvals_only=True, subset_by_index=[0, 5])
    np.testing.assert_allclose(rom.omega2, w, rtol=1e-9)


def test_guyan_is_the_static_condensation():
    model = random_model(40, seed=5, consistent_mass=True, n_in=3)
    s = np.array([2, 11, 17, 30])
    rom = reduce(model, "guyan", retained=s)
    K = model.K.toarray()
    M = model.M.toarray()
    o = np.setdiff1d(np.arange(40), s)
    K_cond = K[np.ix_(s, s)] - K[np.ix_(s, o)] @ np.linalg.solve(K[np.ix_(o, o)], K[np.ix_(o, s)])
    np.testing.assert_allclose(rom.K_red, K_cond, rtol=1e-10, atol=1e-12 * np.abs(K).max())
    T = np.zeros((40, s.size))
    T[s] = np.eye(s.size)
    T[o] = -np.linalg.solve(K[np.ix_(o, o)], K[np.ix_(o, s)])
    np.testing.assert_allclose(rom.M_red, T.T @ M @ T, rtol=1e-10, atol=1e-13)
    assert rom.n_r == 4
    with pytest.raises(ModelError, match="exactly 4"):
        reduce(model, "guyan", retained=s, n_modes=6)


def _literal_cb(model, partition, s_cb, counts):
    """Classic Craig-Bampton written out subdomain by subdomain (dense)."""
    K, M = model.K.toarray(), model.M.toarray()
    N = model.n_dof
    is_s = np.zeros(N, dtype=bool)
    is_s[s_cb] = True
    cols = []
    for i, n_q in enumerate(counts):
        d = partition.dofs(i)
        o = d[~is_s[d]]
        # interior DOF couple to nothing outside their subdomain but s_cb
        others = np.setdiff1d(np.arange(N), np.concatenate([o, s_cb]))
        assert not np.any(K[np.ix_(o, others)])
        w, V = sla.eigh(K[np.ix_(o, o)], M[np.ix_(o, o)], subset_by_index=[0, n_q - 1])
        Phi = np.zeros((N, n_q))
        Phi[o] = fix_signs(V)
        cols.append(Phi)
    Psi = np.zeros((N, s_cb.size))
    Psi[s_cb] = np.eye(s_cb.size)
    for i in range(partition.n_subdomains):
        d = partition.dofs(i)
        o = d[~is_s[d]]
        Psi[o] = -np.linalg.solve(K[np.ix_(o, o)], K[np.ix_(o, s_cb)])
    return np.hstack(cols), Psi


@pytest.mark.parametrize("interface", ["separator", "boundary"])
def test_craig_bampton_is_the_theorem_basis_with_the_interface_retained(interface):
    model = random_model(48, seed=7, bandwidth=3, n_in=2)
    part = _halves(model)
    b = interface_dofs(model, part, interface)
    s_cb = np.union1d(b, np.unique(model.B0.tocoo().row))
    counts = [5, 4]
    basis = craig_bampton_basis(model, partition=part, n_modes=counts, interface=interface)
    T = basis.T
    assert T.shape[1] == sum(counts) + s_cb.size
    np.testing.assert_array_equal(basis.retained, s_cb)
    Phi_lit, Psi_lit = _literal_cb(model, part, s_cb, counts)
    # constraint modes: the column with a unit entry at DOF d, zeros at the other s
    for j in range(s_cb.size):
        c = np.flatnonzero(np.all(np.isclose(T[s_cb], np.eye(s_cb.size)[:, [j]]), axis=0))
        assert c.size == 1
        np.testing.assert_allclose(T[:, c[0]], Psi_lit[:, j], rtol=1e-10, atol=1e-12)
    # fixed-interface modes, in order, equal up to the sign convention
    q_cols = np.flatnonzero(~np.any(T[s_cb] != 0, axis=0))
    assert q_cols.size == sum(counts)
    np.testing.assert_allclose(fix_signs(T[:, q_cols]), Phi_lit, rtol=1e-8, atol=1e-10)


def test_separator_interface_cuts_every_cross_coupling():
    model = random_model(60, seed=2, bandwidth=4)
    part = Partition.from_sets([np.arange(20), np.arange(20, 45), np.arange(45, 60)], 60)
    sep = interface_dofs(model, part, "separator")
    both = interface_dofs(model, part, "boundary")
    assert set(sep) < set(both)
    C = sp.coo_matrix(model.K)
    cut = np.isin(C.row, sep) | np.isin(C.col, sep)
    cross = part.subdomain[C.row] != part.subdomain[C.col]
    assert not np.any(cross & ~cut)


def test_craig_bampton_with_all_modes_is_exact():
    model = random_model(40, seed=11, consistent_mass=True)
    part = _halves(model)
    s_cb = np.union1d(interface_dofs(model, part), np.unique(model.B0.tocoo().row))
    is_s = np.isin(np.arange(40), s_cb)
    all_modes = [int((~is_s[part.dofs(i)]).sum()) for i in range(2)]
    rom = reduce(model, "craig_bampton", partition=part, n_modes=all_modes)
    assert rom.n_r == 40
    np.testing.assert_allclose(rom.omega2, _dense_eig(model), rtol=1e-9)
    # and with fewer modes the error is real but bounded from below (Rayleigh-Ritz)
    rom6 = reduce(model, "craig_bampton", partition=part, n_modes=6)
    w = _dense_eig(model)[:5]
    assert np.all(rom6.omega2[:5] >= w * (1 - 1e-12))
    assert np.max(rom6.omega2[:5] / w - 1) > 1e-6


def test_modal_static_captures_the_static_response_exactly():
    model = random_model(60, seed=4, consistent_mass=True, n_in=2)
    rom = reduce(model, "modal_static", n_modes=6)
    assert rom.n_r == 6 and rom.info["n_modes"] == 4 and rom.info["n_static"] == 2
    np.testing.assert_allclose(rom.M_red, np.eye(6), atol=1e-10)
    K = model.K.toarray()
    G0 = model.S1 @ np.linalg.solve(K, model.B0.toarray())
    G0_rom = rom.S1_red @ np.linalg.solve(rom.K_red, rom.B_red)
    np.testing.assert_allclose(G0_rom, G0, rtol=1e-10)
    # plain modal truncation of the same size misses it
    rom_m = reduce(model, "modal", n_modes=6)
    G0_m = rom_m.S1_red @ np.linalg.solve(rom_m.K_red, rom_m.B_red)
    assert np.max(np.abs(G0_m - G0)) > 1e-3 * np.max(np.abs(G0))
    # the 4 modes kept are exact eigenpairs of the full model
    np.testing.assert_allclose(rom.omega2[:1], _dense_eig(model)[:1], rtol=1e-6)
    with pytest.raises(ModelError, match="n_modes >= 2"):
        reduce(model, "modal_static", n_modes=1)


def _gramians_hsv(A, B, C):
    Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    return np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1]


def test_balanced_truncation_hsv_and_error_bound():
    import control

    model = random_model(14, seed=9, n_in=2)
    xi = 0.02
    (A, B, C, D), _, _ = full_state_space(model, xi)
    hsv_ref = _gramians_hsv(A, B, C)
    rom = reduce(model, "balanced", n_modes=4, xi=xi)
    hsv = np.asarray(rom.info["hsv"])
    # the same HSV as slycot on the unbalanced system (partcb balances first: round-off)
    np.testing.assert_allclose(hsv, np.real(control.hsvd(control.ss(A, B, C, D))), rtol=1e-10)
    np.testing.assert_allclose(hsv, hsv_ref, rtol=1e-6, atol=1e-9 * hsv[0])
    Ar, Br, Cr, Dr = rom.state_space()
    r = Ar.shape[0]
    assert r == 8 and rom.n_r == 4 and isinstance(rom, StateSpaceROM)
    # a balanced truncation keeps exactly the leading Hankel singular values
    np.testing.assert_allclose(_gramians_hsv(Ar, Br, Cr), hsv[:r], rtol=1e-6)
    # H-infinity error bound 2 * sum of the discarded HSV, on sampled frequencies
    w_n = np.sqrt(np.abs(np.linalg.eigvals(A)))
    omega = np.unique(np.concatenate([np.geomspace(1e-2, 1e2, 3000), w_n]))
    from partcb.metrics import ss_frf

    err = np.linalg.norm(ss_frf(A, B, C, D, omega) - ss_frf(Ar, Br, Cr, Dr, omega), 2, axis=(1, 2))
    bound = 2 * hsv[r:].sum()
    assert err.max() <= bound
    assert err.max() >= 0.2 * hsv[r]  # the sampled error is close to its sup >= sigma_{r+1}
    assert rom.info["hsv_discarded_sum"] == pytest.approx(hsv[r:].sum())


def test_balanced_refuses_large_models():
    n = BALANCED_MAX_DOF + 1
    I = sp.identity(n, format="csr")
    model = StructuralModel(K=I, M=I, B0=sp.csr_matrix(np.ones((n, 1))))
    with pytest.raises(ModelError, match=f"at most {BALANCED_MAX_DOF} DOF"):
        reduce(model, "balanced", n_modes=2)


def test_unknown_method_lists_the_rivals():
    model = random_model(10)
    with pytest.raises(ModelError, match="balanced.*craig_bampton|craig_bampton.*balanced"):
        reduce(model, "nope", n_modes=2)


def test_craig_bampton_total_is_spread_by_frequency():
    # an int means the same for Craig-Bampton as for the partitioned method
    from partcb.methods.budget import budget_total

    model = random_model(40, seed=11, consistent_mass=True)
    part = _halves(model)
    s_cb = np.union1d(interface_dofs(model, part), np.unique(model.B0.tocoo().row))
    counts = list(budget_total(model, part, s_cb, 6).n_modes)
    by_int = reduce(model, "craig_bampton", partition=part, n_modes=6)
    by_list = reduce(model, "craig_bampton", partition=part, n_modes=counts)
    assert by_int.info["n_modes"] == counts
    np.testing.assert_allclose(by_int.omega2, by_list.omega2, rtol=1e-12)
