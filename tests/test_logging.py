"""Logging across the package and ``partcb.cli``: one channel, named ``partcb.*``
loggers, shown on stderr by the CLI's ``-v``."""

import logging

import numpy as np
import pytest

import partcb
from partcb.cli import main
from partcb.linalg import factorize, lowest_modes


@pytest.fixture(scope="module")
def truss_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("truss")
    assert main(["example", "--out", str(folder), "-q"]) == 0
    return folder / "truss.npz"


def test_linear_algebra_logs_on_its_named_loggers(caplog):
    m = partcb.paper_truss().model
    caplog.set_level(logging.DEBUG, logger="partcb")
    factorize(m.K, "splu", "K")
    lowest_modes(m.K, m.M, 3)
    got = {(r.name, r.levelno) for r in caplog.records}
    assert ("partcb.linalg.factor", logging.DEBUG) in got
    assert ("partcb.linalg.eigen", logging.DEBUG) in got
    assert any("factorized K (n = 84, splu)" in r.getMessage() for r in caplog.records)


def _reduce(truss_file, tmp_path, *flags):
    out = tmp_path / "rom.npz"
    argv = ["reduce", "--model", str(truss_file), "--subdomains", "2", "--modes", "12"]
    return main([*argv, "--out", str(out), *flags])


def test_cli_verbose_shows_the_log_on_stderr(truss_file, tmp_path, capsys):
    assert _reduce(truss_file, tmp_path) == 0
    assert "partcb." not in capsys.readouterr().err  # silent by default
    assert _reduce(truss_file, tmp_path, "-v") == 0
    err = capsys.readouterr().err
    assert "partcb.partition: METIS: 28 graph vertices into 2 subdomains" in err
    assert "partcb.linalg" not in err  # DEBUG needs -vv
    assert _reduce(truss_file, tmp_path, "-vv") == 0
    assert "partcb.linalg.factor: factorized K_oo (n = 80" in capsys.readouterr().err
    assert _reduce(truss_file, tmp_path, "-vv", "--quiet") == 0
    assert "partcb." not in capsys.readouterr().err  # --quiet wins


def test_cli_leaves_the_logger_as_it_found_it(truss_file, tmp_path):
    logger = logging.getLogger("partcb")
    before = (list(logger.handlers), logger.level)
    assert _reduce(truss_file, tmp_path, "-vv") == 0
    assert (list(logger.handlers), logger.level) == before


def test_results_do_not_depend_on_the_log_level(truss_file, tmp_path):
    from partcb.io import load_rom

    assert _reduce(truss_file, tmp_path) == 0
    quiet = load_rom(tmp_path / "rom.npz")
    assert _reduce(truss_file, tmp_path, "-vv") == 0
    loud = load_rom(tmp_path / "rom.npz")
    np.testing.assert_array_equal(quiet.K_red, loud.K_red)
    np.testing.assert_array_equal(quiet.omega2, loud.omega2)
