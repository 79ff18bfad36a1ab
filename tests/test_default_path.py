"""The default fast path: the chosen plan, the Lanczos start, the compact ROM."""

import numpy as np
import pytest
from _models import free_truss

import partcb
from partcb.cli import main
from partcb.errors import ModelError
from partcb.io import load_rom, save_model
from partcb.linalg import dense_modes
from partcb.methods import reduce
from partcb.methods.plan import choose_defaults, count_below
from partcb.partition import metis_partition

RET = np.array([12, 40, 41, 97])


@pytest.fixture(scope="module")
def lattice():
    m = partcb.lattice_truss(12, 3, 3)  # 324 DOF
    w, _ = dense_modes(m.K.toarray(), m.M.toarray())
    return m, w


def _spy(monkeypatch, module, name):
    """Replace ``module.name`` by a wrapper; returns the list of what each call returned."""
    used, orig = [], getattr(module, name)

    def spy(*a, **k):
        used.append(orig(*a, **k))
        return used[-1]

    monkeypatch.setattr(module, name, spy)
    return used


def _static_at_retained(model, T, K_red, ret):
    # unit loads at the retained DOF: the ROM's response there against the full solve
    F = np.zeros((model.n_dof, ret.size))
    F[ret, np.arange(ret.size)] = 1.0
    full = np.linalg.solve(model.K.toarray(), F)[ret]
    red = T[ret] @ np.linalg.solve(K_red, T.T @ F)
    return np.abs(red - full).max() / np.abs(full).max()


@pytest.mark.parametrize("start", ["lanczos", "krylov"])
def test_start_without_eigen_solve_is_certified(lattice, start):
    m, w = lattice
    part = metis_partition(m, 1)
    rom = reduce(m, partition=part, retained=RET, n_modes=[20], tol=1e-8, n_target=12,
                 start=start)  # fmt: skip
    assert rom.info["refine"]["converged"]
    eb = rom.error_bound[:12]
    rel = (rom.omega2[:12] - w[:12]) / w[:12]
    assert np.all(rel > -1e-10) and np.all(rel <= eb * (1 + 1e-9) + 1e-11)
    assert eb.max() <= 1e-8
    T = rom.T
    assert np.array_equal(T[RET][:, -4:], np.eye(4)) and not T[RET][:, :-4].any()
    assert _static_at_retained(m, T, rom.K_red, RET) < 1e-10


def test_lanczos_start_free_free():
    # K singular (3-2-1 support would restrain it; two DOF only leave rigid motion free)
    m = free_truss(8)
    w, _ = dense_modes(m.K.toarray(), m.M.toarray())
    ret = np.array([0, 1, 2, 4, 5, 11])  # 3-2-1: K_oo regular, K singular
    part = metis_partition(m, 1)
    rom = reduce(m, partition=part, retained=ret, n_modes=[16], tol=1e-8, n_target=10,
                 start="lanczos")  # fmt: skip
    assert rom.info["refine"]["converged"]
    assert np.abs(rom.omega2[:6]).max() < 1e-8 * w[6]
    rel = (rom.omega2[6:10] - w[6:10]) / w[6:10]
    assert np.all(rel <= rom.error_bound[6:10] * (1 + 1e-9) + 1e-11)


def test_keep_certified_against_dense(lattice):
    m, w = lattice
    part = metis_partition(m, 1)
    # the paper's start on 3 subdomains: modal columns above the targets stay uncertified
    part = metis_partition(m, 3)
    kw = dict(partition=part, retained=RET, n_modes=30, tol=1e-8, n_target=12)
    full = reduce(m, **kw)
    rom = reduce(m, keep="certified", **kw)
    n_c = rom.info["keep"]["n_certified"]
    assert n_c >= 12
    assert n_c == int(np.argmax(np.asarray(full.error_bound) > 1e-8))  # the certified prefix
    assert rom.n_r == n_c + RET.size < full.n_r
    # the kept modes are certified against the exact eigenvalues, index by index
    rel = (rom.omega2[:n_c] - w[:n_c]) / w[:n_c]
    assert np.all(rel > -1e-10)
    assert np.all(rel <= rom.error_bound[:n_c] * (1 + 1e-9) + 1e-11)
    assert rom.error_bound[:n_c].max() <= 1e-8
    assert rom.error_bound.size == rom.n_r  # a bound for every kept mode
    # no better than the full ROM's (a subspace of it), and retained DOF still physical
    assert np.all(rom.omega2[:n_c] >= full.omega2[:n_c] * (1 - 1e-12))
    T = rom.T
    assert np.array_equal(T[RET][:, -4:], np.eye(4)) and not T[RET][:, :-4].any()
    assert _static_at_retained(m, T, rom.K_red, RET) < 1e-10
    # the reduced matrices are those of the compact basis itself
    assert np.allclose(rom.K_red, T.T @ (m.K @ T), rtol=1e-10, atol=1e-8 * np.abs(rom.K_red).max())


def test_keep_certified_needs_a_tolerance(lattice):
    m, _ = lattice
    part = metis_partition(m, 1)
    with pytest.raises(ModelError, match="keep='certified'"):
        reduce(m, partition=part, retained=RET, n_modes=10, tol=0, keep="certified")


def test_plan_defaults_and_overrides(lattice):
    m, _ = lattice
    p = choose_defaults(m, RET, n_target=10, cores=2)
    assert (p.n_subdomains, p.start, p.jobs, p.n_target) == (1, "lanczos", 1, 10)
    assert p.n_modes > 10 and len(p.reasons) == 3
    q = choose_defaults(m, RET, n_target=10, n_subdomains=4, n_modes=30, jobs=1)
    assert (q.n_subdomains, q.start, q.jobs, q.n_modes) == (4, "modes", 1, 30)
    r = choose_defaults(m, RET, n_target=10, n_subdomains=4, cores=2)
    assert r.jobs == 2 and r.start == "modes"
    assert choose_defaults(m, RET, n_target=10, tol=0).start == "modes"  # the paper's
    with pytest.raises(ModelError, match="how many modes"):
        choose_defaults(m, RET)


def test_fmax_targets_are_the_modes_below(lattice):
    m, w = lattice
    f = float(np.sqrt(0.5 * (w[7] + w[8])) / (2 * np.pi))
    assert count_below(m, f) == 8
    p = choose_defaults(m, RET, fmax_hz=f)
    assert p.n_target == 8 and p.start == "lanczos"


def test_cli_target_modes_alone_takes_the_default_path(lattice, tmp_path, capsys):
    m, w = lattice
    save_model(m, tmp_path / "m.npz")
    argv = ["reduce", "--model", str(tmp_path / "m.npz"), "--retain", "12,40,41,97",
            "--target-modes", "10"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "a.npz")]) == 0
    out = capsys.readouterr().out
    assert "default: partition: 1 subdomain" in out and "default: jobs: 1" in out
    assert main([*argv, "--keep", "certified", "--out", str(tmp_path / "b.npz")]) == 0
    a, b = load_rom(tmp_path / "a.npz"), load_rom(tmp_path / "b.npz")
    assert 10 + 4 <= b.n_r <= a.n_r
    rel = (b.omega2[:10] - w[:10]) / w[:10]
    assert np.all(rel <= 1e-6)
    capsys.readouterr()
    assert main([*argv, "--keep", "certified", "--tol", "0", "--out", str(tmp_path / "c.npz")]) == 2
    assert "--keep certified needs" in capsys.readouterr().err


def test_lanczos_certificate_is_the_roms_own(lattice):
    # the certificate computed in the build is handed to project(): it must be the
    # certificate of the ROM's own eigenpairs, as a fresh one from scratch says
    from partcb.certify import Interior, ritz_bounds
    from partcb.linalg import factorize

    m, _ = lattice
    part = metis_partition(m, 1)
    rom = reduce(m, partition=part, retained=RET, n_modes=[16], tol=1e-8, n_target=12,
                 start="lanczos", sturm=True)  # fmt: skip
    assert rom.info["certificate"]["sturm"]["passed"]
    assert "refine" not in rom.info["times_s"] and rom.info["refine"]["steps"] == 0
    o = np.setdiff1d(np.arange(m.n_dof), RET)
    interior = Interior.build(m.K, m.M, o, RET, factorize(m.K[o][:, o]))
    fresh = ritz_bounds(rom.omega2, rom.T, interior, Phi=rom.Phi)["linear_bound"]
    assert np.allclose(rom.info["certificate"]["linear_bound"], fresh, rtol=1e-6, atol=1e-14)


def test_cli_fmax_default_path(lattice, tmp_path, capsys):
    # every mode below F certified, with no --modes: the Sturm count makes them the targets
    m, w = lattice
    save_model(m, tmp_path / "m.npz")
    n = 5 + int(np.argmax(w[6:] > 1.01 * w[5:-1]))  # a gap above index n (modes in pairs)
    f = float((w[n] * w[n + 1]) ** 0.25 / (2 * np.pi))  # between modes n and n + 1
    argv = ["reduce", "--model", str(tmp_path / "m.npz"), "--retain", "12,40,41,97",
            "--fmax-hz", f"{f:.6g}", "--keep", "certified",
            "--out", str(tmp_path / "f.npz")]  # fmt: skip
    assert main(argv) == 0
    assert f"the {n + 1} exact modes below" in capsys.readouterr().out
    rom = load_rom(tmp_path / "f.npz")
    assert rom.freq_hz[n] < f < rom.freq_hz[n + 1]  # none missing below F, and all kept
    assert np.all(np.asarray(rom.error_bound)[: n + 1] <= 1e-6)
    assert main([*argv[:-2], "--max-modes", "4", "--out", str(tmp_path / "g.npz")]) == 2


def test_lanczos_slices_prove_their_count(monkeypatch):
    # spectrum slicing on a model above the dense limit, slices of a dozen modes: the
    # modes must be the lowest ones (each slice's count proved by its LDL' inertia)
    import partcb.methods.lanczos as pm

    m = partcb.lattice_truss(20, 4, 4)  # 912 DOF
    w, _ = dense_modes(m.K.toarray(), m.M.toarray())
    ret = np.array([12, 40, 41, 97])
    monkeypatch.setattr(pm, "SLICE_MODES", 12)
    used = _spy(monkeypatch, pm, "sliced_modes")
    part = metis_partition(m, 1)
    rom = reduce(m, partition=part, retained=ret, n_modes=[34], tol=1e-8, n_target=30,
                 start="lanczos")  # fmt: skip
    assert len(used) == 1 and used[0] is not None  # sliced, not the one-run fallback
    assert rom.info["refine"]["converged"]
    rel = (rom.omega2[:30] - w[:30]) / w[:30]
    assert np.all(rel > -1e-10) and np.all(rel <= rom.error_bound[:30] * (1 + 1e-9) + 1e-11)


@pytest.mark.parametrize("free", [False, True])
def test_block_lanczos_start_finds_the_lowest_modes(monkeypatch, free):
    # the block solver instead of ARPACK (many modes); the free-free case solves at the
    # certificate's mass shift; the modes must be the lowest, their bounds honest
    import partcb.linalg.eigen as eigen
    import partcb.methods.lanczos as pm

    if free:
        m, ret, n_rigid = free_truss(40), np.array([0, 1, 2, 4, 5, 11]), 6
        monkeypatch.setattr(eigen, "DENSE_EIG_MAX", 10)  # above the dense limit
    else:
        m, ret, n_rigid = partcb.lattice_truss(20, 4, 4), np.array([12, 40, 41, 97]), 0
    w, _ = dense_modes(m.K.toarray(), m.M.toarray())
    monkeypatch.setattr(pm, "BLOCK_EIG_MIN", 8)
    used = _spy(monkeypatch, pm, "block_modes")
    part = metis_partition(m, 1)
    rom = reduce(m, partition=part, retained=ret, n_modes=[24], tol=1e-8, n_target=20,
                 start="lanczos")  # fmt: skip
    assert len(used) == 1 and used[0] is not None  # the block solver, not ARPACK
    assert rom.info["refine"]["converged"] and rom.info["refine"]["steps"] == 0
    assert np.abs(rom.omega2[:n_rigid]).max(initial=0) < 1e-8 * w[n_rigid]
    rel = (rom.omega2[n_rigid:20] - w[n_rigid:20]) / w[n_rigid:20]
    assert np.all(rel > -1e-10)
    assert np.all(rel <= rom.error_bound[n_rigid:20] * (1 + 1e-9) + 1e-11)
