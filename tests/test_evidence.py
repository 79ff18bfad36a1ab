"""FRF evidence computed in the build (``reduce(evidence=True)``), stored with the ROM."""

import logging

import numpy as np
import pytest
import scipy.sparse as sp

import partcb
from partcb.check import check_rom
from partcb.cli import main
from partcb.errors import ModelError
from partcb.frfbound import frf_error_bound
from partcb.frfevidence import dense_frf
from partcb.io import load_rom, save_model, save_rom
from partcb.methods import reduce
from partcb.partition import metis_partition

RETAINED = np.array([12, 40, 41, 97])


@pytest.fixture(scope="module")
def lattice():
    """912 DOF (above the dense cut-offs: the factors and counts are the back end's)."""
    m = partcb.lattice_truss(20, 4, 4)
    B0 = sp.csr_matrix((np.ones(4), (RETAINED, np.arange(4))), shape=(m.n_dof, 4))
    return m.with_(B0=B0, S1=B0.T.tocsr())


def _build(m, **kw):
    return reduce(m, partition=metis_partition(m, 1), retained=RETAINED, n_modes=[24],
                  tol=1e-8, n_target=20, start="lanczos", **kw)  # fmt: skip


@pytest.fixture(scope="module")
def roms(lattice):
    return _build(lattice, keep_T=True), _build(lattice, keep_T=False, evidence=True)


def test_stored_evidence_gives_the_bound_of_the_basis(lattice, roms):
    # the build's K_oo factor instead of a factor of K, no T kept: the same certified bound,
    # for any modal damping (no solve depends on it), and it covers the dense true error
    with_T, with_e = roms
    assert with_e.T is None and with_e.residuals is not None
    assert with_e.residuals.sturm is not None and with_e.residuals.sturm["passed"]
    omega = np.linspace(0, 1.2 * np.sqrt(with_T.omega2[9]), 60)
    for xi in (0.02, 0.005):
        ref = frf_error_bound(lattice, with_T, omega, xi=xi)
        fb = frf_error_bound(lattice, with_e, omega, xi=xi)
        # the same to round-off of G_r (the two factors differ in their last digits)
        np.testing.assert_allclose(fb.bound, ref.bound, rtol=1e-6, atol=1e-12 * fb.g_max.max())
        assert fb.sturm == ref.sturm
        G, floor = dense_frf(lattice, fb)  # the dense reference, to its own round-off
        assert np.all(np.abs(G - fb.g_r) <= fb.bound + floor)


@pytest.mark.parametrize("ext", ["npz", "mat"])
def test_evidence_is_saved_with_the_rom(lattice, roms, tmp_path, ext):
    rom = roms[1]
    omega = np.linspace(0, 2 * np.sqrt(rom.omega2[5]), 30)
    save_rom(rom, tmp_path / f"r.{ext}")
    back = load_rom(tmp_path / f"r.{ext}")
    a = frf_error_bound(lattice, rom, omega, xi=0.02)
    b = frf_error_bound(lattice, back, omega, xi=0.02)
    np.testing.assert_allclose(a.bound, b.bound, rtol=1e-13)  # .mat: another memory order
    assert a.sturm == b.sturm
    # the check of a ROM file without T bounds the FRF error from the stored data
    rep = check_rom(lattice, back, full=False, xi=0.02)
    assert rep.frf_bound is not None
    assert not any("no certified FRF bound" in n for n in rep.notices)


def test_evidence_holds_for_its_own_model_only(lattice, roms):
    other = lattice.with_(K=lattice.K * (1 + 1e-6))  # same sizes, another structure
    with pytest.raises(ModelError, match="another model"):
        frf_error_bound(other, roms[1], np.array([1.0]), xi=0.02)


def test_no_evidence_for_a_damping_without_bound(lattice, caplog):
    # a C that is not Rayleigh: the build still succeeds, without evidence, and says why
    C = sp.diags(np.linspace(0.01, 0.1, lattice.n_dof)).tocsr()
    with caplog.at_level(logging.WARNING):
        rom = _build(lattice.with_(C=C), evidence=True)
    assert rom.residuals is None and "Rayleigh" in rom.info["evidence_error"]
    assert any("no FRF evidence" in r.message for r in caplog.records)


def test_cli_reduce_evidence_not_reached_is_exit_3(lattice, tmp_path, capsys):
    # the ROM is written, but the evidence asked for is missing: not exit 0
    C = sp.diags(np.linspace(0.01, 0.1, lattice.n_dof)).tocsr()
    save_model(lattice.with_(C=C), tmp_path / "m.npz")
    rc = main(["reduce", "--model", str(tmp_path / "m.npz"), "--target-modes", "10",
               "--evidence", "--out", str(tmp_path / "r.npz")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 3 and (tmp_path / "r.npz").exists()
    assert "--evidence: no FRF evidence" in err and "Rayleigh" in err


def test_cli_reduce_evidence_then_check_writes_the_bound(lattice, tmp_path, capsys):
    save_model(lattice, tmp_path / "m.npz")
    rc = main(["reduce", "--model", str(tmp_path / "m.npz"), "--target-modes", "10",
               "--evidence", "--out", str(tmp_path / "r.npz")])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0 and "with FRF evidence" in out
    assert "FRF evidence stored (" in out and "proved below" in out
    rc = main(["check", "--rom", str(tmp_path / "r.npz"), "--model", str(tmp_path / "m.npz"),
               "--no-full", "--xi", "0.02", "--out", str(tmp_path / "chk")])  # fmt: skip
    assert rc == 0
    import json

    d = json.loads((tmp_path / "chk" / "check.json").read_text())["frf_bound"]
    assert len(d["bound"]) == len(d["omega"]) > 100 and max(d["bound"]) > 0
    assert d["sturm"]["passed"]
