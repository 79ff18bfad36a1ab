"""``partcb.methods.partitioned`` on free-free structures: singular K, singular K_oo,
floating subdomains, exactly rigid modes."""

import warnings

import numpy as np
import pytest
from _models import free_truss

from partcb.cli import main
from partcb.errors import FreeFreeError
from partcb.linalg import RIGID_RTOL, dense_modes, eigen, pencil_scale
from partcb.methods.budget import budget_total
from partcb.methods.partitioned import partitioned_basis
from partcb.partition import Partition, metis_partition
from partcb.response import mac
from partcb.rom import project


@pytest.fixture(scope="module")
def truss():
    model = free_truss(10)
    w, V = dense_modes(model.K.toarray(), model.M.toarray())
    lab = {s: i for i, s in enumerate(model.labels)}
    return model, w, V, lab


def _dofs(lab, names):
    return np.array(sorted(lab[n] for n in names))


# statically determinate 3-2-1 support: restrains exactly the six rigid-body motions
R321 = ["0:UX", "0:UY", "0:UZ", "1:UY", "1:UZ", "3:UZ"]
# three translations of one node: the three rotations about it stay free
R3 = ["0:UX", "0:UY", "0:UZ"]


def _rom(model, retained, n_sub, n_q, **kw):
    part = metis_partition(model, n_sub)
    basis = partitioned_basis(model, part, [n_q] * n_sub, retained=retained, **kw)
    return basis, project(model, basis, method="partitioned")


def _check_rom(rom, w_full, V_full, model, *, rtol, mac_min, n_rigid=6):
    w = rom.omega2
    wmax = w.max()
    nr = n_rigid
    rigid = np.abs(w) < 1e-8 * wmax
    assert rigid.sum() == nr  # exactly the rigid-body modes, to round-off
    assert np.all(rigid[:nr])
    assert np.abs(w[:nr]).max() < 1e-12 * wmax
    # the rigid-body vectors span the full model's rigid-body space
    X = rom.T @ rom.Phi[:, :nr]
    K_el = np.linalg.norm(model.K @ (rom.T @ rom.Phi[:, nr : nr + 1]))
    assert np.linalg.norm(model.K @ X) < 1e-9 * K_el
    cover = mac(V_full[:, :nr], X, model.M).sum(axis=0)
    assert cover.min() > 1 - 1e-9
    # elastic modes against the full dense solve (subspace MAC: twin models repeat each
    # frequency exactly, so single-mode MAC is arbitrary there)
    el = slice(nr, nr + 6)
    rel = (w[el] - w_full[el]) / w_full[el]
    assert np.all(rel > -1e-10)  # Rayleigh-Ritz: reduced eigenvalues are upper bounds
    assert rel.max() < rtol
    M_ = mac(V_full[:, el], rom.T @ rom.Phi[:, el], model.M)
    m = np.diag(M_) if n_rigid == 6 else M_.sum(axis=0)
    assert m.min() > mac_min
    return rel


def test_reference_truss_has_six_rigid_modes_and_a_gap(truss):
    model, w, _, _ = truss
    assert np.sum(np.abs(w) < 1e-8 * w.max()) == 6
    assert w[6] > 1.0  # first elastic mode well separated


def test_retained_dofs_that_restrain_rigid_motion_need_no_shift(truss):
    # K is singular but K_oo is not: the retained DOF hold the structure statically
    model, w, V, lab = truss
    basis, rom = _rom(model, _dofs(lab, R321), 2, 30)
    assert basis.info["n_rigid_null"] == 0 and basis.info["shift"] == 0.0
    rel = _check_rom(rom, w, V, model, rtol=1e-3, mac_min=0.999)
    assert rel.max() < 1e-3


def test_retained_dofs_that_leave_k_oo_singular_are_deflated(truss):
    model, w, V, lab = truss
    basis, rom = _rom(model, _dofs(lab, R3), 2, 30)
    assert basis.info["n_rigid_null"] == 3  # the three rotations about node 0
    assert basis.info["shift"] < 0
    _check_rom(rom, w, V, model, rtol=1e-3, mac_min=0.999)


def test_free_free_rom_converges_as_modes_are_added(truss):
    model, w, V, lab = truss
    errs = []
    for n_q in (10, 20, 40):
        _, rom = _rom(model, _dofs(lab, R3), 2, n_q)
        errs.append(np.max((rom.omega2[6:12] - w[6:12]) / w[6:12]))
    assert errs[0] > errs[1] > errs[2]
    # keeping every mode reproduces the full spectrum (with R3 the null-space vectors
    # would come on top of a complete basis; with R321 T is square)
    part = metis_partition(model, 2)
    ret = _dofs(lab, R321)
    n_o = [int(np.setdiff1d(part.dofs(i), ret).size) for i in range(2)]
    basis = partitioned_basis(model, part, n_o, retained=ret)
    rom = project(model, basis, method="partitioned")
    assert rom.n_r == model.n_dof
    np.testing.assert_allclose(rom.omega2[6:], w[6:], rtol=1e-8)


@pytest.mark.parametrize("sparse", [False, True])
def test_floating_subdomain_zero_modes_are_dropped(truss, sparse, monkeypatch):
    # one subdomain, three translations retained: k_1^o = K_oo is singular, its three
    # zero-frequency fixed-interface modes duplicate the rigid-body null space of K_oo
    model, w, V, lab = truss
    if sparse:  # shift-invert Lanczos on the singular k_1^o (retry with a mass shift)
        monkeypatch.setattr(eigen, "DENSE_EIG_MAX", 30)
    ret = _dofs(lab, R3)
    part = metis_partition(model, 1)
    budget = budget_total(model, part, ret, 40)
    np.testing.assert_allclose(budget.modes[0].omega2[:3], 0, atol=1e-8 * w.max())
    basis = partitioned_basis(
        model, part, budget.n_modes, retained=ret, subdomain_modes=budget.modes
    )
    assert basis.info["n_dropped_rigid"] == 3
    assert basis.info["n_rigid_null"] == 3
    # without dropping them the basis would carry three ~1e-15 columns (cond(M*) ~ 1e30)
    assert np.linalg.cond(basis.T.T @ (model.M @ basis.T)) < 1e8
    rom = project(model, basis, method="partitioned")
    assert rom.n_r == 40 - 3 + 3 + 3
    _check_rom(rom, w, V, model, rtol=5e-3, mac_min=0.98)


@pytest.fixture(scope="module")
def twin():
    # two unconnected copies of the truss in one model: 12 rigid-body modes
    model = free_truss(10, copies=2)
    w, V = dense_modes(model.K.toarray(), model.M.toarray())
    lab = {s: i for i, s in enumerate(model.labels)}
    return model, w, V, lab


@pytest.mark.parametrize(("support", "n_null"), [(R321, 6), (R3, 9)])
def test_floating_subdomain_among_held_ones_is_deflated(twin, support, n_null):
    # subdomain 0 = copy A, held by the retained DOF (3-2-1: k_0^o regular; or a pin:
    # three free rotations); subdomain 1 = copy B, no retained DOF: it floats (k_1^o
    # singular, six zero modes). K_oo has 6 or 9 null vectors (more than the usual 6).
    model, w, V, lab = twin
    part = Partition((model.dof_nodes >= 40).astype(int))
    ret = _dofs(lab, support)
    budget = budget_total(model, part, ret, 60)
    n_zero = [int(np.sum(sm.omega2 < 1e-8 * w.max())) for sm in budget.modes]
    assert n_zero == [n_null - 6, 6]
    basis = partitioned_basis(
        model, part, budget.n_modes, retained=ret, subdomain_modes=budget.modes
    )
    assert basis.info["n_rigid_null"] == n_null
    assert basis.info["n_dropped_rigid"] == n_null
    rom = project(model, basis, method="partitioned")
    _check_rom(rom, w, V, model, rtol=5e-3, mac_min=0.99, n_rigid=12)


def test_free_free_error_mode_refuses_a_singular_k_oo(truss):
    model, _, _, lab = truss
    part = metis_partition(model, 2)
    with pytest.raises(
        FreeFreeError,
        match="K_oo .* is singular: the retained DOF do not restrain every rigid-body motion",
    ):
        partitioned_basis(model, part, [5, 5], retained=_dofs(lab, R3), free_free="error")
    # restraining retained DOF make K_oo regular: no error even in "error" mode
    partitioned_basis(model, part, [5, 5], retained=_dofs(lab, R321), free_free="error")


def test_cli_no_free_free_exits_2_with_one_line(truss, tmp_path, capsys):
    from partcb.io import save_model

    model, _, _, _ = truss
    save_model(model, tmp_path / "free.npz")
    out = tmp_path / "rom.npz"
    argv = [
        "reduce",
        "--model",
        str(tmp_path / "free.npz"),
        "--retain",
        "0:UX,0:UY,0:UZ",
        "--subdomains",
        "2",
        "--modes",
        "20",
        "--out",
        str(out),
        "-q",
    ]
    assert main([*argv, "--no-free-free"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("partcb reduce: error: K_oo")
    assert "Use --free-free for a mass-shifted factorization" in err[0]  # the flag, not Python
    assert not out.exists()
    assert main(argv) == 0
    assert out.exists()


def test_shifted_solve_without_null_space_is_exact(truss):
    # if the singularity test fires on a regular K_oo (a false alarm on a very soft
    # structure), the shifted factor has no null space to deflate: the solve must still
    # return K_oo^-1 R, not (K_oo + alpha M_oo)^-1 R
    from partcb.linalg import factorize, mass_shift
    from partcb.methods.koo import solve_K_oo

    model, _, _, lab = truss
    o = np.setdiff1d(np.arange(model.n_dof), _dofs(lab, R321))
    K, M = model.K[o][:, o], model.M[o][:, o]
    alpha = 10 * mass_shift(K, M)
    F = factorize(K + alpha * M, solver="splu")
    R = np.random.default_rng(1).standard_normal((o.size, 3))
    X = solve_K_oo(F, K, M, np.zeros((o.size, 0)), -alpha, R)
    np.testing.assert_allclose(X, np.linalg.solve(K.toarray(), R), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("retained", [[], ["0:UX", "37:UZ"]])
def test_rigid_modes_exact_in_a_steel_free_free_rom(retained):
    """A stiff free-free structure's rigid-body modes are exactly rigid.

    A steel truss (E = 2e11, rho = 7800, 5 cm bays): elastic omega^2 ~ 2e6 to 1.5e10, so
    the rigid ones came out at -2.5e-7 .. 1.3e-7 and the state space's A had a real pole
    at +5e-4 rad/s. Reference: the dense full model (its six zero eigenvalues' space and
    its lowest elastic modes).
    """
    import partcb

    model = free_truss(20, bay=0.05, width=0.05, E=2e11, A=1e-4, rho=7800.0)
    lab = {s: i for i, s in enumerate(model.labels)}
    if retained:  # inputs at two DOF that do not restrain the rigid-body motion
        dofs = [lab[d] for d in retained]
        B0 = np.zeros((model.n_dof, 2))
        B0[dofs, [0, 1]] = 1.0
        model = model.with_(B0=B0, S1=B0.T)
    w_full, V_full = dense_modes(model.K.toarray(), model.M.toarray())
    rigid_full = np.abs(w_full) <= RIGID_RTOL * w_full.max()
    assert rigid_full.sum() == 6 and w_full[6] > 1e6  # the reference: 6 rigid, stiff
    rom = partcb.reduce(model, partition=metis_partition(model, 8), n_modes=40)
    w = rom.omega2
    assert np.all(w[:6] == 0.0) and np.all(rom.freq_hz[:6] == 0.0)  # exactly rigid
    assert w[6] > 1e6
    # the rigid modes span the full model's rigid-body space, and K* annihilates them
    X = rom.T @ rom.Phi[:, :6]
    assert mac(V_full[:, :6], X, model.M).sum(axis=0).min() > 1 - 1e-9
    Kr = rom.K_red @ rom.Phi[:, :6]
    assert np.abs(Kr).max() <= 1e-12 * np.abs(rom.K_red).max()
    # elastic modes still accurate (Rayleigh-Ritz upper bounds, refined to 1e-6)
    el = slice(6, 12)
    rel = (w[el] - w_full[el]) / w_full[el]
    assert rel.min() > -1e-10 and rel.max() < 1e-6
    # no pole of A in the right half-plane, undamped or damped: a double pole at 0 per
    # rigid mode
    if retained:
        for xi in (0.0, 0.02):
            A, *_ = rom.state_space(xi)
            lam = np.linalg.eigvals(A)
            assert lam.real.max() <= 1e-12 * np.sqrt(w.max()), (xi, lam.real.max())
            assert np.sum(lam == 0) == 12


def test_a_k_oo_mode_far_below_the_mass_shift_goes_into_the_null_space():
    # two free truss copies joined by one axial spring 1e-9 of the largest K_jj, 3-2-1
    # retained on copy A: K_oo has six zero modes and one at 2.7e-11 of its scale, far
    # below the mass shift. The refinement of the shifted solve cannot resolve that one
    # (it contracts by alpha / (w + alpha) per step), so it must join the null space:
    # with the rigid-mode rule in its place the solve for T stopped at residual 1.0
    import scipy.sparse as sp

    m = free_truss(10, copies=2)
    n, a, b = m.n_dof, m.n_dof // 2 - 1, m.n_dof - 1
    ks = 1e-9 * float(m.K.diagonal().max())
    spring = sp.csr_matrix(([ks, ks, -ks, -ks], ([a, b, a, b], [a, b, b, a])), (n, n))
    model = m.with_(K=m.K + spring)
    ret = np.array([0, 1, 2, 4, 5, 7])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # "shifted solve ... stopped"
        basis = partitioned_basis(model, metis_partition(model, 2), [6, 6], retained=ret)
    assert basis.info["n_rigid_null"] == 7
    rom = project(model, basis, method="partitioned")
    w = dense_modes(model.K.toarray(), model.M.toarray(), 12)[0]
    scale = pencil_scale(model.K, model.M)
    np.testing.assert_allclose(rom.omega2[:12], w, rtol=1e-2, atol=1e-12 * scale)
