"""LQG costs and Gramians on a physically scaled structure, against independent references.

A steel lattice of 1 cm cells (omega from 6e4 to 5e5 rad/s, static gain ~3e-8 m/N): the
modal state ``[zeta; zeta']`` spans ten decades, and a Lyapunov solve in it gave
negative costs (``J_full = -3.7e6``; it is 3.8e5). The references here solve the same
closed loop in energy coordinates ``[omega zeta; zeta']`` (chosen from the physics,
not by the package's balancing) and by the eigen-decomposition of the loop.
"""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import partcb.lqg as lqg_mod
from partcb import lattice_truss
from partcb.lqg import LQGWeights, closed_loop, closed_loop_check, full_lqg_cost, lqg_design
from partcb.methods import reduce
from partcb.metrics import reference


@pytest.fixture(scope="module")
def steel():
    model = lattice_truss(3, 3, 3, spacing=0.01, E=2.1e11, A=1e-5, rho=7850.0)
    dofs = [53, 50]  # z forces at two tip nodes, collocated displacement sensors
    B0 = sp.csr_matrix((np.ones(2), (dofs, [0, 1])), shape=(model.n_dof, 2))
    model = model.with_(B0=B0, S1=sp.csr_matrix(B0.T))
    ref = reference(model, xi=0.005)
    return model, ref, full_lqg_cost(ref, LQGWeights())


def _energy_cost(plant_w2, ctrl_w2, plant, ctrl, weights, g0):
    """The closed loop's cost in energy coordinates ``[omega zeta; zeta']`` (dense scipy)."""
    K, L = lqg_design(*ctrl, weights, g0)
    A_cl, B_cl, C_cl = closed_loop(plant, ctrl, K, L, weights, g0)
    t = np.concatenate([1 / np.sqrt(plant_w2), np.ones(plant_w2.size)])
    t = np.concatenate([t, 1 / np.sqrt(ctrl_w2), np.ones(ctrl_w2.size)])  # x = diag(t) x_e
    A_e, B_e, C_e = A_cl * t[None, :] / t[:, None], B_cl / t[:, None], C_cl * t[None, :]
    P = sla.solve_continuous_lyapunov(A_e, -B_e @ B_e.T)
    # the same cost from the loop's poles: int |C e^{At} B|^2 dt summed over pole pairs
    lam, V = np.linalg.eig(A_e)
    CV, VB = C_e @ V, np.linalg.solve(V, B_e)
    X = (VB @ VB.conj().T) * (CV.T @ CV.conj())
    J_eig = float(np.real(np.sum(X / -(lam[:, None] + lam.conj()[None, :]))))
    return float(np.trace(C_e @ P @ C_e.T)), J_eig


def test_full_lqg_cost_of_a_steel_lattice_is_right(steel):
    model, ref, J = steel
    assert np.sqrt(ref.omega2[0]) > 1e4 and np.sqrt(ref.omega2[-1]) > 1e5  # the scales
    plant = ref.ss[:3]
    J_energy, J_eig = _energy_cost(ref.omega2, ref.omega2, plant, plant, LQGWeights(), ref.g0)
    assert J_eig == pytest.approx(J_energy, rel=1e-8)  # the two references agree
    assert J > 0 and J == pytest.approx(J_energy, rel=1e-8)


@pytest.mark.parametrize("n_modes", [10, 54])
def test_rom_lqg_cost_on_a_steel_lattice_is_right_and_above_the_optimum(steel, n_modes):
    model, ref, J_full = steel
    w = LQGWeights()
    rom = reduce(model, "modal", n_modes=n_modes)
    ss = rom.state_space(ref.xi)
    cl = closed_loop_check(ss, ref, weights=w, J_full=J_full)
    assert cl["closed_loop_stable"] and cl["closed_loop_note"] is None
    J_energy, J_eig = _energy_cost(ref.omega2, rom.omega2, ref.ss[:3], ss[:3], w, ref.g0)
    assert J_eig == pytest.approx(J_energy, rel=1e-8)
    assert cl["J"] == pytest.approx(J_energy, rel=1e-8)
    # the complete model's controller is optimal: nothing closed on it costs less
    assert cl["J_ratio"] >= 1 - lqg_mod.J_RATIO_RTOL
    if n_modes == model.n_dof:  # the ROM is the complete model: the same controller
        assert cl["J_ratio"] == pytest.approx(1.0, rel=1e-8)
    else:
        assert cl["J_ratio"] > 1.01


def test_an_inaccurate_lyapunov_solve_is_refused(steel, monkeypatch):
    model, ref, _ = steel
    rom = reduce(model, "modal", n_modes=10)
    solve = sla.solve_continuous_lyapunov
    # a solver that returns a wrong (indefinite) solution: the cost is not reported
    monkeypatch.setattr(lqg_mod.sla, "solve_continuous_lyapunov", lambda a, q: -solve(a, q))
    cl = closed_loop_check(rom.state_space(ref.xi), ref)
    assert cl["J"] is None and cl["J_ratio"] is None
    assert cl["closed_loop_note"].startswith("LQG cost not computed: the closed-loop Lyapunov")
    assert cl["closed_loop_stable"]  # the poles stand


def test_a_cost_below_the_optimum_is_not_reported(steel, monkeypatch):
    model, ref, J_full = steel
    cost = lqg_mod.lqg_cost
    monkeypatch.setattr(lqg_mod, "lqg_cost", lambda *a: 0.5 * cost(*a))
    rom = reduce(model, "modal", n_modes=10)
    cl = closed_loop_check(rom.state_space(ref.xi), ref, J_full=J_full)
    assert cl["J"] is None and cl["J_ratio"] is None
    assert "J / J_full = 0.96" in cl["closed_loop_note"]  # 1.93 / 2


def _lattice(spacing, E, A, rho):
    model = lattice_truss(3, 3, 3, spacing=spacing, E=E, A=A, rho=rho)
    B0 = sp.csr_matrix((np.ones(2), ([53, 50], [0, 1])), shape=(model.n_dof, 2))
    return model.with_(B0=B0, S1=sp.csr_matrix(B0.T))


def test_balanced_truncation_of_a_steel_lattice(steel):
    # the steel lattice is the unit lattice (E = A = rho = spacing = 1) with K scaled by
    # c = E A / spacing = 2.1e8 and M by rho A spacing: its transfer function is the unit
    # one at scaled frequency over c, so its Hankel singular values are the unit ones / c
    model, ref, _ = steel
    rom = reduce(model, "balanced", n_modes=10, xi=0.005)  # slycot failed here
    unit = reduce(_lattice(1.0, 1.0, 1.0, 1.0), "balanced", n_modes=10, xi=0.005)
    hsv, hsv_unit = np.array(rom.info["hsv"]), np.array(unit.info["hsv"])
    big = hsv_unit > 1e-8 * hsv_unit[0]
    np.testing.assert_allclose(hsv[big], hsv_unit[big] / 2.1e8, rtol=1e-6)
    # and the ROM obeys the H-infinity bound 2 sum(discarded HSV) on a dense grid
    from partcb.metrics import sigma_max, ss_frf

    w = np.sqrt(ref.omega2)
    w = np.sort(np.concatenate([w, np.geomspace(w[0] / 10, 2 * w[-1], 2000)]))
    err = sigma_max(ss_frf(*rom.state_space(), w) - ss_frf(*ref.ss, w)).max()
    assert 0.01 * hsv[20:].sum() < err <= 2 * hsv[20:].sum()
