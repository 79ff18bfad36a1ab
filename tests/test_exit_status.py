"""CLI exit statuses a script can trust: 0 all done, 2 refused, 3 written but uncertified.

Each case runs the CLI on a small model, asserts the status, the one stderr line that
says why, and that the output was written (3) or not (2).
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
import scipy.linalg as sla
from helpers import random_model

from partcb.cli import main
from partcb.cli.common import COMMANDS, EXIT_STATUS_HELP
from partcb.io import load_rom, save_model


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("status")
    save_model(random_model(40, seed=1), d / "m.npz")
    return d


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:  # --help
            rc = exc.code
    return int(rc), out.getvalue(), err.getvalue()


def _exact_omega2():
    m = random_model(40, seed=1)
    return sla.eigh(m.K.toarray(), m.M.toarray(), eigvals_only=True)


def test_reduce_fully_certified_exits_0(folder):
    rom = folder / "ok.npz"
    rc, _, err = _run(["reduce", "--model", str(folder / "m.npz"), "--subdomains", "2",
                       "--modes", "10", "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 0 and err == ""
    r = load_rom(rom)
    n = r.info["settings"]["refine"]["n_target"]
    # the certified modes are the exact ones (dense reference) to the default 1e-6
    w = _exact_omega2()
    assert np.all(np.abs(r.omega2[:n] - w[:n]) <= 1e-6 * w[:n])


def test_tol_not_reached_in_max_steps_exits_3_with_the_rom_written(folder):
    rom = folder / "tol.npz"
    rc, _, err = _run(["reduce", "--model", str(folder / "m.npz"), "--subdomains", "2",
                       "--modes", "10", "--tol", "1e-12", "--max-steps", "1",
                       "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"ROM written to {rom}" in lines[0]
    assert "--tol 1e-12 not reached in 1 refinement steps" in lines[0]
    r = load_rom(rom)  # written, and says so itself
    assert r.info["settings"]["refine"]["converged"] is False


def test_target_modes_beyond_the_modal_columns_is_not_a_silent_cut(folder):
    model = ["--model", str(folder / "m.npz")]
    # with --modes the count is known up front: refused, nothing written
    rom = folder / "cut.npz"
    rc, _, err = _run(["reduce", *model, "--modes", "4", "--target-modes", "9",
                       "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 2 and "--modes 4 keeps only 4 modal columns" in err and not rom.exists()
    # with --fmax-hz on the fixed-interface path only the budget knows: written, status 3
    rc, _, err = _run(["reduce", *model, "--subdomains", "2", "--fmax-hz", "0.1",
                       "--target-modes", "20", "--out", str(rom), "-q"])  # fmt: skip
    n_q = load_rom(rom).info["settings"]["refine"]["n_target"]
    assert rc == 3 and n_q < 20 and f"--target-modes 20: only {n_q} modal columns" in err
    # on the default path the count is checked against the model up front: refused
    rom.unlink()
    rc, _, err = _run(["reduce", *model, "--fmax-hz", "0.1", "--target-modes", "50",
                       "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 2 and "cannot certify 50 modes" in err and not rom.exists()


def test_failed_sturm_count_exits_3_in_reduce_and_in_check(folder):
    # the paper's (unrefined) basis with 6 modes over 3 subdomains misses exact modes
    save_model(random_model(40, seed=2), folder / "m2.npz")
    rom = folder / "sturm.npz"
    model = ["--model", str(folder / "m2.npz")]
    rc, _, err = _run(["reduce", *model, "--subdomains", "3", "--modes", "6", "--tol", "0",
                       "--sturm", "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 3 and "--sturm: Sturm check FAILED: 14 exact modes below" in err
    assert "the ROM has 8 (6 missing" in err and len(err.strip().splitlines()) == 1
    r = load_rom(rom)
    # independent: the dense spectrum has 14 modes below the ROM's eighth eigenvalue
    m = random_model(40, seed=2)
    w = sla.eigh(m.K.toarray(), m.M.toarray(), eigvals_only=True)
    assert r.n_r == 8 and np.sum(w < r.omega2[7]) == 14
    # partcb check --sturm of the same ROM: the report is written and the status is 3
    chk = folder / "chk"
    rc, out, err = _run(["check", "--rom", str(rom), *model, "--k", "8", "--sturm",
                         "--out", str(chk), "--no-plots", "-q"])  # fmt: skip
    assert rc == 3 and "Sturm check FAILED" in out
    assert f"report written to {chk}" in err and "--sturm: Sturm check FAILED" in err
    assert (chk / "check.json").is_file() and (chk / "check.md").is_file()
    # the same check without --sturm asks for no certificate: status 0
    rc, _, err = _run(["check", "--rom", str(rom), *model, "--k", "8", "--no-plots", "-q"])
    assert rc == 0 and err == ""


def test_a_failed_check_report_after_the_rom_is_written_exits_3(folder, monkeypatch):
    import partcb.check as check_mod
    from partcb.errors import ModelError

    def fail(*args, **kwargs):
        raise ModelError("the report could not be made")

    monkeypatch.setattr(check_mod, "check_rom", fail)
    rom = folder / "rep.npz"
    rc, _, err = _run(["reduce", "--model", str(folder / "m.npz"), "--subdomains", "2",
                       "--modes", "10", "--check", "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 3 and "the --check report failed: the report could not be made" in err
    assert load_rom(rom).n_r > 0  # the ROM stands


def test_a_refused_run_exits_2_and_writes_nothing(folder):
    rom = folder / "no.npz"
    rc, _, err = _run(["reduce", "--model", str(folder / "m.npz"), "--modes", "10",
                       "--tol", "-1", "--out", str(rom), "-q"])  # fmt: skip
    assert rc == 2 and len(err.strip().splitlines()) == 1 and not rom.exists()


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_help_states_the_exit_statuses(command):
    rc, out, _ = _run([command, "--help"])
    assert rc == 0
    text = " ".join(out.split())
    assert " ".join(EXIT_STATUS_HELP.split()) in text
    assert "3 written, but not all that was asked" in text


def test_a_passed_count_that_cannot_index_the_modes_is_an_unmet_certificate():
    from partcb.cli.common import unmet_certificates

    ok = {"sigma": 2.0, "n_below": 7, "n_rom_below": 7, "backend": "dense", "passed": True}
    assert unmet_certificates(sturm={**ok, "indexwise": True}) == []
    assert unmet_certificates(sturm=ok) == []  # ROM files written before the field
    (msg,) = unmet_certificates(sturm={**ok, "indexwise": False})
    assert msg.startswith("--sturm") and "not per mode" in msg
