"""Fuzz the CLI's arguments and input files.

Every run must end in exit 0 with a valid output (3 if a certificate asked for was not
reached), or exit 2 with exactly one line on stderr; never a traceback; an existing
output file is unchanged after a failure.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio
import scipy.sparse as sp
from helpers import random_model
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from partcb.cli import main
from partcb.io import load_rom, save_model

N = 12


def _write_models(folder: Path) -> dict[str, list[str]]:
    """Small model files, good and bad, as the CLI arguments that name them."""
    good = random_model(N, seed=3)
    save_model(good, folder / "good.npz")
    sio.mmwrite(folder / "K.mtx", good.K)
    sio.mmwrite(folder / "M.mtx", good.M)
    K = good.K.toarray()
    w, V = np.linalg.eigh(K)
    Kneg = K - (w[0] + 1.0) * np.outer(V[:, 0], V[:, 0])  # one negative eigenvalue
    sio.mmwrite(folder / "Kneg.mtx", sp.csr_matrix(Kneg))
    d = good.M.diagonal().copy()
    d[::4] = 0.0  # massless DOF
    sio.mmwrite(folder / "Mmassless.mtx", sp.diags(d).tocsr())
    sio.mmwrite(folder / "Mzero.mtx", sp.csr_matrix((N, N)))
    Kasym = K.copy()
    Kasym[0, 1] *= 1 + 1e-8
    sio.mmwrite(folder / "Kasym.mtx", sp.csr_matrix(Kasym))
    sio.mmwrite(folder / "Khuge.mtx", good.K * 1e300)
    sio.mmwrite(folder / "K1.mtx", sp.csr_matrix([[2.0]]))
    sio.mmwrite(folder / "M1.mtx", sp.csr_matrix([[1.0]]))
    (folder / "garbage.mtx").write_text("%%MatrixMarket matrix coordinate real general\n3 3 9\n1 1")
    (folder / "empty.npz").write_bytes(b"")
    (folder / "dir.npz").mkdir()  # a folder with a ROM file's name
    m = ["-M", "M.mtx"]
    return {
        "good": ["--model", "good.npz"],
        "mtx": ["-K", "K.mtx", *m],
        "indefinite": ["-K", "Kneg.mtx", *m],
        "massless": ["-K", "K.mtx", "-M", "Mmassless.mtx"],
        "no mass": ["-K", "K.mtx", "-M", "Mzero.mtx"],
        "asymmetric": ["-K", "Kasym.mtx", *m],
        "asymmetric, tolerated": ["-K", "Kasym.mtx", *m, "--symmetry-rtol", "1e-6"],
        "huge": ["-K", "Khuge.mtx", *m],
        "1x1": ["-K", "K1.mtx", "-M", "M1.mtx"],
        "garbage": ["-K", "garbage.mtx", *m],
        "empty": ["--model", "empty.npz"],
        "missing": ["--model", "nowhere.npz"],
        "nothing": [],
    }


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    models = _write_models(folder)
    with contextlib.chdir(folder):
        assert _run(["reduce", *models["good"], "--retain", "0,5", "--modes", "4",
                     "--out", "rom.npz", "--save-T", "-q"])[0] == 0  # fmt: skip
    return folder, models


def _run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = exc.code
    return int(rc), err.getvalue()


NUMBERS = ["0", "-1", "-3", "1", "2", "4", "500", "nan", "inf", "1e-6", "0.02", "x", "", "2.5"]
DOFS = ["0", "0,5", "11", "12", "-1", "1.5", "28:UX", "0,1,2,3,4,5,6,7,8,9,10,11", "abc"]


def _opts(draw, choices: dict[str, list[str]]) -> list[str]:
    out: list[str] = []
    for flag, values in choices.items():
        if draw(st.booleans()):
            out += [flag, draw(st.sampled_from(values))]
    return out


@st.composite
def commands(draw):
    cmd = draw(st.sampled_from(["reduce", "check", "compare"]))
    # the models that can succeed drawn as often as all the broken ones together
    model = draw(st.sampled_from([*sorted(MODEL_KEYS), *GOOD_MODELS * 3]))
    if cmd == "reduce":
        argv = ["reduce", "--retain", draw(st.sampled_from(DOFS))]
        argv += [
            "--modes",
            draw(st.sampled_from(["0", "2", "4", "3,3", "100", "-1", "x", "2,2,2"])),
        ]
        argv += _opts(draw, {
            "--subdomains": ["1", "2", "0", "-2", "50"],
            "--xi": ["0", "0.02", "-1", "1", "nan", "0.01,0.02", "x"],
            "--tol": ["0", "1e-6", "-1", "nan", "2"],
            "--solver": ["splu", "auto", "nope"],
            "--check-out": ["good.npz", "chk", "no/such/dir"],
        })  # fmt: skip
        argv += ["--out", draw(st.sampled_from(["out.npz", "out.txt", "no/such/out.npz"]))]
    elif cmd == "check":
        argv = ["check", "--rom", draw(st.sampled_from(["rom.npz", "good.npz", "nowhere.npz"]))]
        argv += _opts(draw, {
            "--k": NUMBERS, "--n-freq": ["0", "5", "-1", "x"], "--band-hz": ["0,1", "1,0", "x"],
            "--out": ["chk", "good.npz"],
        })  # fmt: skip
        argv += ["--no-plots"]
    else:
        argv = ["compare", "--methods", draw(st.sampled_from(["modal,guyan", "modal", "nope", ""]))]
        argv += ["--retain", draw(st.sampled_from(["0,5", "0", "99"]))]
        argv += _opts(draw, {
            "--sizes": ["2", "2,4", "0", "-4", "500", "x", ""], "--tf": NUMBERS,
            "--k": NUMBERS, "--xi": NUMBERS, "--q-y": NUMBERS, "--subdomains": ["1", "0"],
            "--out": ["cmp", "good.npz"],
        })  # fmt: skip
        argv += ["--no-plots"]
        if "--sizes" not in argv:
            argv += ["--sizes", "2"]
    return cmd, model, argv + ["-q"]


MODEL_KEYS = {
    "good", "mtx", "indefinite", "massless", "no mass", "asymmetric",
    "asymmetric, tolerated", "huge", "1x1", "garbage", "empty", "missing", "nothing",
}  # fmt: skip


GOOD_MODELS = ["good", "mtx", "massless", "asymmetric, tolerated"]


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(case=commands())
def test_the_cli_answers_or_refuses_in_one_line(files, case):
    folder, models = files
    cmd, model, argv = case
    argv = argv[:1] + models[model] + argv[1:]
    with contextlib.chdir(folder):
        before = {p: p.read_bytes() for p in folder.iterdir() if p.is_file()}
        rc, err = _run(argv)
        assert "Traceback" not in err
        if rc == 2:
            lines = [ln for ln in err.splitlines() if ln.strip()]
            assert len(lines) == 1, (argv, err)
            assert "error" in lines[0]
            # nothing that existed was changed by a failed run
            for p, data in before.items():
                assert p.read_bytes() == data, (argv, p)
        else:
            # 3: written, but a certificate asked for (--tol, --sturm) was not reached
            assert rc == 0 or (rc == 3 and "not certified as asked" in err), (argv, rc, err)
            if cmd == "reduce":
                out = argv[argv.index("--out") + 1]
                rom = load_rom(out)
                assert np.all(np.isfinite(rom.omega2)) and rom.omega2.min() > -1e-8
            elif cmd == "compare":
                res = json.loads(Path(argv[argv.index("--out") + 1]
                                      if "--out" in argv else "partcb-compare").joinpath(
                    "compare.json").read_text())  # fmt: skip
                assert res["runs"], argv


@pytest.mark.parametrize(
    "argv, message",
    [
        (["compare", "paper", "--tf", "0"], "--tf (the response window [s]) must lie in (0, inf)"),
        (["compare", "paper", "--tf", "-1"], "--tf (the response window [s]) must lie in (0, inf)"),
        (["compare", "paper", "--tf", "nan"], "--tf (the response window [s]) must be finite"),
        (["compare", "paper", "--k", "0"], "--k (modes compared) must be at least 1"),
        (["compare", "paper", "--k", "-2"], "--k (modes compared) must be at least 1"),
        (["compare", "paper", "--sizes", "0"], "must be at least 1"),
        (["compare", "paper", "--sizes", "-4"], "must be at least 1"),
        (["compare", "paper", "--sizes", "500"], "must be at most 83"),
        (["compare", "paper", "--q-y", "-10"], "--q-y (an LQG weight) must lie in (0, inf)"),
        (["check", "--rom", "rom.npz", "--model", "good.npz", "--k", "0"], "--k must be"),
        (["check", "--rom", "rom.npz", "--model", "good.npz", "--k", "-3"], "--k must be"),
        (["reduce", "-K", "Kasym.mtx", "-M", "M.mtx", "--retain", "0", "--modes", "2",
          "--out", "x.npz"], "above the symmetry tolerance 1e-10 (raise --symmetry-rtol"),
        (["reduce", "-K", "Kneg.mtx", "-M", "M.mtx", "--retain", "0", "--modes", "2",
          "--out", "x.npz", "--solver", "splu"], "K is not positive semi-definite"),
        (["compare", "-K", "Kneg.mtx", "-M", "M.mtx", "--retain", "0", "--sizes", "2",
          "--methods", "modal", "--out", "cmpneg"], "K is not positive semi-definite"),
        (["reduce", "-K", "Khuge.mtx", "-M", "M.mtx", "--retain", "0", "--modes", "2",
          "--out", "x.npz"], "rescale the units"),
        (["reduce", "--model", "good.npz", "--retain", "0", "--modes", "2", "--out", "x.npz",
          "--check-out", "good.npz"], "--check-out good.npz: exists and is not a folder"),
        # true messages, conflicts and bad values refused up front
        (["reduce", "--model", "good.npz", "--retain=-1", "--modes", "2", "--out", "x.npz"],
         "DOF index -1 is out of range (the model has 12 DOF)"),
        (["reduce", "--model", "good.npz", "--retain", "1.5", "--modes", "2", "--out", "x.npz"],
         "DOF index 1.5 is not an integer"),
        (["reduce", "-K", "K.mtx", "-M", "M.mtx", "--retain", "0:UX", "--modes", "2",
          "--out", "x.npz"], "DOF label '0:UX': this model has no node labels"),
        (["reduce", "--model", "good.npz", "--retain", "0", "--modes", "2", "--subdomains", "2",
          "--seed", "-1", "--out", "x.npz"], "--seed must be at least 0, got -1"),
        (["reduce", "--model", "good.npz", "--retain", "0", "--modes", "2", "--out", "dir.npz"],
         "--out dir.npz: is a folder; give the ROM file's name"),
        (["check", "--rom", "rom.npz", "--model", "good.npz", "--band-hz", "-1,1"],
         "a value that starts with '-' is written --flag=VALUE"),
        (["compare", "--model", "good.npz", "--retain", "0", "--sizes", "2", "--tf", "1e9",
          "--out", "cmptf"], "coarser than 1/10 of the lowest period"),
        (["compare", "--model", "good.npz", "--retain", "0", "--sizes", "2,2", "--out", "cmp2"],
         "--sizes: 2 is given twice"),
        (["compare", "--model", "good.npz", "--retain", "0", "--sizes", "2", "--methods",
          "modal,modal", "--out", "cmp2"], "--methods: modal is given twice"),
        (["compare", "paper", "--retain", "3", "--sizes", "4"], "--retain: 'compare paper' uses"),
        (["compare", "paper", "--subdomains", "5", "--inputs", "B0.mtx", "--sizes", "4"],
         "--inputs, --subdomains: 'compare paper' uses"),
        (["paper", "--bay", "-1", "--out", "pp"], "--bay must lie in (0, inf), got -1"),
        (["paper", "--width", "0", "--out", "pp"], "--width must lie in (0, inf), got 0"),
        (["paper", "--bay", "nan", "--out", "pp"], "--bay must be finite, got nan"),
        (["check", "--rom", "good.npz", "--model", "good.npz"],
         "models go to --model, ROM files to --rom"),
        (["check", "--rom", "rom.npz", "--model", "good.npz", "--n-freq", "100000000"],
         "--n-freq must be at most 100000"),
        (["reduce", "--model", "good.npz", "--retain", "0", "--modes", "2", "--target-modes",
          "3", "--out", "x.npz"], "--target-modes 3: --modes 2 keeps only 2 modal columns"),
    ],
)  # fmt: skip
def test_bad_inputs_are_refused_in_one_true_line(files, argv, message):
    folder, _ = files
    with contextlib.chdir(folder):
        rc, err = _run(argv)
        assert rc == 2 and len(err.strip().splitlines()) == 1, err
        assert message in err
        assert not Path("x.npz").exists()  # no output of a refused run, not even the ROM
        for folder_out in ("cmptf", "cmp2", "pp"):
            assert not Path(folder_out).exists()


def test_a_failed_paper_leaves_no_folder(tmp_path, monkeypatch):
    import partcb.paper as paper
    from partcb.errors import ModelError

    def fail(**_):
        raise ModelError("boom")

    monkeypatch.setattr(paper, "run_experiments", fail)
    rc, err = _run(["paper", "--out", str(tmp_path / "out"), "--no-plots"])
    assert rc == 2 and "boom" in err and not (tmp_path / "out").exists()


def test_one_dof_and_all_retained_models_reduce_with_every_solver(files):
    folder, models = files
    with contextlib.chdir(folder):
        # a 1x1 model and every DOF retained: T = I, with every back end
        from partcb.linalg import available_solvers

        for solver in available_solvers():
            rc, err = _run(["reduce", *models["1x1"], "--retain", "0", "--modes", "0",
                            "--out", "one.npz", "--solver", solver, "-q"])  # fmt: skip
            assert rc == 0, err
            np.testing.assert_allclose(load_rom("one.npz").omega2, [2.0])
            every = ",".join(map(str, range(N)))
            rc, err = _run(["reduce", *models["good"], "--retain", every, "--modes", "0",
                            "--out", "all.npz", "--solver", solver, "-q"])  # fmt: skip
            assert rc == 0, err
            good = random_model(N, seed=3)
            w = np.sort(np.linalg.eigvals(np.linalg.solve(good.M.toarray(), good.K.toarray())))
            np.testing.assert_allclose(load_rom("all.npz").omega2, w.real, rtol=1e-10)


# ------------------------- accepted inputs said, outputs checked first, nothing lost
def test_a_tolerated_asymmetry_is_symmetrised_and_said(files):
    from partcb import StructuralModel

    folder, models = files
    K = sio.mmread(folder / "Kasym.mtx").toarray()
    M = sio.mmread(folder / "M.mtx").tocsr()
    with pytest.warns(RuntimeWarning, match=r"K is not symmetric \(max \|K - K'\| = .* using "
                      r"its symmetric part \(K \+ K'\)/2"):  # fmt: skip
        model = StructuralModel(K=sp.csr_matrix(K), M=M, symmetry_rtol=1e-6)
    np.testing.assert_array_equal(model.K.toarray(), (K + K.T) / 2)
    with contextlib.chdir(folder):
        every = ",".join(map(str, range(N)))  # T = I: the ROM is the model
        rc, err = _run(["reduce", *models["asymmetric, tolerated"], "--retain", every,
                        "--modes", "0", "--out", "asym.npz"])  # fmt: skip
        assert rc == 0
        (line,) = [ln for ln in err.splitlines() if "warning" in ln]
        assert "K is not symmetric" in line and "of max |K|" in line and "(K + K')/2" in line
        w = sio.mmread("M.mtx").diagonal()
        exact = np.linalg.eigvalsh((K + K.T) / 2 / np.sqrt(np.outer(w, w)))  # lumped M
        np.testing.assert_allclose(load_rom("asym.npz").omega2, exact, rtol=1e-10)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc (Linux)")
def test_unwritable_outputs_are_refused_before_the_work(files):
    folder, models = files
    with contextlib.chdir(folder):
        red = ["reduce", *models["good"], "--retain", "0", "--modes", "2", "-q"]
        for argv, flag in [
            ([*red, "--out", "/proc/rom.npz"], "--out /proc/rom.npz"),
            ([*red, "--out", "early.npz", "--check-out", "/proc/chk"], "--check-out /proc/chk"),
            (["check", "--rom", "rom.npz", *models["good"], "--out", "/proc/c"], "--out /proc/c"),
            (["compare", *models["good"], "--retain", "0", "--sizes", "2", "--out", "/proc/c"],
             "--out /proc/c"),
            (["paper", "--out", "/proc/p"], "--out /proc/p"),
            (["example", "--out", "/proc/e"], "--out /proc/e"),
        ]:  # fmt: skip
            rc, err = _run(argv)
            assert rc == 2 and f"{flag}: cannot write in /proc" in err, (argv, err)
        assert not Path("early.npz").exists()  # refused before the ROM was made


def test_a_reader_that_goes_away_loses_no_output(files):
    import os
    import subprocess
    import sys

    folder, models = files
    # a real pipe whose reader has gone: the command finishes, writes its file, and
    # leaves no traceback (BrokenPipeError at the first print used to abort the work)
    script = (
        f"{sys.executable} -m partcb reduce {' '.join(models['good'])} --retain 0,5 "
        "--modes 4 --out piped.npz 2> err.txt | true; echo ${PIPESTATUS[0]} > rc.txt"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1] / "src"))
    subprocess.run(["bash", "-c", script], cwd=folder, env=env, check=True, timeout=300)
    assert (folder / "rc.txt").read_text().strip() == "0"
    assert "Traceback" not in (folder / "err.txt").read_text()
    assert load_rom(folder / "piped.npz").n_r >= 6  # 4 modes, 2 retained (+ refinement)
    # in process: stdout a pipe with no reader at all
    r, w = os.pipe()
    os.close(r)
    with open(w, "w", buffering=1) as dead, contextlib.redirect_stdout(dead):
        with contextlib.chdir(folder):
            rc = main(["reduce", *models["good"], "--retain", "0,5", "--modes", "4",
                       "--out", "piped2.npz"])  # fmt: skip
    assert rc == 0 and load_rom(folder / "piped2.npz").n_r >= 6


def test_a_reused_out_folder_keeps_no_stale_figures(files):
    folder, models = files
    with contextlib.chdir(folder):
        cmp = ["compare", *models["good"], "--retain", "0", "--methods", "modal", "-q"]
        assert _run([*cmp, "--sizes", "2,4", "--out", "reused"])[0] == 0
        figs = sorted(p.name for p in Path("reused").glob("*.png"))
        assert "frf_4.png" in figs and "poles_4.png" in figs
        Path("reused/mine.png").write_bytes(b"not partcb's")  # a user's file stays
        assert _run([*cmp, "--sizes", "2", "--out", "reused"])[0] == 0
        now = sorted(p.name for p in Path("reused").glob("*.png"))
        assert "frf_4.png" not in now and "poles_4.png" not in now and "frf_2.png" in now
        assert _run([*cmp, "--sizes", "2", "--out", "reused", "--no-plots"])[0] == 0
        assert sorted(p.name for p in Path("reused").glob("*.png")) == ["mine.png"]
        # check: frf.png of an earlier run with plots goes with --no-plots
        chk = ["check", "--rom", "rom.npz", *models["good"], "--out", "chk2", "-q"]
        assert _run(chk)[0] == 0 and Path("chk2/frf.png").is_file()
        assert _run([*chk, "--no-plots"])[0] == 0 and not Path("chk2/frf.png").exists()
        assert not Path("chk2/frf_bound.png").exists()


def test_stage_times_are_true(files, monkeypatch):
    import time

    import partcb.methods.budget_eigs as eigs_mod
    from partcb import reduce
    from partcb.partition import metis_partition

    solve = eigs_mod.subdomain_eig
    calls = []

    def slow(*args, **kwargs):  # each fixed-interface eigen-solve takes >= 0.2 s
        calls.append(1)
        time.sleep(0.2)
        return solve(*args, **kwargs)

    monkeypatch.setattr(eigs_mod, "subdomain_eig", slow)
    model = random_model(N, seed=3)
    rom = reduce(model, partition=metis_partition(model, 2), n_modes=4, retained=[0, 5])
    times = rom.info["times_s"]
    assert len(calls) == 2 and times["subdomain_modes"] >= 0.2 * len(calls)  # was 0.00 s
    assert "solver_load" in times and "budget" not in times
