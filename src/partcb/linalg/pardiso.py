"""Intel MKL PARDISO through ``pypardiso``, one solver instance (handle) per `Factor`.

Symmetric positive definite mode (``mtype=2``, upper triangle in CSR), or symmetric
indefinite (``mtype=-2``) with its inertia; out of core inside `out_of_core`.
"""

from __future__ import annotations

import ctypes
import functools
import os

import numpy as np
import scipy.sparse as sp

from ..errors import OutOfMemoryError, PartcbError, SingularMatrixError
from .backend import Backend, Built, check_pivots, ooc_budget

__all__ = ["BACKEND", "build", "load_mkl_rt"]


@functools.cache
def load_mkl_rt() -> None:
    """Load MKL's runtime once and tell pypardiso where it is (``PYPARDISO_MKL_RT``).

    Without the variable every ``PyPardisoSolver()`` searches the whole environment
    tree for the library (0.2-0.5 s each, more than a subdomain's factorization); worker
    processes inherit it.
    """
    # Intel OpenMP threads spin for 200 ms after each parallel region by default; on a
    # few cores they then steal the CPU from the next BLAS call (measured: T'KT after a
    # PARDISO solve 15x slower, the solve itself 2x). Must be set before MKL starts.
    os.environ.setdefault("KMP_BLOCKTIME", "0")
    path = os.environ.get("PYPARDISO_MKL_RT")
    if path:
        lib = ctypes.CDLL(path)
    else:
        from pypardiso import PyPardisoSolver

        lib = PyPardisoSolver().libmkl
        path = getattr(lib, "_name", None)
        if path:
            os.environ["PYPARDISO_MKL_RT"] = path
    # Determinism: with MKL_DYNAMIC on (its default) MKL may run fewer threads than
    # set when the machine is busy, which changes PARDISO's summation order.
    set_dynamic = getattr(lib, "MKL_Set_Dynamic", None)
    if set_dynamic is not None:
        set_dynamic(ctypes.c_int(0))


def _pardiso_entry(ps):
    """MKL's ``pardiso`` C entry point with all arguments as plain pointers.

    ``CDLL[name]`` gives a fresh function object, so these argtypes do not touch the
    ones pypardiso set on its own.
    """
    fn = ps.libmkl["pardiso"]
    fn.argtypes = [ctypes.c_void_p] * 16
    fn.restype = None
    return fn


def build(A: sp.spmatrix, name: str, definite: bool = True, stats: dict | None = None) -> Built:
    """PARDISO Cholesky (``mtype=2``) or LDL' (``mtype=-2``), out of core if asked (`Build`)."""
    from pypardiso import PyPardisoSolver

    load_mkl_rt()
    n = A.shape[0]
    mtype = 2 if definite else -2  # real SPD (Cholesky) or real symmetric indefinite (LDL')
    if definite and not np.all(A.diagonal() > 0):  # SPD: a positive, stored diagonal
        raise SingularMatrixError(f"{name} is not positive definite: a diagonal entry is <= 0")
    # mtype 2/-2 read the upper triangle
    U = sp.triu(A, format="csr").astype(np.float64)
    U.sort_indices()
    data = np.ascontiguousarray(U.data)
    ia = (U.indptr + 1).astype(np.int32)  # one-based, kept for every solve call
    ja = (U.indices + 1).astype(np.int32)
    del U
    # One PyPardisoSolver (one PARDISO handle ``pt``) per Factor: pypardiso's module-level
    # spsolve shares one, so two live factorizations through it would clobber each other.
    ps = PyPardisoSolver(mtype=mtype)
    ip = ps.iparm
    ip[0] = 1  # use the values below, not PARDISO's defaults for everything
    cnr = os.environ.get("PARTCB_PARDISO_CNR", "") not in ("", "0")
    # nested-dissection ordering (METIS), its OpenMP version unless bitwise reproducible
    # solves are asked for (MKL forbids it with CNR). The same permutation; 1e5 lattice,
    # the analysis phase 0.8-1.0 s against 1.2-1.6 s, alternated (2026-12-24)
    ip[1] = 2 if cnr else 3
    if not definite:
        ip[9] = 8  # pivot perturbation 1e-8, Bunch-Kaufman pivoting
        ip[10] = 1  # scaling and weighted matching: MKL's advice for indefinite matrices
        ip[12] = 1
    ip[17] = -1  # report the factor's nonzeros in iparm[17]
    ip[55] = 1  # allow pardiso_getdiag (pivots, for the singularity test)
    if cnr:
        # bitwise reproducible solves (MKL's conditional numerical reproducibility): the
        # threads of a default solve sum in a varying order, so two runs of the same
        # build differ in the last bits. Not the default: one-vector solves took 2.2x as
        # long (1e5 lattice: 91 ms against 41 ms; blocks of 32 about the same)
        ip[33] = max(1, int(ps.libmkl.MKL_Get_Max_Threads()))
    ooc_mb = ooc_budget()
    if ooc_mb is not None:
        # out of core: MKL reads its in-core budget from the environment at each phase 1.
        # (MKL_PARDISO_OOC_PATH gave error -10 here: the files go to the working folder.)
        os.environ["MKL_PARDISO_OOC_MAX_CORE_SIZE"] = str(max(1, int(ooc_mb)))
        ip[59] = 2
    entry = _pardiso_entry(ps)
    perm = np.zeros(n, dtype=np.int32)

    def call(phase: int, B: np.ndarray, X: np.ndarray) -> int:
        err = ctypes.c_int32(0)
        i32 = lambda v: ctypes.byref(ctypes.c_int32(v))  # noqa: E731
        ptr = lambda arr: arr.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        nrhs = 1 if B.ndim == 1 else B.shape[1]
        entry(
            ptr(ps.pt), i32(1), i32(1), i32(mtype), i32(phase), i32(n), ptr(data), ptr(ia),
            ptr(ja), ptr(perm), i32(nrhs), ptr(ip), i32(0), ptr(B), ptr(X), ctypes.byref(err),
        )  # fmt: skip
        return err.value

    release = lambda: ps.free_memory(everything=True)  # noqa: E731
    dummy = np.zeros(n)
    err = call(12, dummy, dummy.copy())  # analysis + numerical factorization
    if err:
        release()
        if err == -4:  # zero or negative pivot: not positive definite
            raise SingularMatrixError(f"{name} is not positive definite (PARDISO error -4)")
        if err == -2:
            raise OutOfMemoryError(f"PARDISO ran out of memory factorizing {name}")
        raise PartcbError(f"PARDISO failed on {name} with error {err}")
    nnz = int(ip[17])
    if stats is not None and ooc_mb is not None:
        # MKL writes its factor to fixed names (mkl_pardiso_*.bin) in the working folder,
        # so what went to disk is measured there; 8 bytes per factor entry if not found
        files = [f for f in os.listdir(".") if f.startswith("mkl_pardiso_")]
        disk = sum(os.path.getsize(f) for f in files) / 1e6 if files else 8e-6 * nnz
        stats.update(out_of_core=True, ooc_disk_mb=disk, ooc_core_mb=float(ooc_mb))
    if stats is not None and not definite:
        # iparm(22)/(23): numbers of positive and negative pivots of the LDL' factor;
        # iparm(14): pivots perturbed to 1e-8 (the count is for a perturbed matrix then)
        stats.update(n_pos=int(ip[21]), n_neg=int(ip[22]), n_perturbed=int(ip[13]))
    df, da, gerr = np.zeros(n), np.zeros(n), ctypes.c_int32(0)
    ps.libmkl.pardiso_getdiag(
        ps.pt.ctypes.data_as(ctypes.c_void_p),
        df.ctypes.data_as(ctypes.c_void_p),
        da.ctypes.data_as(ctypes.c_void_p),
        ctypes.byref(ctypes.c_int32(1)),
        ctypes.byref(gerr),
    )
    if definite and gerr.value == 0:  # df: the LDL' pivots of the Cholesky factor
        try:
            check_pivots(df, name)
        except SingularMatrixError:
            release()
            raise

    def solve(B: np.ndarray) -> np.ndarray:
        # phase 33 on the stored factor, the whole block in one call; column-major in
        # and out, so a Fortran-ordered block is neither copied nor transposed.
        B = np.asfortranarray(B)
        X = np.empty_like(B, order="F")
        err = call(33, B, X)
        if err:
            raise PartcbError(f"PARDISO solve with {name} failed with error {err}")
        return X

    return solve, nnz, release


BACKEND = Backend("pardiso", build, requires=("pypardiso",), install="pip install pypardiso")
