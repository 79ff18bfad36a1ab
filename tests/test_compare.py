"""Comparison metrics, the closed-loop check and `partcb compare`, on cases with known answers."""

import json

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp
from helpers import random_model

import partcb.lqg as lqg_mod
from partcb import ModelError, StructuralModel, lattice_truss
from partcb.check import default_io
from partcb.cli import main
from partcb.compare import CompareSettings, compare_model, evaluate, paper_split
from partcb.lqg import LQGWeights, closed_loop_check, full_lqg_cost, lqg_design
from partcb.lqg import closed_loop as _loop
from partcb.lqg import lqg_cost as _lqg_cost
from partcb.methods import reduce
from partcb.metrics import (
    eigen_metrics,
    frf_metrics,
    h2_inner,
    match_modes,
    modal_form,
    reference,
    response_metrics,
    ss_response,
)
from partcb.model import retained_dofs
from partcb.report import write_outputs
from partcb.response import modal_response
from partcb.rom import Basis, project

XI = 0.01


@pytest.fixture(scope="module")
def small():
    model = random_model(16, seed=21, n_in=2)
    return model, reference(model, xi=XI, n_t=401)


def test_identical_model_gives_zero_error(small):
    model, ref = small
    rom = reduce(model, "modal", n_modes=model.n_dof)
    m = evaluate(model, rom, ref, closed_loop=False)
    assert m["eig_err"] < 1e-11 and m["mac_min"] > 1 - 1e-10
    for key in ("step_max", "impulse_max", "step_cum", "impulse_cum", "frf_err"):
        assert m[key] < 1e-9, key
    assert m["h2_err"] < 1e-6  # difference of squares: sqrt(round-off)


def test_full_order_balanced_model_gives_zero_error(small):
    # the first-order path (exact ZOH stepping, eigen-decomposed FRF) on the full model
    model, ref = small
    rom = reduce(model, "balanced", n_modes=model.n_dof, xi=XI)
    m = evaluate(model, rom, ref, closed_loop=False)
    assert m["eig_err"] < 1e-9 and m["mac_min"] is None
    for key in ("step_max", "impulse_max", "frf_err"):
        assert m[key] < 1e-8, key


def test_stepping_matches_duhamel(small):
    model, ref = small
    y = ss_response(*ref.ss, ref.t, "impulse")
    np.testing.assert_allclose(y, ref.y_impulse, atol=1e-10 * np.abs(ref.y_impulse).max())
    sys3 = ref.modal.truncate(3)
    y3 = modal_response(sys3, ref.t, kind="step", xi=XI)
    rom = reduce(model, "modal", n_modes=3)
    r = response_metrics(rom, ref)
    expected = np.abs(y3 - ref.y_step).max() / np.abs(ref.y_step).max()
    assert r["step_max"] == pytest.approx(expected, rel=1e-9)
    assert r["step_max"] > 1e-3


@pytest.mark.parametrize("d", [0.01, -0.03])
def test_known_frequency_shift_gives_known_eigenvalue_error(small, d):
    model, ref = small
    shifted = model.with_(K=model.K * (1 + d))
    rom = reduce(shifted, "modal", n_modes=5)
    m = eigen_metrics(rom, ref, model, k=5)
    np.testing.assert_allclose(m["eig_errs"], abs(d), rtol=1e-9)
    assert m["mac_min"] > 1 - 1e-9  # same mode shapes
    # the FRF moves: H-infinity error of a shifted resonance is large
    assert frf_metrics(rom, ref)["frf_err"] > 0.1


def test_h2_inner_matches_python_control():
    import control

    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 6)) - 4 * np.eye(6)
    B, C = rng.standard_normal((6, 2)), rng.standard_normal((3, 6))
    f = modal_form(A, B, C)
    ref = control.norm(control.ss(A, B, C, 0), p=2)
    assert np.sqrt(h2_inner(f, f)) == pytest.approx(ref, rel=1e-9)


def _two_mass(act, sen):
    K = sp.csr_matrix([[2.0, -1.0], [-1.0, 1.0]])
    B0 = sp.csr_matrix(([1.0], ([act], [0])), shape=(2, 1))
    S1 = sp.csr_matrix(([1.0], ([0], [sen])), shape=(1, 2))
    return StructuralModel(K=K, M=sp.identity(2, format="csr"), B0=B0, S1=S1)


def test_closed_loop_flags_spillover_instability():
    # non-collocated: force at the tip mass, sensor at the root mass; the LQG designed
    # on mode 1 alone drives the dropped mode 2 unstable (observation spillover)
    model = _two_mass(act=1, sen=0)
    ref = reference(model, xi=0.005)
    rom = reduce(model, "modal", n_modes=1)
    cl = closed_loop_check(rom.state_space(0.005), ref)
    assert not cl["closed_loop_stable"] and cl["cl_max_re"] > 0
    assert cl["spill_max_re"] == pytest.approx(cl["cl_max_re"])  # it is the dropped mode
    assert cl["spillover"] > 0.005  # it lost more than its open-loop damping
    assert cl["J"] is None
    # the same design with both modes is stable and as good as the full design
    J_full = full_lqg_cost(ref)
    rom2 = reduce(model, "modal", n_modes=2)
    cl2 = closed_loop_check(rom2.state_space(0.005), ref, J_full=J_full)
    assert cl2["closed_loop_stable"] and cl2["cl_max_re"] < 0
    assert cl2["spillover"] is None
    assert cl2["J_ratio"] == pytest.approx(1.0, rel=1e-6)


def test_closed_loop_passes_a_stable_truncated_design():
    # collocated actuator and sensor, moderate gain: the one-mode design is stable,
    # adds damping to the dropped mode, and costs more than the full design
    model = _two_mass(act=1, sen=1)
    ref = reference(model, xi=0.005)
    w = LQGWeights(q_y=1.0, v=1e-3)
    rom = reduce(model, "modal", n_modes=1)
    cl = closed_loop_check(rom.state_space(0.005), ref, weights=w, J_full=full_lqg_cost(ref, w))
    assert cl["closed_loop_stable"] and cl["cl_max_re"] < 0
    assert cl["spillover"] < 0
    assert cl["J_ratio"] > 1.0


def test_paper_split_is_the_papers():
    assert paper_split(34) == [10, 20]
    assert paper_split(4) == [0, 0]
    assert paper_split(10) == [2, 4]
    assert paper_split(3) is None


def test_compare_paper_end_to_end(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "paper", "--sizes", "4,10", "--out", str(out), "--solver", "splu"]) == 0
    data = json.loads((out / "compare.json").read_text())
    runs = data["runs"]
    got = {(r["method"], r["size"]) for r in runs}
    assert got == {
        ("partitioned", 4),
        ("partitioned_refined", 4),
        ("partitioned_refined", 10),
        ("modal", 4),
        ("modal_static", 4),
        ("guyan", 4),
        ("balanced", 4),
        ("partitioned", 10),
        ("modal", 10),
        ("modal_static", 10),
        ("balanced", 10),
        ("partitioned_refined", 4),
        ("partitioned_refined", 10),
    }  # Craig-Bampton needs 12 (8 interface + 4 actuator DOF); Guyan only at 4
    for r in runs:
        for key in (
            "method",
            "size",
            "eig_err",
            "resp_err",
            "frf_err",
            "build_s",
            "closed_loop_stable",
        ):
            assert key in r
        assert isinstance(r["closed_loop_stable"], bool)
    by = {(r["method"], r["size"]): r for r in runs}
    # the paper's extreme case N_r = n_2s = 4 is Guyan condensation onto the actuators
    assert by["partitioned", 4]["eig_err"] == pytest.approx(by["guyan", 4]["eig_err"], rel=1e-9)
    # modal truncation has the exact eigenvalues, and the errors fall with size
    assert by["modal", 10]["eig_err"] < 1e-9
    assert by["partitioned", 10]["step_max"] < by["partitioned", 4]["step_max"]
    assert by["balanced", 4]["states"] == 8
    assert {s["method"] for s in data["skipped"]} == {"craig_bampton", "guyan"}
    assert (out / "compare.md").read_text().count("| 10 |") == 5
    assert (out / "poles_4.png").stat().st_size > 0 and (out / "error_eig_err.png").exists()
    assert "| 4 | guyan |" in capsys.readouterr().out


def test_compare_on_a_users_matrix_market_files(tmp_path):
    model = random_model(30, seed=8)
    scipy.io.mmwrite(tmp_path / "K.mtx", model.K)
    scipy.io.mmwrite(tmp_path / "M.mtx", model.M)
    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--stiffness",
        str(tmp_path / "K.mtx"),
        "--mass",
        str(tmp_path / "M.mtx"),
        "--retain",
        "4,22",
        "--sizes",
        "2,16",
        "--subdomains",
        "2",
        "--out",
        str(out),
        "--no-plots",
        "--quiet",
        "--methods",
        "partitioned,modal,guyan,craig_bampton",
    ]
    assert main(argv) == 0
    data = json.loads((out / "compare.json").read_text())
    got = {(r["method"], r["size"]) for r in data["runs"]}
    assert ("guyan", 2) in got and ("partitioned", 16) in got and ("craig_bampton", 16) in got
    assert ("guyan", 16) not in got and ("craig_bampton", 2) not in got
    # no --inputs: the retained DOF are the actuators
    assert data["model"]["n_retained"] == 2


def test_compare_errors_are_one_line(capsys):
    assert main(["compare", "--sizes", "4"]) == 2
    assert "error:" in capsys.readouterr().err
    assert main(["compare", "paper", "--sizes", "4,x"]) == 2


# ------------------------------------------------------ matching, spillover, LQG
def _chain(n, act, sen):
    """n unit masses and springs clamped at one end (analytic modes)."""
    K = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tolil()
    K[n - 1, n - 1] = 1.0
    B0 = sp.csr_matrix(([1.0], ([act], [0])), shape=(n, 1))
    S1 = sp.csr_matrix(([1.0], ([0], [sen])), shape=(1, n))
    return StructuralModel(K=K.tocsr(), M=sp.identity(n, format="csr"), B0=B0, S1=S1)


def _skip_mode_rom(model, ref, keep):
    """A ROM spanned by the chosen full modes (exact eigenvalues, a mode left out)."""
    basis = Basis(ref.Phi[:, keep], np.array([], dtype=np.int64), {})
    return project(model, basis, method="modal")


def test_match_modes_is_one_to_one_on_log_frequency():
    w2_full = np.array([1.0, 2.0, 4.0, 8.0])
    np.testing.assert_array_equal(match_modes(np.array([4.1, 0.9]), w2_full), [2, 0])
    # two ROM values nearest the same full mode: the second takes the next best
    np.testing.assert_array_equal(match_modes(np.array([1.9, 2.1]), w2_full), [0, 1])
    # 3.0 is nearer 4 than 2 in log frequency (ln 1.5 > ln 4/3)
    np.testing.assert_array_equal(match_modes(np.array([3.0]), w2_full), [2])


def test_eigen_error_matches_a_rom_that_skips_a_mode():
    # chain of 3: omega_j = 2 sin((2j+1) pi / 14); a ROM of modes 0 and 2 has exact
    # eigenvalues (matched error ~0) but its 2nd eigenvalue is not the 2nd mode
    model = _chain(3, 0, 0)
    ref = reference(model, xi=0.005)
    w2 = (2 * np.sin((2 * np.arange(3) + 1) * np.pi / 14)) ** 2
    np.testing.assert_allclose(ref.omega2, w2, rtol=1e-12)
    m = eigen_metrics(_skip_mode_rom(model, ref, [0, 2]), ref, model, k=2)
    assert m["eig_match"] == [0, 2]
    assert m["eig_err"] < 1e-12 and m["mac_min"] > 1 - 1e-12
    assert m["eig_err_index"] == pytest.approx((w2[2] - w2[1]) / w2[1], rel=1e-10)


def test_spillover_residual_modes_are_the_unmatched_full_modes():
    # collocated chain of 3, LQG on modes 0 and 2: the skipped mode 1 (not "the modes
    # above N_r = 2") is the residual mode, and it is the one the loop destabilises
    model = _chain(3, 0, 0)
    ref = reference(model, xi=0.005)
    rom = _skip_mode_rom(model, ref, [0, 2])
    cl = closed_loop_check(rom.state_space(0.005), ref)
    assert cl["n_residual"] == 1
    assert not cl["closed_loop_stable"] and cl["cl_max_re"] > 0.05
    assert cl["spill_max_re"] == pytest.approx(cl["cl_max_re"])
    assert cl["spillover"] > 0.005  # lost more than its open-loop damping
    w = np.sqrt(ref.omega2)
    p = cl["poles"][cl["poles"].real > 0]
    assert np.all(np.abs(np.abs(p.imag) - w[1]) < 0.1 * w[1])  # the unstable pair is mode 1
    # a first-order ROM with as many poles as modes leaves no residual mode
    bal = reduce(model, "balanced", n_modes=3, xi=0.005)
    assert closed_loop_check(bal.state_space(0.005), ref)["n_residual"] == 0


def test_lqg_design_agrees_with_python_control_on_a_well_scaled_plant(small):
    import control

    _, ref = small
    A, B, C, _ = ref.ss
    w = LQGWeights()
    K, L = lqg_design(A, B, C, w, ref.g0)
    p, q = B.shape[1], C.shape[0]
    Q = (w.q_y / ref.g0**2) * C.T @ C
    K_c, _, _ = control.lqr(A, B, (Q + Q.T) / 2, w.r_u * np.eye(p))
    L_c, _, _ = control.lqe(A, B, C, w.w * np.eye(p), w.v * ref.g0**2 * np.eye(q))
    np.testing.assert_allclose(K, K_c, rtol=1e-6, atol=1e-8 * np.abs(K_c).max())
    np.testing.assert_allclose(L, L_c, rtol=1e-6, atol=1e-8 * np.abs(L_c).max())


@pytest.fixture(scope="module")
def scaled():
    # steel-like bars in SI units: omega^2 ~ 1e5..1e7, static gain ~ 2e-7 m/N (slycot's
    # CARE fails on the unscaled weights)
    model = lattice_truss(4, 3, 3)
    io_model = default_io(model, retained_dofs(model, "3,10"))
    return model, io_model, reference(io_model, xi=0.005)


def test_mac_sees_the_eigenspace_of_a_repeated_eigenvalue(scaled):
    # the square-section lattice has repeated bending pairs: a ROM's basis of a pair
    # need not be the reference's, and its MAC with the eigenspace is still 1
    from partcb.response import mac

    _, model, ref = scaled
    j = int(np.flatnonzero(np.diff(ref.omega2) <= 1e-9 * ref.omega2[1:])[0])
    assert j < 8
    rot = np.eye(model.n_dof)
    c, s_ = np.cos(0.6), np.sin(0.6)
    rot[np.ix_([j, j + 1], [j, j + 1])] = [[c, -s_], [s_, c]]
    # a ROM spanned by the lowest 10 modes, the pair in a rotated basis: the
    # mode-by-mode MAC of the pair is cos^2(0.6), the MAC with the eigenspace is 1
    m_pair = mac(ref.Phi @ rot[:, [j]], ref.Phi[:, [j]], model.M)[0, 0]
    assert m_pair == pytest.approx(c**2, rel=1e-9)
    rom = project(model, Basis(ref.Phi @ rot[:, :10], np.array([], int), {}), method="modal")
    m = eigen_metrics(rom, ref, model, k=10)
    assert m["eig_err"] < 1e-10 and m["mac_min"] > 1 - 1e-9


def test_lqg_design_is_optimal_on_a_physically_scaled_model(scaled):
    _, _, ref = scaled
    A, B, C, _ = ref.ss
    w = LQGWeights()
    K, L = lqg_design(A, B, C, w, ref.g0)
    poles = np.linalg.eigvals(_loop((A, B, C), (A, B, C), K, L, w, ref.g0)[0])
    assert -3.0 < poles.real.max() < -1.5  # stable (~ -2.2)
    J = full_lqg_cost(ref, w)
    # the LQG optimum: scaling either gain by 10% costs more
    for dK, dL in ((1.1, 1.0), (0.9, 1.0), (1.0, 1.1), (1.0, 0.9)):
        J_p = _lqg_cost(*_loop((A, B, C), (A, B, C), dK * K, dL * L, w, ref.g0))
        assert J_p > J * (1 + 1e-6), (dK, dL)


def test_compare_runs_on_a_physically_scaled_model_via_the_cli(tmp_path, scaled):
    model = scaled[0]
    scipy.io.mmwrite(tmp_path / "K.mtx", model.K)
    scipy.io.mmwrite(tmp_path / "M.mtx", model.M)
    out = tmp_path / "cmp"
    argv = ["compare", "-K", str(tmp_path / "K.mtx"), "-M", str(tmp_path / "M.mtx")]
    argv += ["--retain", "3,10", "--sizes", "2,12", "--out", str(out), "--no-plots", "-q"]
    assert main(argv) == 0
    data = json.loads((out / "compare.json").read_text())
    assert data["model"]["n_dof"] == 81 and len(data["runs"]) >= 5
    assert data["reference"]["J_full"] > 0 and data["reference"]["J_full_note"] is None
    for r in data["runs"]:
        assert isinstance(r["closed_loop_stable"], bool) and r["closed_loop_note"] is None
        if r["J_ratio"] is not None:
            assert r["J_ratio"] >= 1 - 1e-9  # nothing beats the full design
    (modal12,) = [r for r in data["runs"] if (r["method"], r["size"]) == ("modal", 12)]
    assert modal12["eig_err"] < 1e-10 and modal12["mac_min"] > 1 - 1e-9  # repeated pairs


def test_failed_lqg_design_is_a_recorded_skip(small, monkeypatch, tmp_path):
    model, _ = small

    def fail(*args, **kwargs):
        raise np.linalg.LinAlgError("no stabilising solution")

    monkeypatch.setattr(lqg_mod, "_riccati", fail)  # every design solves its Riccati here
    res = compare_model(model, [4], methods=["modal"], settings=CompareSettings(xi=XI, n_t=201))
    assert res["reference"]["J_full"] is None
    assert "no stabilising solution" in res["reference"]["J_full_note"]
    (r,) = res["runs"]
    assert r["closed_loop_stable"] is None and r["cl_max_re"] is None
    assert (
        r["closed_loop_note"] == "LQG design or loop failed: LinAlgError: no stabilising solution"
    )
    assert r["step_max"] > 0  # the open-loop metrics are still there
    write_outputs(res, tmp_path, plots=True)
    data = json.loads((tmp_path / "compare.json").read_text())
    assert data["runs"][0]["closed_loop_stable"] is None
    assert "Closed loop not evaluated" in (tmp_path / "compare.md").read_text()


def test_compare_needs_positive_damping(capsys, small):
    with pytest.raises(ModelError, match="xi > 0"):
        CompareSettings(xi=0.0)
    with pytest.raises(ModelError, match="xi > 0"):
        reference(small[0], xi=0.0)
    capsys.readouterr()
    assert main(["compare", "paper", "--xi", "0", "--sizes", "4", "--no-plots", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "compare needs modal damping xi > 0" in err[0]


def test_large_model_reference_matches_the_dense_one():
    # above COMPARE_MAX_DOF the reference is modal + static correction;
    # on a model small enough for both, it must agree with the exact dense reference
    from partcb import lattice_truss
    from partcb.metrics import reference, sigma_max

    model = lattice_truss(8, 4, 4)
    n = model.n_dof
    dofs = np.array([n - 1, n - 4])
    B0 = sp.csr_matrix((np.ones(2), (dofs, [0, 1])), shape=(n, 2))
    model = model.with_(B0=B0, S1=sp.csr_matrix(B0.T))
    exact = reference(model, xi=0.02, dense=True)
    big = reference(model, xi=0.02, dense=False, n_modes=120)
    assert big.kind == "modal+static" and exact.kind == "dense"
    assert np.allclose(big.omega2, exact.omega2[:120], rtol=1e-9)
    frf = float(sigma_max(big.H - exact.H).max() / sigma_max(exact.H).max())
    step = float(np.abs(big.y_step - exact.y_step).max() / np.abs(exact.y_step).max())
    # the stated own error is an honest order of magnitude of the true one (measured:
    # FRF 1.6e-4 true vs 1.7e-4 stated, step 2.0e-2 vs 1.1e-2, impulse 0.40 vs 0.22)
    e = big.own_error
    assert e["n_modes"] == 120
    assert 1e-6 < frf <= 3 * e["frf"] and frf < 1e-3
    assert step <= 3 * e["step"] and step < 0.05
    imp = float(np.abs(big.y_impulse - exact.y_impulse).max() / np.abs(exact.y_impulse).max())
    assert imp <= 3 * e["impulse"]


def test_compare_takes_a_method_size_rule_from_its_record(monkeypatch):
    # compare knows no method by name: a new Method record with its own size rule runs
    # in compare as it is (here modal truncation keeping half the size)
    import partcb.methods as methods
    from partcb.compare import method_options
    from partcb.methods.modal import modal_basis

    def half(size, model, **_):
        return {"n_modes": size // 2} if size >= 2 else "needs size >= 2"

    toy = methods.Method("half_modal", modal_basis, "modal truncation at half size", half)
    monkeypatch.setattr(methods, "METHODS", (*methods.METHODS, toy))
    model = lattice_truss(4, 2, 2)
    model = model.with_(B0=sp.csr_matrix(([1.0], ([model.n_dof - 1], [0])), (model.n_dof, 1)))
    ret = retained_dofs(model)
    assert method_options("half_modal", 8, model, partition=None, retained=ret) == {"n_modes": 4}
    assert method_options("half_modal", 1, model, partition=None, retained=ret) == "needs size >= 2"
    rom = reduce(model, "half_modal", n_modes=4)
    np.testing.assert_allclose(rom.omega2, reduce(model, "modal", n_modes=4).omega2, rtol=1e-12)
