"""``partcb.methods.budget``: the mode budget rules (explicit counts, a total taken by
frequency, a band below factor x fmax) against a dense reference."""

import numpy as np
import pytest
import scipy.linalg as sla

import partcb
from partcb import ModelError
from partcb.linalg import eigen
from partcb.methods import partitioned as red
from partcb.methods.budget import (
    DEFAULT_FMAX_FACTOR,
    budget_band,
    budget_explicit,
    budget_total,
    format_budget,
)
from partcb.partition import metis_partition


@pytest.fixture(scope="module")
def setup():
    model = partcb.lattice_truss(9, 3, 3)
    part = metis_partition(model, 3)
    retained = np.array([5, 40, 41, 97, 150])
    # independent reference: dense eigh of every k_i^o, m_i^o (retained DOF clamped)
    is_s = np.zeros(model.n_dof, bool)
    is_s[retained] = True
    ref = []
    K, M = model.K.toarray(), model.M.toarray()
    for i in range(part.n_subdomains):
        d = part.dofs(i)
        o = d[~is_s[d]]
        ref.append(sla.eigh(K[np.ix_(o, o)], M[np.ix_(o, o)], eigvals_only=True))
    return model, part, retained, ref


def _cut_between(ref, j):
    """An fmax whose cut (default factor) lies mid-gap after the j-th eigenvalue of subdomain 0."""
    allw = np.sort(np.concatenate(ref))
    lam = ref[0]
    w_cut = np.sqrt(lam[j] * lam[j + 1])
    gap = np.min(np.abs(allw - w_cut) / w_cut)
    assert gap > 1e-6  # no eigenvalue sits on the cut
    return np.sqrt(w_cut) / (2 * np.pi) / DEFAULT_FMAX_FACTOR


@pytest.mark.parametrize("sparse", [False, True])
def test_band_picks_exactly_the_modes_below_the_cut(setup, sparse, monkeypatch):
    model, part, retained, ref = setup
    if sparse:  # force the shift-invert Lanczos path and the growing loop
        monkeypatch.setattr(eigen, "DENSE_EIG_MAX", 20)
    fmax = _cut_between(ref, 11)
    b = budget_band(model, part, retained, fmax)
    w_cut = (2 * np.pi * DEFAULT_FMAX_FACTOR * fmax) ** 2
    want = tuple(int(np.sum(r < w_cut)) for r in ref)
    assert b.n_modes == want
    assert b.rule == "band" and not b.capped
    assert b.cutoff_hz == pytest.approx(DEFAULT_FMAX_FACTOR * fmax)
    for sm, r, n in zip(b.modes, ref, want, strict=True):
        assert sm.n_q == n
        np.testing.assert_allclose(sm.omega2, r[:n], rtol=1e-9)
        assert sm.omega2.max() < w_cut
    assert "band" in format_budget(b) and str(sum(want)) in format_budget(b)


def test_band_factor_widens_the_cut_and_the_cap_keeps_the_lowest(setup):
    model, part, retained, ref = setup
    fmax = _cut_between(ref, 15)
    wide = budget_band(model, part, retained, fmax / 2, factor=2 * DEFAULT_FMAX_FACTOR)
    assert wide.n_modes == budget_band(model, part, retained, fmax).n_modes
    cap = 10
    b = budget_band(model, part, retained, fmax, max_modes=cap)
    assert b.capped and b.total == cap and b.requested == cap
    # the cap keeps the globally lowest modes
    allw = np.sort(np.concatenate(ref))
    kept = np.sort(np.concatenate([sm.omega2 for sm in b.modes]))
    np.testing.assert_allclose(kept, allw[:cap], rtol=1e-9)
    assert b.cutoff_hz == pytest.approx(np.sqrt(allw[cap - 1]) / (2 * np.pi))
    assert "capped" in format_budget(b)


@pytest.mark.parametrize("sparse", [False, True])
@pytest.mark.parametrize("total", [1, 17, 40])
def test_total_picks_the_globally_lowest(setup, total, sparse, monkeypatch):
    model, part, retained, ref = setup
    if sparse:
        monkeypatch.setattr(eigen, "DENSE_EIG_MAX", 20)
    b = budget_total(model, part, retained, total)
    tags = np.concatenate([np.full(r.size, i) for i, r in enumerate(ref)])
    order = np.argsort(np.concatenate(ref), kind="stable")[:total]
    want = tuple(np.bincount(tags[order], minlength=len(ref)).tolist())
    assert b.n_modes == want and b.total == total and b.rule == "total"
    top = np.sort(np.concatenate(ref))[total - 1]
    assert b.cutoff_hz == pytest.approx(np.sqrt(top) / (2 * np.pi), rel=1e-9)


def test_impossible_totals_and_explicit_counts_are_refused(setup):
    model, part, retained, _ = setup
    n_o = part.sizes - np.bincount(part.subdomain[retained], minlength=3)
    with pytest.raises(ModelError, match="cannot keep"):
        budget_total(model, part, retained, int(n_o.sum()) + 1)
    with pytest.raises(ModelError, match=f"subdomain 1 has {n_o[1]} ordinary DOF"):
        budget_explicit(model, part, retained, [1, int(n_o[1]) + 1, 1])
    with pytest.raises(ModelError, match="2 mode counts given for 3"):
        budget_explicit(model, part, retained, [1, 2])
    with pytest.raises(ModelError, match="positive"):
        budget_band(model, part, retained, -1.0)
    b = budget_explicit(model, part, retained, [3, 4, 5])
    assert b.n_modes == (3, 4, 5) and b.modes is None and b.total == 12


def test_budget_modes_are_reused_by_the_basis(setup, monkeypatch):
    model, part, retained, _ = setup
    b = budget_total(model, part, retained, 24)
    ref = red.partitioned_basis(model, part, b.n_modes, retained=retained)

    def boom(*a, **k):
        raise AssertionError("fixed-interface modes solved twice")

    monkeypatch.setattr(red, "fixed_interface_modes", boom)
    got = red.partitioned_basis(model, part, b.n_modes, retained=retained, subdomain_modes=b.modes)
    np.testing.assert_allclose(got.T, ref.T, atol=1e-10 * np.abs(ref.T).max())
    with pytest.raises(ModelError, match="does not match"):
        red.partitioned_basis(model, part, [1, 1, 1], retained=retained, subdomain_modes=b.modes)
    with pytest.raises(ModelError, match="other DOF sets"):
        red.partitioned_basis(model, part, None, retained=retained[:-1], subdomain_modes=b.modes)
