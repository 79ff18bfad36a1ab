"""``partcb.rom.modal_damping``, one damping rule for every method: modal ratios xi add
to the projected viscous C.

With every mode kept a ROM is the model it came from, so its FRF must equal the full
damped FRF of ``M s^2 + (C + C_xi) s + K``, with ``C_xi`` the modal damping of the
full model, built here independently from a dense eigen-decomposition.
"""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from partcb import StructuralModel
from partcb.methods import METHOD_NAMES, reduce
from partcb.partition import Partition
from partcb.response import frf_modal, rom_modal_system

N, XI = 6, 0.02
OMEGA = np.linspace(0.0, 12.0, 97)
RETAINED = np.array([2, 5])


@pytest.fixture(scope="module")
def chain():
    # a clamped spring-mass chain, uneven so that no two eigenvalues are close
    k = np.array([900.0, 700.0, 1100.0, 500.0, 800.0, 600.0])
    m = np.array([1.0, 1.5, 0.8, 1.2, 0.9, 1.1])
    K = np.diag(k + np.r_[k[1:], 0.0]) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    B0 = np.zeros((N, 1))
    B0[5, 0] = 1.0
    S1 = np.zeros((2, N))
    S1[0, 2] = S1[1, 5] = 1.0
    S2 = np.zeros((2, N))
    S2[1, 5] = 0.3  # a velocity sensor too, so both output terms of Eq. 18 count
    model = StructuralModel(
        K=sp.csr_matrix(K),
        M=sp.diags(m).tocsr(),
        C=sp.csr_matrix(0.01 * K),
        B0=sp.csr_matrix(B0),
        S1=sp.csr_matrix(S1),
        S2=sp.csr_matrix(S2),
    )
    return model, K, np.diag(m), 0.01 * K, B0, S1, S2


def _full_frf(K, M, C, B0, S1, S2):
    w2, Phi = sla.eigh(K, M)  # mass-normalised
    C_xi = M @ Phi @ np.diag(2 * XI * np.sqrt(w2)) @ Phi.T @ M
    H = [
        (S1 + 1j * w * S2) @ np.linalg.solve(K - w**2 * M + 1j * w * (C + C_xi), B0) for w in OMEGA
    ]
    return np.asarray(H)


def _ss_frf(A, B, C, D):
    n = A.shape[0]
    return np.asarray([C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D for w in OMEGA])


PART = Partition(np.array([0, 0, 0, 1, 1, 1]))
ALL_MODES = {
    "partitioned": {"partition": PART, "n_modes": [2, 2], "retained": RETAINED},
    "partitioned_refined": {"partition": PART, "n_modes": [2, 2], "retained": RETAINED},
    "modal": {"n_modes": N},
    "modal_static": {"n_modes": N},
    "guyan": {"retained": np.arange(N)},
    "craig_bampton": {"partition": PART, "n_modes": 4, "retained": RETAINED},
    "balanced": {"n_modes": N, "xi": XI},
}


def test_every_registered_method_is_covered():
    assert set(ALL_MODES) == set(METHOD_NAMES)


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_all_modes_kept_gives_the_full_damped_frf(chain, method):
    if method == "balanced":
        pytest.importorskip("control")
    model, *dense = chain
    H_ref = _full_frf(*dense)
    rom = reduce(model, method, solver="splu", **ALL_MODES[method])
    assert rom.n_r == N
    H = _ss_frf(*rom.state_space(XI))
    scale = np.abs(H_ref).max()
    np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-8 * scale)
    if method != "balanced":  # the modal FRF of Eq. 18, the other path to the same number
        H_m = frf_modal(rom_modal_system(rom), OMEGA, XI)
        np.testing.assert_allclose(H_m, H_ref, rtol=0, atol=1e-8 * scale)


def test_the_damping_is_not_dropped(chain):
    # the test above would be blind if C or xi had no effect at these frequencies
    model, K, M, C, B0, S1, S2 = chain
    H_ref = _full_frf(K, M, C, B0, S1, S2)
    rom = reduce(model, "modal", n_modes=N)
    scale = np.abs(H_ref).max()
    for xi, C_ in ((0.0, C), (XI, None)):
        rom_ = rom if C_ is not None else reduce(model.with_(C=None), "modal", n_modes=N)
        H = _ss_frf(*rom_.state_space(xi))
        assert np.abs(H - H_ref).max() > 1e-3 * scale
