"""The basis of the partitioned reduction of Liu & Onoda (Eq. 4-13).

Data flow: `StructuralModel` + `Partition` + retained DOF -> fixed-interface modes of
every subdomain (Eq. 5) -> the basis ``T`` of Eq. (13), a `partcb.rom.Basis` that
`partcb.rom.project` turns into a `partcb.rom.ReducedModel` (Eq. 14-18). The
derivation is in ``docs/theory.md``.

Notes
-----
Writing ``T = Km^-1 Kd T~`` out block by block (``o`` = every ordinary DOF, ``s`` =
every retained DOF, ``o_i``/``s_i`` those of subdomain i)::

    T[s, q_i] = 0              T[s, s] = I
    T[o, q_i] = K_oo^-1 E_i k_i^o Phi_i^o
    T[o, s_i] = -K_oo^-1 E_i k_i^os

with ``E_i`` the injection of ``o_i`` into ``o``. When a retained DOF lies on a
subdomain boundary the theorem's hypothesis fails: ``Kd (I - Psi~)`` is then not
``Km`` but the block upper-triangular ``[[K_oo, K^x_os], [0, blockdiag(k_i^s)]]``, where
``K^x_os`` holds the couplings ``K[o_j, s_i]`` for ``j != i``. Inverting it gives the same
formula with ``E_i k_i^os`` replaced by the global coupling ``K[o, s_i]``::

    T[o, s] = -K_oo^-1 K[o, s]

which equals the first form when the hypothesis holds (then ``K[o_j, s_i] = 0``). So
one block solve with one factorization of ``K_oo`` gives T in every case; neither
``Psi~`` nor the constraint modes of Eq. (4) are ever formed.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Literal

import numpy as np

from ..certify import Interior, ritz_bounds, ritz_residuals, sturm_check, sturm_shift
from ..errors import FreeFreeError, ModelError
from ..linalg import (
    check_semidefinite,
    dense_one_thread,
    dense_threads,
    factorize,
    mass_shift,
    pencil_scale,
)
from ..model import StructuralModel, retained_dofs
from ..partition import Partition
from ..refine import (
    DEFAULT_MAX_STEPS,
    RefineResult,
    refine_basis,
    target_count,
)
from ..rom import Basis
from .koo import factor_K_oo, solve_K_oo
from .lanczos import krylov_start, lanczos_columns
from .literal import literal_basis, literal_matrices
from .subdomains import SubdomainModes, check_subdomain_modes, fixed_interface_modes, subdomain_eig

__all__ = [
    "FreeFreeError",
    "SubdomainModes",
    "subdomain_eig",
    "fixed_interface_modes",
    "partitioned_basis",
    "literal_matrices",
    "literal_basis",
]

#: A subdomain mode below this fraction of its spectrum's scale loads ``T`` by the
#: floating limit direction ``M_i phi`` (parallel to ``K_i phi`` for an eigenvector):
#: not the rigid-mode rule, but where ``K_i phi`` (size ``w2``) is mostly the round-off
#: of the product (``eps * scale``), i.e. has lost more than half its digits.
FLOATING_RTOL = 1e-8

#: Right-hand sides per block solve for T (PARDISO reaches its per-vector speed by ~32-64).
SOLVE_BLOCK = 64


def partitioned_basis(
    model: StructuralModel,
    partition: Partition,
    n_modes: Sequence[int],
    *,
    retained: np.ndarray | None = None,
    solver: str = "auto",
    free_free: Literal["auto", "error"] = "auto",
    executor: Executor | None = None,
    subdomain_modes: Sequence[SubdomainModes] | None = None,
    tol: float | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    n_target: int | None = None,
    cutoff_omega2: float | None = None,
    certify: bool = True,
    sturm: bool = False,
    refine_progress: Callable[[int, float], None] | None = None,
    start: Literal["modes", "krylov", "lanczos"] = "modes",
) -> Basis:
    """The basis ``T`` of the paper's theorem, Eq. (13), for any placement of retained DOF.

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    n_modes : sequence of int
        Fixed-interface modes kept per subdomain (n_iq).
    retained : ndarray of int, optional
        Retained DOF ``d^s`` (default: DOF of B0, S1, S2).
    solver : str
        Factorization back end.
    free_free : {"auto", "error"}
        What to do if ``K_oo`` is singular (rigid-body motion not restrained by the
        retained DOF): handle it (mass-shifted factorization, inertia-relief of the
        right-hand sides, rigid-body null space added to the basis) or raise
        `FreeFreeError`.
    executor : Executor, optional
        Parallel runner of the subdomain eigen-solves.
    subdomain_modes : sequence of SubdomainModes, optional
        Fixed-interface modes already computed (e.g. by `partcb.methods.budget`) for this
        partition and retained set; ``n_modes`` must then match their counts.
    tol : float, optional
        Refine the modal columns (`partcb.refine.refine_basis`, solves with the same
        ``K_oo`` factor) until every target mode has a certified relative eigenvalue
        error ``<= tol``. None or 0: the paper's basis, bit for bit.
    max_steps : int
        Most refinement steps.
    n_target : int, optional
        Modes the tolerance applies to (default: the reduced eigenvalues at or below
        ``cutoff_omega2``, at most the number of modal columns).
    cutoff_omega2 : float, optional
        The mode budget's cut-off ``omega^2`` (default: the lowest of the subdomains'
        highest kept fixed-interface eigenvalues, up to which every subdomain is
        represented).
    certify : bool
        Attach a certifier: `partcb.rom.project` then bounds the error of every
        reduced eigenvalue (``ReducedModel.error_bound``; one more block solve of N_r
        columns).
    sturm : bool
        Also prove by a Sturm count (LDL' inertia of ``K - sigma M``, one more sparse
        factorization of the full size) that no exact mode is missing below the target
        modes; their bounds are then rigorous per index (``info["certificate"]["sturm"]``).
    refine_progress : callable, optional
        ``refine_progress(step, largest_bound)`` after each refinement step (in partcb
        ``progress`` always names a wrapper of a loop, tqdm-like, as in `budgeted_basis`).
    start : {"modes", "krylov", "lanczos"}
        Where the modal columns start. ``"modes"``: the fixed-interface modes (Eq. 5, the
        paper). The other two need one subdomain, ``tol`` and ``n_target``, and solve no
        fixed-interface problem (on one subdomain it *is* the global problem with the
        retained DOF clamped, solved with a second factor): ``"krylov"``: the
        ``n_modes[0]`` modal columns start as one inverse iteration ``K_oo^-1 M_oo G`` of
        a fixed pseudo-random block ``G``, and the refinement (block Krylov with the
        ``K_oo`` factor) finds the target modes from there; ``"lanczos"``: the lowest
        ``n_modes[0]`` modes of the full pencil ``(K, M)`` by shift-invert Lanczos
        (ARPACK) with ``K^-1`` applied through the same ``K_oo`` factor
        (`partcb.certify.Interior`), less their part along the constraint columns. The
        refinement then only certifies them (zero steps unless a bound misses ``tol``).
        A free-free model (singular ``K_oo``) falls back from ``"lanczos"`` to
        ``"krylov"``.

    Returns
    -------
    Basis
        ``T`` with columns ordered ``[q_1, s_1, q_2, s_2, ...]`` (``eta`` of Eq. 9),
        followed by the rigid-body null-space vectors in the free-free case. After
        refinement the ``q`` columns hold the refined vectors, lowest first; the ``s``
        columns are unchanged.

    Notes
    -----
    A floating subdomain (singular ``k_i^o``) has zero-frequency fixed-interface
    modes, for which ``K_oo^-1 E_i k_i^o phi = lambda K_oo^-1 E_i m_i^o phi`` vanishes;
    their column is taken as the limit direction ``K_oo^-1 E_i m_i^o phi``. If that
    load has no part left after inertia relief (the mode is a rigid-body motion
    already in the null space of ``K_oo``), the column is dropped
    (``info["n_dropped_rigid"]``).
    """
    if partition.n_dof != model.n_dof:
        raise ModelError(
            f"the partition covers {partition.n_dof} DOF but the model has {model.n_dof}"
        )
    retained = retained_dofs(model) if retained is None else np.unique(retained)
    if retained.size and (retained.min() < 0 or retained.max() >= model.n_dof):
        raise ModelError("a retained DOF is out of range")
    tic = time.perf_counter()
    times: dict[str, float] = {}
    is_s = np.zeros(model.n_dof, dtype=bool)
    is_s[retained] = True
    o = np.flatnonzero(~is_s)
    pos_o = np.full(model.n_dof, -1)
    pos_o[o] = np.arange(o.size)
    K_o = model.K[o]  # rows o once: K_oo and the retained couplings K[o, s] both need them
    K_oo = K_o[:, o]
    M_oo = model.M[o][:, o]

    t0 = time.perf_counter()
    F, Z, shift = factor_K_oo(K_oo, M_oo, solver, free_free)
    times["factor_K_oo"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if start in ("krylov", "lanczos"):
        if start == "lanczos" and (Z.shape[1] or shift != 0.0):
            start = "krylov"  # the projections of a free-free build are the Krylov path's
        subs = krylov_start(partition, is_s, n_modes, tol, n_target, start)
    elif subdomain_modes is None:
        subs = fixed_interface_modes(
            model, partition, retained, n_modes, solver=solver, shift=shift, executor=executor
        )
    else:
        subs = check_subdomain_modes(subdomain_modes, partition, is_s, n_modes)
    times["subdomain_modes"] = time.perf_counter() - t0

    R, s_cols, s_dofs, keep = _load_columns(model, subs, o, pos_o, K_o, M_oo, Z, start)
    n_r = R.shape[1]
    del K_o

    t0 = time.perf_counter()
    # Solve in column blocks written straight into T: T is the only N x N_r array besides
    # R, and a block of SOLVE_BLOCK right-hand sides is as fast per vector as all of them.
    T = np.zeros((model.n_dof, n_r + Z.shape[1]))
    # the Lanczos start fills its modal columns below: solve the constraint columns only
    todo = s_cols if start == "lanczos" else np.arange(n_r)
    for j in range(0, todo.size, SOLVE_BLOCK):
        # T has the null-space columns after n_r
        J = todo[j : j + SOLVE_BLOCK]
        T[o, J[0] : J[-1] + 1] = solve_K_oo(F, K_oo, M_oo, Z, shift, R[:, J[0] : J[-1] + 1])
    times["solve_T"] = time.perf_counter() - t0
    del R
    T[s_dofs, s_cols] = 1.0
    T[o, n_r:] = Z
    is_q = np.ones(n_r + Z.shape[1], dtype=bool)
    is_q[s_cols] = False
    is_q[n_r:] = False
    if not keep.all():
        cols = np.concatenate([keep, np.ones(Z.shape[1], dtype=bool)])
        T, is_q = T[:, cols], is_q[cols]
    refined = certifier = interior = cache = None
    if tol or certify or sturm:
        t0 = time.perf_counter()
        psi_cols = np.flatnonzero(~is_q)[: s_dofs.size]
        interior = Interior.build(
            model.K, model.M, o, s_dofs, F, shift, Psi_o=T[np.ix_(o, psi_cols)]
        )
        if not interior.definite and shift == 0.0 and s_dofs.size:
            # K_oo is positive definite, so K is semi-definite iff its Schur complement
            # on the retained DOF (the Guyan stiffness) is (Haynsworth): refuse an
            # indefinite K here rather than as a failed certificate
            ev = np.linalg.eigvalsh(interior.guyan_stiffness())
            # round-off of the Schur complement is relative to K_ss, not to S
            scale = float(np.abs(model.K.diagonal()[s_dofs]).max())
            what = "the Guyan stiffness of K on the retained DOF"
            check_semidefinite(ev, scale, what, rtol=1e-8)
        if not interior.definite:
            # K itself is singular although K_oo is not (free-free, the retained DOF
            # restrain the rigid-body motion): certify in the pencil K + alpha M, which
            # needs its own factor
            alpha = mass_shift(K_oo, M_oo)
            F_a = factorize(K_oo + alpha * M_oo, solver=solver, name="K_oo + alpha M_oo")
            interior = Interior.build(model.K, model.M, o, s_dofs, F_a, -alpha)
        if start == "lanczos":
            t1 = time.perf_counter()
            q = np.flatnonzero(is_q)
            T[np.ix_(o, q)] = lanczos_columns(
                model, interior, q.size, psi_cols, T, tol, solver, n_target
            )
            times["lanczos"] = time.perf_counter() - t1
        if cutoff_omega2 is None and start == "modes":
            tops = [float(sm.omega2.max()) for sm in subs if sm.n_q]
            cutoff_omega2 = min(tops) if tops else None
        cache = None
        if tol and start == "lanczos":
            # the modes are converged: certify the ROM project() will make, once, and
            # refine only if a target misses tol (the certificate is handed to project)
            t1 = time.perf_counter()
            cache, refined = _lanczos_certificate(
                model, T, is_q, interior, n_target, tol, sturm, cutoff_omega2, solver
            )
            times["certify_early"] = time.perf_counter() - t1
        if tol and refined is None:
            with dense_one_thread():
                refined = refine_basis(
                    T,
                    np.flatnonzero(is_q),
                    np.flatnonzero(~is_q),
                    interior,
                    lambda R: solve_K_oo(F, K_oo, M_oo, Z, shift, R),
                    tol=tol,
                    n_target=n_target,
                    cutoff=cutoff_omega2,
                    max_steps=max_steps,
                    refine_progress=refine_progress,
                    blocks=(K_oo, M_oo),
                    overwrite_T=True,  # the unrefined T is not used again
                )
            T = refined.T
            times["refine"] = time.perf_counter() - t0
        if certify or sturm:
            certifier = functools.partial(
                _certify,
                interior=interior,
                sturm=sturm,
                n_target=refined.n_target if refined is not None else n_target,
                n_q=int(is_q.sum()),
                cutoff=cutoff_omega2,
                solver=solver,
                cache=cache,
            )
    times["total"] = time.perf_counter() - tic
    info = {
        "method": "partitioned",
        "n_subdomains": partition.n_subdomains,
        "subdomain_sizes": partition.sizes.tolist(),
        "n_modes": [sm.n_q for sm in subs],
        "n_retained": [int(sm.s.size) for sm in subs],
        "n_rigid_null": int(Z.shape[1]),
        "n_dropped_rigid": int((~keep).sum()),
        "shift": shift,
        "solver": getattr(F, "backend", "?"),
        "factor_nnz_K_oo": F.known_nnz,
        "factor_stats_K_oo": {k: v for k, v in F.stats.items() if k != "n_perturbed"},
        "times_s": times,
        "subdomain_omega2": [sm.omega2.tolist() for sm in subs],
    }
    if refined is not None:
        info["refine"] = {"tol": float(tol), **refined.to_dict()}
    grams = None if cache is None else cache[4]  # T'KT, T'MT of this very T
    return Basis(T, retained, info, certifier=certifier, interior=interior, grams=grams)


def _load_columns(model, subs, o, pos_o, K_o, M_oo, Z, start):
    """The right-hand sides of the solve for T, Eq. (13): ``R = [E_i k_i^o Phi_i, -K[o, s_i]]``.

    Returns ``(R, s_cols, s_dofs, keep)``: ``R`` (len(o) x N_r, Fortran order), the
    columns of the retained DOF and those DOF, and the modal columns kept (a floating
    subdomain's rigid mode already in the null space ``Z`` is dropped, see
    `partitioned_basis`). The Lanczos start leaves its modal columns empty, the Krylov
    start fills them with ``M_oo G``.
    """
    n_r = sum(sm.n_q + sm.s.size for sm in subs)
    R = np.zeros((o.size, n_r), order="F")  # column blocks of R go to the solver uncopied
    s_cols, s_dofs = [], []
    keep = np.ones(n_r, dtype=bool)
    c = 0
    for sm in subs:
        if sm.n_q:
            if start in ("krylov", "lanczos"):  # one inverse iteration of M_oo G
                if start == "krylov":
                    R[:, c : c + sm.n_q] = M_oo @ sm.Phi
                c += sm.n_q + sm.s.size
                s_cols.extend(range(c - sm.s.size, c))
                s_dofs.extend(sm.s)
                continue
            K_i, M_i = model.K[sm.o][:, sm.o], model.M[sm.o][:, sm.o]
            R_i = K_i @ sm.Phi
            rigid = sm.omega2 <= FLOATING_RTOL * pencil_scale(K_i, M_i)
            if rigid.any():  # floating subdomain: the limit direction (see Notes)
                R_i[:, rigid] = M_i @ sm.Phi[:, rigid]
                if Z.shape[1]:
                    Rr = R_i[:, rigid]
                    g = np.zeros((o.size, Rr.shape[1]))
                    g[pos_o[sm.o]] = Rr
                    left = np.linalg.norm(g - M_oo @ (Z @ (Z.T @ g)), axis=0)
                    dead = left <= 1e-8 * np.linalg.norm(Rr, axis=0)
                    keep[c + np.flatnonzero(rigid)[dead]] = False
                    R_i[:, np.flatnonzero(rigid)[dead]] = 0.0
            R[pos_o[sm.o], c : c + sm.n_q] = R_i
        c += sm.n_q
        s_cols.extend(range(c, c + sm.s.size))
        s_dofs.extend(sm.s)
        c += sm.s.size
    s_cols, s_dofs = np.asarray(s_cols, int), np.asarray(s_dofs, int)
    if s_dofs.size:
        R[:, s_cols] = -(K_o[:, s_dofs]).toarray()
    return R, s_cols, s_dofs, keep


def _certify(
    omega2: np.ndarray,
    T: np.ndarray,
    Phi: np.ndarray,
    *,
    interior: Interior,
    sturm: bool,
    n_target: int | None,
    n_q: int,
    cutoff: float | None,
    solver: str,
    cache: tuple | None = None,
) -> dict:
    """`partcb.certify.ritz_bounds` of the reduced eigenpairs `project` computes.

    The Ritz vectors ``T Phi`` are formed a chunk at a time. With ``sturm`` a Sturm count
    at a shift just above the target modes proves their index, and their quadratic bounds
    are recomputed with the proven gap (from the same residuals); if it fails (a mode is
    missing) every bound falls back to the nearest-eigenvalue one. ``cache`` is
    ``(omega2, T, Phi, bounds)`` of a certificate already computed: it is returned as it
    is only for bit-identical eigenpairs of the same ``T``.
    """
    if cache is not None:
        w_c, T_c, Phi_c, b_c, _ = cache
        if T is T_c and np.array_equal(omega2, w_c) and np.array_equal(Phi, Phi_c):
            return b_c
    with dense_threads(omega2.size):  # the Ritz vectors T Phi and their Gram matrix
        r = ritz_residuals(omega2, T, interior, Phi=Phi)
        b = ritz_bounds(omega2, T, interior, residuals=r)
    if not sturm:
        return b
    # the modes the tolerance is about: the refinement's targets, or the same rule
    n = n_target or target_count(omega2, n_q, cutoff)
    n = int(min(max(n, 1), omega2.size))
    sigma = sturm_shift(omega2, b["lower"], n)  # after n, or after the cluster it is in
    res = sturm_check(interior.K, interior.M, omega2, sigma, lower=b["lower"], solver=solver)
    if res.passed:
        proved = (res.n_rom_below, sigma)
        b = ritz_bounds(omega2, T, interior, residuals=r, proved=proved)
    if not (res.passed and b["indexwise"]):
        # a mode is missing, or the count cannot tell which Ritz value is which mode
        b["error_bound"] = b["linear_bound"]
    b["sturm"] = {**res.to_dict(), "indexwise": bool(res.passed and b["indexwise"])}
    return b


def _lanczos_certificate(
    model, T, is_q, interior, n_target, tol, sturm, cutoff, solver
) -> tuple[tuple | None, RefineResult | None]:
    """The certificate of a Lanczos-started basis, on the eigenpairs `project` will have.

    Returns ``(cache, refined)``: the cache for `_certify` (its last item ``(T, T'KT,
    T'MT)``, which `partcb.rom.project` then need not compute again) and a zero-step
    `partcb.refine.RefineResult` if every target is within ``tol``, else ``(None, None)``
    (the refinement takes over).
    """
    from ..rom import congruence, reduced_modes

    K_red, M_red = congruence(model.K, T), congruence(model.M, T)
    w, Phi, _ = reduced_modes(model, K_red.copy(), M_red)
    n_q = int(is_q.sum())
    b = _certify(
        w, T, Phi, interior=interior, sturm=sturm, n_target=n_target, n_q=n_q,
        cutoff=cutoff, solver=solver,
    )  # fmt: skip
    n = int(min(max(n_target, 1), n_q))
    bound = np.asarray(b["error_bound"])
    worst = float(bound[:n].max())
    if not worst <= tol:
        return None, None
    ok = bound[:n] <= tol
    return (w, T, Phi, b, (T, K_red, M_red)), RefineResult(T, 0, [worst], bound, n, ok, n_q)
