"""Factorization back ends: same answers as splu, singularity detection, fallback."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import partcb.linalg as linalg
import partcb.linalg.factor as factor
from partcb import truss
from partcb.errors import FreeFreeError
from partcb.linalg import (
    SingularMatrixError,
    available_solvers,
    factorize,
    lowest_modes,
)
from partcb.methods.partitioned import partitioned_basis
from partcb.partition import Partition
from partcb.rom import project
from partcb.truss import lattice_truss

FAST = [s for s in available_solvers() if s != "splu"]
ALL = available_solvers()


def slab_partition(model, n_sub):
    """Subdomains = slabs of node layers along x (the clamped face is x = 0)."""
    x = model.node_coords[model.dof_nodes, 0]
    layers = np.unique(x)
    edges = layers[np.linspace(0, layers.size, n_sub + 1).astype(int)[1:-1]]
    return Partition(np.searchsorted(edges, x, side="right"))


@pytest.fixture(scope="module")
def mid():
    # 36 x 6 x 5 nodes: 3150 DOF, 4 slabs of 720-810 DOF (> DENSE_EIG_MAX, so the subdomain
    # problems take the sparse shift-invert path); ny != nz so no bending pair is
    # degenerate and the eigenvectors (hence T) are unique up to the fixed signs.
    model = lattice_truss(36, 6, 5)
    part = slab_partition(model, 4)
    assert part.sizes.min() > linalg.DENSE_EIG_MAX
    tip = np.flatnonzero(model.node_coords[model.dof_nodes, 0] == 35.0)
    interior = np.flatnonzero(model.node_coords[model.dof_nodes, 0] == 17.0)
    retained = np.concatenate([tip[[0, 5, 40, 89]], interior[[2, 31]]])
    return model, part, retained


@pytest.fixture(scope="module")
def splu_reference(mid):
    model, part, retained = mid
    basis = partitioned_basis(model, part, [10] * 4, retained=retained, solver="splu")
    rom = project(model, basis, method="partitioned")
    return basis, rom


@pytest.mark.parametrize("solver", FAST)
def test_backend_gives_same_basis_and_eigenvalues_as_splu(mid, splu_reference, solver):
    model, part, retained = mid
    ref_basis, ref_rom = splu_reference
    basis = partitioned_basis(model, part, [10] * 4, retained=retained, solver=solver)
    assert basis.info["solver"] == solver
    assert basis.T.shape == ref_basis.T.shape == (model.n_dof, 46)
    err_T = np.abs(basis.T - ref_basis.T).max() / np.abs(ref_basis.T).max()
    assert err_T < 1e-10
    rom = project(model, basis, method="partitioned")
    np.testing.assert_allclose(rom.omega2, ref_rom.omega2, rtol=1e-10)
    w_sub = np.concatenate(basis.info["subdomain_omega2"])
    np.testing.assert_allclose(
        w_sub, np.concatenate(ref_basis.info["subdomain_omega2"]), rtol=1e-10
    )


def test_splu_reference_is_the_theorem_basis(mid, splu_reference):
    # an independent check that the splu path itself is right: the ordinary rows of T
    # satisfy K_oo T_o = R exactly for the retained-DOF columns (R = -K[o, s]).
    model, _, retained = mid
    basis, _ = splu_reference
    o = np.setdiff1d(np.arange(model.n_dof), retained)
    T = basis.T
    s_cols = np.flatnonzero(np.abs(T[retained]).sum(axis=0) > 0)
    assert s_cols.size == retained.size
    K = model.K
    res = K[o][:, o] @ T[o][:, s_cols] + K[o][:, retained] @ T[retained][:, s_cols]
    assert np.abs(res).max() < 1e-9 * np.abs(K[o][:, retained]).max()


@pytest.mark.parametrize("solver", ALL)
def test_block_solve_equals_splu_and_single_solves(mid, solver):
    model, _, _ = mid
    rng = np.random.default_rng(7)
    B = rng.standard_normal((model.n_dof, 9))
    F = factorize(model.K, solver=solver)
    assert F.backend == solver
    X = F.solve(B)
    X_ref = factorize(model.K, solver="splu").solve(B)
    assert X.shape == B.shape
    assert np.abs(X - X_ref).max() < 1e-10 * np.abs(X_ref).max()
    x3 = F.solve(B[:, 3])
    assert x3.shape == (model.n_dof,)
    assert np.abs(x3 - X[:, 3]).max() < 1e-12 * np.abs(X[:, 3]).max()
    res = model.K @ X - B
    assert np.linalg.norm(res) < 1e-10 * np.linalg.norm(B)
    # a Cholesky-type factor holds at least the lower triangle of A
    assert F.factor_nnz >= sp.tril(model.K).nnz


@pytest.mark.parametrize("solver", ALL)
def test_two_live_factors_do_not_share_state(mid, solver):
    model, _, _ = mid
    B = np.random.default_rng(3).standard_normal((model.n_dof, 3))
    F1 = factorize(model.K, solver=solver)
    F2 = factorize(model.K + 5.0 * model.M, solver=solver)
    X1 = F1.solve(B)
    X2 = F2.solve(B)
    X1b = F1.solve(B)  # after F2 was made and used
    np.testing.assert_array_equal(X1, X1b)
    assert np.linalg.norm((model.K + 5.0 * model.M) @ X2 - B) < 1e-10 * np.linalg.norm(B)


@pytest.fixture(scope="module")
def free():
    """The 6 x 3 x 3 lattice without its clamp: K is singular (6 rigid-body modes)."""
    real = truss.truss_model
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(truss, "truss_model", lambda *a, **k: real(*a, **{**k, "clamped": ()}))
        model = truss.lattice_truss(6, 3, 3)
    w = sla.eigh(model.K.toarray(), model.M.toarray(), eigvals_only=True)
    assert np.sum(np.abs(w) < 1e-6 * w.max()) >= 6  # rigid-body modes (and mechanisms)
    return model


@pytest.mark.parametrize("solver", ALL)
def test_singular_and_indefinite_matrices_raise(free, solver):
    cases = {
        "free-free stiffness": free.K,
        "zero diagonal": sp.diags([1.0, 0.0, 2.0]).tocsr(),
        "negative definite": -sp.identity(5, format="csr"),
        "rank one block": sp.csr_matrix(np.array([[4.0, 2, 0], [2, 1, 0], [0, 0, 3]])),
    }
    for label, A in cases.items():
        with pytest.raises(SingularMatrixError):
            factorize(A, solver=solver, name=label)


@pytest.mark.parametrize("solver", ALL)
def test_free_free_detection_in_reduction_still_works(free, solver):
    part = slab_partition(free, 2)
    with pytest.raises(FreeFreeError):
        partitioned_basis(
            free, part, [3, 3], retained=np.array([0]), solver=solver, free_free="error"
        )


def test_missing_backend_falls_back_to_splu_with_a_warning(monkeypatch, mid):
    model, _, _ = mid
    monkeypatch.setattr(factor, "_BACKENDS", {"splu": factor._BACKENDS["splu"]})
    assert available_solvers() == ["splu"]
    for name in ("pardiso", "cholmod"):
        with pytest.warns(RuntimeWarning, match=f"{name}.*not installed.*splu"):
            F = factorize(model.K, solver=name)
        assert F.backend == "splu"
    assert factorize(model.K, solver="auto").backend == "splu"


def test_auto_prefers_pardiso_then_cholmod(monkeypatch):
    fake = dict.fromkeys(("splu", "cholmod"), factor._BACKENDS["splu"])
    monkeypatch.setattr(factor, "_BACKENDS", fake)
    assert available_solvers() == ["cholmod", "splu"]
    # the one "auto" rule: the fastest installed; for an indefinite matrix (the inertia
    # of a Sturm count) the fastest that factors one itself, so never CHOLMOD
    assert linalg.resolve_solver("auto") == "cholmod"
    assert linalg.resolve_solver("auto", definite=False) == "splu"
    fake["pardiso"] = factor._BACKENDS["splu"]
    assert available_solvers() == ["pardiso", "cholmod", "splu"]
    assert linalg.resolve_solver("auto") == linalg.resolve_solver("auto", definite=False)
    assert linalg.resolve_solver("auto") == "pardiso"
    assert linalg.resolve_solver("splu") == "splu"


def test_unknown_solver_is_an_error():
    with pytest.raises(ValueError, match="unknown solver 'umfpack'"):
        factorize(sp.identity(3, format="csr"), solver="umfpack")


@pytest.mark.parametrize("solver", ALL)
def test_lowest_modes_sparse_path_matches_dense_eigh(solver):
    model = lattice_truss(20, 4, 3)  # 684 DOF
    assert model.n_dof > linalg.DENSE_EIG_MAX
    w, V = lowest_modes(model.K, model.M, 8, solver=solver)
    w_ref = sla.eigh(model.K.toarray(), model.M.toarray(), eigvals_only=True)[:8]
    np.testing.assert_allclose(w, w_ref, rtol=1e-10)
    np.testing.assert_allclose(V.T @ (model.M @ V), np.eye(8), atol=1e-10)
    res = model.K @ V - (model.M @ V) * w
    assert np.abs(res).max() < 1e-8 * np.abs(model.K @ V).max()


def test_auto_shift_takes_the_mass_shift_only_for_a_singular_K():
    # the one "singular, so shift by the mass" rule: a free lattice (six rigid-body
    # modes) on the sparse path, against dense eigh; a clamped one is not shifted
    free = lattice_truss(20, 4, 3, clamped=False)
    assert free.n_dof > linalg.DENSE_EIG_MAX
    _, shift = linalg.factor_with_mass_shift(free.K, free.M, solver="splu")
    assert shift == -linalg.mass_shift(free.K, free.M) < 0
    clamped = lattice_truss(20, 4, 3)
    assert linalg.factor_with_mass_shift(clamped.K, clamped.M, solver="splu")[1] == 0.0
    w, V = lowest_modes(free.K, free.M, 14, solver="splu", shift="auto")
    w_ref = sla.eigh(free.K.toarray(), free.M.toarray(), eigvals_only=True)[:14]
    scale = linalg.pencil_scale(free.K, free.M)
    zero = linalg.is_rigid(w_ref, scale)
    assert zero.sum() >= 6 and not zero.all()  # rigid-body modes (and mechanisms)
    np.testing.assert_array_equal(linalg.is_rigid(w, scale), zero)
    np.testing.assert_allclose(w[~zero], w_ref[~zero], rtol=1e-9)
    np.testing.assert_allclose(V.T @ (free.M @ V), np.eye(14), atol=1e-9)


@pytest.mark.parametrize("solver", ALL)
def test_indefinite_factorization_solves_K_minus_w2_M(solver):
    from partcb.truss import lattice_truss

    m = lattice_truss(6, 3, 3)
    w2 = 1.5 * lowest_modes(m.K, m.M, 5, solver="splu")[0][-1]  # above 5 resonances
    A = (m.K - w2 * m.M).tocsr()
    B = np.random.default_rng(0).normal(size=(m.n_dof, 3))
    X = factorize(A, solver=solver, definite=False).solve(B)
    assert np.linalg.norm(A @ X - B) <= 1e-9 * np.linalg.norm(B)
    if solver != "splu":  # SuperLU cannot tell indefinite once it pivoted off the diagonal
        with pytest.raises(SingularMatrixError):
            factorize(A, solver=solver)  # the SPD path refuses it


def test_is_rigid_is_relative_to_the_spectrum_scale():
    # round-off zeros are rigid; a soft genuine mode beside a stiff one is not
    w2 = np.array([-3e-5, 2e-4, 100.0, 1e12])
    np.testing.assert_array_equal(linalg.is_rigid(w2), [True, True, False, False])
    np.testing.assert_array_equal(linalg.is_rigid(w2, scale=1.0), [False, False, False, False])
