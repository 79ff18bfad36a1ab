"""The small-gain certificate of a loop designed on a ROM, against the dense complete model."""

import numpy as np
from helpers import random_model
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from partcb.frfbound import residual_data, rho_global
from partcb.lqg import LQGWeights, closed_loop, lqg_design
from partcb.methods import reduce
from partcb.metrics import reference
from partcb.partition import Partition
from partcb.smallgain import (
    _residual_systems,
    _series,
    certify_loop,
    hinf_norm,
    loop_transfer,
    small_gain_certificate,
)

XI = 0.1


def _setup(seed, method, xi=XI):
    model = random_model(20, seed=seed, n_in=1)
    if method == "modal_static":
        rom = reduce(model, "modal_static", n_modes=10)
    else:
        part = Partition((np.arange(20) * 2) // 20)
        rom = reduce(model, partition=part, n_modes=[5, 5], tol=method or 0)
    return model, rom, reference(model, xi=xi)


def _true_small_gain(model, rom, ref, K, L, omega, xi=XI):
    """``max_w sigma(G - G_r) sigma(R)`` on a grid, from the dense complete model."""
    A, B, C, _ = ref.ss
    Ar, Br, Cr, _ = rom.state_space(xi)
    RA, RB, RC, _ = loop_transfer(Ar, Br, Cr, K, L)
    out = 0.0
    for w in omega:
        G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        Gr = Cr @ np.linalg.solve(1j * w * np.eye(Ar.shape[0]) - Ar, Br)
        Rw = RC @ np.linalg.solve(1j * w * np.eye(RA.shape[0]) - RA, RB)
        out = max(out, np.linalg.norm(G - Gr, 2) * np.linalg.norm(Rw, 2))
    return out


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 1000),
    method=st.sampled_from([None, 1e-10, "modal_static"]),
    log_q=st.floats(-3, 2),
    log_r=st.floats(-1, 1),
    xi=st.sampled_from([0.02, XI]),
)
def test_certified_loop_is_stable_on_the_complete_model(seed, method, log_q, log_r, xi):
    model, rom, ref = _setup(seed, method, xi)
    w = LQGWeights(q_y=10**log_q, r_u=10**log_r)
    ss = rom.state_space(xi)
    K, L = lqg_design(ss[0], ss[1], ss[2], w, ref.g0)
    cert = small_gain_certificate(ss, K, L, data=residual_data(model, rom, xi=xi))
    A_cl, _, _ = closed_loop(ref.ss[:3], ss[:3], K, L, w, ref.g0)
    stable = np.linalg.eigvals(A_cl).real.max() < 0
    if cert["certified_stable"]:
        assert stable
    # the margin bounds the true small-gain product (sampled) from above
    top = np.sqrt(ref.omega2.max())
    omega = np.concatenate([np.linspace(0, 1.5 * top, 150), np.sqrt(ref.omega2)])
    true = _true_small_gain(model, rom, ref, K, L, omega, xi)
    assert cert["small_gain_margin"] >= true * (1 - 1e-6)


def test_a_refined_rom_with_a_gentle_controller_is_certified():
    model, rom, ref = _setup(1, 1e-10)
    res = certify_loop(model, rom, xi=XI, g0=ref.g0, weights=LQGWeights(q_y=1e-2), omega=ref.omega)
    assert res["certified_stable"] is True and res["small_gain_margin"] < 1
    assert res["frf_bound_hinf"] > 0


def test_an_unstable_loop_is_not_certified():
    # the ROM without static correction and a strong controller: the complete loop is
    # unstable, and the certificate must not claim otherwise
    model, rom, ref = _setup(2, None)
    for q in (1e2, 1e4):
        w = LQGWeights(q_y=q, v=1e-6)
        ss = rom.state_space(XI)
        K, L = lqg_design(ss[0], ss[1], ss[2], w, ref.g0)
        A_cl, _, _ = closed_loop(ref.ss[:3], ss[:3], K, L, w, ref.g0)
        cert = small_gain_certificate(ss, K, L, data=residual_data(model, rom, xi=XI))
        if np.linalg.eigvals(A_cl).real.max() >= 0:
            assert not cert["certified_stable"]


def test_block_scalings_never_loosen_the_unscaled_margin():
    # the scaled margin is the norm of one rescaling of the same loop: it may only be
    # smaller than 2 rho ||V_p R V_d'||_inf (the unscaled form, t = d = 1 and ||E|| <= 2 rho)
    model, rom, ref = _setup(4, 1e-10, 0.02)
    ss = rom.state_space(0.02)
    K, L = lqg_design(ss[0], ss[1], ss[2], LQGWeights(), ref.g0)
    d = residual_data(model, rom, xi=0.02)
    cert = small_gain_certificate(ss, K, L, data=d)
    Vp, VdT = _residual_systems(d, ss[0])
    H = _series(_series(VdT, loop_transfer(ss[0], ss[1], ss[2], K, L)), Vp)
    unscaled = 2 * rho_global(d.xi_min) * hinf_norm(*H)
    assert cert["small_gain_margin"] <= unscaled * (1 + 1e-6)
