"""Evidence report: frequencies, MAC, residuals, FRF full vs reduced."""

import dataclasses
import json

import numpy as np
import pytest
from _models import free_truss

import partcb
from partcb import ModelError
from partcb import check as chk
from partcb.check import check_rom, default_io
from partcb.frfplots import plot_check_frf as plot_frf
from partcb.io import load_rom, save_rom
from partcb.linalg import dense_modes
from partcb.methods.partitioned import partitioned_basis
from partcb.partition import Partition, metis_partition
from partcb.plots import plot_mac
from partcb.report import write_check
from partcb.rom import Basis, project

FRF_TOL = 1e-5  # low-frequency FRF error of the good ROM is 1.3e-6


@pytest.fixture(scope="module")
def paper():
    pt = partcb.paper_truss()
    m = pt.model
    part = Partition.from_sets(pt.subdomains, m.n_dof)
    ret = partcb.retained_dofs(m)
    basis = partitioned_basis(m, part, [10, 20], retained=ret)
    rom = project(m, basis, method="partitioned")
    w, V = dense_modes(m.K.toarray(), m.M.toarray())
    return m, basis, rom, ret, w, V


def test_report_against_dense_reference(paper):
    m, _, rom, _, w, V = paper
    rep = check_rom(m, rom, k=8)
    f = np.sqrt(w[:8]) / (2 * np.pi)
    np.testing.assert_allclose(rep.freq_full_hz, f, rtol=1e-9)
    np.testing.assert_allclose(rep.freq_rom_hz, rom.freq_hz[:8], rtol=1e-12)
    np.testing.assert_allclose(rep.freq_rel_err, (rom.freq_hz[:8] - f) / f, rtol=1e-6)
    assert np.all(rep.freq_rel_err >= -1e-10) and rep.freq_rel_err.max() < 1e-2
    # MAC against an independent dense computation
    X = rom.T @ rom.Phi[:, :8]
    Mx = m.M @ X
    ref = (V[:, :8].T @ Mx) ** 2 / np.outer(np.ones(8), np.einsum("ij,ij->j", X, Mx))
    np.testing.assert_allclose(rep.mac, ref, atol=1e-10)
    assert rep.mac_subspace.min() > 0.999  # modes 1-2 (and 4-5) are a near-repeated pair
    assert np.all(rep.mac_subspace >= rep.mac_diag - 1e-12)
    # Ritz residuals by hand
    r = np.linalg.norm(m.K @ X - (m.M @ X) * rom.omega2[:8], axis=0) / np.linalg.norm(
        m.K @ X, axis=0
    )
    np.testing.assert_allclose(rep.residuals, r, rtol=1e-10)
    assert not rep.rigid.any() and rep.notices == ()


def test_exact_basis_gives_zero_error(paper):
    # with every mode kept the ROM is exact: errors at round-off
    m, _, _, ret, _, _ = paper
    pt = partcb.paper_truss()
    part = Partition.from_sets(pt.subdomains, m.n_dof)
    n_o = [int(np.setdiff1d(d, ret).size) for d in pt.subdomains]
    rom = project(m, partitioned_basis(m, part, n_o, retained=ret), method="partitioned")
    rep = check_rom(m, rom, k=10, n_freq=50)
    assert np.abs(rep.freq_rel_err).max() < 1e-9
    assert rep.residuals.max() < 1e-8
    assert rep.frf_err_max < 1e-6


def test_frf_catches_wrong_input_and_missing_static_correction(paper):
    m, basis, rom, ret, w, V = paper
    good = check_rom(m, rom)
    assert good.frf_err_low < FRF_TOL
    assert good.frf_low_hz == pytest.approx(0.5 * np.sqrt(w[0]) / (2 * np.pi))
    T = basis.T
    # 1. B_red from a column-permuted T (K_red, M_red right)
    perm = np.random.default_rng(0).permutation(T.shape[1])
    wrong_B = dataclasses.replace(rom, B_red=T[:, perm].T @ m.B0.toarray())
    assert check_rom(m, wrong_B).frf_err_low > 100 * FRF_TOL
    # 2. T without its constraint-mode columns
    s_cols = np.flatnonzero(np.abs(T[ret]).sum(axis=0) > 0.5)
    assert s_cols.size == ret.size
    no_cm = project(m, Basis(np.delete(T, s_cols, axis=1), ret), method="no-constraint-modes")
    assert check_rom(m, no_cm).frf_err_low > 100 * FRF_TOL
    # 3. constraint columns reduced to bare unit vectors (the static part -K_oo^-1 K_os gone)
    T3 = T.copy()
    o = np.setdiff1d(np.arange(m.n_dof), ret)
    T3[np.ix_(o, s_cols)] = 0.0
    bare = project(m, Basis(T3, ret), method="no-static-correction")
    assert check_rom(m, bare).frf_err_low > 100 * FRF_TOL
    # 4. modal truncation with as many modes: no static correction either
    trunc = project(m, Basis(V[:, : rom.n_r], ret), method="modal")
    assert check_rom(m, trunc).frf_err_low > 30 * FRF_TOL  # 3.7e-4


def test_frf_against_direct_solve(paper):
    m, _, rom, _, _, _ = paper
    rep = check_rom(m, rom, n_freq=7, band_hz=(0.0, 0.5))
    assert rep.freq_hz.size >= 7 and rep.freq_hz[0] == 0.0
    assert np.all(np.diff(rep.freq_hz) > 0)
    K, M = m.K.toarray(), m.M.toarray()
    for j, f in enumerate(rep.freq_hz):
        om = 2 * np.pi * f
        H = m.S1.toarray() @ np.linalg.solve(K - om**2 * M, m.B0.toarray())
        np.testing.assert_allclose(rep.H_full[j], H, rtol=1e-8)
    # samples are kept away from resonances
    res = np.concatenate([rep.freq_full_hz, rom.freq_hz])
    near = np.min(np.abs(rep.freq_hz[:, None] - res[None]) / res[None], axis=1)
    assert near.min() >= 5e-3 * (1 - 1e-9)


def test_frf_samples_log_spaced_and_dense_at_every_resonance(paper):
    # 200 linearly spaced samples missed the resonance peaks
    m, _, rom, _, _, _ = paper
    rep = check_rom(m, rom, n_freq=40)
    f = rep.freq_hz
    inside = rom.freq_hz[(rom.freq_hz > f[1]) & (rom.freq_hz < f[-1])]
    assert inside.size >= 10
    for r in inside:  # samples within 2 % on both sides of every reduced resonance
        assert np.any((f < r) & (f > 0.98 * r)) and np.any((f > r) & (f < 1.02 * r))
    # the low decade is sampled too (log spacing), not 1 or 2 linear samples
    assert np.sum((f > 0) & (f < 0.1 * f[-1])) >= 10
    # the certified bound covers the dense true error of every pair
    assert rep.frf_bound is not None and rep.frf_bound_true is not None
    assert np.all(rep.frf_bound_true <= rep.frf_bound.bound + rep.frf_bound_ref_floor)
    assert "covered everywhere (to the dense reference's round-off): True" in rep.to_markdown()
    d = rep.to_dict()["frf_bound"]
    assert len(d["omega"]) == len(d["bound"]) == len(d["g_max"]) and d["xi"] > 0


def test_rom_file_with_and_without_T(paper, tmp_path):
    m, _, rom, _, _, _ = paper
    ref = check_rom(m, rom)
    save_rom(rom, tmp_path / "t.npz", include_T=True)
    save_rom(rom, tmp_path / "n.npz")
    with_T = check_rom(m, load_rom(tmp_path / "t.npz"))
    np.testing.assert_allclose(with_T.mac, ref.mac, atol=1e-12)
    np.testing.assert_allclose(with_T.frf_rel_err, ref.frf_rel_err, rtol=1e-8, atol=1e-14)
    no_T = check_rom(m, load_rom(tmp_path / "n.npz"))
    assert no_T.mac is None and no_T.residuals is None
    assert any("no basis T" in n for n in no_T.notices)
    np.testing.assert_allclose(no_T.freq_rom_hz, ref.freq_rom_hz, rtol=1e-12)
    np.testing.assert_allclose(no_T.frf_rel_err, ref.frf_rel_err, rtol=1e-8, atol=1e-14)
    # without T there is no FRF bound, and a check without the full solves says so
    # instead of calling the (missing) bound the evidence
    assert no_T.frf_bound is None and any("no certified FRF bound" in n for n in no_T.notices)
    bare = check_rom(m, load_rom(tmp_path / "n.npz"), full=False)
    assert bare.frf_bound is None
    assert not any("the certified bound is the evidence" in n for n in bare.notices)
    assert any("no FRF evidence" in n for n in bare.notices)
    assert check_rom(m, load_rom(tmp_path / "t.npz"), full=False).frf_bound is not None


def test_large_model_skips_full_solve(paper, monkeypatch):
    m, _, rom, _, _, _ = paper
    monkeypatch.setattr(chk, "FULL_EIG_MAX", 50)
    rep = check_rom(m, rom)
    assert rep.freq_full_hz is None and rep.mac is None
    assert any("skipped" in n for n in rep.notices)
    assert rep.residuals is not None and rep.frf_rel_err is not None
    assert "skipped" in rep.to_markdown()


def test_check_of_a_free_free_rom_sets_the_rigid_modes_apart():
    model = free_truss(8)
    lab = {s: i for i, s in enumerate(model.labels)}
    ret = np.array([lab["0:UX"], lab["0:UY"], lab["0:UZ"]])
    model = default_io(model, ret)
    part = metis_partition(model, 2)
    rom = project(model, partitioned_basis(model, part, [25, 25], retained=ret), method="p")
    rep = check_rom(model, rom, k=10)
    assert rep.rigid.sum() == 6 and np.all(np.isnan(rep.freq_rel_err[:6]))
    assert np.nanmax(rep.freq_rel_err) < 1e-2
    assert rep.mac_subspace[:6].min() > 1 - 1e-9
    assert rep.residuals[:6].max() < 1e-10
    assert rep.freq_hz[0] > 0  # no sample at 0 Hz where a free body's FRF is infinite
    assert np.isfinite(rep.frf_rel_err).all()


def test_default_io_is_unit_forces_with_collocated_outputs(paper):
    m, *_ = paper
    bare = m.with_(B0=None, S1=None, S2=None)
    io = default_io(bare, np.array([3, 7]))
    assert io.B0.shape == (m.n_dof, 2) and io.S1.shape == (2, m.n_dof)
    assert io.B0[3, 0] == 1 and io.B0[7, 1] == 1 and io.B0.nnz == 2
    np.testing.assert_array_equal(io.S1.toarray(), io.B0.T.toarray())
    assert default_io(m, np.array([3])) is m  # given B0/S1 are kept


def test_outputs_markdown_json_plots(paper, tmp_path):
    m, _, rom, _, _, _ = paper
    rep = check_rom(m, rom, k=5)
    md = rep.to_markdown()
    assert "| mode | f_full [Hz]" in md and md.count("\n| ") == 6
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["k"] == 5 and len(d["mac_diag"]) == 5 and d["frf_err_low"] < FRF_TOL
    files = write_check(rep, tmp_path / "chk")
    assert [f.name for f in files] == [
        "check.md",
        "check.json",
        "frf.png",
        "frf_bound.png",
        "mac.png",
    ]
    assert all(f.stat().st_size > 1000 for f in files[2:])
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    assert plot_frf(rep, ax=ax) is ax and plot_mac(rep, ax=ax) is ax


def test_check_refuses_a_model_of_another_size(paper):
    m, _, rom, _, _, _ = paper
    other = partcb.lattice_truss(3, 2, 2)
    with pytest.raises(ModelError, match="84 DOF"):
        check_rom(other, rom)
