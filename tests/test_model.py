"""``partcb.model``, ``partcb.truss`` and ``partcb.partition.Partition``: model
validation, DOF labels and the truss builder, against hand calculations."""

import numpy as np
import pytest
import scipy.sparse as sp

from partcb import ModelError, StructuralModel, parse_dofs, retained_dofs, truss_model
from partcb.partition import Partition


def _ok():
    K = sp.csr_matrix(np.array([[2.0, -1.0], [-1.0, 2.0]]))
    return K, sp.identity(2, format="csr")


def test_bar_stiffness_and_lumped_mass_by_hand():
    L, E, A, rho, m_pt = 2.0, 7e10, 1e-4, 2700.0, 5.0
    n = np.array([1.0, 2.0, 2.0]) / 3.0
    coords = np.array([[0.0, 0, 0], L * n])
    model = truss_model(
        coords, np.array([[0, 1]]), E=E, A=A, rho=rho, point_masses={1: m_pt}, clamped=[0]
    )
    assert model.n_dof == 3
    assert np.allclose(model.K.toarray(), E * A / L * np.outer(n, n), rtol=1e-14)
    assert np.allclose(model.M.diagonal(), rho * A * L / 2 + m_pt)
    assert model.labels == ("1:UX", "1:UY", "1:UZ")


def test_validation_messages_name_the_matrix():
    K, M = _ok()
    with pytest.raises(ModelError, match=r"K is not symmetric: max \|K - K'\| = 0.5"):
        StructuralModel(K=sp.csr_matrix([[2.0, -1.0], [-1.5, 2.0]]), M=M)
    with pytest.raises(ModelError, match="M has a negative diagonal entry -1 at DOF 1"):
        StructuralModel(K=K, M=sp.diags([1.0, -1.0]))
    with pytest.raises(ModelError, match="K has a non-finite entry"):
        StructuralModel(K=sp.csr_matrix([[np.nan, 0], [0, 1.0]]), M=M)
    with pytest.raises(ModelError, match=r"M has shape \(3, 3\), but K has shape \(2, 2\)"):
        StructuralModel(K=K, M=sp.identity(3))
    with pytest.raises(ModelError, match="K must be square"):
        StructuralModel(K=sp.csr_matrix((2, 3)), M=M)
    with pytest.raises(ModelError, match="B0 has 3 rows"):
        StructuralModel(K=K, M=M, B0=np.ones((3, 1)))
    with pytest.raises(ModelError, match="S1 has 3 columns"):
        StructuralModel(K=K, M=M, S1=np.ones((1, 3)))


def test_model_is_frozen_and_copies_validate():
    K, M = _ok()
    m = StructuralModel(K=K, M=M)
    with pytest.raises(AttributeError):
        m.K = K
    with pytest.raises(ModelError):
        m.with_(M=sp.diags([1.0, -2.0]))
    m2 = m.with_(S1=np.array([[1.0, 0.0]]))
    assert m2.S2.shape == (1, 2) and m2.S2.nnz == 0


def test_dof_labels_parse_and_retained_dofs_include_io():
    coords = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    model = truss_model(
        coords, np.array([[0, 1], [1, 2], [0, 2]]), E=1.0, A=1.0, rho=1.0, node_ids=[10, 20, 30]
    )
    assert parse_dofs(model, "20:UY, 3,10:ux").tolist() == [0, 3, 4]
    with pytest.raises(ModelError, match="unknown DOF label '99:UX'"):
        parse_dofs(model, "99:UX")
    with pytest.raises(ModelError, match="out of range"):
        parse_dofs(model, [9])
    m = model.with_(
        B0=sp.csr_matrix(([1.0], ([5], [0])), shape=(9, 1)),
        S1=sp.csr_matrix(([1.0], ([0], [7])), shape=(1, 9)),
    )
    assert retained_dofs(m, "0").tolist() == [0, 5, 7]


def test_overlapping_missing_and_empty_subdomains_are_refused():
    with pytest.raises(ModelError, match="DOF 2 is in subdomain 0 and in subdomain 1"):
        Partition.from_sets([[0, 1, 2], [2, 3]], 4)
    with pytest.raises(ModelError, match="DOF 3 is in no subdomain"):
        Partition.from_sets([[0, 1], [2]], 4)
    with pytest.raises(ModelError, match="subdomain 1 is empty"):
        Partition.from_sets([[0, 1], []], 2)
    with pytest.raises(ModelError, match="subdomain 1 is empty"):
        Partition(np.array([0, 0, 2]))


@pytest.mark.parametrize("missing", ["K", "M"])
def test_a_missing_matrix_is_a_model_error(missing):
    mats = {"K": sp.identity(3, format="csr"), "M": sp.identity(3, format="csr")}
    mats[missing] = None
    with pytest.raises(ModelError, match=f"{missing}, the .* matrix, is required"):
        StructuralModel(**mats)
