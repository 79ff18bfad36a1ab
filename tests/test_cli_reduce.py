"""``partcb reduce`` and ``partcb check`` end to end, and bad input."""

import os

import numpy as np
import pytest
import scipy.io as sio
import scipy.sparse as sp

import partcb
from partcb.cli import main
from partcb.io import load_rom, save_matrix, save_model
from partcb.linalg import dense_modes


@pytest.fixture(scope="module")
def lattice():
    m = partcb.lattice_truss(10, 3, 3)  # 243 DOF
    w, _ = dense_modes(m.K.toarray(), m.M.toarray())
    return m, w


@pytest.fixture
def mtx(tmp_path, lattice):
    m, _ = lattice
    sio.mmwrite(tmp_path / "K.mtx", m.K)
    sio.mmwrite(tmp_path / "M.mtx", m.M)
    return tmp_path


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


LATTICE_ARGS = ["--retain", "12,40,41,97", "--subdomains", "4", "--modes", "40"]


def test_reduce_of_mtx_files_has_unit_force_inputs_at_the_retained_dof(
    mtx, lattice, capsys, monkeypatch
):
    m, w = lattice
    monkeypatch.chdir(mtx)
    rc, out, err = _run(
        ["reduce", "--stiffness", "K.mtx", "--mass", "M.mtx", *LATTICE_ARGS, "--out", "rom.npz"],
        capsys,
    )
    assert rc == 0, err
    assert err == ""
    rom = load_rom(mtx / "rom.npz")
    n_r = 40 + 4
    assert rom.K_red.shape == rom.M_red.shape == (n_r, n_r)
    assert rom.B_red.shape == (n_r, 4)  # unit forces at the 4 retained DOF
    A, B, C, D = rom.state_space()  # with the xi it was saved with
    assert A.shape == (2 * n_r, 2 * n_r) and B.shape == (2 * n_r, 4)
    assert C.shape == (4, 2 * n_r) and D.shape == (4, 4)
    assert list(rom.retained) == [12, 40, 41, 97]
    assert rom.labels == ("12", "40", "41", "97")
    assert np.all(np.diff(rom.omega2) >= 0)
    # Rayleigh-Ritz upper bounds, close for the lowest modes
    rel = (rom.omega2[:4] - w[:4]) / w[:4]
    assert np.all(rel > -1e-9) and rel.max() < 0.05
    s = rom.info["settings"]
    assert s["budget"]["rule"] == "total" and sum(s["budget"]["n_modes"]) == 40
    assert s["partition"]["n_subdomains"] == 4 and s["default_inputs"] is True
    for word in (
        "partition (metis): 4 subdomains",
        "balance",
        "mode budget (total 40",
        "N_r = 44",
        "lowest reduced frequencies",
        "timings",
        "wrote rom.npz",
    ):
        assert word in out
    # unit input and output at the retained DOF: B0 = S1' = identity columns
    G = B[n_r:]
    np.testing.assert_allclose(G, rom.Phi.T @ rom.B_red, atol=1e-12)
    np.testing.assert_allclose(C[:, :n_r], G.T, atol=1e-10)
    # deterministic: a second run gives the same file contents
    assert (
        _run(
            ["reduce", "-K", "K.mtx", "-M", "M.mtx", *LATTICE_ARGS, "--out", "b.npz", "-q"], capsys
        )[0]
        == 0
    )
    again = load_rom(mtx / "b.npz")
    for key in ("K_red", "M_red", "B_red", "Phi"):
        np.testing.assert_array_equal(getattr(again, key), getattr(rom, key))
    for a, b in zip(again.state_space(), rom.state_space(), strict=True):
        np.testing.assert_array_equal(a, b)


def _formats(tmp_path, model):
    """The model written in every format the io module writes; argv pieces for each."""
    yield (
        "mtx.gz",
        [
            "--stiffness",
            save_matrix(model.K, tmp_path / "K.mtx.gz"),
            "--mass",
            save_matrix(model.M, tmp_path / "M.mtx.gz"),
        ],
    )
    for fmt, name in (
        ("npz", "m.npz"),
        ("mat", "m.mat"),
        ("mat73", "m73.mat"),
        ("op4", "m.op4"),
        ("op4-ascii", "ma.op4"),
    ):
        yield fmt, ["--model", save_model(model, tmp_path / name, format=fmt)]


def test_every_format_gives_the_same_rom(tmp_path, lattice, capsys):
    m, _ = lattice
    model = m.with_(B0=sp.csr_matrix(([1.0, -1.0], ([30, 200], [0, 0])), shape=(m.n_dof, 1)))
    # one DOF partition for all: formats without node labels (mtx, op4) would otherwise
    # make METIS work on the DOF graph instead of the node graph
    np.save(tmp_path / "part.npy", (np.arange(m.n_dof) * 3) // m.n_dof)
    ref = None
    for fmt, argv in _formats(tmp_path, model):
        out = tmp_path / f"rom-{fmt}.npz"
        extra = ["--inputs", tmp_path / "B0.mtx"] if fmt == "mtx.gz" else []
        if extra:
            save_matrix(model.B0, tmp_path / "B0.mtx")
        rc, _, err = _run(
            [
                "reduce",
                *argv,
                *extra,
                "--retain",
                "12,40",
                "--partition",
                tmp_path / "part.npy",
                "--modes",
                "24",
                "--out",
                out,
                "-q",
            ],
            capsys,
        )
        assert rc == 0, (fmt, err)
        rom = load_rom(out)
        assert rom.B_red.shape[1] == 1, fmt  # the file's B0
        assert list(rom.retained) == [12, 30, 40, 200], fmt
        labelled = fmt in ("npz", "mat", "mat73")
        assert (rom.labels[0] == m.labels[12]) == labelled, fmt
        if ref is None:
            ref = rom
        np.testing.assert_allclose(rom.omega2, ref.omega2, rtol=1e-10, err_msg=fmt)
        np.testing.assert_allclose(
            np.abs(rom.modal_input()),
            np.abs(ref.modal_input()),
            rtol=1e-8,
            atol=1e-12,
            err_msg=fmt,
        )


def test_counts_band_partition_file_and_damping_reach_the_rom(tmp_path, lattice, capsys):
    m, w = lattice
    save_model(m, tmp_path / "m.npz")
    base = ["reduce", "--model", tmp_path / "m.npz", "--retain", "50:UX,97"]
    # explicit counts, .mat output, damping, T, labels
    rc, out, err = _run(
        [
            *base,
            "--subdomains",
            "2",
            "--modes",
            "10,15",
            "--xi",
            "0.02",
            "--save-T",
            "--out",
            tmp_path / "r.mat",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "mode budget (explicit): n_iq = 10, 15" in out
    rom = load_rom(tmp_path / "r.mat")
    assert rom.T.shape == (m.n_dof, 27)
    assert set(rom.labels) == {"50:UX", m.labels[97]}
    n = rom.n_r
    wn = np.sqrt(np.clip(rom.omega2, 0, None))
    A = rom.state_space()[0]  # the saved xi = 0.02
    np.testing.assert_allclose(-np.diag(A[n:, n:]), 2 * 0.02 * wn, atol=1e-12)
    # band rule with factor and cap
    rc, out, err = _run(
        [
            *base,
            "--subdomains",
            "2",
            "--fmax-hz",
            "100",
            "--fmax-factor",
            "2",
            "--max-modes",
            "6",
            "--out",
            tmp_path / "b.npz",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "below 2 x 100 Hz" in out and "capped at max_modes = 6" in out
    assert sum(load_rom(tmp_path / "b.npz").info["settings"]["budget"]["n_modes"]) == 6
    # partition file and per-mode damping list
    (tmp_path / "p.txt").write_text(
        "node,subdomain\n" + "".join(f"{n},{int(n >= 45)}\n" for n in np.unique(m.dof_nodes))
    )
    rc, out, err = _run(
        [
            *base,
            "--partition",
            tmp_path / "p.txt",
            "--modes",
            "12",
            "--xi",
            "0.01,0.05",
            "--out",
            tmp_path / "p.npz",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "partition (file): 2 subdomains" in out
    rom = load_rom(tmp_path / "p.npz")
    assert rom.xi[0] == 0.01 and np.all(rom.xi[1:] == 0.05)


def test_reduce_check_and_check_command(tmp_path, mtx, capsys):
    out = tmp_path / "rom.npz"
    rc, text, err = _run(
        [
            "reduce",
            "-K",
            mtx / "K.mtx",
            "-M",
            mtx / "M.mtx",
            *LATTICE_ARGS,
            "--out",
            out,
            "--check",
            "--save-T",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "| mode | f_full [Hz]" in text
    for f in ("check.md", "check.json", "frf.png", "mac.png"):
        assert (tmp_path / "rom-check" / f).stat().st_size > 0
    rc, text, err = _run(
        [
            "check",
            "--rom",
            out,
            "-K",
            mtx / "K.mtx",
            "-M",
            mtx / "M.mtx",
            "--k",
            "6",
            "--out",
            tmp_path / "chk",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "lowest 6 modes" in text and "MAC" in text
    assert (tmp_path / "chk" / "mac.png").exists()
    # a ROM without T: frequencies and FRF only, said so
    rc, _, _ = _run(
        [
            "reduce",
            "-K",
            mtx / "K.mtx",
            "-M",
            mtx / "M.mtx",
            *LATTICE_ARGS,
            "--out",
            tmp_path / "noT.npz",
            "-q",
        ],
        capsys,
    )
    rc, text, err = _run(
        [
            "check",
            "--rom",
            tmp_path / "noT.npz",
            "-K",
            mtx / "K.mtx",
            "-M",
            mtx / "M.mtx",
            "--n-freq",
            "20",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "no basis T" in text and "FRF (undamped, " in text  # 20 log samples + resonance ladders


# ------------------------------------------------------------------ bad input
def _write(path, A):
    sio.mmwrite(path, sp.csr_matrix(A) if sp.issparse(A) else A)
    return path


def _bad_cases(tmp_path, m):
    K, M = m.K.tolil(), m.M.tolil()
    Kn = K.copy()
    Kn[0, 1] += 1e3
    yield (
        "non-symmetric",
        ["-K", _write(tmp_path / "Kn.mtx", Kn), "-M", tmp_path / "M.mtx"],
        "K is not symmetric",
    )
    Mn = M.copy()
    Mn[5, 5] = -1.0
    yield (
        "negative mass",
        ["-K", tmp_path / "K.mtx", "-M", _write(tmp_path / "Mn.mtx", Mn)],
        "negative diagonal",
    )
    Knan = K.copy()
    Knan[3, 3] = np.nan
    yield "nan", ["-K", _write(tmp_path / "Knan.mtx", Knan), "-M", tmp_path / "M.mtx"], "non-finite"
    yield (
        "sizes",
        ["-K", tmp_path / "K.mtx", "-M", _write(tmp_path / "Ms.mtx", M[:-3, :-3])],
        "shape",
    )
    ok = ["-K", tmp_path / "K.mtx", "-M", tmp_path / "M.mtx"]
    yield "retain range", [*ok, "--retain", "12,99999"], "out of range"
    yield "retain label", [*ok, "--retain", "12,77:UQ"], "'77:UQ': this model has no node labels"
    yield "too many modes", [*ok, "--retain", "12", "--modes", "500,5"], "cannot keep 500"
    yield "too many total", [*ok, "--retain", "12", "--modes", "100000"], "cannot keep 100000"
    yield "empty subdomain (metis)", [*ok, "--retain", "12", "--subdomains", "10000"], "empty"
    np.save(tmp_path / "gap.npy", np.where(np.arange(m.n_dof) < 100, 0, 2))
    yield (
        "empty subdomain (file)",
        [*ok, "--retain", "12", "--partition", tmp_path / "gap.npy"],
        "subdomain 1 is empty",
    )
    text = (tmp_path / "K.mtx").read_text()
    (tmp_path / "Kt.mtx").write_text(text[: len(text) // 2])
    yield "truncated", ["-K", tmp_path / "Kt.mtx", "-M", tmp_path / "M.mtx"], "Kt.mtx"
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 this is not a zip file at all")
    yield "corrupt", ["--model", tmp_path / "bad.npz"], "bad.npz"
    yield "one matrix", ["--model", tmp_path / "K.mtx"], "one by one: --stiffness FILE, --mass FILE"
    yield "missing", ["-K", tmp_path / "nope.mtx", "-M", tmp_path / "M.mtx"], "nope.mtx"
    yield "no retained", ok, "nothing to retain"
    yield "bad xi", [*ok, "--retain", "12", "--xi", "1.5"], "--xi"


def test_bad_input_one_line_no_output(tmp_path, lattice, capsys):
    m, _ = lattice
    sio.mmwrite(tmp_path / "K.mtx", m.K)
    sio.mmwrite(tmp_path / "M.mtx", m.M)
    out = tmp_path / "out" / "rom.npz"
    out.parent.mkdir()
    for name, argv, match in _bad_cases(tmp_path, m):
        full = ["reduce", *argv, "--out", out]
        if "--modes" not in argv:
            full += ["--modes", "8"]
        if "--subdomains" not in argv and "--partition" not in argv:
            full += ["--subdomains", "2"]
        rc, _, err = _run(full, capsys)
        lines = err.strip().splitlines()
        assert rc == 2, (name, err)
        assert len(lines) == 1 and lines[0].startswith("partcb reduce: error: "), (name, err)
        assert match in lines[0], (name, lines[0])
        assert "Traceback" not in err
        assert os.listdir(out.parent) == [], name  # no output, no temporary left behind


def test_parallel_jobs_give_the_same_rom(mtx, capsys):
    base = ["reduce", "-K", mtx / "K.mtx", "-M", mtx / "M.mtx", *LATTICE_ARGS, "-q"]
    assert _run([*base, "--out", mtx / "serial.npz"], capsys)[0] == 0
    rc, _, err = _run([*base, "--jobs", "2", "--solver", "splu", "--out", mtx / "par.npz"], capsys)
    assert rc == 0, err
    a, b = load_rom(mtx / "serial.npz"), load_rom(mtx / "par.npz")
    np.testing.assert_allclose(b.omega2, a.omega2, rtol=1e-10)


def test_missing_extra_gives_one_line(monkeypatch, capsys, tmp_path):
    import sys

    from partcb.cli import main

    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ModuleNotFoundError
    rc = main(["compare", "paper", "--sizes", "4", "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "pip install 'partcb[control]'" in err[0]


def _static_gain(A, B, C, D):
    """``D - C A^-1 B``: the state space's DC gain (A is invertible: no rigid-body mode)."""
    return D - C @ np.linalg.solve(A, B)


def test_default_outputs_are_collocated(tmp_path, capsys):
    """With --inputs and no --sensors the outputs are S1 = B0'.

    B0's columns at DOF 83, 12, 40, 41 (not sorted): output i must be the displacement
    at input i, so the ROM's static gain is the full model's B0' K^-1 B0 (the partitioned
    basis holds the static response of the retained DOF exactly). It was 94 % off with
    the outputs at the retained DOF in sorted order.
    """
    model = partcb.paper_truss().model
    n = model.n_dof
    cols = [83, 12, 40, 41]
    rng = np.random.default_rng(3)
    B0 = sp.csr_matrix(
        (rng.uniform(0.5, 2.0, 4), (cols, np.arange(4))), shape=(n, 4)
    )  # unequal forces: B0' is not just a selection either
    ref = B0.T.toarray() @ np.linalg.solve(model.K.toarray(), B0.toarray())  # dense reference
    for name, A in (("K", model.K), ("M", model.M), ("B0", B0)):
        save_matrix(A, tmp_path / f"{name}.mtx")
    out = tmp_path / "rom.npz"
    files = ["-K", tmp_path / "K.mtx", "-M", tmp_path / "M.mtx", "--inputs", tmp_path / "B0.mtx"]
    rc, _, _ = _run(
        ["reduce", *files, "--subdomains", "2", "--modes", "20", "--out", out, "-q"], capsys
    )
    assert rc == 0
    cli = load_rom(out)
    G = _static_gain(*cli.state_space())
    assert np.abs(G - ref).max() <= 1e-8 * np.abs(ref).max()
    # the Python API: the same files give the same outputs, and to_control() works
    api_model = partcb.load_model(
        stiffness=tmp_path / "K.mtx", mass=tmp_path / "M.mtx", inputs=tmp_path / "B0.mtx"
    )
    np.testing.assert_array_equal(api_model.S1.toarray(), B0.T.toarray())
    from partcb.partition import metis_partition

    rom = partcb.reduce(api_model, partition=metis_partition(api_model, 2), n_modes=20)
    ss = rom.to_control()
    assert np.abs(_static_gain(ss.A, ss.B, ss.C, ss.D) - ref).max() <= 1e-8 * np.abs(ref).max()


def test_model_help_lists_the_registered_model_formats():
    from partcb.cli.common import MODEL_FILES
    from partcb.io import FORMATS

    help_ = dict(MODEL_FILES)[("--model",)]
    for fmt in FORMATS:
        for ext in fmt.extensions:  # a model file holds several matrices
            assert (ext in help_) == (not fmt.single_matrix), (ext, help_)
