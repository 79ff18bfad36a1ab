"""``partcb.linalg`` back ends and ``partcb.model``: an indefinite K is refused by every
back end; a massless DOF works; a model without mass is refused."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from helpers import random_model

from partcb import StructuralModel, reduce
from partcb.check import check_rom
from partcb.errors import ModelError, SingularMatrixError
from partcb.linalg import available_solvers, dense_modes, factorize, lowest_modes
from partcb.partition import Partition

N = 40
PART = Partition.from_sets([np.arange(20), np.arange(20, N)], N)


def _indefinite(where: str) -> StructuralModel:
    """A model whose K has one negative eigenvalue (-0.5) and a positive diagonal."""
    m = random_model(N, seed=1)
    K, M = m.K.toarray(), m.M.toarray()
    if where == "everywhere":  # a rank-one update along the lowest mode
        w, V = sla.eigh(K, M)
        v = M @ V[:, 0]
        K = K - (w[0] + 0.5) * np.outer(v, v)
    else:  # only the coupling of the two retained DOF: K_oo stays positive definite
        a, b = np.flatnonzero(np.asarray(m.B0.sum(axis=1)).ravel())
        K[a, b] = K[b, a] = 3 * max(K[a, a], K[b, b])
    assert K.diagonal().min() > 0 and sla.eigh(K, M, eigvals_only=True)[0] < -0.1
    return m.with_(K=sp.csr_matrix(K))


@pytest.mark.parametrize("solver", available_solvers())
@pytest.mark.parametrize("where", ["everywhere", "retained"])
@pytest.mark.parametrize(
    "method, n_modes",
    [("partitioned", [3, 3]), ("partitioned_refined", [3, 3]), ("modal", 6), ("guyan", None)],
)
def test_indefinite_K_refused_by_every_backend(solver, where, method, n_modes):
    model = _indefinite(where)
    with pytest.raises(SingularMatrixError, match="K is not positive semi-definite"):
        reduce(model, method, partition=PART, n_modes=n_modes, solver=solver)


@pytest.mark.parametrize("solver", available_solvers())
def test_factor_sign_test_is_the_same_for_every_backend(solver):
    # off-diagonal pivoting hid this one from SuperLU: |U_ii| > 0 but it is indefinite
    A = sp.csr_matrix(np.array([[1.0, 3.0], [3.0, 2.0]]))
    with pytest.raises(SingularMatrixError):
        factorize(A, solver)
    factorize(sp.csr_matrix(np.array([[2.0, 1.0], [1.0, 2.0]])), solver)


def _massless():
    """The random model with every sixth DOF massless, and the exact finite spectrum."""
    m = random_model(N, seed=2)
    d = m.M.diagonal().copy()
    # rotations without rotary inertia, say; the retained (actuator) DOF keep their mass
    ml = np.setdiff1d(np.arange(3, N, 6), np.flatnonzero(np.asarray(m.B0.sum(axis=1))))
    d[ml] = 0.0
    model = m.with_(M=sp.diags(d).tocsr())
    K = model.K.toarray()
    mas = np.setdiff1d(np.arange(N), ml)
    # the massless DOF condensed by hand: K_mm - K_m0 K_00^-1 K_0m on the massive DOF
    Kc = K[np.ix_(mas, mas)] - K[np.ix_(mas, ml)] @ np.linalg.solve(
        K[np.ix_(ml, ml)], K[np.ix_(ml, mas)]
    )
    w_ref = sla.eigh(Kc, np.diag(d[mas]), eigvals_only=True)
    return model, w_ref


def test_massless_dof_dense_and_sparse_solves(monkeypatch):
    model, w_ref = _massless()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w, Phi = dense_modes(model.K.toarray(), model.M.toarray())
        assert w.size == w_ref.size  # only the finite eigenvalues
        np.testing.assert_allclose(w, w_ref, rtol=1e-10)
        np.testing.assert_allclose(Phi.T @ model.M @ Phi, np.eye(w.size), atol=1e-10)
        np.testing.assert_allclose(model.K @ Phi, model.M @ Phi * w, atol=1e-8)
        import partcb.linalg.eigen as eigen

        monkeypatch.setattr(eigen, "DENSE_EIG_MAX", 10)  # the ARPACK path
        w6, _ = lowest_modes(model.K, model.M, 6)
        np.testing.assert_allclose(w6, w_ref[:6], rtol=1e-9)


def test_massless_dof_reduce_and_check():
    model, w_ref = _massless()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for method, n_modes in [("partitioned", 10), ("modal", 10), ("craig_bampton", 10)]:
            rom = reduce(model, method, partition=PART, n_modes=n_modes)
            assert np.linalg.eigvalsh(rom.M_red).min() > 0
            # Rayleigh-Ritz: upper bounds, close for the lowest modes
            assert np.all(rom.omega2[:4] >= w_ref[:4] * (1 - 1e-10))
            np.testing.assert_allclose(rom.omega2[:4], w_ref[:4], rtol=1e-2)
        # every mode with mass kept: the exact finite spectrum
        rom = reduce(model, partition=PART, n_modes=w_ref.size - 2)
        np.testing.assert_allclose(rom.omega2[: w_ref.size], w_ref, rtol=1e-9)
        rep = check_rom(model, reduce(model, "partitioned_refined", partition=PART, n_modes=10))
        assert np.max(np.abs(rep.freq_rel_err[:4])) < 1e-8
        assert rep.mac_diag[:4].min() > 0.999


def test_mass_free_models_refused():
    m = random_model(N, seed=2)
    with pytest.raises(ModelError, match="no mass"):
        m.with_(M=sp.csr_matrix((N, N)))
    with pytest.raises(ModelError, match="carry mass"):  # more modes than massive DOF
        d = m.M.diagonal().copy()
        d[5:] = 0.0
        reduce(m.with_(M=sp.diags(d).tocsr()), "modal", n_modes=10)
