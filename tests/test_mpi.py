"""``partcb.mpi`` and the MUMPS back end: in one process, and under ``mpirun -n 2``.

References are independent back ends (PARDISO, else SuperLU) on the same model. The
``mpirun`` tests run the CLI exactly as a user would and compare the ROM files.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio
import scipy.sparse as sp

import partcb
from partcb import linalg
from partcb.errors import SingularMatrixError
from partcb.io import load_rom
from partcb.partition import metis_partition

pytestmark = pytest.mark.skipif(
    not linalg.is_available("mumps"),
    reason="MUMPS back end not installed (apt-get install libmumps-dev openmpi-bin; "
    "pip install mpi4py pymumps)",
)
REF = "pardiso" if linalg.is_available("pardiso") else "splu"
MPIRUN = shutil.which("mpirun")
SRC = str(Path(__file__).resolve().parents[1] / "src")
RETAIN = [12, 40, 41, 97]


def _rel(a, b):
    """Relative difference in the Frobenius (2-) norm."""
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def lattice():
    return partcb.lattice_truss(12, 4, 4)  # 528 DOF


def test_auto_never_picks_mumps():
    assert "mumps" not in linalg.available_solvers()
    assert "mumps" in linalg.SOLVER_NAMES


def test_block_solve_matches_reference(lattice):
    K = lattice.K
    B = np.random.default_rng(1).standard_normal((K.shape[0], 64))
    F = linalg.factorize(K, "mumps", "K")
    X = F.solve(B)
    X0 = linalg.factorize(K, REF, "K").solve(B)
    assert X.shape == B.shape and X.dtype == np.float64
    assert _rel(X, X0) < 1e-12
    assert np.allclose(F.solve(B[:, 3]), X[:, 3], rtol=0, atol=1e-12 * np.abs(X).max())
    assert F.factor_nnz > K.nnz / 2
    assert F.stats["ranks"] == 1 and len(F.stats["factor_mb_per_rank"]) == 1


def test_metis_ordering_is_a_permutation_and_beats_pord(monkeypatch):
    from partcb.mpi import mumps, ordering

    K = partcb.lattice_truss(24, 8, 8).K  # 4,416 DOF: big enough for orderings to differ
    perm = ordering.metis_order(sp.triu(K, format="coo"))
    assert np.array_equal(np.sort(perm), np.arange(1, K.shape[0] + 1))
    B = np.random.default_rng(2).standard_normal((K.shape[0], 3))
    F = linalg.factorize(K, "mumps", "K")
    assert F.stats["ordering"] == "metis" and F.stats["t_ordering"] > 0
    monkeypatch.setattr(mumps, "ORDERING", "4")
    G = linalg.factorize(K, "mumps", "K")
    assert G.stats["ordering"] == "pord"
    # METIS's nested dissection is what makes MUMPS's factor as small as PARDISO's
    assert F.factor_nnz < 0.95 * G.factor_nnz
    X0 = linalg.factorize(K, REF, "K").solve(B)
    assert _rel(F.solve(B), X0) < 1e-12 and _rel(G.solve(B), X0) < 1e-12


def test_memory_check_refuses_a_factorization_that_cannot_fit(lattice, monkeypatch):
    from partcb.mpi import MumpsError

    monkeypatch.setenv("PARTCB_MEM_AVAILABLE_MB", "0.5")  # a node with 0.5 MB to give
    in_core = r"in core needs about .* available: use partcb.linalg.out_of_core\(MB\)"
    with pytest.raises(MumpsError, match=in_core):
        linalg.factorize(lattice.K, "mumps", "K")
    with linalg.out_of_core(1), pytest.raises(MumpsError, match="out of core .* more nodes"):
        linalg.factorize(lattice.K, "mumps", "K")
    monkeypatch.setenv("PARTCB_MEM_AVAILABLE_MB", "1e6")
    B = np.ones(lattice.K.shape[0])  # the refusals freed their MUMPS instances cleanly
    x = linalg.factorize(lattice.K, "mumps", "K").solve(B)
    assert _rel(x, linalg.factorize(lattice.K, REF, "K").solve(B)) < 1e-12


def test_reduced_model_matches_reference(lattice):
    part = metis_partition(lattice, 4)
    # the paper's basis: the factorizations compared, not the refinement's amplification
    kw = dict(partition=part, n_modes=40, retained=np.array(RETAIN), tol=0)
    rom = partcb.reduce(lattice, solver="mumps", **kw)
    ref = partcb.reduce(lattice, solver=REF, **kw)
    assert rom.info["solver"] == "mumps"
    assert _rel(rom.T, ref.T) < 1e-12
    assert _rel(rom.omega2, ref.omega2) < 1e-12
    assert _rel(rom.K_red, ref.K_red) < 1e-12


def test_mumps_refuses_indefinite_and_singular_matrices(lattice):
    with pytest.raises(SingularMatrixError, match="negative pivot"):
        linalg.factorize(lattice.K - 3e6 * lattice.M, "mumps", "K - s M")
    free = partcb.lattice_truss(6, 3, 3, clamped=False)
    with pytest.raises(SingularMatrixError):
        linalg.factorize(free.K, "mumps", "K_free")
    # a free-free chain: singular, positive semi-definite (MUMPS error -10 or, depending
    # on the ordering, a round-off pivot that the test solve catches)
    n = 400
    L = sp.diags([np.r_[1.0, 2.0 * np.ones(n - 2), 1.0], -np.ones(n - 1), -np.ones(n - 1)],
                 [0, 1, -1], format="csr")  # fmt: skip
    with pytest.raises(SingularMatrixError, match="singular"):
        linalg.factorize(L, "mumps", "L")
    # singular to working precision, every pivot positive (lambda_min 1e-15, cond ~4e15):
    # no inertia test sees it, the test solve (condition number bound) does
    with pytest.raises(SingularMatrixError, match="condition number"):
        linalg.factorize(L + 1e-15 * sp.eye(n), "mumps", "L")


def test_inertia_matches_dense_eigenvalues():
    m = partcb.lattice_truss(16, 5, 5)  # above DENSE_EIG_MAX: a factorization counts
    A = m.K - 3e6 * m.M
    got = linalg.inertia(A, solver="mumps")
    ev = np.linalg.eigvalsh(A.toarray())
    assert got == (int(np.sum(ev > 0)), int(np.sum(ev < 0)), 0, "mumps")
    assert got[1] > 0


@pytest.mark.parametrize("backend", ["mumps", REF])
def test_out_of_core_equals_in_core(lattice, backend, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # PARDISO writes its factor files to the working folder
    monkeypatch.setenv("MUMPS_OOC_TMPDIR", str(tmp_path))
    B = np.random.default_rng(2).standard_normal((lattice.n_dof, 20))
    X0 = linalg.factorize(lattice.K, backend, "K").solve(B)
    with linalg.out_of_core(1):
        F = linalg.factorize(lattice.K, backend, "K")
    if backend == "splu":
        assert "ooc_disk_mb" not in F.stats  # SuperLU has no out-of-core mode
    else:
        assert F.stats["out_of_core"] and F.stats["ooc_disk_mb"] > 0
    assert _rel(F.solve(B), X0) < 1e-12


# ---------------------------------------------------------------- mpirun -n 2
needs_mpirun = pytest.mark.skipif(MPIRUN is None, reason="mpirun (openmpi-bin) not installed")


def _mpirun(args, cwd, extra_env=None):
    env = dict(os.environ, PYTHONPATH=SRC, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    env.update(extra_env or {})
    cmd = [MPIRUN, "--oversubscribe", "-n", "2", "-x", "PYTHONPATH", "-x", "OPENBLAS_NUM_THREADS"]
    for k in extra_env or {}:
        cmd += ["-x", k]
    cmd += [sys.executable, "-m", "partcb", *map(str, args)]
    # a hang is a failure, not a stuck CI job
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=240)


@pytest.fixture
def files(tmp_path, lattice):
    sio.mmwrite(tmp_path / "K.mtx", lattice.K)
    sio.mmwrite(tmp_path / "M.mtx", lattice.M)
    return tmp_path


ARGS = ["--retain", ",".join(map(str, RETAIN)), "--subdomains", "4", "--modes", "40"]


@needs_mpirun
def test_mpirun_two_ranks_rom_equals_single_process(files):
    common = ["reduce", "-K", "K.mtx", "-M", "M.mtx", *ARGS, "--tol", "0", "--save-T", "-q"]
    r = _mpirun([*common, "--solver", "mumps", "--out", "mumps.npz"], files)
    assert r.returncode == 0, r.stderr
    one = subprocess.run(
        [sys.executable, "-m", "partcb", *common, "--solver", REF, "--out", "ref.npz"],
        cwd=files, env=dict(os.environ, PYTHONPATH=SRC), capture_output=True, text=True,
    )  # fmt: skip
    assert one.returncode == 0, one.stderr
    a, b = load_rom(files / "mumps.npz"), load_rom(files / "ref.npz")
    for k in ("T", "K_red", "M_red", "omega2", "B_red"):
        assert _rel(getattr(a, k), getattr(b, k)) < 1e-12, k


@needs_mpirun
def test_mpirun_out_of_core_reports_disk(files, tmp_path):
    r = _mpirun(
        ["reduce", "-K", "K.mtx", "-M", "M.mtx", *ARGS, "--solver", "mumps", "--out",
         "ooc.npz", "--out-of-core", "100", "--tol", "0"],
        files, {"MUMPS_OOC_TMPDIR": str(tmp_path)},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "out-of-core:" in r.stdout and "MB of the K_oo factor on disk" in r.stdout
    assert "K_oo factor per MPI rank" in r.stdout


def _partcb_lines(stderr):
    return [ln for ln in stderr.splitlines() if ln.startswith("partcb")]


@needs_mpirun
def test_mpirun_indefinite_K_is_one_line_exit_2(files, lattice):
    sio.mmwrite(files / "Kneg.mtx", (lattice.K - 3e6 * lattice.M).tocoo())
    r = _mpirun(["reduce", "-K", "Kneg.mtx", "-M", "M.mtx", *ARGS, "--solver", "mumps",
                 "--out", "x.npz", "-q"], files)  # fmt: skip
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = _partcb_lines(r.stderr)
    assert len(lines) == 1 and "not positive" in lines[0], r.stderr
    assert not (files / "x.npz").exists()


@needs_mpirun
@pytest.mark.parametrize("phase", ["job2", "solve"])  # factorization, a solve for T
def test_mpirun_fault_on_a_worker_is_one_line_exit_2(files, phase):
    r = _mpirun(["reduce", "-K", "K.mtx", "-M", "M.mtx", *ARGS, "--solver", "mumps",
                 "--out", "x.npz", "-q"], files, {"PARTCB_MUMPS_FAULT": f"1:{phase}"})  # fmt: skip
    assert r.returncode == 2
    lines = _partcb_lines(r.stderr)
    assert len(lines) == 1 and "rank 1: MemoryError: injected fault" in lines[0], r.stderr


@needs_mpirun
def test_mpirun_memory_refusal_is_one_line_exit_2(files):
    r = _mpirun(["reduce", "-K", "K.mtx", "-M", "M.mtx", *ARGS, "--solver", "mumps",
                 "--out", "x.npz", "-q"], files, {"PARTCB_MEM_AVAILABLE_MB": "0.5"})  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = _partcb_lines(r.stderr)
    assert len(lines) == 1 and "(2 rank(s)) and 0 MB are available" in lines[0], r.stderr
    assert "use --out-of-core MB (MUMPS then needs" in lines[0], r.stderr
    assert not (files / "x.npz").exists()


def test_plain_run_does_not_start_mpi(files):
    # no launcher variables: the CLI must not import mpi4py (no MPI_Init, no mpirun needed)
    code = (
        "import sys; from partcb.cli import main; "
        "rc = main(['reduce', '-K', 'K.mtx', '-M', 'M.mtx', '--retain', '12', '--modes', '5', "
        "'--out', 'r.npz', '-q']); "
        "sys.exit(rc if 'mpi4py' not in sys.modules else 99)"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMI", "SLURM_"))}
    r = subprocess.run([sys.executable, "-c", code], cwd=files, env=dict(env, PYTHONPATH=SRC),
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
