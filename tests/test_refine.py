"""Refinement of the partitioned basis with the K_oo factor."""

import numpy as np
import pytest
from _models import free_truss
from helpers import random_model

from partcb import paper_truss
from partcb.linalg import dense_modes
from partcb.methods.partitioned import partitioned_basis
from partcb.parallel import make_executor
from partcb.partition import Partition, metis_partition
from partcb.response import (
    cumulative_error,
    direct_superposition,
    full_modes,
    modal_response,
    rom_modal_system,
)
from partcb.rom import project


@pytest.fixture(scope="module")
def truss():
    pt = paper_truss()
    part = Partition.from_sets(pt.subdomains, pt.model.n_dof)
    w, V = dense_modes(pt.model.K.toarray(), pt.model.M.toarray())
    return pt, part, w, V


def _rom(model, part, n_modes, **kw):
    basis = partitioned_basis(model, part, n_modes, **kw)
    return basis, project(model, basis, method="partitioned")


def _static_at(model, T, dofs):
    """Static displacement under B0 at ``dofs``: full solve and through the ROM."""
    f = model.B0.toarray()
    x_full = np.linalg.solve(model.K.toarray(), f)
    K_red = T.T @ (model.K @ T)
    x_rom = T @ np.linalg.solve(K_red, T.T @ f)
    return x_full[dofs], x_rom[dofs]


def test_refinement_certifies_the_paper_truss_at_the_same_size(truss):
    pt, part, w, _ = truss
    model = pt.model
    plain_b, plain = _rom(model, part, [10, 20])
    ref_b, ref = _rom(model, part, [10, 20], tol=1e-10)
    err_plain = np.abs(plain.omega2[:10] - w[:10]) / w[:10]
    err_ref = np.abs(ref.omega2[:10] - w[:10]) / w[:10]
    assert err_plain.max() > 1e-3  # the paper's basis is 0.8 % off
    assert err_ref.max() <= 1e-8
    assert ref_b.info["refine"]["converged"] and ref_b.info["refine"]["steps"] >= 1
    # N_r unchanged, retained DOF physical: T[s, q] = 0 and T[s, s] = I
    assert ref.n_r == plain.n_r == 34
    s = pt.actuator_dofs
    q = np.any(plain_b.T[s] != 0, axis=0) == 0
    assert np.array_equal(ref_b.T[np.ix_(s, ~q)], np.eye(4))
    assert np.all(ref_b.T[np.ix_(s, q)] == 0)
    # the static response at the actuators stays exact
    for T in (plain_b.T, ref_b.T):
        a, b = _static_at(model, T, s)
        assert np.allclose(a, b, rtol=1e-10, atol=0)


def test_refined_step_error_below_plain(truss):
    pt, part, w, V = truss
    model = pt.model
    t = np.linspace(0, 0.01, 2001)
    wf, Pf = full_modes(model)
    ref = modal_response(direct_superposition(model, wf, Pf), t)[:, 0]
    eps = {}
    for tol in (None, 1e-8):
        _, rom = _rom(model, part, [10, 20], tol=tol)
        eps[tol] = cumulative_error(t, modal_response(rom_modal_system(rom), t)[:, 0], ref)
    assert eps[1e-8] < eps[None]


def test_tol_none_is_the_paper_basis(truss):
    pt, part, _, _ = truss
    a = partitioned_basis(pt.model, part, [10, 20], certify=False)
    b = partitioned_basis(pt.model, part, [10, 20], tol=None)
    c = partitioned_basis(pt.model, part, [10, 20], tol=0)
    assert np.array_equal(a.T, b.T) and np.array_equal(a.T, c.T)
    assert "refine" not in b.info and b.certifier is not None
    assert project(pt.model, b, method="p").error_bound.shape == (34,)


def test_unconverged_is_reported(truss):
    pt, part, _, _ = truss
    b = partitioned_basis(pt.model, part, [10, 20], tol=1e-14, max_steps=1)
    info = b.info["refine"]
    assert info["steps"] == 1 and not info["converged"]
    assert info["uncertified_modes"] and min(info["uncertified_modes"]) >= 1


def test_refine_progress_is_called_once_per_step_with_the_largest_bound(truss):
    # the step callback is refine_progress (``progress`` is a loop wrapper in partcb),
    # called for the unrefined basis (step 0) and after each step
    pt, part, _, _ = truss
    seen = []
    b = partitioned_basis(
        pt.model, part, [10, 20], tol=1e-14, max_steps=2, refine_progress=lambda *a: seen.append(a)
    )
    info = b.info["refine"]
    assert [s for s, _ in seen] == list(range(info["steps"] + 1)) and info["steps"] == 2
    assert seen[-1][1] == pytest.approx(info["history"][-1], rel=0)


@pytest.mark.parametrize("consistent", [False, True])
def test_random_models_converge(consistent):
    model = random_model(80, seed=3, consistent_mass=consistent, n_in=3)
    part = Partition(np.repeat(np.arange(4), 20))
    w, _ = dense_modes(model.K.toarray(), model.M.toarray())
    b, rom = _rom(model, part, [4, 4, 4, 4], tol=1e-9, n_target=6)
    assert b.info["refine"]["converged"]
    assert np.max(np.abs(rom.omega2[:6] - w[:6]) / w[:6]) <= 1e-9


def test_refinement_keeps_the_rigid_modes_of_a_free_truss_exact(truss):
    model = free_truss(10)
    lab = {s: i for i, s in enumerate(model.labels)}
    w, _ = dense_modes(model.K.toarray(), model.M.toarray())
    part = metis_partition(model, 2)
    ret = np.array([lab["0:UX"], lab["0:UY"], lab["0:UZ"]])  # rotations left free
    b0, plain = _rom(model, part, [8, 8], retained=ret)
    b1, ref = _rom(model, part, [8, 8], retained=ret, tol=1e-9)
    wmax = w.max()
    assert np.all(np.abs(ref.omega2[:6]) <= 1e-10 * wmax)  # rigid-body modes stay exact
    e0 = np.abs(plain.omega2[6:14] - w[6:14]) / w[6:14]
    e1 = np.abs(ref.omega2[6:14] - w[6:14]) / w[6:14]
    assert e1.max() < 1e-3 * e0.max() and e1.max() < 1e-6


def test_parallel_equals_serial(truss):
    pt, part, _, _ = truss
    a = partitioned_basis(pt.model, part, [10, 20], tol=1e-8)
    with make_executor(jobs=2) as ex:
        b = partitioned_basis(pt.model, part, [10, 20], tol=1e-8, executor=ex)
    assert np.array_equal(a.T, b.T)
    ra, rb = project(pt.model, a, method="p"), project(pt.model, b, method="p")
    assert np.array_equal(ra.error_bound, rb.error_bound)


def test_thick_restart_keeps_the_answer(truss, monkeypatch):
    import functools

    import partcb.methods.partitioned as mp
    from partcb.refine import refine_basis

    pt, part, w, _ = truss
    # a space of at most 55 vectors for 30 modal columns: restarted from step 2 on
    monkeypatch.setattr(mp, "refine_basis", functools.partial(refine_basis, max_dim=55))
    b = partitioned_basis(pt.model, part, [10, 20], tol=1e-10, n_target=10)
    # (without restarts the space grows to 68 here)
    assert b.info["refine"]["converged"] and b.info["refine"]["subspace_dim"] <= 55
    rom = project(pt.model, b, method="p")
    err = np.abs(rom.omega2[:10] - w[:10]) / w[:10]
    assert err.max() <= 1e-9
    assert np.all(err <= rom.error_bound[:10] + 1e-12)


def test_overwriting_T_gives_the_copy_s_basis(truss, monkeypatch):
    """The build refines T in place (memory at scale); a copy must give the same basis."""
    import partcb.methods.partitioned as mp
    from partcb.refine import refine_basis

    pt, part, _, _ = truss
    seen = {}

    def spy(T, *a, **kw):
        before = T.copy()
        res = refine_basis(T, *a, **kw)
        seen[kw["overwrite_T"]] = (before, T, res.T)
        return res

    monkeypatch.setattr(mp, "refine_basis", spy)
    b_in = partitioned_basis(pt.model, part, [10, 20], tol=1e-10)
    monkeypatch.setattr(
        mp, "refine_basis", lambda *a, **kw: spy(*a, **{**kw, "overwrite_T": False})
    )
    b_copy = partitioned_basis(pt.model, part, [10, 20], tol=1e-10)
    before, T_in, out = seen[True]
    assert out is T_in and not np.array_equal(before, T_in)  # written in place
    before, T_in, out = seen[False]
    assert out is not T_in and np.array_equal(before, T_in)  # left alone
    assert np.array_equal(b_in.T, b_copy.T)
