"""Comparison metrics, the closed-loop check and `partcb compare`, on cases with known answers."""

import json

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp
from helpers import random_model

from partcb import StructuralModel
from partcb.cli import main
from partcb.compare import (
    LQGWeights,
    closed_loop_check,
    eigen_metrics,
    evaluate,
    frf_metrics,
    full_lqg_cost,
    h2_inner,
    modal_form,
    paper_split,
    reference,
    response_metrics,
    ss_response,
)
from partcb.reduction import reduce
from partcb.response import modal_response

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
    cl = closed_loop_check(rom.state_space(0.005), ref, n_rom=1)
    assert not cl["closed_loop_stable"] and cl["cl_max_re"] > 0
    assert cl["spill_max_re"] == pytest.approx(cl["cl_max_re"])  # it is the dropped mode
    assert cl["spillover"] > 0.005  # it lost more than its open-loop damping
    assert cl["J"] is None
    # the same design with both modes is stable and as good as the full design
    J_full = full_lqg_cost(ref)
    rom2 = reduce(model, "modal", n_modes=2)
    cl2 = closed_loop_check(rom2.state_space(0.005), ref, n_rom=2, J_full=J_full)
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
    cl = closed_loop_check(
        rom.state_space(0.005), ref, n_rom=1, weights=w, J_full=full_lqg_cost(ref, w)
    )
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
        ("modal", 4),
        ("modal_static", 4),
        ("guyan", 4),
        ("balanced", 4),
        ("partitioned", 10),
        ("modal", 10),
        ("modal_static", 10),
        ("balanced", 10),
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
    assert (out / "compare.md").read_text().count("| 10 |") == 4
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
