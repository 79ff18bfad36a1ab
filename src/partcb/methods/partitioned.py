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
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from ..certify import Interior, ritz_bounds, ritz_residuals, sturm_check, sturm_shift
from ..errors import FreeFreeError, IndefiniteError, ModelError, SingularMatrixError
from ..linalg import (
    Factor,
    check_semidefinite,
    dense_modes,
    dense_one_thread,
    eigen,
    factor_with_mass_shift,
    factorize,
    local_solver,
    lowest_modes,
    mass_shift,
    n_massive,
    out_of_core,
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

__all__ = [
    "FreeFreeError",
    "SubdomainModes",
    "subdomain_eig",
    "fixed_interface_modes",
    "partitioned_basis",
    "literal_matrices",
    "literal_basis",
]


#: Most zero-energy modes of K_oo searched for (6 per floating piece); more means mechanisms.
MAX_NULL = 64

#: A mode of K_oo below this fraction of the mass shift ``alpha`` goes into the null space
#: ``Z`` (solved by inertia relief). Not the rigid-mode rule (`partcb.linalg.is_rigid`):
#: the shifted solve refines by ``alpha / (w + alpha)`` per step, so a mode far below the
#: shift is one the refinement cannot resolve, whatever the spectrum's scale. (With the
#: rigid-mode rule instead, a K_oo mode at 2.7e-11 of the scale left the 240-DOF solve
#: for T stopped at relative residual 1.0.)
NULL_SHIFT_RTOL = 1e-3

#: A subdomain mode below this fraction of its spectrum's scale loads ``T`` by the
#: floating limit direction ``M_i phi`` (parallel to ``K_i phi`` for an eigenvector):
#: not the rigid-mode rule, but where ``K_i phi`` (size ``w2``) is mostly the round-off
#: of the product (``eps * scale``), i.e. has lost more than half its digits.
FLOATING_RTOL = 1e-8

#: How error messages name a subdomain's interior block.
SUB_NAME = "k_i^o (a subdomain's block of K)"

#: Right-hand sides per block solve for T (PARDISO reaches its per-vector speed by ~32-64).
SOLVE_BLOCK = 64


@dataclass(frozen=True, eq=False)
class SubdomainModes:
    """Fixed-interface normal modes of one subdomain (Eq. 5).

    Attributes
    ----------
    index : int
        Subdomain number i.
    o, s : ndarray of int
        Global indices of its ordinary and retained DOF.
    omega2 : ndarray, shape (n_iq,)
        Eigenvalues ``lambda^o`` (ascending).
    Phi : ndarray, shape (len(o), n_iq)
        Mass-normalised eigenvectors ``Phi_i^o``.
    """

    index: int
    o: np.ndarray
    s: np.ndarray
    omega2: np.ndarray
    Phi: np.ndarray

    @property
    def n_q(self) -> int:
        """Number of kept modes n_iq."""
        return self.Phi.shape[1]


def subdomain_eig(K_i: sp.spmatrix, M_i: sp.spmatrix, n_q: int, solver: str, shift: float):
    """Lowest ``n_q`` fixed-interface modes ``(lambda^o, Phi_i^o)`` of one subdomain, Eq. (5).

    A floating subdomain (singular ``k_i^o``) is solved with a negative mass shift.
    Module-level so that process pools and Dask can ship it. Always in core and on a local
    back end (`partcb.linalg.local_solver`): a distributed or out-of-core factor only pays
    for the one big ``K_oo``, not for ARPACK's one-vector solves with small blocks.
    """
    solver = local_solver(solver)
    with out_of_core(None):
        # a floating subdomain (k_i^o singular although K_oo is not) takes the mass shift
        shift = shift or "auto"
        return lowest_modes(K_i, M_i, n_q, solver=solver, shift=shift, name=SUB_NAME)


def fixed_interface_modes(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    n_modes: Sequence[int],
    *,
    solver: str = "auto",
    shift: float = 0.0,
    executor: Executor | None = None,
) -> list[SubdomainModes]:
    """Fixed-interface normal modes of every subdomain, Eq. (5).

    Parameters
    ----------
    model : StructuralModel
    partition : Partition
    retained : ndarray of int
        Retained DOF (clamped in every subdomain problem).
    n_modes : sequence of int
        n_iq for each subdomain.
    solver : str
        Factorization back end for the shift-invert eigen-solves.
    shift : float
        Spectral shift (negative for singular ``k_i^o``).
    executor : concurrent.futures.Executor, optional
        Runs the independent subdomain problems in parallel.

    Returns
    -------
    list of SubdomainModes
    """
    n_modes = [int(n) for n in n_modes]
    if len(n_modes) != partition.n_subdomains:
        raise ModelError(
            f"{len(n_modes)} mode counts given for {partition.n_subdomains} subdomains"
        )
    is_s = np.zeros(model.n_dof, dtype=bool)
    is_s[retained] = True
    jobs = []
    for i, n_q in enumerate(n_modes):
        d = partition.dofs(i)
        o, s = d[~is_s[d]], d[is_s[d]]
        cap = n_massive(model.M[o][:, o])  # a massless DOF has no finite mode
        if n_q < 0 or n_q > cap:
            raise ModelError(
                f"subdomain {i} has {o.size} ordinary DOF ({cap} with mass); "
                f"cannot keep {n_q} modes"
            )
        jobs.append((i, o, s, n_q))
    args = [(model.K[o][:, o], model.M[o][:, o], n_q, solver, shift) for _, o, _, n_q in jobs]
    if executor is None:
        results = [subdomain_eig(*a) for a in args]
    else:
        results = list(executor.map(subdomain_eig, *zip(*args, strict=True)))
    return [
        SubdomainModes(i, o, s, w, V) for (i, o, s, _), (w, V) in zip(jobs, results, strict=True)
    ]


def _factor_K_oo(K_oo, M_oo, solver: str, free_free: str):
    """Factor ``K_oo``; detect singularity (rigid-body motion left free by the retained DOF).

    Returns ``(factor, Z, shift)`` where ``Z`` is an ``M_oo``-orthonormal basis of the
    null space of ``K_oo`` (empty if it is non-singular) and ``factor`` is of
    ``K_oo - shift M_oo``.
    """
    try:
        # singular (free-free) K_oo is positive definite once shifted; indefinite is not
        F, shift = factor_with_mass_shift(K_oo, M_oo, solver=solver, name="K_oo", probe=True)
    except SingularMatrixError:
        raise IndefiniteError(
            "K is not positive semi-definite: K_oo (K without the retained DOF) stays "
            f"singular or indefinite after a mass shift alpha = {mass_shift(K_oo, M_oo):.3g}; "
            "a stiffness matrix has no negative eigenvalue: check the element stiffnesses, "
            "their signs and the constraints"
        ) from None
    if shift == 0.0:
        return F, np.zeros((K_oo.shape[0], 0)), 0.0
    if free_free == "error":
        raise FreeFreeError(
            "K_oo (K without the retained DOF) is singular: the retained DOF do not restrain "
            "every rigid-body motion (a free-free structure). Use free_free='auto' "
            "for a mass-shifted factorization with rigid-body modes kept."
        )
    # 6 rigid-body modes per free piece: retained DOF that cut the structure into several
    # floating pieces leave more, so ask for more modes until a non-null one shows up
    n = K_oo.shape[0]
    k = min(7, n - 1)
    while True:
        w, V = lowest_modes(K_oo, M_oo, k, factor=F, shift=shift)
        null = np.abs(w) < NULL_SHIFT_RTOL * -shift
        if not null.all() or k >= n - 1:
            break
        if k >= MAX_NULL:  # asking for more would end in a dense solve of all of K_oo
            raise FreeFreeError(
                f"K_oo has more than {MAX_NULL} zero-energy modes: the model has "
                "mechanisms (unrestrained DOF), not only rigid-body motion"
            )
        k = min(2 * k, n - 1, MAX_NULL + 1)
    Z = V[:, null]
    return F, Z, shift


def _solve_K_oo(F: Factor, K_oo, M_oo, Z: np.ndarray, shift: float, R: np.ndarray) -> np.ndarray:
    """``K_oo^-1 R``; for singular ``K_oo`` the M-orthogonal pseudo-solution of ``P R``.

    With a null space ``Z`` the right-hand side is made consistent by inertia relief
    (``P = I - M Z Z'``) and solved by iterative refinement on the shifted factor.
    """
    if Z.shape[1] == 0 and shift == 0.0:
        return F.solve(R)
    R = R - M_oo @ (Z @ (Z.T @ R))
    X = np.zeros_like(R)
    nrm = np.linalg.norm(R, axis=0)
    nrm[nrm == 0] = 1.0
    prev = np.inf
    for _ in range(100):
        res = R - K_oo @ X
        err = float(np.max(np.linalg.norm(res, axis=0) / nrm))
        # stop at 1e-13 or where round-off stalls the refinement (K_oo Z is only ~0)
        if err < 1e-13 or (err > 0.5 * prev and err < 1e-8):
            break
        prev = err
        X += F.solve(res)
        X -= Z @ (Z.T @ (M_oo @ X))
    else:
        warnings.warn(
            f"shifted solve for T stopped at relative residual {err:.1e}",
            RuntimeWarning,
            stacklevel=3,
        )
    return X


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
    F, Z, shift = _factor_K_oo(K_oo, M_oo, solver, free_free)
    times["factor_K_oo"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if start in ("krylov", "lanczos"):
        if start == "lanczos" and (Z.shape[1] or shift != 0.0):
            start = "krylov"  # the projections of a free-free build are the Krylov path's
        subs = _krylov_start(partition, is_s, n_modes, tol, n_target, start)
    elif subdomain_modes is None:
        subs = fixed_interface_modes(
            model, partition, retained, n_modes, solver=solver, shift=shift, executor=executor
        )
    else:
        subs = _check_subdomain_modes(subdomain_modes, partition, is_s, n_modes)
    times["subdomain_modes"] = time.perf_counter() - t0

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
        T[o, J[0] : J[-1] + 1] = _solve_K_oo(F, K_oo, M_oo, Z, shift, R[:, J[0] : J[-1] + 1])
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
    refined = certifier = None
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
            T[np.ix_(o, q)] = _lanczos_columns(model, interior, q.size, psi_cols, T, tol, solver)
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
                    lambda R: _solve_K_oo(F, K_oo, M_oo, Z, shift, R),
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
    return Basis(T, retained, info, certifier=certifier)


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
        w_c, T_c, Phi_c, b_c = cache
        if T is T_c and np.array_equal(omega2, w_c) and np.array_equal(Phi, Phi_c):
            return b_c
    with dense_one_thread():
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
    else:
        b["error_bound"] = b["linear_bound"]
    b["sturm"] = res.to_dict()
    return b


def _lanczos_certificate(
    model, T, is_q, interior, n_target, tol, sturm, cutoff, solver
) -> tuple[tuple | None, RefineResult | None]:
    """The certificate of a Lanczos-started basis, on the eigenpairs `project` will have.

    Returns ``(cache, refined)``: the cache for `_certify` and a zero-step
    `partcb.refine.RefineResult` if every target is within ``tol``, else ``(None, None)``
    (the refinement takes over).
    """
    from ..rom import congruence, reduced_modes

    w, Phi, _ = reduced_modes(model, congruence(model.K, T), congruence(model.M, T))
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
    return (w, T, Phi, b), RefineResult(T, 0, [worst], bound, n, ok, n_q)


#: Seed of the Krylov start block (deterministic bases).
KRYLOV_SEED = 0


def _krylov_start(
    partition: Partition, is_s: np.ndarray, n_modes: Sequence[int], tol, n_target, start: str
) -> list[SubdomainModes]:
    """The one subdomain's start block ``G`` (in ``Phi``) for ``start="krylov"``."""
    if partition.n_subdomains != 1:
        raise ModelError(f"start={start!r} needs one subdomain (the whole model)")
    if not tol or not n_target:
        raise ModelError(f"start={start!r} needs a tolerance and a number of target modes")
    d = partition.dofs(0)
    o, s = d[~is_s[d]], d[is_s[d]]
    n_q = int(n_modes[0])
    if not 0 < n_q <= o.size:
        raise ModelError(f"start={start!r}: cannot start {n_q} columns on {o.size} DOF")
    if start == "lanczos":  # no start block: `_lanczos_columns` fills the columns
        return [SubdomainModes(0, o, s, np.zeros(0), np.zeros((o.size, n_q)))]
    G = np.random.default_rng(KRYLOV_SEED).standard_normal((o.size, n_q))
    return [SubdomainModes(0, o, s, np.zeros(0), G)]


#: ARPACK's tolerance on the default path: ``LANCZOS_TOL_FACTOR * sqrt(tol)``. The
#: certified eigenvalue error is quadratic in the residual (Kato-Temple), so a residual
#: of sqrt(tol) / 100 relative to the eigenvalue leaves a wide margin; ARPACK's default
#: (machine precision) took 13-17% more solves at 24 and 210 modes of the 1e4 lattice.
LANCZOS_TOL_FACTOR = 1e-2


def _lanczos_columns(
    model: StructuralModel,
    interior: Interior,
    n_q: int,
    psi_cols: np.ndarray,
    T: np.ndarray,
    tol: float,
    solver: str = "auto",
) -> np.ndarray:
    """Modal columns of ``start="lanczos"``: the lowest ``n_q`` modes less their ``Psi`` part.

    ARPACK's shift-invert Lanczos on ``(K, M)`` at ``sigma = 0`` (the certificate's mass
    shift where K is singular) with ``OPinv = K^-1``
    through the ``K_oo`` factor (`Interior.solve`: no factor of K), a fixed start vector,
    a tolerance of ``LANCZOS_TOL_FACTOR * sqrt(tol)``. Each mode ``x`` enters as
    ``x_o - Psi_o x_s``, which vanishes on the retained DOF: ``span(T)`` holds the modes.
    """
    import scipy.sparse.linalg as spla

    N = interior.n

    def op(y):
        return interior.solve(y, interior_block=False)[0]

    v0 = np.ones(N) / np.sqrt(N)  # deterministic, as `lowest_modes`
    OPinv = spla.LinearOperator((N, N), matvec=op, dtype=float)
    # sigma: the certificate's shift (the mass shift of a singular K), whose inverse
    # `Interior.solve` applies
    sig = interior.shift
    if N <= eigen.DENSE_EIG_MAX or n_q >= N - 1:  # small: ARPACK cannot, dense is exact
        X = dense_modes(model.K.toarray(), model.M.toarray(), n_q, name="K")[1]
    else:
        a_tol = LANCZOS_TOL_FACTOR * np.sqrt(tol)
        X = None
        n_sl = slices(n_q) if sig == 0.0 else 1
        if n_sl > 1:
            X = _sliced_modes(model, OPinv, n_q, a_tol, n_sl, v0, solver)
        if X is None and n_q >= BLOCK_EIG_MIN:
            X = _block_modes(interior, model.M, n_q, a_tol)
        if X is None:  # one run (or the slices could not prove their count)
            with dense_one_thread():
                w, X = spla.eigsh(model.K, k=n_q, M=model.M, sigma=sig, OPinv=OPinv,
                                  v0=v0, tol=a_tol)  # fmt: skip
            X = X[:, np.argsort(w)]
    o, s = interior.o, interior.s
    Q = X[o] - T[np.ix_(o, psi_cols)] @ X[s] if s.size else X[o]
    return Q / np.linalg.norm(Q, axis=0)


#: Modal columns from which the Lanczos start solves by blocks (`_block_modes`) instead
#: of ARPACK. ARPACK reorthogonalises with one vector at a time (memory-bound) and solves
#: one right-hand side per step; the block method solves 32 at once (16 ms a column
#: against 36 ms alone on the 1e5 lattice) and orthogonalises by matrix products. It
#: solves 2-3x as many columns, so it pays only for many modes: 1e5 lattice, 200 modes,
#: 33 s of CPU against 59 s for ARPACK (864 against 503 columns); 20 modes, 7.4 s
#: against 6.8 s (240 against 86 columns), `benchmarks/blockeig.py`.
BLOCK_EIG_MIN = 50


def _block_modes(interior: Interior, M, n_q: int, a_tol: float) -> np.ndarray | None:
    """The lowest ``n_q`` modes by `partcb.linalg.blockeig.block_eigsh`, or None.

    The block solve is `Interior.solve` (the ``K_oo`` factor and the Guyan system on the
    retained DOF, at the certificate's shift); None if the restarts run out (ARPACK then
    takes over) or if the space is too small for the block basis.
    """
    from ..linalg.blockeig import BlockEigNoConvergence, block_eigsh, fits

    if not fits(interior.n, n_q):
        return None

    def solve(Y):
        return interior.solve(Y, interior_block=False)[0]

    try:
        with dense_one_thread():
            r = block_eigsh(solve, M, n_q, sigma=interior.shift, tol=a_tol)
    except BlockEigNoConvergence:
        return None
    return r.X


#: Modes per spectrum slice of the Lanczos start (`slices`); below twice this, one run.
#: Off by default: at 1e4 DOF and 500 modes four slices of 150 took 75.8 s against
#: 70.0 s for one run (same benchmark, shared machine) and 8% more memory.
SLICE_MODES = 10**9


def slices(n_q: int) -> int:
    """Spectrum slices for ``n_q`` modes: one per `SLICE_MODES` (one run below 2x that).

    ARPACK's work for k modes grows like k^2 (it reorthogonalises ~2k Lanczos vectors,
    memory-bound); s slices of k/s modes each cost one more LDL' factorization apiece.
    """
    return 1 if n_q < 2 * SLICE_MODES else int(np.ceil(n_q / SLICE_MODES))


def _sliced_modes(model, OPinv0, n_q: int, a_tol: float, n_sl: int, v0, solver: str):
    """The lowest ``n_q`` modes by spectrum slicing, every slice's count proved, or None.

    The first slice is the lowest ``m = n_q / n_sl + 10`` modes at ``sigma = 0`` (the
    ``K_oo`` factor's ``K^-1``). Each next shift is placed by a power-law fit of the
    eigenvalues found, ``K - sigma M`` is factored (LDL', whose inertia counts the exact
    modes below sigma, Sylvester) and ARPACK finds the ``m`` modes nearest it. A slice
    whose new modes below sigma fall short of the count (a copy of a multiple eigenvalue
    that Lanczos missed, or a gap between slices) is searched again with the modes found
    deflated; if the count still fails, None (the caller runs one Lanczos instead).
    """
    import scipy.sparse.linalg as spla

    K, M = model.K, model.M
    N = K.shape[0]
    m = int(np.ceil(n_q / n_sl)) + 10
    w, X = spla.eigsh(K, k=m, M=M, sigma=0.0, OPinv=OPinv0, v0=v0, tol=a_tol)
    order = np.argsort(w)
    W, V = [w[order]], [X[:, order]]
    count = m  # the lowest m, all of them (K - 0 M is positive definite)
    while count < n_q:
        found = np.concatenate(W)
        i = np.arange(1, found.size + 1)
        h = found.size // 2
        beta, log_a = np.polyfit(np.log(i[h:]), np.log(found[h:]), 1)
        # a third of the slice below its shift: the density grows with the frequency, so
        # the m nearest modes reach less far below sigma than above
        sigma = float(np.exp(log_a) * (count + m / 3) ** beta)
        try:
            G = factorize(sp.csr_matrix(K - sigma * M), solver=solver, name="K - sigma M",
                          definite=False)  # fmt: skip
        except SingularMatrixError:
            return None  # sigma on an eigenvalue
        n_below = G.stats.get("n_neg")
        if n_below is None:
            return None  # no inertia from this back end: nothing proves the count
        top = float(found[-1])
        w, X = spla.eigsh(K, k=m, M=M, sigma=sigma, OPinv=G.linear_operator(), v0=v0,
                          tol=a_tol)  # fmt: skip
        new = w > top * (1 + 1e-9)
        W_new, V_new = w[new], X[:, new]
        missing = n_below - count - int(np.sum(W_new < sigma))
        if 0 < missing <= m // 2:
            # search again with every mode found so far deflated (M-orthogonal projection)
            Y = np.hstack([*V, V_new])
            MY = M @ Y

            def op(y, G=G, Y=Y, MY=MY):
                z = G.solve(y - MY @ (Y.T @ y))
                return z - Y @ (MY.T @ z)

            P = spla.LinearOperator((N, N), matvec=op, dtype=float)
            w2, X2 = spla.eigsh(K, k=missing + 2, M=M, sigma=sigma, OPinv=P, v0=v0,
                                tol=a_tol)  # fmt: skip
            keep = (w2 > top * (1 + 1e-9)) & (w2 < sigma)
            W_new = np.concatenate([W_new, w2[keep]])
            V_new = np.hstack([V_new, X2[:, keep]])
            missing = n_below - count - int(np.sum(W_new < sigma))
        del G
        if missing != 0:
            return None
        order = np.argsort(W_new)
        W.append(W_new[order])
        V.append(V_new[:, order])
        count = n_below + int(np.sum(W_new >= sigma))
    w = np.concatenate(W)
    X = np.hstack(V)
    order = np.argsort(w)[:n_q]
    return X[:, order]


def _check_subdomain_modes(
    subdomain_modes: Sequence[SubdomainModes],
    partition: Partition,
    is_s: np.ndarray,
    n_modes: Sequence[int] | None,
) -> list[SubdomainModes]:
    """Check precomputed fixed-interface modes against the partition and retained set."""
    subs = list(subdomain_modes)
    if len(subs) != partition.n_subdomains:
        raise ModelError(
            f"{len(subs)} sets of subdomain modes given for {partition.n_subdomains} subdomains"
        )
    for i, sm in enumerate(subs):
        d = partition.dofs(i)
        if not (np.array_equal(sm.o, d[~is_s[d]]) and np.array_equal(sm.s, d[is_s[d]])):
            raise ModelError(f"the precomputed modes of subdomain {i} are for other DOF sets")
    if n_modes is not None and [int(n) for n in n_modes] != [sm.n_q for sm in subs]:
        raise ModelError("n_modes does not match the precomputed subdomain modes")
    return subs


def literal_matrices(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    subs: Sequence[SubdomainModes],
) -> dict[str, np.ndarray]:
    """Dense ``Psi~``, ``T~``, ``Kd``, ``Km`` of Eq. (9)-(11), in global DOF order.

    For small models only: this is the literal construction the theorem path is
    tested against.

    Returns
    -------
    dict
        ``Psi``, ``Ttilde``, ``Kd``, ``Km`` (dense arrays).
    """
    N = model.n_dof
    K = model.K.toarray()
    is_s = np.zeros(N, dtype=bool)
    is_s[retained] = True
    Psi = np.zeros((N, N))
    n_r = sum(sm.n_q + sm.s.size for sm in subs)
    Tt = np.zeros((N, n_r))
    Kd = np.zeros((N, N))
    Km = np.zeros((N, N))
    o_all = np.flatnonzero(~is_s)
    Km[np.ix_(o_all, o_all)] = K[np.ix_(o_all, o_all)]
    c = 0
    for sm in subs:
        o, s = sm.o, sm.s
        k_o = K[np.ix_(o, o)]
        others = np.setdiff1d(np.arange(N), np.concatenate([o, s]))
        Psi[np.ix_(o, others)] = -np.linalg.solve(k_o, K[np.ix_(o, others)])  # Eq. 4
        Tt[o, c : c + sm.n_q] = sm.Phi
        c += sm.n_q
        Tt[np.ix_(o, np.arange(c, c + s.size))] = -np.linalg.solve(k_o, K[np.ix_(o, s)])
        Tt[s, np.arange(c, c + s.size)] = 1.0
        c += s.size
        Kd[np.ix_(o, o)] = k_o
        Kd[np.ix_(s, s)] = K[np.ix_(s, s)]
        Km[np.ix_(s, s)] = K[np.ix_(s, s)]
    return {"Psi": Psi, "Ttilde": Tt, "Kd": Kd, "Km": Km}


def literal_basis(
    model: StructuralModel,
    partition: Partition,
    retained: np.ndarray,
    subs: Sequence[SubdomainModes],
) -> np.ndarray:
    """``T = (I - Psi~)^-1 T~`` by a direct dense solve of Eq. (9) (small models only)."""
    L = literal_matrices(model, partition, retained, subs)
    return np.linalg.solve(np.eye(model.n_dof) - L["Psi"], L["Ttilde"])
