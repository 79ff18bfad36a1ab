"""``partcb.response``: analytic Duhamel responses against numerical simulation, and
the error measures."""

import numpy as np
import pytest
import scipy.signal as sig
from scipy.integrate import solve_ivp

from partcb import ModelError, paper_truss
from partcb.methods import reduce
from partcb.partition import Partition
from partcb.response import (
    ModalSystem,
    cumulative_error,
    frf_full,
    frf_modal,
    full_modes,
    mac,
    max_error,
    modal_response,
    rom_modal_system,
)


@pytest.fixture(scope="module")
def rom():
    pt = paper_truss()
    part = Partition.from_sets(pt.subdomains, 84)
    return pt, reduce(pt.model, partition=part, n_modes=[10, 20])


@pytest.mark.parametrize("xi", [0.0, 0.02])
def test_state_space_simulation_equals_duhamel_step(rom, xi):
    pt, r = rom
    A, B, C, D = r.state_space(xi)
    t = np.linspace(0, 0.05, 501)
    u = np.ones((t.size, 1))
    # lsim discretises exactly (matrix exponential) for a piecewise-constant input
    _, y_sim, _ = sig.lsim((A, B, C, D), u, t)
    y_duh = modal_response(rom_modal_system(r), t, xi=xi)[:, 0]
    assert np.abs(y_sim - y_duh).max() <= 1e-9 * np.abs(y_duh).max()


def test_state_space_ode_equals_duhamel_impulse(rom):
    pt, r = rom
    A, B, C, D = r.state_space(0.01)
    t = np.linspace(0, 0.05, 201)
    # unit impulse = initial state B
    sol = solve_ivp(
        lambda _, x: A @ x, (0, t[-1]), B[:, 0], t_eval=t, rtol=1e-11, atol=1e-14, method="DOP853"
    )
    y_ode = (C @ sol.y)[0]
    y_duh = modal_response(rom_modal_system(r), t, kind="impulse", xi=0.01)[:, 0]
    assert np.abs(y_ode - y_duh).max() <= 1e-7 * np.abs(y_duh).max()


def test_single_oscillator_closed_form():
    w2, f = 4.0, 3.0
    sys = ModalSystem([w2], [[f]], [[1.0]], [[0.0]])
    t = np.linspace(0, 10, 1001)
    y = modal_response(sys, t)[:, 0]
    assert np.allclose(y, f / w2 * (1 - np.cos(2 * t)), atol=1e-14)
    # rigid-body mode: y = f t^2 / 2
    sys0 = ModalSystem([0.0, w2], [[f], [0.0]], [[1.0, 0.0]], [[0.0, 0.0]])
    assert np.allclose(modal_response(sys0, t)[:, 0], 0.5 * f * t**2, rtol=1e-14)
    # velocity output of the impulse response: d/dt sin(wt)/w = cos(wt)
    sysv = ModalSystem([w2], [[1.0]], [[0.0]], [[1.0]])
    assert np.allclose(modal_response(sysv, t, kind="impulse")[:, 0], np.cos(2 * t), atol=1e-14)


def test_damping_ratio_of_one_is_refused():
    sys = ModalSystem([1.0], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ModelError):
        modal_response(sys, np.linspace(0, 1, 3), xi=1.0)


def test_cumulative_error_exact_for_linear():
    t = np.linspace(0, 2, 11)
    assert cumulative_error(t, 3 * t, t) == pytest.approx(4.0, rel=1e-14)  # int 2t dt
    assert max_error(3 * t, t) == pytest.approx(4.0)


def test_mac_is_scale_invariant_bounded_and_identity_for_orthonormal():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(10, 3))
    Mac = mac(A, -2.0 * A)
    assert np.allclose(np.diag(Mac), 1.0)
    assert np.all((Mac >= 0) & (Mac <= 1 + 1e-12))
    Q, _ = np.linalg.qr(A)
    assert np.allclose(mac(Q, Q), np.eye(3), atol=1e-14)


def test_ds_all_modes_equals_static_limit():
    # with damping the step response settles on the static solution K^-1 B0
    import scipy.sparse.linalg as spla

    pt = paper_truss()
    m = pt.model
    w, Phi = full_modes(m)
    sys = ModalSystem(w, (m.B0.T @ Phi).T, m.S1 @ Phi, m.S2 @ Phi)
    y_end = modal_response(sys, np.array([0.0, 2000.0]), xi=0.3)[-1, 0]
    y_static = (m.S1 @ spla.spsolve(m.K.tocsc(), m.B0.toarray()[:, 0]))[0]
    assert y_end == pytest.approx(y_static, rel=1e-10)


def test_frf_full_equals_modal_of_all_modes():
    pt = paper_truss()
    m = pt.model
    w, Phi = full_modes(m)
    sys = ModalSystem(w, (m.B0.T @ Phi).T, m.S1 @ Phi, m.S2 @ Phi)
    omega = np.array([0.0, 0.3, 5.0, 31.0])
    assert np.allclose(frf_full(m, omega), frf_modal(sys, omega), rtol=1e-9)


def test_small_genuine_mode_beside_a_stiff_one_is_not_rigid():
    # a soft mode next to a very stiff local one keeps its own oscillation
    sys = ModalSystem([100.0, 1e12], [[1.0], [1.0]], [[1.0, 0.0]], [[0.0, 0.0]])
    t = np.linspace(0, 0.5, 11)
    y = modal_response(sys, t)[:, 0]
    assert np.allclose(y, (1 - np.cos(10 * t)) / 100, rtol=1e-12, atol=1e-18)


def test_damped_impulse_of_rigid_mode_has_constant_velocity():
    # zeta'' = delta: velocity 1 for all t whatever the damping ratio of the other modes
    sys = ModalSystem([0.0, 4.0], [[1.0], [0.0]], [[0.0, 0.0]], [[1.0, 0.0]])
    t = np.array([0.0, 1.0, 10.0])
    v = modal_response(sys, t, kind="impulse", xi=0.05)[:, 0]
    assert np.allclose(v, 1.0, rtol=1e-14)


@pytest.mark.parametrize("xi", [0.0, 0.3])
def test_tiny_times_have_no_cancellation(xi):
    # s(t) -> t^2/2 as t -> 0; the naive 1 - cos form loses every digit here
    sys = ModalSystem([1e4], [[1.0]], [[1.0]], [[0.0]])
    t = np.array([1e-9])
    assert modal_response(sys, t, xi=xi)[0, 0] == pytest.approx(0.5e-18, rel=1e-6)
