"""``partcb.methods.reduce`` (``partcb.reduce``) is what ``partcb reduce`` runs: the same
budgets give the same ROM."""

import re

import numpy as np
import pytest

import partcb
from partcb.cli import main
from partcb.io import load_rom, save_model
from partcb.methods import METHOD_NAMES, METHODS, get_method
from partcb.partition import Partition


@pytest.fixture(scope="module")
def truss_files(tmp_path_factory):
    pt = partcb.paper_truss()
    folder = tmp_path_factory.mktemp("truss")
    save_model(pt.model, folder / "truss.npz")
    part = Partition.from_sets(pt.subdomains, pt.model.n_dof)
    lines = ["dof,subdomain"] + [f"{d},{s}" for d, s in enumerate(part.subdomain)]
    (folder / "part.csv").write_text("\n".join(lines) + "\n")
    return pt.model, part, folder


@pytest.mark.parametrize(
    ("argv", "kwargs"),
    [
        (["--modes", "40"], {"n_modes": 40}),
        (["--modes", "12,20"], {"n_modes": [12, 20]}),
        (["--fmax-hz", "3"], {"fmax_hz": 3.0}),
        (
            ["--fmax-hz", "3", "--fmax-factor", "2", "--max-modes", "25"],
            {"fmax_hz": 3.0, "fmax_factor": 2.0, "max_modes": 25},
        ),
        (["--modes", "40", "--tol", "0"], {"n_modes": 40, "tol": 0}),
        (["--modes", "40", "--tol", "0"], {"n_modes": 40, "tol": None}),
        (
            ["--modes", "30", "--max-steps", "1", "--sturm"],
            {"n_modes": 30, "max_steps": 1, "sturm": True},
        ),  # fmt: skip
        (
            ["--modes", "40", "--tol", "1e-9", "--target-modes", "12"],
            {"n_modes": 40, "tol": 1e-9, "n_target": 12},
        ),
    ],
)
def test_reduce_equals_the_cli(truss_files, tmp_path, argv, kwargs):
    model, part, folder = truss_files
    out = tmp_path / "rom.npz"
    rc = main(
        ["reduce", "--model", str(folder / "truss.npz"), "--partition", str(folder / "part.csv")]
        + argv
        + ["--solver", "splu", "--out", str(out), "-q"]
    )
    cli = load_rom(out)
    refine = cli.info["settings"]["refine"]
    # exit status 3: written, but --tol not reached within --max-steps (one step here)
    assert rc == (3 if refine is not None and not refine["converged"] else 0)
    # no tol: the API's default is the CLI's (refined to 1e-6)
    api = partcb.reduce(model, partition=part, solver="splu", **kwargs)
    # bit-identical: the CLI runs this very call
    for key in ("K_red", "M_red", "B_red", "S1_red", "Phi", "omega2", "error_bound"):
        assert np.array_equal(getattr(api, key), getattr(cli, key)), key
    assert api.info["budget"] == cli.info["settings"]["budget"]
    assert sum(api.info["budget"]["n_modes"]) == api.n_r - api.retained.size


def test_a_total_is_the_lowest_fixed_interface_modes(truss_files):
    model, part, _ = truss_files
    rom = partcb.reduce(model, partition=part, n_modes=30, solver="splu")
    w = np.concatenate([np.asarray(x) for x in rom.info["subdomain_omega2"]])
    # 30 modes kept in all, one common cut-off: every kept one below every dropped one
    assert w.size == 30 and rom.info["budget"]["rule"] == "total"
    cut = (2 * np.pi * rom.info["budget"]["cutoff_hz"]) ** 2
    np.testing.assert_allclose(w.max(), cut, rtol=1e-12)


def test_budget_options_are_checked(truss_files):
    model, part, _ = truss_files
    with pytest.raises(partcb.ModelError, match="not both"):
        partcb.reduce(model, partition=part, n_modes=10, fmax_hz=3.0)
    with pytest.raises(partcb.ModelError, match="max_modes goes with fmax_hz"):
        partcb.reduce(model, partition=part, n_modes=10, max_modes=5)
    with pytest.raises(
        partcb.ModelError, match="unknown reduction method 'nope'; known: partitioned"
    ):
        partcb.reduce(model, "nope", n_modes=10)


def test_method_records_are_the_one_list():
    assert METHOD_NAMES == tuple(m.name for m in METHODS)
    assert get_method("balanced").first_order and get_method("partitioned").needs_partition


def test_the_defaults_are_the_clis(truss_files, tmp_path):
    """``reduce(model, n_modes=40)`` is ``partcb reduce --modes 40``.

    No partition (the CLI's default: one subdomain), no tol (the CLI refines to 1e-6):
    the same ROM bit for bit.
    """
    model, _, folder = truss_files
    out = tmp_path / "rom.npz"
    argv = ["reduce", "--model", str(folder / "truss.npz"), "--modes", "40"]
    assert main(argv + ["--solver", "splu", "--out", str(out), "-q"]) == 0
    cli = load_rom(out)
    api = partcb.reduce(model, n_modes=40, solver="splu")
    for key in ("K_red", "M_red", "B_red", "S1_red", "Phi", "omega2", "error_bound"):
        assert np.array_equal(getattr(api, key), getattr(cli, key)), key
    assert api.info["n_subdomains"] == 1 and api.info["refine"]["tol"] == 1e-6
    assert api.info["refine"]["steps"] == cli.info["settings"]["refine"]["steps"]


@pytest.mark.parametrize(
    "kwargs, flag, match",
    [
        ({"tol": float("nan")}, "--tol", "must be finite"),
        ({"tol": -1}, "--tol", r"must lie in \[0, 1\)"),
        ({"tol": 2}, "--tol", r"must lie in \[0, 1\)"),
        ({"max_steps": -1}, "--max-steps", "must be at least 0"),
        ({"n_target": 0}, "--target-modes", "must be at least 1"),
        ({"subdomains": 0}, "--subdomains", "must be at least 1"),
        ({"fmax_hz": -3.0}, "--fmax-hz", r"must lie in \(0, inf\)"),
    ],
)
def test_api_and_cli_refuse_alike(truss_files, tmp_path, capsys, kwargs, flag, match):
    """The one validation: the API names the parameter, the CLI its flag, same rule."""
    model, _, folder = truss_files
    ((key, value),) = kwargs.items()
    api_kw = {"n_modes": 10, **kwargs} if key != "fmax_hz" else kwargs
    with pytest.raises(partcb.ModelError, match=f"^{key} {match}"):
        partcb.reduce(model, **api_kw)
    budget = [] if key == "fmax_hz" else ["--modes", "10"]
    argv = ["reduce", "--model", str(folder / "truss.npz"), *budget, flag, str(value)]
    assert main(argv + ["--out", str(tmp_path / "x.npz"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(f"{flag} {match}", err), err
    assert not (tmp_path / "x.npz").exists()
