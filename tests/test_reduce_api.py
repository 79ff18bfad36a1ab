"""`partcb.reduce` is what `partcb reduce` runs: the same budgets give the same ROM."""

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
    assert rc == 0
    cli = load_rom(out)
    # the CLI refines to its default --tol 1e-6
    api = partcb.reduce(model, partition=part, solver="splu", tol=1e-6, **kwargs)
    # bit-identical: the CLI runs this very call
    for key in ("K_red", "M_red", "B_red", "S1_red", "Phi", "omega2"):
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
    with pytest.raises(partcb.ModelError, match="go with fmax_hz"):
        partcb.reduce(model, partition=part, n_modes=10, max_modes=5)
    with pytest.raises(partcb.ModelError, match="needs a partition"):
        partcb.reduce(model, n_modes=10)
    with pytest.raises(
        partcb.ModelError, match="unknown reduction method 'nope'; known: partitioned"
    ):
        partcb.reduce(model, "nope", n_modes=10)


def test_method_records_are_the_one_list():
    assert METHOD_NAMES == tuple(m.name for m in METHODS)
    assert get_method("balanced").first_order and get_method("partitioned").needs_partition
