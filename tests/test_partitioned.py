"""``partcb.methods.partitioned``: the paper's theorem (the fast basis equals the literal
one) and the reduced model, against independent references."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from helpers import random_model
from hypothesis import given, settings
from hypothesis import strategies as st

from partcb import paper_truss
from partcb.methods import reduce
from partcb.methods.partitioned import (
    fixed_interface_modes,
    literal_basis,
    literal_matrices,
    partitioned_basis,
)
from partcb.partition import Partition
from partcb.response import full_modes


@pytest.fixture(scope="module")
def truss():
    pt = paper_truss()
    return pt, Partition.from_sets(pt.subdomains, pt.model.n_dof)


def _theorem_vs_literal(model, part, n_modes, retained):
    basis = partitioned_basis(model, part, n_modes, retained=retained, solver="splu")
    subs = fixed_interface_modes(model, part, basis.retained, n_modes, solver="splu")
    T_lit = literal_basis(model, part, basis.retained, subs)
    return basis.T, T_lit


def test_paper_truss_sizes_and_actuators_off_the_boundary(truss):
    pt, part = truss
    assert pt.model.n_dof == 84
    assert len(pt.members) == 91
    assert pt.members.max() + 1 == 32
    assert part.sizes.tolist() == [36, 48]
    assert np.all(np.isin(pt.actuator_dofs, pt.subdomains[1]))
    # the theorem's hypothesis: no actuator DOF on the subdomain boundary
    assert not part.boundary(pt.model.K)[pt.actuator_dofs].any()


def test_theorem_equals_literal_on_truss(truss):
    pt, part = truss
    T, T_lit = _theorem_vs_literal(pt.model, part, [10, 20], pt.actuator_dofs)
    assert np.abs(T - T_lit).max() <= 1e-11 * np.abs(T_lit).max()


def test_theorem_identity_Kd_I_minus_Psi_is_Km(truss):
    pt, part = truss
    subs = fixed_interface_modes(pt.model, part, pt.actuator_dofs, [10, 20])
    L = literal_matrices(pt.model, part, pt.actuator_dofs, subs)
    lhs = L["Kd"] @ (np.eye(84) - L["Psi"])
    assert np.abs(lhs - L["Km"]).max() <= 1e-12 * np.abs(L["Km"]).max()


def test_boundary_retained_dof_breaks_identity_but_T_is_right(truss):
    pt, part = truss
    K = pt.model.K
    bnd = np.flatnonzero(part.boundary(K))
    retained = np.concatenate([pt.actuator_dofs, bnd[[0, 1, -1]]])
    subs = fixed_interface_modes(pt.model, part, np.unique(retained), [10, 20])
    L = literal_matrices(pt.model, part, np.unique(retained), subs)
    lhs = L["Kd"] @ (np.eye(84) - L["Psi"])
    # the theorem's K_m is no longer K_d (I - Psi~): the cross couplings K[o_j, s_i] remain
    assert np.abs(lhs - L["Km"]).max() > 1e-3 * np.abs(L["Km"]).max()
    T, T_lit = _theorem_vs_literal(pt.model, part, [10, 20], retained)
    assert np.abs(T - T_lit).max() <= 1e-11 * np.abs(T_lit).max()


@pytest.mark.parametrize("consistent", [False, True])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_theorem_equals_literal_random_spd(seed, consistent):
    model = random_model(n=45, seed=seed, consistent_mass=consistent)
    rng = np.random.default_rng(seed)
    cuts = np.array([rng.integers(10, 18), rng.integers(25, 33)])
    part = Partition.from_sets(np.split(np.arange(45), cuts), 45)
    # some retained DOF on a boundary, some not
    bnd = np.flatnonzero(part.boundary(model.K))
    retained = np.unique(np.concatenate([model.B0.tocoo().row, bnd[:2], [cuts[0] // 2]]))
    n_modes = [3, 4, 5]
    T, T_lit = _theorem_vs_literal(model, part, n_modes, retained)
    assert np.abs(T - T_lit).max() <= 1e-10 * np.abs(T_lit).max()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(12, 40),
    n_sub=st.integers(1, 4),
    consistent=st.booleans(),
)
def test_theorem_equals_literal_on_random_partitions(seed, n, n_sub, consistent):
    model = random_model(n=n, seed=seed, consistent_mass=consistent, n_in=1)
    rng = np.random.default_rng(seed)
    labels = np.sort(rng.integers(0, n_sub, n))
    part = Partition(np.unique(labels, return_inverse=True)[1])  # renumbered: none empty
    retained = np.unique(np.concatenate([[0], rng.choice(n, 2, replace=False)]))
    is_s = np.isin(np.arange(n), retained)
    n_modes = [
        int(rng.integers(0, (~is_s[part.dofs(i)]).sum() + 1)) for i in range(part.n_subdomains)
    ]
    T, T_lit = _theorem_vs_literal(model, part, n_modes, retained)
    assert np.abs(T - T_lit).max() <= 1e-9 * max(np.abs(T_lit).max(), 1.0)


def test_rayleigh_ritz_upper_bounds_and_convergence(truss):
    pt, part = truss
    w_full, _ = full_modes(pt.model)
    errs = []
    for n1, n2 in [(0, 0), (2, 4), (5, 10), (10, 20), (20, 40)]:
        rom = reduce(pt.model, partition=part, n_modes=[n1, n2], tol=0)  # the paper's basis
        k = rom.n_r
        assert np.all(rom.omega2 >= w_full[:k] * (1 - 1e-12))  # Cauchy interlacing
        errs.append((rom.omega2[0] - w_full[0]) / w_full[0])
    assert all(a >= b - 1e-15 for a, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] < 1e-6 and errs[0] > 1e-3


@pytest.mark.parametrize("consistent", [False, True])
def test_all_modes_kept_is_exact(consistent):
    model = random_model(n=36, seed=7, consistent_mass=consistent)
    part = Partition.from_sets([np.arange(16), np.arange(16, 36)], 36)
    ret = np.unique(model.B0.tocoo().row)
    n_o = [int((~np.isin(part.dofs(i), ret)).sum()) for i in range(2)]
    rom = reduce(model, partition=part, n_modes=n_o)
    assert rom.n_r == 36
    w, Phi = sla.eigh(model.K.toarray(), model.M.toarray())
    assert np.allclose(rom.omega2, w, rtol=1e-10, atol=0)
    Phi_rom = rom.T @ rom.Phi
    # same modes up to sign (all distinct eigenvalues here)
    cos = np.abs(np.einsum("ij,ij->j", Phi, model.M @ Phi_rom))
    assert np.allclose(cos, 1.0, atol=1e-8)


def test_all_modes_kept_truss_exact(truss):
    pt, part = truss
    rom = reduce(pt.model, partition=part, n_modes=[36, 44])
    w_full, _ = full_modes(pt.model)
    assert np.max(np.abs(rom.omega2 - w_full) / w_full) < 1e-10


def test_static_response_reproduced_exactly(truss):
    pt, part = truss
    model = pt.model
    rom = reduce(model, partition=part, n_modes=[3, 2])
    u_full = sp.linalg.spsolve(model.K.tocsc(), model.B0.toarray()[:, 0])
    u_rom = rom.T @ np.linalg.solve(rom.K_red, rom.B_red[:, 0])
    assert np.abs(u_rom - u_full).max() <= 1e-11 * np.abs(u_full).max()


def test_reduced_matrices_are_projections(truss):
    pt, part = truss
    rom = reduce(pt.model, partition=part, n_modes=[4, 6], tol=0)  # the paper's basis
    K, M = pt.model.K.toarray(), pt.model.M.toarray()
    assert np.allclose(rom.K_red, rom.T.T @ K @ rom.T, rtol=1e-13, atol=1e-9)
    assert np.allclose(rom.M_red, rom.T.T @ M @ rom.T, rtol=1e-13, atol=1e-12)
    # retained rows of T are [0, I]: eta's last entries are the physical actuator DOF
    Ts = rom.T[pt.actuator_dofs]
    assert np.array_equal(Ts[:, -4:], np.eye(4)) and not Ts[:, :-4].any()
    # reduced modes are M*-orthonormal
    assert np.allclose(rom.Phi.T @ rom.M_red @ rom.Phi, np.eye(rom.n_r), atol=1e-12)


def test_reduce_is_deterministic_across_runs(truss):
    pt, part = truss
    a = reduce(pt.model, partition=part, n_modes=[10, 20])
    b = reduce(pt.model, partition=part, n_modes=[10, 20])
    assert np.array_equal(a.T, b.T) and np.array_equal(a.Phi, b.Phi)


def test_sparse_eigsh_path_matches_dense():
    # subdomains above the dense threshold go through ARPACK shift-invert
    from partcb.linalg import DENSE_EIG_MAX, lowest_modes
    from partcb.truss import lattice_truss

    model = lattice_truss(8, 5, 6)
    assert model.n_dof > DENSE_EIG_MAX
    w, V = lowest_modes(model.K, model.M, 8, solver="splu")
    w_ref = sla.eigh(
        model.K.toarray(), model.M.toarray(), eigvals_only=True, subset_by_index=[0, 7]
    )
    assert np.allclose(w, w_ref, rtol=1e-10)
    assert np.allclose(V.T @ (model.M @ V), np.eye(8), atol=1e-10)
    res = model.K @ V - (model.M @ V) * w
    assert np.linalg.norm(res) <= 1e-8 * np.linalg.norm(model.K @ V)


def test_too_many_or_too_few_mode_counts_are_refused(truss):
    from partcb import ModelError

    pt, part = truss
    with pytest.raises(ModelError, match="subdomain 0 has 36 ordinary DOF"):
        reduce(pt.model, partition=part, n_modes=[37, 2])
    with pytest.raises(ModelError, match="2 subdomains"):
        reduce(pt.model, partition=part, n_modes=[3])


def test_consistent_mass_truss_theorem_and_bounds():
    pt = paper_truss(mass="consistent")
    model = pt.model
    assert model.M.nnz > model.n_dof  # really consistent (off-diagonal terms)
    # the consistent and lumped bar masses carry the same rigid-translation mass
    from partcb.truss import truss_model

    coords = model.node_coords
    for mass in ("lumped", "consistent"):
        free = truss_model(coords, pt.members, E=1e7, A=1e-3, rho=2700.0, mass=mass)
        r = np.tile([1.0, 0.0, 0.0], len(coords))
        assert r @ free.M @ r == pytest.approx(2700.0 * 1e-3 * _total_length(pt), rel=1e-12)
    part = Partition.from_sets(pt.subdomains, 84)
    T, T_lit = _theorem_vs_literal(model, part, [10, 20], pt.actuator_dofs)
    assert np.abs(T - T_lit).max() <= 1e-11 * np.abs(T_lit).max()
    w_full, _ = full_modes(model)
    rom = reduce(model, partition=part, n_modes=[10, 20], tol=0)  # the paper's basis
    assert np.all(rom.omega2 >= w_full[:34] * (1 - 1e-12))
    assert np.max(np.abs(rom.omega2[:5] - w_full[:5]) / w_full[:5]) < 1e-2
    rom_all = reduce(model, partition=part, n_modes=[36, 44])
    assert np.max(np.abs(rom_all.omega2 - w_full) / w_full) < 1e-10


def _total_length(pt):
    xyz = pt.model.node_coords
    return np.linalg.norm(xyz[pt.members[:, 1]] - xyz[pt.members[:, 0]], axis=1).sum()


def test_projected_damping_enters_the_state_space(truss):
    pt, part = truss
    model = pt.model.with_(C=0.02 * pt.model.K + 0.1 * pt.model.M)  # Rayleigh damping
    rom = reduce(model, partition=part, n_modes=[10, 20])
    A, B, C, D = rom.state_space()
    n = rom.n_r
    # Rayleigh damping is diagonal in the reduced modes: 0.02 w^2 + 0.1
    assert np.allclose(np.diag(A[n:, n:]), -(0.02 * rom.omega2 + 0.1), rtol=1e-10)
    # the reduced FRF at low frequency equals the full damped one (sparse solve)
    from partcb.response import frf_full

    for w in (0.3, 2.0):
        H_full = frf_full(model, np.array([w]))[0, 0, 0]
        H_rom = (C @ np.linalg.solve(1j * w * np.eye(2 * n) - A, B))[0, 0]
        assert abs(H_rom - H_full) <= 1e-2 * abs(H_full)
    # without the projected C (a silently undamped ROM) the resonant response is far off
    A0 = A.copy()
    A0[n:, n:] = 0.0
    w1 = np.sqrt(rom.omega2[0])
    H_full = frf_full(model, np.array([w1]))[0, 0, 0]
    H_und = (C @ np.linalg.solve(1j * w1 * np.eye(2 * n) - A0 + 1e-9 * np.eye(2 * n), B))[0, 0]
    assert abs(H_und - H_full) > 10 * abs(H_full)


def test_mechanisms_are_refused_not_solved_densely():
    import scipy.sparse as sp

    from partcb import StructuralModel
    from partcb.errors import FreeFreeError

    n = 700  # above the dense threshold: the null-space search must stop, not densify
    k = np.r_[np.ones(n // 2), np.zeros(n - n // 2)]  # half the DOF have no stiffness
    model = StructuralModel(K=sp.diags(k), M=sp.identity(n), B0=np.eye(n)[:, :1])
    part = Partition(np.zeros(n, int))
    with pytest.raises(FreeFreeError, match="mechanisms"):
        reduce(model, partition=part, n_modes=[2])
