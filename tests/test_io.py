"""``partcb.io``: model and ROM files round trip in every format, the ANSYS example
reads, bad files are refused."""

from __future__ import annotations

import dataclasses
import os
import pickle
import sys

import h5py
import numpy as np
import pytest
import scipy.io as sio
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from partcb import ModelError, lattice_truss, paper_truss, parse_dofs
from partcb.io import (
    MissingExtraError,
    ModelFileError,
    load_model,
    load_rom,
    read_matrix,
    save_matrix,
    save_model,
    save_rom,
)
from partcb.io.formats import read_file
from partcb.methods import reduce
from partcb.partition import Partition
from partcb.rom import StateSpaceROM

MATRICES = ("K", "M", "C", "B0", "S1", "S2")


@pytest.fixture(scope="module")
def truss():
    m = paper_truss().model
    # A Rayleigh damping matrix, so C goes through every writer too.
    return m.with_(C=1e-4 * m.K + 1e-2 * m.M)


@pytest.fixture(scope="module")
def lattice():
    return lattice_truss(3, 2, 2)


@pytest.fixture(scope="module")
def rom():
    p = paper_truss()
    return reduce(p.model, partition=Partition.from_sets(p.subdomains, 84), n_modes=[10, 20])


def assert_same_matrices(a, b, names=MATRICES, rtol=0.0):
    for key in names:
        A, B = getattr(a, key), getattr(b, key)
        if A is None:
            assert B is None, key
            continue
        assert B is not None and A.shape == B.shape, key
        diff = abs(A - B).max() if (A - B).nnz else 0.0
        assert diff <= rtol * abs(A).max(), (key, diff)


def assert_same_labels(a, b):
    assert a.labels == b.labels
    assert np.array_equal(a.dof_nodes, b.dof_nodes)
    assert a.dof_dirs == b.dof_dirs


# ---------------------------------------------------------------- model round trips
@pytest.mark.parametrize(
    ("filename", "fmt", "labels"),
    [
        ("model.npz", None, True),
        ("model.mat", None, True),
        ("model73.mat", "mat73", True),
        ("model.op4", None, False),
        ("model_ascii.op4", "op4-ascii", False),
    ],
)
@pytest.mark.parametrize("which", ["truss", "lattice"])
def test_model_round_trip(tmp_path, request, filename, fmt, labels, which):
    model = request.getfixturevalue(which)
    out = save_model(model, tmp_path / filename, format=fmt)
    back = load_model(out)
    # Binary formats are bit-exact; the ASCII OP4 writes 17 significant digits.
    assert_same_matrices(model, back, rtol=1e-15 if fmt == "op4-ascii" else 0.0)
    if labels:
        assert_same_labels(model, back)
        assert back.name == model.name
        assert np.array_equal(back.node_ids, model.node_ids)
        assert np.array_equal(back.node_coords, model.node_coords)
        # Labels are usable: the same DOF by name in both models.
        lab = model.labels[-5]
        assert parse_dofs(back, lab).tolist() == [model.n_dof - 5]
    else:  # OP4 carries no labels
        assert back.dof_nodes is None
        assert back.labels[3] == "3"


@pytest.mark.parametrize("ext", ["mtx", "mtx.gz", "op4", "op4-ascii", "mat", "npz"])
def test_matrix_files_round_trip(tmp_path, truss, ext):
    suffix = "op4" if ext == "op4-ascii" else ext
    files = {}
    for key in ("K", "M", "C", "B0", "S1"):
        files[key] = save_matrix(getattr(truss, key), tmp_path / f"{key}.{suffix}", format=ext)
    back = load_model(
        stiffness=files["K"],
        mass=files["M"],
        damping=files["C"],
        inputs=files["B0"],
        sensors=files["S1"],
    )
    text = ext in ("mtx", "mtx.gz", "op4-ascii")
    assert_same_matrices(truss, back, ("K", "M", "C", "B0", "S1"), rtol=1e-15 if text else 0.0)
    assert back.S2.nnz == 0 and back.S2.shape == truss.S2.shape
    assert np.array_equal(read_matrix(files["B0"]).toarray(), truss.B0.toarray())


def test_mtx_is_stored_symmetric_and_exact(tmp_path, truss):
    f = save_matrix(truss.K, tmp_path / "K.mtx")
    head = f.read_text().splitlines()[0]
    assert head == "%%MatrixMarket matrix coordinate real symmetric"
    assert (read_matrix(f) != truss.K).nnz == 0


def test_multi_matrix_file_as_role_argument(tmp_path, truss):
    f = save_model(truss, tmp_path / "model.op4")
    # The matrices of one file found by their Nastran names, and overridden one at a time.
    back = load_model(stiffness=f, mass=f)
    assert_same_matrices(truss, back, ("K", "M"))
    B = sp.csr_matrix(np.ones((truss.n_dof, 2)))
    back = load_model(f, inputs=B)
    assert back.B0.shape == (84, 2)
    assert (back.C != truss.C).nnz == 0


def test_matlab_names_case_insensitive_and_cell_labels(tmp_path, truss):
    f = tmp_path / "nastran_style.mat"
    dirs = np.empty((truss.n_dof, 1), dtype=object)
    dirs[:, 0] = list(truss.dof_dirs)  # a MATLAB cell array of char
    sio.savemat(
        f,
        {
            "KAA": truss.K,
            "maa": truss.M,
            "b0": truss.B0,
            "DOF_NODES": truss.dof_nodes * 1.0,
            "dof_dirs": dirs,
        },
    )
    back = load_model(f)
    assert_same_matrices(truss, back, ("K", "M", "B0"))
    assert_same_labels(truss, back)
    assert back.name == "nastran_style"


def test_mat73_as_matlab_writes_it(tmp_path, truss):
    # MATLAB v7.3 layout written by hand: sparse K as a data/ir/jc group, M dense and
    # transposed, dof_dirs a cell array (object references into "#refs#").
    f = tmp_path / "matlab73.mat"
    Kc = sp.csc_matrix(truss.K)
    with h5py.File(f, "w", userblock_size=512) as h:
        g = h.create_group("Kaa")
        g.attrs["MATLAB_class"] = np.bytes_("double")
        g.attrs["MATLAB_sparse"] = np.uint64(84)
        g["data"], g["ir"], g["jc"] = Kc.data, Kc.indices.astype("u8"), Kc.indptr.astype("u8")
        h["M"] = truss.M.toarray().T
        h["M"].attrs["MATLAB_class"] = np.bytes_("double")
        refs = h.create_group("#refs#")
        cell = np.empty((1, 84), dtype=h5py.ref_dtype)  # HDF5 shape of an 84 x 1 cell
        for i, d in enumerate(truss.dof_dirs):
            ds = refs.create_dataset(f"r{i}", data=np.array([[ord(c)] for c in d], "u2"))
            ds.attrs["MATLAB_class"] = np.bytes_("char")
            cell[0, i] = ds.ref
        h.create_dataset("dof_dirs", data=cell).attrs["MATLAB_class"] = np.bytes_("cell")
        h["dof_nodes"] = truss.dof_nodes[None, :].astype(float)
        h["dof_nodes"].attrs["MATLAB_class"] = np.bytes_("double")
    back = load_model(f)
    assert_same_matrices(truss, back, ("K", "M"))
    assert_same_labels(truss, back)


def test_plain_and_scipy_sparse_npz_files_are_read(tmp_path, truss):
    # Any .npz of plain arrays works too, and a scipy.sparse.save_npz file is one matrix.
    f = tmp_path / "plain.npz"
    np.savez(f, k=truss.K.toarray(), m=truss.M.toarray())
    assert_same_matrices(truss, load_model(f), ("K", "M"))
    sp.save_npz(tmp_path / "K_scipy.npz", truss.K)
    assert (read_matrix(tmp_path / "K_scipy.npz") != truss.K).nnz == 0


def test_mat73_file_is_matlab_shaped(tmp_path, truss):
    from scipy.io.matlab import matfile_version

    f = save_model(truss, tmp_path / "m.mat", format="mat73")
    assert f.read_bytes()[:19] == b"MATLAB 7.3 MAT-file"
    assert matfile_version(str(f)) == (2, 0)
    with h5py.File(f, "r") as h:
        K = h["K"]
        assert K.attrs["MATLAB_class"] == b"double"
        assert int(K.attrs["MATLAB_sparse"]) == 84
        assert K["jc"].shape == (85,) and K["ir"].dtype == np.uint64
        # MATLAB's column-major arrays appear transposed in HDF5.
        assert h["node_coords"].shape == truss.node_coords.T.shape
        assert h["dof_dirs"].attrs["MATLAB_class"] == b"char"
        assert h["dof_dirs"].shape == (2, 84)


# ---------------------------------------------------------------- ANSYS .full
# Lowest 20 natural frequencies [Hz] of the ANSYS example file, from the example in
# ansys.mapdl.reader.examples.load_km (computed there with the library's own solve).
ANSYS_FREQ_HZ = [
    1283.20036921, 1283.20036921, 5781.97486169, 6919.39887714, 6919.39887714,
    10172.61497694, 16497.85701889, 16497.85701889, 17343.9939669, 27457.18472747,
    27457.18472747, 28908.52552073, 30326.16886062, 39175.76412419, 39175.76412419,
    40503.70406456, 49819.91597612, 51043.03965541, 51043.03965541, 52193.86143879,
]  # fmt: skip


def test_ansys_full_file_reads_with_labels_and_its_frequencies(tmp_path):
    from ansys.mapdl import reader
    from ansys.mapdl.reader import examples

    full = reader.read_binary(examples.fullfile)
    dof_ref, _, _ = full.load_km(sort=True)
    constrained = {tuple(map(int, c)) for c in full.const}
    free = [(int(n), int(d)) for n, d in dof_ref if (int(n), int(d)) not in constrained]

    model = load_model(examples.fullfile)
    assert model.n_dof == full.neqn - len(full.const) == 900
    for A in (model.K, model.M):  # the stored upper triangle made into a full matrix
        assert (A != A.T).nnz == 0
        assert sp.tril(A, -1).nnz == sp.triu(A, 1).nnz > 0
    assert model.dof_nodes.tolist() == [n for n, _ in free]
    assert model.dof_dirs == tuple("UX UY UZ".split()[d] for _, d in free)
    assert model.labels[0] == f"{free[0][0]}:UX"
    w = np.sort(spla.eigsh(model.K, k=20, M=model.M, sigma=0, return_eigenvectors=False))
    np.testing.assert_allclose(np.sqrt(w) / (2 * np.pi), ANSYS_FREQ_HZ, rtol=1e-7)
    back = load_model(save_model(model, tmp_path / "ansys.npz"))
    assert_same_matrices(model, back)
    assert_same_labels(model, back)


def test_truncated_ansys_file_is_refused_not_crashing(tmp_path):
    # The library's compiled reader aborts the process on this file; partcb checks first.
    from ansys.mapdl.reader import examples

    data = open(examples.fullfile, "rb").read()
    f = tmp_path / "cut.full"
    f.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match=r"cut\.full: truncated ANSYS file"):
        load_model(f)


# ---------------------------------------------------------------- ROM files
@pytest.mark.parametrize("ext", ["npz", "mat"])
@pytest.mark.parametrize("xi", [0.02, "per-mode"])
def test_rom_round_trip(tmp_path, rom, ext, xi):
    if xi == "per-mode":
        xi = np.linspace(0.01, 0.05, rom.n_r)
    settings = {"n_modes": [np.int64(10), 20], "solver": "auto", "xi": xi}
    f = save_rom(rom, tmp_path / f"rom.{ext}", xi=xi, settings=settings)
    r = load_rom(f)
    stored = read_file(f)[1]
    for key, got, want in zip("ABCD", r.state_space(), rom.state_space(xi), strict=True):
        assert got.shape == want.shape and np.array_equal(got, want)
        assert np.array_equal(np.atleast_2d(stored[key]).reshape(want.shape), want), key
    assert np.array_equal(r.omega2, rom.omega2)
    assert np.all(np.diff(r.omega2) >= 0)
    for key in ("K_red", "M_red", "B_red", "S1_red", "S2_red", "Phi"):
        assert np.array_equal(getattr(r, key), getattr(rom, key)), key
    assert r.T is None
    assert r.retained.tolist() == rom.retained.tolist()
    assert r.labels == rom.labels == ("28:UX", "29:UX", "30:UX", "31:UX")
    assert r.method == rom.method and r.n_full == 84
    assert np.array_equal(np.asarray(r.xi), np.asarray(xi))
    assert r.info["settings"] == {
        "n_modes": [10, 20],
        "solver": "auto",
        "xi": np.asarray(xi).tolist(),
    }
    sys_ = r.to_control()
    assert np.array_equal(sys_.A, r.state_space()[0]) and sys_.ninputs == 1 and sys_.noutputs == 1


def test_rom_with_T_and_without_io(tmp_path, rom):
    f = save_rom(rom, tmp_path / "rom.npz", include_T=True)
    assert np.array_equal(load_rom(f).T, rom.T)
    # A ROM of a model with no B0/S1 still has A, with zero inputs and outputs.
    bare = dataclasses.replace(rom, B_red=None, S1_red=None, S2_red=None)
    f = save_rom(bare, tmp_path / "bare.npz", xi=0.01)
    stored = read_file(f)[1]
    assert stored["A"].shape == (2 * rom.n_r,) * 2 and stored["B"].shape == (2 * rom.n_r, 0)
    assert stored["C"].shape == (0, 2 * rom.n_r)
    assert load_rom(f).B_red is None


@pytest.mark.parametrize("ext", ["npz", "mat"])
def test_balanced_rom_round_trip(tmp_path, truss, ext):
    pytest.importorskip("control")
    rom = reduce(truss, "balanced", n_modes=6)
    assert isinstance(rom, StateSpaceROM)
    r = load_rom(save_rom(rom, tmp_path / f"bal.{ext}", settings={"note": "bt"}))
    assert isinstance(r, StateSpaceROM)
    for got, want in zip(r.state_space(), rom.state_space(), strict=True):
        assert got.shape == want.shape and np.array_equal(got, want)
    assert np.array_equal(r.omega2, rom.omega2) and r.n_r == rom.n_r == 6
    assert r.method == "balanced" and r.n_full == truss.n_dof
    assert r.info["hsv"] == rom.info["hsv"] and r.info["settings"] == {"note": "bt"}
    with pytest.raises(ModelError, match="no basis T"):
        save_rom(rom, tmp_path / "t.npz", include_T=True)


def test_rom_and_model_files_are_not_confused(tmp_path, rom, truss):
    rf = save_rom(rom, tmp_path / "rom.npz")
    mf = save_model(truss, tmp_path / "model.npz")
    with pytest.raises(ModelFileError, match="ROM file, not a model"):
        load_model(rf)
    with pytest.raises(ModelFileError, match="model.npz: is a partcb model file"):
        load_rom(mf)


# ---------------------------------------------------------------- refusing bad files
class _Exploit:
    """Unpickling this creates a folder: the test checks it never happens."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (os.mkdir, (self.target,))


@pytest.mark.parametrize("reader", [load_model, read_matrix, load_rom])
def test_pickled_npz_is_refused(tmp_path, truss, reader):
    canary = tmp_path / "pwned"
    evil = np.empty(1, dtype=object)
    evil[0] = _Exploit(str(canary))
    f = tmp_path / "evil.npz"
    np.savez(f, K=evil, M=truss.M.toarray())
    assert b"mkdir" in pickle.dumps(evil[0])  # the file really carries the payload
    with pytest.raises(ModelFileError, match=r"evil\.npz: refusing to load 'K', a pickled"):
        reader(f) if reader is not read_matrix else reader(f, "K")
    assert not canary.exists()


def _files_of_every_format(folder, truss, rom):
    files = [
        save_model(truss, folder / "m.npz"),
        save_model(truss, folder / "m5.mat"),
        save_model(truss, folder / "m73.mat", format="mat73"),
        save_model(truss, folder / "mb.op4"),
        save_model(truss, folder / "ma.op4", format="op4-ascii"),
        save_matrix(truss.K, folder / "K.mtx"),
        save_matrix(truss.K, folder / "K.mtx.gz"),
        save_rom(rom, folder / "rom.npz"),
        save_rom(rom, folder / "rom.mat"),
    ]
    from ansys.mapdl.reader import examples

    full = folder / "ansys.full"
    full.write_bytes(open(examples.fullfile, "rb").read())
    return [*files, full]


def _read_any(f):
    if f.name.startswith("rom"):
        return load_rom(f)
    if f.name.startswith("K."):
        return read_matrix(f)
    return load_model(f)


@pytest.mark.parametrize("damage", ["cut in half", "cut short", "random bytes"])
def test_damaged_files_raise_one_line_naming_the_file(tmp_path, truss, rom, damage):
    rng = np.random.default_rng(7)
    good = tmp_path / "good"
    good.mkdir()
    for f in _files_of_every_format(good, truss, rom):
        data = f.read_bytes()
        bad = tmp_path / f.name
        if damage == "cut in half":
            bad.write_bytes(data[: len(data) // 2])
        elif damage == "cut short":
            bad.write_bytes(data[:40])
        else:
            bad.write_bytes(rng.bytes(len(data)))
        with pytest.raises(ModelFileError) as err:
            _read_any(bad)
        msg = str(err.value)
        assert msg.startswith(str(bad)) and "\n" not in msg, msg


def test_wrong_extension_unknown_extension_and_missing_files(tmp_path, truss):
    f = save_matrix(truss.K, tmp_path / "K.mtx")
    wrong = tmp_path / "K.mat"
    wrong.write_bytes(f.read_bytes())
    with pytest.raises(ModelFileError, match=r"K\.mat: is not a MATLAB \.mat file"):
        load_model(wrong)
    odd = tmp_path / "K.xyz"
    odd.write_bytes(f.read_bytes())
    with pytest.raises(ModelFileError, match=r"K\.xyz: unknown file type '\.xyz'"):
        load_model(odd)
    with pytest.raises(ModelFileError, match=r"nothere\.npz: no such file"):
        load_model(tmp_path / "nothere.npz")
    folder = tmp_path / "dir.mtx"
    folder.mkdir()
    with pytest.raises(ModelFileError, match=r"dir\.mtx: is a folder"):
        load_model(stiffness=folder, mass=f)
    with pytest.raises(ModelFileError, match="single matrix; give .* stiffness=FILE, mass=FILE"):
        load_model(f)


def test_missing_matrices_are_named_in_the_error(tmp_path, truss):
    f = tmp_path / "only_k.mat"
    sio.savemat(f, {"K": truss.K, "X": truss.M})
    with pytest.raises(ModelFileError, match=r"only_k\.mat: no mass matrix \(looked for M, MAA"):
        load_model(f)
    with pytest.raises(ModelFileError, match="no matrix named Y"):
        read_matrix(f, "Y")
    with pytest.raises(ModelFileError, match="holds 2 matrices"):
        read_matrix(f)
    with pytest.raises(ModelFileError, match="no mass matrix given"):
        load_model(stiffness=save_matrix(truss.K, tmp_path / "K.mtx"))


def test_bad_matrices_name_the_files(tmp_path, truss, lattice):
    k = save_matrix(truss.K, tmp_path / "K.mtx")
    m = save_matrix(lattice.M, tmp_path / "M_lattice.mtx")
    with pytest.raises(ModelError, match=r"K\.mtx, .*M_lattice\.mtx: M has shape"):
        load_model(stiffness=k, mass=m)
    K = truss.K.tolil()
    K[3, 3] = np.nan
    nan = save_matrix(K.tocsr(), tmp_path / "K_nan.mtx")
    with pytest.raises(ModelError, match=r"K_nan\.mtx.*non-finite"):
        load_model(stiffness=nan, mass=save_matrix(truss.M, tmp_path / "M.mtx"))
    f = tmp_path / "complex.mat"
    sio.savemat(f, {"K": truss.K.toarray() * 1j, "M": truss.M})
    with pytest.raises(ModelFileError, match="K is complex"):
        load_model(f)


def test_missing_extra_names_the_pip_extra(tmp_path, truss, monkeypatch):
    f = save_model(truss, tmp_path / "m.op4")
    monkeypatch.setitem(sys.modules, "pyyeti", None)  # makes `import pyyeti` fail
    with pytest.raises(MissingExtraError, match=r"pip install 'partcb\[nastran\]'"):
        load_model(f)


# ---------------------------------------------------------------- atomic writes
def test_failed_save_leaves_no_file(tmp_path, truss, rom, monkeypatch):
    def broken(f, **arrays):
        f.write(b"PK\x03\x04 half an archive")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(ModelFileError, match=r"model\.npz: cannot write \(OSError: disk full\)"):
        save_model(truss, tmp_path / "model.npz")
    with pytest.raises(ModelFileError, match="cannot write"):
        save_rom(rom, tmp_path / "rom.npz")
    assert list(tmp_path.iterdir()) == []
    # An existing file survives a failed overwrite untouched.
    monkeypatch.undo()
    f = save_model(truss, tmp_path / "model.npz")
    before = f.read_bytes()
    with pytest.raises(ModelError, match="JSON"):
        save_rom(rom, f, settings={"bad": object()})
    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(ModelFileError):
        save_model(lattice_truss(2, 2, 2), f)
    assert f.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["model.npz"]


def test_unknown_output_format_and_folder_write_nothing(tmp_path, truss):
    with pytest.raises(ModelFileError, match="cannot write format 'csv'"):
        save_model(truss, tmp_path / "m.csv")
    with pytest.raises(ModelFileError, match="no such folder"):
        save_model(truss, tmp_path / "nowhere" / "m.npz")
    assert list(tmp_path.iterdir()) == []
