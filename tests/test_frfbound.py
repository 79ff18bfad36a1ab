"""The certified FRF-error bound against dense references (`partcb.frfbound`)."""

import numpy as np
import pytest
import scipy.sparse as sp
from helpers import random_model
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import partcb
from partcb.compare import method_options
from partcb.errors import CertificateError
from partcb.frfbound import (
    frf_error_bound,
    rayleigh_coefficients,
    residual_data,
    rho_global,
)
from partcb.frfgalerkin import spectral_split
from partcb.frfmisfit import misfit_gram_term, residual_bounds
from partcb.linalg import dense_modes
from partcb.methods import reduce
from partcb.partition import Partition
from partcb.rom import Basis, project

GALERKIN = ["partitioned", "partitioned_refined", "modal", "modal_static", "guyan", "craig_bampton"]


def dense_frf(model, omega, xi, ab=(0.0, 0.0)):
    """The complete model's FRF, damped as partcb defines it: C plus xi on every exact mode."""
    lam, Phi = dense_modes(model.K.toarray(), model.M.toarray())
    g = np.asarray((model.B0.T @ Phi).T)
    c1 = np.asarray(model.S1 @ Phi)
    c2 = np.zeros_like(c1) if model.S2 is None else np.asarray(model.S2 @ Phi)
    w = omega[:, None]
    a, b = ab
    d = lam - w**2 + 1j * w * (2 * xi * np.sqrt(lam) + a + b * lam)
    c = c1[None] + 1j * w[:, :, None] * c2[None]
    return np.einsum("wqn,wn,np->wqp", c, 1 / d, g)


def assert_covers(model, rom, omega, xi, ab=(0.0, 0.0)):
    fb = frf_error_bound(model, rom, omega, xi=xi)
    true = np.abs(dense_frf(model, omega, xi, ab) - fb.g_r)
    # the dense reference is itself known to round-off only
    slack = 1e-12 * np.abs(fb.g_r).max()
    worst = np.max(true - fb.bound)
    assert worst <= slack, f"bound below the true error by {worst:.3g} ({rom.method})"
    return fb, true


def _clustered(model):
    """Two unconnected copies of a model: every eigenvalue is double."""
    K = sp.block_diag([model.K, model.K * (1 + 1e-9)]).tocsr()
    M = sp.block_diag([model.M, model.M]).tocsr()
    B0 = sp.vstack([model.B0, model.B0]).tocsr()
    return partcb.StructuralModel(K=K, M=M, B0=B0, S1=B0.T.tocsr())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(14, 36),
    consistent=st.booleans(),
    method=st.sampled_from(GALERKIN + ["random basis"]),
    xi=st.sampled_from([0.002, 0.02, 0.1]),
    rayleigh=st.booleans(),
    clustered=st.booleans(),
    size=st.integers(6, 12),
)
def test_bound_never_below_the_true_error(
    seed, n, consistent, method, xi, rayleigh, clustered, size
):
    model = random_model(n, seed=seed, consistent_mass=consistent, n_in=2)
    if clustered:
        model = _clustered(model)
    rng = np.random.default_rng(seed)
    ab = (0.0, 0.0)
    if rayleigh:
        lam1 = dense_modes(model.K.toarray(), model.M.toarray(), 1)[0][0]
        ab = (1e-3 * np.sqrt(lam1), 1e-3 / np.sqrt(lam1))
        model = model.with_(C=ab[0] * model.M + ab[1] * model.K)
    retained = np.unique(model.B0.tocoo().row)
    if method == "random basis":  # K^-1 B0 is not in its span: the load term is explicit
        T = rng.standard_normal((model.n_dof, size))
        rom = project(model, Basis(T, retained), method="random")
    else:
        part = Partition((np.arange(model.n_dof) * 2) // model.n_dof)
        opts = method_options(method, size, model, partition=part, retained=retained)
        if isinstance(opts, str):
            return
        if method in ("partitioned", "partitioned_refined"):
            opts["tol"] = 1e-8 if method == "partitioned_refined" else 0  # 0: paper's basis
        rom = reduce(model, "partitioned" if method == "partitioned_refined" else method, **opts)
    top = np.sqrt(rom.omega2[min(4, rom.n_r - 1)])
    omega = np.concatenate([[0.0], np.linspace(0.02, 1.5, 60) * top, np.sqrt(rom.omega2[:5])])
    assert_covers(model, rom, omega, xi, ab)


def test_velocity_outputs_and_the_global_factor():
    model = random_model(30, seed=3, n_in=2)
    model = model.with_(S2=model.S1 * 0.3)
    part = Partition((np.arange(30) * 3) // 30)
    rom = reduce(model, partition=part, n_modes=[3, 3, 3])
    omega = np.linspace(0, 2.0, 80) * np.sqrt(rom.omega2[-1])
    fb, true = assert_covers(model, rom, omega, 0.05)
    assert fb.rho.max() <= rho_global(0.05) * (1 + 1e-12)
    assert np.isclose(rho_global(0.05), 1 / (2 * 0.05 * np.sqrt(1 - 0.05**2)))


def test_frf_bound_covers_the_paper_truss_and_is_tight():
    # the paper's targets: SRM34 and the refined SRM34, xi = 0.02, 400 frequencies up to
    # 1.2 x the 10th reduced frequency
    pt = partcb.paper_truss()
    model = pt.model
    part = Partition.from_sets(pt.subdomains, model.n_dof)
    medians = {}
    for tol in (0, 1e-10):
        rom = reduce(model, partition=part, n_modes=[10, 20], tol=tol)
        wmax = 1.2 * np.sqrt(rom.omega2[9])
        omega = np.linspace(wmax / 400, wmax, 400)
        fb, true = assert_covers(model, rom, omega, 0.02)
        above = true > 1e3 * np.finfo(float).eps * np.abs(fb.g_r).max()
        medians[tol] = float(np.median(fb.bound[above] / true[above]))
        assert fb.sturm is not None and fb.sturm["passed"]
    assert medians[0] <= 10
    # refined: the residuals are 1e-10 but for the damping misfit of the unrefined top
    # modes, which lies above the Sturm shift (measured 6.4x the true error; 16x with one
    # spectral factor for the whole spectrum)
    assert medians[1e-10] <= 10


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_misfit_gram_term_bounds_the_exact_misfit(seed):
    # D = X' C_xi X - 2 xi sqrt(Theta) from the dense modes, against its Gram bound, for
    # random complex coefficients (and the entrywise bound it must not exceed by much)
    model = random_model(30, seed=seed, n_in=2)
    rng = np.random.default_rng(seed)
    T = rng.standard_normal((30, 8))
    rom = project(model, Basis(T, np.unique(model.B0.tocoo().row)), method="random")
    xi = 0.05
    d = residual_data(model, rom, xi=xi)
    lam, Phi = dense_modes(model.K.toarray(), model.M.toarray())
    C = Phi.T @ (model.M @ (T @ rom.Phi))
    D = 2 * xi * (C.T @ (np.sqrt(lam)[:, None] * C) - np.diag(np.sqrt(d.theta)))
    sq = np.sqrt(d.theta)
    cauchy = 1 / (sq[:, None] + sq[None, :])
    Y = rng.standard_normal((1, 8, 3)) + 1j * rng.standard_normal((1, 8, 3))
    Z = rng.standard_normal((1, 8, 2)) + 1j * rng.standard_normal((1, 8, 2))
    w = np.array([1.7])
    bound = misfit_gram_term(d, w, Y, Z, cauchy)[0]
    exact = w[0] * np.abs(Z[0].T @ D @ Y[0])
    assert np.all(exact <= bound * (1 + 1e-10))
    # the first-order split of the misfit: C_xi x_k = 2 xi sqrt(theta_k) M x_k +
    # (xi / sqrt(theta_k)) R_k - rem_k, ||rem_k||_{K^-1} <= (xi / sqrt(theta_k)) g2_k / theta_k
    rho_ = lam[:, None] * C - C * d.theta[None, :]
    g2 = np.sqrt(np.sum(rho_**2 * (lam[:, None] - d.theta[None, :]) ** 2 / lam[:, None], axis=0))
    assert np.allclose(d.g2, g2, rtol=1e-6, atol=1e-12 * g2.max())
    rem = C * (np.sqrt(lam)[:, None] - sq[None, :] - (lam[:, None] - d.theta) / (2 * sq))
    rem_norm = 2 * xi * np.sqrt(np.sum(rem**2 / lam[:, None], axis=0))  # K^-1 norm of M Phi rem
    assert np.all(rem_norm <= xi / sq * d.g2 / d.theta * (1 + 1e-10))
    # the quadratic forms alone (z = y) are within the Loewner factor of the truth
    diag = misfit_gram_term(d, w, Y, Y, cauchy)[0].diagonal()
    assert np.all(w[0] * np.abs(np.einsum("nk,nm,mk->k", Y[0].conj(), D, Y[0])) <= diag)


@pytest.mark.parametrize("noise", [1e-6, 1e-2])
def test_split_residual_bound_covers_the_dense_residual(noise):
    # the first-order split of C_xi x_k (mass coefficient a + xi sqrt(theta), remainder per
    # mode) bounds ||B0 - A(w) X y||_{K^-1} of the dense model, for nearly converged and
    # for poor Ritz vectors
    model = random_model(30, seed=7, n_in=2)
    Kd, Md = model.K.toarray(), model.M.toarray()
    lam, Phi = dense_modes(Kd, Md)
    T = np.hstack([Phi[:, 6:12] + noise * Phi[:, 7:13], np.linalg.solve(Kd, model.B0.toarray())])
    rom = project(model, Basis(T, np.unique(model.B0.tocoo().row)), method="random")
    xi = 0.05
    d = residual_data(model, rom, xi=xi)
    sq = np.sqrt(d.theta)
    X = T @ rom.Phi
    Cxi = Md @ Phi @ np.diag(2 * xi * np.sqrt(lam)) @ Phi.T @ Md
    w = np.linspace(0.1, 1.3, 7) * sq[-1]
    dr = d.theta[None] - w[:, None] ** 2 + 2j * xi * w[:, None] * sq[None]
    Yp = d.g[None] / dr[:, :, None]
    Zd = d.c1.T[None] / dr[:, :, None]
    a_p, f_p, m_p, *_ = residual_bounds(
        d, w, Yp, Zd, d.xi * sq, d.xi / sq * np.minimum(d.e, d.g2 / d.theta)
    )
    for k, wk in enumerate(w):
        A = Kd - wk**2 * Md + 1j * wk * Cxi
        r = model.B0.toarray() - A @ X @ Yp[k]
        true = np.sqrt(np.real(np.einsum("ij,ij->j", r.conj(), np.linalg.solve(Kd, r))))
        assert np.all(true <= (a_p + f_p + m_p)[k] * (1 + 1e-9) + 1e-14)


def _dense_residuals(model, rom, d, w, xi, ab):
    """The exact residuals' primal-dual term and K^-1 norms, from the dense model."""
    Kd, Md = model.K.toarray(), model.M.toarray()
    lam, Phi = dense_modes(Kd, Md)
    Cd = Md @ Phi @ np.diag(2 * xi * np.sqrt(lam)) @ Phi.T @ Md + ab[0] * Md + ab[1] * Kd
    X = np.asarray(rom.T) @ rom.Phi
    cr = 2 * xi * np.sqrt(d.theta) + ab[0] + ab[1] * d.theta
    dr = d.theta[None] - w[:, None] ** 2 + 1j * w[:, None] * cr[None]
    Yp, Zd = d.g[None] / dr[:, :, None], d.c1.T[None] / dr[:, :, None]
    pd, n_p, n_d = [], [], []
    for k, wk in enumerate(w):
        A = Kd - wk**2 * Md + 1j * wk * Cd
        rp = model.B0.toarray() - A @ X @ Yp[k]
        rd = model.S1.T.toarray() - A @ X @ Zd[k]
        pd.append(np.abs(rd.T @ np.linalg.solve(A, rp)))
        n_p.append(np.sqrt(np.real(np.einsum("ij,ij->j", rp.conj(), np.linalg.solve(Kd, rp)))))
        n_d.append(np.sqrt(np.real(np.einsum("ij,ij->j", rd.conj(), np.linalg.solve(Kd, rd)))))
    return Yp, Zd, np.array(pd), np.array(n_p), np.array(n_d)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(16, 36),
    tol=st.sampled_from([0, 1e-4, 1e-8, 1e-12]),
    xi=st.sampled_from([0.002, 0.02, 0.1]),
    rayleigh=st.booleans(),
    clustered=st.booleans(),
)
def test_spectral_split_bounds_the_exact_primal_dual_term(seed, n, tol, xi, rayleigh, clustered):
    # the split at the Sturm shift, given the exact residual norms, bounds the exact
    # r_d' A^-1 r_p (refined and unrefined partitioned bases, close and double modes)
    model = random_model(n, seed=seed, n_in=2)
    if clustered:
        model = _clustered(model)
    ab = (0.0, 0.0)
    if rayleigh:
        lam1 = dense_modes(model.K.toarray(), model.M.toarray(), 1)[0][0]
        ab = (1e-3 * np.sqrt(lam1), 1e-3 / np.sqrt(lam1))
        model = model.with_(C=ab[0] * model.M + ab[1] * model.K)
    part = Partition((np.arange(model.n_dof) * 2) // model.n_dof)
    m = max(2, model.n_dof // 6)
    rom = reduce(model, partition=part, n_modes=[m, m], tol=tol)
    d = residual_data(model, rom, xi=xi)
    top = np.sqrt(rom.omega2[-1])
    w = np.concatenate([[0.0], np.linspace(0.03, 1.3, 25) * top, np.sqrt(rom.omega2[:6])])
    Yp, Zd, pd, n_p, n_d = _dense_residuals(model, rom, d, w, xi, ab)
    split = spectral_split(d, w, Yp, Zd, n_p, n_d)
    assert np.all(pd <= split * (1 + 1e-9) + 1e-13 * np.abs(d.c1).max() * np.abs(d.g).max())


def test_spectral_split_is_active_for_a_refined_basis():
    # refined modes below the Sturm shift: their resonances no longer multiply the residual
    model = random_model(40, seed=11, n_in=2)
    part = Partition((np.arange(40) * 2) // 40)
    rom = reduce(model, partition=part, n_modes=[6, 6], tol=1e-10)
    xi = 0.02
    d = residual_data(model, rom, xi=xi)
    assert d.spectrum.sigma is not None
    w = np.linspace(0.05, 1.0, 40) * np.sqrt(d.spectrum.sigma)
    Yp, Zd, pd, n_p, n_d = _dense_residuals(model, rom, d, w, xi, (0.0, 0.0))
    split = spectral_split(d, w, Yp, Zd, n_p, n_d)
    plain = d.rho(w)[:, None, None] * n_d[:, :, None] * n_p[:, None, :]
    assert np.all(pd <= split * (1 + 1e-9))
    assert np.median(split / plain) < 0.5


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(14, 36),
    tol=st.sampled_from([0, 1e-4, 1e-8]),
    clustered=st.booleans(),
)
def test_certified_spectrum_encloses_the_exact_eigenvalues(seed, n, tol, clustered):
    # lambda_j in [lower_j, upper_j] index by index and lambda_{n+1} >= sigma, also where a
    # poor Ritz vector sits between an exact mode below the Sturm shift and one above
    model = random_model(n, seed=seed, n_in=2)
    if clustered:
        model = _clustered(model)
    part = Partition((np.arange(model.n_dof) * 2) // model.n_dof)
    m = max(2, model.n_dof // 6)
    rom = reduce(model, partition=part, n_modes=[m, m], tol=tol)
    sp_ = residual_data(model, rom, xi=0.02).spectrum
    if sp_.sigma is None:
        return
    lam = dense_modes(model.K.toarray(), model.M.toarray())[0]
    k = sp_.lower.size
    assert np.all(sp_.lower <= lam[:k] * (1 + 1e-12))
    assert np.all(lam[:k] <= sp_.upper * (1 + 1e-12))
    assert lam[k] >= sp_.sigma * (1 - 1e-12)


def test_a_ritz_value_between_two_exact_modes_gets_no_false_interval():
    # the 7th Ritz value (2.504) lies between lambda_7 = 2.067 and lambda_8 = 2.633, just
    # above the Sturm shift 2.629; its residual interval reaches above the shift, so the
    # lower bound of lambda_7 must come from Lehmann's bounds, not from its own interval
    model = random_model(19, seed=2422, n_in=2)
    part = Partition((np.arange(19) * 2) // 19)
    rom = reduce(model, partition=part, n_modes=[3, 3], tol=1e-8)
    sp_ = residual_data(model, rom, xi=0.002).spectrum
    lam = dense_modes(model.K.toarray(), model.M.toarray())[0]
    k = sp_.lower.size
    assert k >= 1 and np.all(sp_.lower <= lam[:k] * (1 + 1e-12))


def test_balanced_truncation_hankel_bound():
    model = random_model(24, seed=5, n_in=1)
    rom = reduce(model, "balanced", n_modes=5, xi=0.05)
    omega = np.linspace(0, 2, 50) * np.sqrt(
        dense_modes(model.K.toarray(), model.M.toarray(), 5)[0][-1]
    )
    fb = frf_error_bound(model, rom, omega)
    true = np.abs(dense_frf(model, omega, 0.05) - fb.g_r)
    assert np.all(true <= fb.bound)
    assert fb.kind == "hankel"
    with pytest.raises(CertificateError, match="xi"):
        frf_error_bound(model, rom, omega, xi=0.01)


def test_no_bound_for_other_damping():
    model = random_model(20, seed=1)
    rng = np.random.default_rng(0)
    D = sp.diags(rng.uniform(0.01, 0.1, 20)).tocsr()  # not a M + b K
    damped = model.with_(C=D)
    rom = reduce(damped, "modal", n_modes=6)
    with pytest.raises(CertificateError, match="Rayleigh"):
        frf_error_bound(damped, rom, np.array([0.1]))
    rom0 = reduce(model, "modal", n_modes=6)
    with pytest.raises(CertificateError, match="per-mode"):
        frf_error_bound(model, rom0, np.array([0.1]), xi=np.linspace(0.01, 0.02, 6))
    assert rayleigh_coefficients(D, model.K, model.M) is None
    a, b = rayleigh_coefficients(0.3 * model.M + 0.002 * model.K, model.K, model.M)
    assert np.isclose(a, 0.3) and np.isclose(b, 0.002)


def test_rom_method_is_the_function():
    model = random_model(20, seed=2)
    rom = reduce(model, "modal_static", n_modes=6)
    omega = np.array([0.0, 0.5, 1.0])
    a = rom.frf_bound(model, omega, xi=0.02).bound
    b = frf_error_bound(model, rom, omega, xi=0.02).bound
    assert np.array_equal(a, b)
